"""Model parameters from the command line: ``--set NAME=VALUE``, ``--subsample``, ``--polarity``.

Shared by ``emdfx run`` and ``emdfx config``. :func:`add_param_options` adds the options to a
parser, :func:`from_args` turns them into an :class:`Overrides`: the parameter values (applied
over the ``--config`` file's ``[params]``) and, for the integer model, per-stage format changes
(``--set formats.li.frac_bits=18``, applied over the config's or the default formats).

A value is read as a TOML value (``3``, ``1.5``, ``true``, ``"light"``); a bare word that is not
one (``light``) is taken as a string. It is then checked exactly as the same key in a TOML
``[params]`` or ``[formats.STAGE]`` table (:func:`emdfx_base.toml_types.check_toml_types`), so a
wrongly typed ``--set`` gives the message the file would, naming the ``--set`` instead of the file.
"""

import dataclasses
import math
import tomllib

import pipelines
from emdfx_base.errors import ParameterError
from emdfx_base.toml_types import check_toml_types, param_types
from golden.estmd import POLARITIES

__all__ = ["Overrides", "add_param_options", "from_args", "parse_sets", "parse_value", "parse_target_size",
           "SHORTCUTS", "TARGET_FIELDS"]

#: Options that are shorthand for one ``--set NAME=VALUE``: option -> (parameter, type, choices).
SHORTCUTS = {
    "subsample": (int, None, "pixels per receptor side: each NxN block of input pixels becomes one receptor"),
    "polarity": (str, POLARITIES, "target contrast: dark (default), light, or both"),
}


@dataclasses.dataclass(frozen=True)
class Overrides:
    """Parameter values and format changes from the command line.

    Attributes
    ----------
    params : dict
        ``{parameter: value}``, applied over the config file's ``[params]``.
    formats : dict
        ``{stage: {key: value}}`` for the integer model, applied over its formats.
    sources : dict
        ``{parameter or "formats.stage.key": the option that set it}`` (for messages).
    """

    params: dict = dataclasses.field(default_factory=dict)
    formats: dict = dataclasses.field(default_factory=dict)
    sources: dict = dataclasses.field(default_factory=dict)

    def __bool__(self):
        return bool(self.params or self.formats)

    def source_of(self, message):
        """The option behind an error ``message`` that starts with a parameter's name, or None."""
        word = str(message).replace("=", " ").split(" ", 1)[0]
        return self.sources.get(word)

    def words(self):
        """The overrides as ``NAME=VALUE`` words (for the metadata and the summary)."""
        out = [f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}" for k, v in self.params.items()]
        out += [f"formats.{s}.{k}={v}" for s, t in self.formats.items() for k, v in t.items()]
        return out


def _pipelines_with(field):
    return [n for n, p in pipelines.PIPELINES.items() if field in {f.name for f in dataclasses.fields(p.params_class)}]


def add_param_options(parser):
    """Add ``--set NAME=VALUE`` (repeatable) and the shortcuts (:data:`SHORTCUTS`) to ``parser``."""
    for name, (kind, choices, what) in SHORTCUTS.items():
        only = ", ".join(_pipelines_with(name))
        parser.add_argument(f"--{name}", type=kind, choices=choices, default=None,
                            metavar=None if choices else "N", help=f"{only} only: {what} (same as --set {name}=...)")
    parser.add_argument("--target-size", metavar="SIZE", default=None, dest="target_size",
                        help=f"{pipelines.ESTMD.name} only: the target's size in input pixels, N or HxW (e.g. 6x10); "
                             "sets subsample, blur_size, blur_sigma and li_scale by the rule of docs/models.md "
                             "('Target scale'); --subsample and --set win over it")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="set",
                        help="set one model parameter (repeatable), e.g. --set blur_size=1 --set tau_fast=5; "
                             "the names, meanings and units are those of `emdfx config` and docs/models.md; "
                             "formats.STAGE.KEY=VALUE changes one stage format of the integer model "
                             "(--model fixed), e.g. --set formats.li.frac_bits=18")


