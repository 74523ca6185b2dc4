"""``emdfx tune estmd``: search the ESTMD's parameters for the best hit rate on a clip with a truth track.

Reads the clip (frames from ``--frames A``, default 0, up to the last truth frame, or to ``B``),
the truth CSV and the base parameters (``--config``, ``--fps``), runs
:func:`studies.tune.tune` and writes :func:`studies.tune.write_report`'s ``best.toml``,
``trials.csv``, ``summary.txt``, plots and ``report.md`` into ``--out`` atomically.
"""

import argparse
import os
import sys

import numpy as np

import pipelines
from emdfx_base.atomic import check_out_dir
from emdfx_base.errors import InputError, ParameterError
from emdfx_base.truth import read_truth, truth_track

from ..io import parse_frames, read_clip
from ..models import check_config, golden_params

__all__ = ["add_parser", "run", "DEFAULT_TRIALS"]

DEFAULT_TRIALS = 60

DESCRIPTION = """\
Search the ESTMD's float parameters (receptor subsample, retina blur, the time constants, the
Lipetz exponent u, the polarity, and the inhibition kernel scale li_scale where the model has it)
for the best hit rate on the frames of a truth track (CSV frame,row,col: clip frame numbers,
target centre in input pixels). A hit: the strongest output pixel (its receptor block's centre in
input pixels) within --radius px (6) of the target in both row and column (--norm box; or
euclidean), frames >= --warmup (10) of the processed range.

Search (budget --trials N, seed --seed S): the base parameters (defaults, or --config, at the
clip's frame rate), then 40 % of the budget drawn at random from the candidate table, then a
coordinate search from the best so far, one parameter at a time over its candidates, until the
budget is spent or a whole pass improves nothing. The same seed gives the same trials and the same
best.toml for any --jobs or --scheduler. Truth frames in --holdout A:B (clip frame numbers) are
never searched on: they are scored and reported beside.

The clip is read from --frames A (default 0) to the last truth frame (or B): frames after the
track are never processed. The golden model (default) runs on the clip block-averaged once per
subsample and kept in memory; --model fixed runs the integer model (slower).

Writes into --out: best.toml (emdfx run estmd CLIP --config DIR/best.toml reproduces the best
trial; it also holds the default integer formats for --model fixed), trials.csv, summary.txt,
trials.png, parameters.png, distance.png and report.md (last)."""

EPILOG = """\
examples:
  emdfx tune estmd clip.mp4 --truth track.csv --out out/tune --fps 60 --holdout 140:184
  emdfx tune estmd 'frames/*.jpg' --truth track.csv --out out/tune --fps 120 --trials 80 --jobs 2
  emdfx tune estmd clip.mp4 --truth track.csv --out out/tune --scheduler tcp://10.0.0.5:8786
  emdfx run estmd clip.mp4 --out out/best --config out/tune/best.toml

exit status: 0 on success, 2 on bad input or parameters (one-line message, nothing written)."""


