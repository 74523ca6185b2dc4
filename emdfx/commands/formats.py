"""``emdfx formats``: the fixed-point format of every stage and every quantised constant.

Prints two tables from a :class:`fixedpoint.PixelEMDConfig` / :class:`fixedpoint.ESTMDConfig`
(the defaults, or a TOML ``--config``): per stage its format, word width, rounding, overflow rule,
the golden range the format holds and the range the stage reaches, the LSB in golden units and
what the stage is; then per constant its float value, its integer word and the quantisation error.
"""

import argparse
from pathlib import Path

import pipelines

__all__ = ["add_parser", "run", "format_table", "constant_table", "line_buffer_line"]

DESCRIPTION = """\
Print the fixed-point format of every stage of the integer model (format, width, rounding,
overflow rule, the golden range the format holds and the range the stage reaches, the LSB in
golden units, what the stage is) and every quantised constant (float value, integer word,
quantisation error in golden units), and for the ESTMD the hardware's line-buffer bits per
receptor column (the retina window and the two lateral-inhibition windows, which grow with
li_scale). The config is the default one, or --config FILE (the TOML
layout of PixelEMDConfig.to_toml() / ESTMDConfig.to_toml()). A config with a format too narrow
for its stage is refused with the stage named."""

EPILOG = """\
examples:
  emdfx formats pixel-emd
  emdfx formats estmd --config estmd.toml

exit status: 0 on success, 2 on a bad or unreadable config."""


def add_parser(sub):
    p = sub.add_parser(
        "formats", help="print the stage formats and quantised constants of the integer model",
        description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pipeline", choices=pipelines.NAMES, help="which motion detector")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="TOML integer-model config (default: the default formats)")
    return p


def _config(pipeline, path):
    cls = pipelines.get(pipeline).config_class
    return cls.default() if path is None else cls.from_toml(Path(path))


def _num(v):
    return "-" if v is None else f"{v:.6g}"


def _table(header, rows):
    """Left-aligned columns, two spaces apart, with a rule under the header."""
    cells = [header] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def format_table(config):
    """The stage table as text."""
    header = ["stage", "format", "bits", "rounding", "overflow", "holds", "reaches", "lsb", "what"]
    rows = []
    for r in config.format_rows():
        fmt = config.formats[r["stage"]]
        hold_lo, hold_hi = fmt.value_range()
        lo, hi = r["range"]
        reaches = "(constants)" if lo is None else f"[{_num(lo)}, {_num(hi)}]"
        rows.append([r["stage"], r["format"], r["width"], r["rounding"], r["overflow"],
                     f"[{_num(hold_lo)}, {_num(hold_hi)}]", reaches, f"{r['lsb']:.6g}", r["what"]])
    return _table(header, rows)


def constant_table(config):
    """The constant table as text."""
    header = ["constant", "value", "word", "format", "error"]
    rows = [[r["name"], f"{r['value']:.10g}", r["word"], r["format"] or "-", f"{r['error']:+.3g}"]
            for r in config.constant_rows()]
    return _table(header, rows)


def line_buffer_line(config):
    """The ESTMD hardware's line-buffer cost per receptor column, by part (None for the pixelEMD,
    whose line buffers do not depend on the formats alone)."""
    if config.PIPELINE != pipelines.ESTMD.name:
        return None
    per = pipelines.ESTMD.hardware.line_buffer_bits_per_column(config)
    p = config.params
    parts = ", ".join(f"{k} {v}" for k, v in per.items() if v)
    return (f"line buffers (hardware): {sum(per.values())} bits per receptor column ({parts}; li_scale={p.li_scale}: "
            f"{5 * p.li_scale - 1} lines per channel), times width // subsample (subsample={p.subsample}) "
            "for a frame")


def run(args):
    config = _config(args.pipeline, args.config)
    source = f"config {args.config}" if args.config else "default config"
    print(f"emdfx {args.pipeline} integer model, {source}")
    print()
    print(format_table(config))
    print()
    print(constant_table(config))
    lb = line_buffer_line(config)
    if lb:
        print()
        print(lb)
    return 0
