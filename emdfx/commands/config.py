"""``emdfx config``: write a complete, commented starting config for ``emdfx run --config``."""

import argparse
import os

import pipelines
from emdfx_base.atomic import atomic_write
from emdfx_base.errors import InputError, ParameterError

from ..config_file import config_text
from ..models import PIPELINES, PRESETS, golden_params
from ..overrides import add_param_options, parse_sets, SHORTCUTS

DESCRIPTION = """\
Write a TOML config with every parameter of a pipeline (its meaning and units as a comment
beside it) and the integer model's per-stage formats, as a starting point to edit. emdfx run
--config FILE reads it back to the same parameters and formats.

The frame rate is written only with --fps (or --set fps=...): without it the file names no fps,
so a run takes --fps, else the video's own rate, else 30."""

EPILOG = """\
examples:
  emdfx config estmd --out estmd.toml
  emdfx config estmd --subsample 3 --set blur_size=1 --polarity light --out estmd.toml
  emdfx config pixel-emd --preset thesis --out thesis.toml
  emdfx config estmd --fps 60 --out estmd60.toml    # for --model fixed on a 60 fps clip
  emdfx run estmd clip.mp4 --config estmd.toml --out out/mine

exit status: 0 on success, 2 on bad parameters (one-line message, nothing written)."""


def add_parser(sub):
    p = sub.add_parser("config", help="write a commented starting config (all parameters and formats)",
                       description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pipeline", choices=PIPELINES, help="which motion detector")
    p.add_argument("--out", required=True, metavar="FILE.toml", help="the config file to write (replaced if it exists)")
    p.add_argument("--preset", choices=PRESETS, default=None,
                   help=f"{', '.join(n for n, q in pipelines.PIPELINES.items() if q.presets)} only: the parameter set "
                        "to start from")
    p.add_argument("--fps", type=float, default=None, metavar="F",
                   help="write this frame rate into the file (default: none, the run takes the video's)")
    add_param_options(p)
    return p


def _command(args):
    parts = ["emdfx config", args.pipeline]
    for flag, value in (("--preset", args.preset), ("--fps", args.fps),
                        *((f"--{n}", getattr(args, n)) for n in SHORTCUTS), ("--target-size", args.target_size)):
        if value is not None:
            parts += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    parts += [f"--set {t}" for t in args.set]
    return " ".join(parts)


def run(args):
    if not args.out.endswith(".toml"):
        raise ParameterError(f"--out {args.out}: give a .toml file name")
    overrides = parse_sets(args.set, args.pipeline, model="fixed",
                           shortcuts={name: getattr(args, name) for name in SHORTCUTS}, target_size=args.target_size)
    if overrides.formats:
        raise ParameterError(f"{next(iter(overrides.sources.values()))}: emdfx config writes the default formats "
                             "for the parameters; edit [formats] in the file instead")
    params, source = golden_params(args.pipeline, preset=args.preset, fps=args.fps, overrides=overrides)
    text, formats = config_text(args.pipeline, params, fps_set=source in ("--fps", "--set"), command=_command(args))
    if os.path.isdir(args.out):
        raise InputError(f"--out {args.out}: is a folder; give a .toml file name")
    parent = os.path.dirname(os.path.abspath(args.out))
    try:
        os.makedirs(parent, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {args.out}: cannot create the folder {parent} ({exc.strerror or exc})") from None
    with atomic_write(args.out, "w", encoding="utf-8") as fh:
        fh.write(text)
    print(f"wrote {args.out}: {args.pipeline} parameters" + (" and integer-model formats" if formats else
                                                           " (no formats: the integer model cannot take them)")
          + (f", fps {params.fps:g}" if source in ("--fps", "--set") else ", no fps (the run takes the video's)"))
    return 0
