"""Type checks of values read from TOML files, shared by every reader of a config.

TOML has its own types (boolean, integer, float, string, table, array); a parameter dataclass
declares Python ones. :func:`check_toml_types` refuses a mismatch with a message that names the
key, the expected type and the file, before any value reaches a constructor (whose own error,
e.g. ``int("yes")``, would name none of them).
"""

import dataclasses
import math

from .errors import ParameterError

__all__ = ["check_toml_types", "param_types", "read_toml", "toml_value"]


def read_toml(path, what):
    """Parse the TOML file ``path``; every failure an InputError ``"{what} {path}: ..."``."""
    import tomllib

    from .errors import InputError

    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"{what} {path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{what} {path}: is a folder, not a TOML file") from None
    except OSError as exc:
        raise InputError(f"{what} {path}: cannot read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{what} {path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"{what} {path}: not a text file (not UTF-8)") from None

_TYPE_NAMES = {bool: "a boolean (true or false)", int: "an integer", float: "a number", str: "a string"}


def param_types(cls):
    """``{field: type}`` of a parameter dataclass, from its annotations (``float = None`` is float)."""
    return {f.name: f.type for f in dataclasses.fields(cls) if f.type in _TYPE_NAMES}


def check_toml_types(table, types, where):
    """Refuse a TOML value of the wrong type, naming the key, the expected type and ``where``.

    ``types`` maps keys to ``bool``, ``int``, ``float`` (an integer is taken too) or ``str``; keys
    not in it are left to the caller.

    Raises
    ------
    ParameterError
    """
    for key, value in table.items():
        want = types.get(key)
        if want is None:
            continue
        if want is float:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        elif want is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok = isinstance(value, want)
        if not ok:
            raise ParameterError(f"{where}: {key} must be {_TYPE_NAMES[want]}, got {value!r} "
                                 f"({_toml_type_name(value)})")


def _toml_type_name(value):
    for t, name in ((bool, "boolean"), (int, "integer"), (float, "float"), (str, "string"), (dict, "table"),
                    (list, "array")):
        if isinstance(value, t):
            return name
    return type(value).__name__


def toml_value(v):
    """A bool, int, float or str as a TOML value (``true``, ``3``, ``1.5``, ``"a"``); the exact
    float (``repr``); ParameterError for anything TOML cannot hold (None, inf, nan, other types)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v) or math.isnan(v):
            raise ParameterError(f"cannot write {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if v is None:
        raise ParameterError("cannot write None to TOML")
    raise ParameterError(f"cannot write {type(v).__name__} to TOML")