def add_parser(sub):
    p = sub.add_parser("tune", help="search the ESTMD's parameters for the best hit rate on a truth track",
                       description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pipeline", choices=(pipelines.ESTMD.name,),
                   help="estmd (the pixelEMD is a motion detector with no target to hit)")
    p.add_argument("input", metavar="CLIP", help="video file, image folder or glob, or .npy clip")
    p.add_argument("--truth", required=True, metavar="FILE", help="truth track CSV (frame,row,col)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created; an earlier tune output is replaced)")
    p.add_argument("--fps", type=float, default=None, metavar="F", help="frame rate, overriding the clip's")
    p.add_argument("--config", metavar="FILE", default=None, help="base parameters (TOML [params]); default the model's defaults")
    p.add_argument("--frames", metavar="A:B", default=None,
                   help="clip frames to process (default from 0 to the last truth frame)")
    p.add_argument("--holdout", metavar="A:B", default=None,
                   help="truth frames A..B-1 (clip frame numbers) kept out of the search and reported separately")
    p.add_argument("--trials", type=int, default=DEFAULT_TRIALS, metavar="N",
                   help=f"evaluation budget, the base configuration included (default {DEFAULT_TRIALS})")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the search (default 0)")
    p.add_argument("--model", choices=("golden", "fixed"), default="golden",
                   help="golden float model (default) or the bit-exact integer model")
    p.add_argument("--jobs", type=int, default=1, metavar="N", help="worker processes (default 1)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="Dask scheduler, e.g. tcp://host:8786 (needs the 'sweep' extra); overrides --jobs")
    p.add_argument("--radius", type=float, default=None, metavar="R", help="hit radius in px (default 6)")
    p.add_argument("--norm", choices=("box", "euclidean"), default=None, help="hit distance (default box)")
    p.add_argument("--warmup", type=int, default=None, metavar="N", help="frames not scored at the start (default 10)")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    return p


def _holdout_range(text):
    rng = parse_frames(text)
    if rng is not None and (rng.start is None or rng.stop is None):
        raise ParameterError(f"--holdout {text!r}: give both ends A:B (clip frame numbers)")
    return rng


def _holdout_mask(rng, first, T):
    if rng is None:
        return None
    t = np.arange(first, first + T)
    return (t >= rng.start) & (t < rng.stop)


def run(args):
    from studies import score as scoring
    from studies import tune
    from studies.scheduling import check_dask
    for name, lo in (("trials", 1), ("jobs", 1), ("seed", 0)):
        if getattr(args, name) < lo:
            raise ParameterError(f"--{name} must be >= {lo}, got {getattr(args, name)}")
    radius = scoring.DEFAULT_RADIUS if args.radius is None else args.radius
    norm = args.norm or scoring.DEFAULT_NORM
    warmup = scoring.DEFAULT_WARMUP if args.warmup is None else args.warmup
    if not radius >= 0:
        raise ParameterError(f"--radius must be a number >= 0, got {radius:g}")
    if warmup < 0:
        raise ParameterError(f"--warmup must be >= 0, got {warmup}")
    out = check_out_dir(args.out)
    if args.scheduler is not None:
        check_dask()   # fail before any work
    check_config(pipelines.ESTMD.name, args.model, config_path=args.config, fps=args.fps)
    truth_frames, truth_pos = read_truth(args.truth)
    rng = parse_frames(args.frames)
    first = 0 if rng is None or rng.start is None else int(rng.start)
    stop = int(truth_frames[-1]) + 1 if rng is None or rng.stop is None else int(rng.stop)
    if stop - first < 2:
        raise ParameterError(f"--frames {args.frames}: clip frames {first}..{stop - 1} hold no truth frame to tune on")
    held = _holdout_range(args.holdout)   # a bad range fails before the clip is decoded
    frames, clip_fps = read_clip(args.input, frames=slice(first, stop), progress=not args.no_progress)
    T = frames.shape[0]
    truth = truth_track(truth_frames, truth_pos, T, first_frame=first)
    if not np.isfinite(truth).all(axis=1).any():
        raise InputError(f"truth file {args.truth}: no frame within the processed clip frames {first}..{first + T - 1}")
    holdout = _holdout_mask(held, first, T)
    if holdout is not None and not scoring.scored_frames(truth, warmup, holdout).any():
        raise ParameterError(f"--holdout {args.holdout}: holds no truth frame of clip frames {first + warmup}..{first + T - 1}")
    base, fps_source = golden_params(pipelines.ESTMD.name, config_path=args.config, fps=args.fps, clip_fps=clip_fps)
    say = None if args.no_progress else (lambda line: print(line, file=sys.stderr, flush=True))
    if say:
        say(f"emdfx tune estmd: {args.input}: {T} frames of {frames.shape[2]}x{frames.shape[1]} (clip frames "
            f"{first}..{first + T - 1}) at {base.fps:g} fps ({fps_source}); {args.trials} trials, seed {args.seed}")
    result = tune.tune(frames, truth, base=base, holdout=holdout, trials=args.trials, seed=args.seed, jobs=args.jobs,
                       scheduler=args.scheduler, model=args.model, radius=radius, norm=norm, warmup=warmup,
                       progress=say)
    n_search = int(scoring.scored_frames(truth, warmup, None if holdout is None else ~holdout).sum())
    meta = {"clip": args.input, "frames": f"clip frames {first}..{first + T - 1} ({T} frames)",
            "truth": f"{args.truth}: {n_search} search frames"
                     + ("" if holdout is None else f", {int(scoring.scored_frames(truth, warmup, holdout).sum())} "
                        f"holdout frames ({args.holdout})"),
            "fps": f"{base.fps:g} ({fps_source})", "first_frame": first, "holdout_mask": holdout,
            "truth_track": truth, "command": "emdfx tune " + " ".join(_argv(args))}
    lines = tune.write_report(result, out, meta=meta)
    print("\n".join(lines))
    print(f"wrote {out}: best.toml, trials.csv, summary.txt, trials.png, parameters.png, distance.png, report.md")
    print(f"reproduce the best trial: emdfx run estmd {args.input} --out OUT --config {os.path.join(args.out, 'best.toml')}"
          + (f" --frames {args.frames}" if args.frames else ""))
    return 0


def _argv(args):
    parts = [args.pipeline, args.input, "--truth", args.truth, "--out", args.out]
    for flag, value in (("--fps", args.fps), ("--config", args.config), ("--frames", args.frames),
                        ("--holdout", args.holdout), ("--radius", args.radius), ("--norm", args.norm),
                        ("--warmup", args.warmup)):
        if value is not None:
            parts += [flag, str(value)]
    parts += ["--trials", str(args.trials), "--seed", str(args.seed), "--model", args.model]
    if args.jobs != 1:
        parts += ["--jobs", str(args.jobs)]
    if args.scheduler:
        parts += ["--scheduler", args.scheduler]
    return parts