def parse_value(text):
    """A ``--set`` value as TOML reads it (``3`` int, ``1.5`` float, ``true`` bool, ``"a"`` string);
    anything TOML does not take (a bare word such as ``light``) is the string itself."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


#: The parameters ``--target-size`` derives (``golden.ESTMDParams.for_target``).
TARGET_FIELDS = ("subsample", "blur_size", "blur_sigma", "li_scale")


def parse_target_size(text):
    """``N`` or ``HxW`` (input pixels, > 0) as a number or an ``(H, W)`` pair."""
    parts = str(text).lower().split("x")
    try:
        values = [float(v) for v in parts]
    except ValueError:
        values = []
    if len(values) not in (1, 2) or not all(math.isfinite(v) and v > 0 for v in values):
        raise ParameterError(f"--target-size {text}: give the target's size in input pixels, N or HxW (e.g. 6x10)")
    return values[0] if len(values) == 1 else tuple(values)


def parse_sets(texts, pipeline, *, model="golden", shortcuts=None, target_size=None):
    """The ``--set`` words (and the shortcut options' values) of ``pipeline`` as :class:`Overrides`.

    Parameters
    ----------
    texts : sequence of str
        ``NAME=VALUE`` or ``formats.STAGE.KEY=VALUE`` (``params.NAME=VALUE`` is taken too).
    pipeline : str
    model : {"golden", "fixed"}
        Format changes are refused for the golden model (it has no formats).
    shortcuts : dict, optional
        ``{option name: value}`` of the :data:`SHORTCUTS` options (None values are ignored).
    target_size : str, optional
        ``--target-size``: fills in :data:`TARGET_FIELDS` from ``ESTMDParams.for_target`` where
        neither a shortcut nor a ``--set`` gave them.

    Raises
    ------
    ParameterError
        For a word without ``=``, an unknown parameter, stage or format key, a value of the wrong
        type (the message of the TOML check), a format change for the golden model, a shortcut
        the pipeline does not have, or two different values for one name.
    """
    p = pipelines.get(pipeline)
    cls = p.params_class
    fields = sorted(f.name for f in dataclasses.fields(cls))
    params, formats, sources = {}, {}, {}

    def put(key, value, source, table, where):
        if key in table and table[key] != value:
            raise ParameterError(f"{source}: {where} set twice, to {table[key]!r} and {value!r}")
        table[key] = value
        sources[where] = source

    for name, value in (shortcuts or {}).items():
        if value is None:
            continue
        if name not in fields:
            raise ParameterError(f"--{name} applies to {', '.join(_pipelines_with(name))} only "
                                 f"(the {pipeline} has no parameter {name})")
        put(name, value, f"--{name} {value}", params, name)
    for text in texts or ():
        source = f"--set {text}"
        name, eq, raw = str(text).partition("=")
        name = name.strip()
        if not eq or not name:
            raise ParameterError(f"{source}: expected NAME=VALUE, e.g. --set blur_size=1")
        value = parse_value(raw.strip())
        path = name.split(".")
        if path[0] == "params" and len(path) == 2:
            path = path[1:]
        if path[0] == "formats":
            stages = list(p.config_class.STAGES)
            from fixedpoint.config import FORMAT_TYPES
            if len(path) != 3:
                raise ParameterError(f"{source}: a format is set as formats.STAGE.KEY=VALUE "
                                     f"(KEY one of {', '.join(FORMAT_TYPES)})")
            _, stage, key = path
            if model != "fixed":
                raise ParameterError(f"{source}: formats belong to the integer model; add --model fixed")
            if stage not in stages:
                raise ParameterError(f"{source}: unknown {pipeline} stage {stage!r}; stages are {', '.join(stages)}")
            if key not in FORMAT_TYPES:
                raise ParameterError(f"{source}: unknown format key {key!r}; keys are {', '.join(FORMAT_TYPES)}")
            check_toml_types({key: value}, FORMAT_TYPES, f"{source}: [formats.{stage}]")
            put(key, value, source, formats.setdefault(stage, {}), f"formats.{stage}.{key}")
            continue
        name = path[0] if len(path) == 1 else name
        if len(path) != 1 or name not in fields:
            raise ParameterError(f"{source}: unknown {pipeline} parameter {name!r}; valid: {', '.join(fields)}")
        types = param_types(cls)
        check_toml_types({name: value}, types, f"{source}: [params]")
        if types.get(name) is float:
            value = float(value)
        put(name, value, source, params, name)
    if target_size is not None:
        if not hasattr(cls, "for_target"):
            raise ParameterError(f"--target-size applies to {pipelines.ESTMD.name} only")
        derived = cls.for_target(parse_target_size(target_size), subsample=params.get("subsample"))
        for name in TARGET_FIELDS:
            if name not in params:
                put(name, getattr(derived, name), f"--target-size {target_size}", params, name)
    return Overrides(params, formats, sources)


def from_args(args, pipeline, model="golden"):
    """:func:`parse_sets` of a parsed ``args`` (from a parser given :func:`add_param_options`)."""
    shortcuts = {name: getattr(args, name, None) for name in SHORTCUTS}
    return parse_sets(getattr(args, "set", None) or (), pipeline, model=model, shortcuts=shortcuts,
                      target_size=getattr(args, "target_size", None))
