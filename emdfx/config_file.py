"""The commented starting config that ``emdfx config`` writes.

:func:`config_text` gives a TOML file with every parameter of a pipeline (each with its meaning and
units, taken from the parameter class's numpydoc docstring, so there is one description of a
parameter, in the code) and, when the integer model can take the parameters, every stage's
fixed-point format (each with the stage's description). ``emdfx run --config`` reads it back to the
same parameters and formats (``tests/test_emdfx_config_file.py``).

The frame rate is written only when it was asked for (``fps_set``): a config that names no
``fps`` lets the run take ``--fps``, else the video's own rate, else 30, instead of a 30 that would
silently override a 60 fps video.
"""

import dataclasses
import re
import textwrap

import pipelines
from emdfx_base.toml_types import toml_value

__all__ = ["field_docs", "config_text", "FORMAT_HELP"]

WIDTH = 99

#: What the keys of a ``[formats.STAGE]`` table mean (the fields of :class:`fixedpoint.Format`).
FORMAT_HELP = (
    "A stage's word is signed + int_bits + frac_bits bits wide and holds value * 2**gain / unit "
    "(golden units): signed (two's complement), int_bits (integer bits, not counting the sign; may "
    "be negative), frac_bits (fraction bits), rounding (floor, half_up or half_even, used when the "
    "stage drops fraction bits), overflow (saturate or wrap; counted either way), gain (power-of-two "
    "stage gain), unit (value of one integer unit at gain 0; 1/255 for grey levels).")


def field_docs(cls):
    """``{field: (type text, description)}`` from the ``Parameters`` or ``Attributes`` section of
    ``cls``'s numpydoc docstring; an entry ``a, b : float`` describes both fields."""
    doc = textwrap.dedent("\n".join((cls.__doc__ or "").splitlines()[1:]))
    lines = doc.splitlines()
    out = {}
    i = 0
    while i < len(lines) and not (lines[i].strip() in ("Parameters", "Attributes")
                                  and i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}):
        i += 1
    i += 2
    entry = None
    while i < len(lines):
        line = lines[i]
        if line and not line[0].isspace():
            if i + 1 < len(lines) and lines[i + 1].strip() and set(lines[i + 1].strip()) == {"-"}:
                break   # the next section
            names, _, kind = line.partition(":")
            entry = ([n.strip() for n in names.split(",") if n.strip()], kind.strip(), [])
            for n in entry[0]:
                out[n] = entry
        elif entry is not None and line.strip():
            entry[2].append(line.strip())
        i += 1
    return {n: (kind, " ".join(desc)) for n, (_, kind, desc) in out.items()}


def _summary(cls):
    """The docstring's first paragraph, without reST markup."""
    para = textwrap.dedent((cls.__doc__ or "").strip()).split("\n\n")[0]
    return _plain(" ".join(para.split()))


def _plain(text):
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text)
    return text.replace("``", "")


def _comment(text, indent=""):
    return textwrap.wrap(_plain(text), WIDTH, initial_indent=f"{indent}# ", subsequent_indent=f"{indent}# ",
                         break_on_hyphens=False) or [f"{indent}#"]


def config_text(pipeline, params, *, fps_set=False, command=None):
    """The commented TOML text of a starting config.

    Parameters
    ----------
    pipeline : str
    params : golden parameter object of ``pipeline``
    fps_set : bool
        Write ``fps`` as a value (the user gave it); else as a commented-out line.
    command : str, optional
        The command that wrote the file (its first comment).

    Returns
    -------
    text : str
    formats : bool
        Whether ``[formats]`` tables were written (not for parameters the integer model refuses,
        e.g. the pixelEMD thesis preset; the file says why).
    """
    from emdfx_base.errors import ParameterError

    p = pipelines.get(pipeline)
    docs = field_docs(p.params_class)
    try:
        config = p.config_class.default(params)
        why_not = None
    except ParameterError as exc:
        config, why_not = None, str(exc)
    lines = [f"# emdfx {pipeline} configuration: every parameter with its meaning, and the integer model's",
             "# stage formats." + (f" Written by: {command}" if command else ""),
             f"# Use: emdfx run {pipeline} INPUT --config FILE [--model fixed]. The command line wins over",
             "# this file: --set NAME=VALUE (and --subsample, --polarity), --preset, --fps.",
             f'pipeline = "{pipeline}"', "", "[params]"]
    lines += _comment(_summary(p.params_class))
    for f in dataclasses.fields(params):
        kind, desc = docs.get(f.name, ("", ""))
        lines.append("")
        lines += _comment(f"{f.name} ({kind}): {desc}" if kind else f"{f.name}: {desc}")
        value = toml_value(getattr(params, f.name))
        if f.name == "fps" and not fps_set:
            lines += _comment("Not set here, so a run takes --fps, else the video's own rate, else "
                              f"{params.fps:g}. Uncomment to fix the rate for every run of this file:")
            lines.append(f"# fps = {value}")
        else:
            lines.append(f"{f.name} = {value}")
    lines.append("")
    if config is None:
        lines += _comment(f"No [formats]: the integer model (--model fixed) cannot take these parameters "
                          f"({why_not}).")
    else:
        lines += _comment("[formats.STAGE]: the integer model's (--model fixed) fixed-point format of every "
                          "stage; the golden model ignores them. " + FORMAT_HELP)
        lines += _comment(f"These are the default formats for the parameters above at {params.fps:g} fps "
                          "(stage gains and constants depend on the frame rate): for the integer model "
                          "at another rate write the file with emdfx config --fps RATE.")
        for stage in p.config_class.STAGES:
            lines += ["", f"[formats.{stage}]"] + _comment(p.config_class.DESCRIPTIONS.get(stage, stage))
            lines += [f"{k} = {toml_value(v)}" for k, v in config.formats[stage].to_dict().items()]
    return "\n".join(lines) + "\n", config is not None
