"""``emdfx optimize``: narrowest fixed-point formats meeting an SQNR budget on one clip.

Runs :func:`studies.optimize.optimize` (a greedy per-stage word-length search, as MATLAB's
``fxpopt``) from the default formats (or ``--config``), writes ``config.toml`` (loadable with
``from_toml``, written atomically by ``to_toml``) and the sidecar ``optimize.json`` (measured SQNR
per output, memory bits per pixel, sum of word widths, per-stage formats) into ``--out``, and
prints per-stage default versus optimised widths.
"""

import argparse
import json
import math
import os
import sys

import pipelines
from emdfx_base.atomic import atomic_write, check_out_dir
from emdfx_base.errors import ParameterError

from . import add_clip_source
from ..models import _fixed_config, golden_params
from .sweep import _check_bounds, _clip, add_clip_options, add_truth_options, hit_scoring, parse_size, read_truth_arg

__all__ = ["add_parser", "run"]

_DESCRIPTION = """\
Greedy word-length search: starting from the default formats (or --config), narrow each stage
(fraction bits by bisection, then integer bits where the stage's known range allows) while every
main output keeps an SQNR of at least --min-sqnr dB against the float golden model on the clip
(pixel-emd: d, c, dh, dv, and the hysteresis mask must stay identical; estmd: output), and/or, with
--min-hit-rate H (estmd), while the integer model still finds the target in at least a fraction H
of the scored frames of --truth FILE (a CSV frame,row,col; hit: the strongest output pixel within
--radius px, default 6 in both row and column, --norm box; on a stimulus's own target SPEC's
Euclidean 3 px). Give --min-sqnr, --min-hit-rate or both. Passes over the stages repeat until no
stage can lose a bit.

Objective "bits" (default) ranks by frame-store memory bits per pixel, then by the sum of all word
widths. Objective "luts" ranks by synthesised LUT4 + --dsp-weight x DSP blocks (default {dspw} LUT4
per DSP, roughly an 18 x 18 multiplier built from LUTs), then as "bits": the hardware is
synthesised (Yosys, as `emdfx synth`) for --device (default {device}) at --synth-size WxH (default
{size}), and only where it matters: per stage, the accuracy search narrows as for "bits", then the
narrowed configuration is synthesised once and kept only if it costs less. Each synthesis takes
seconds (pixel-emd) to minutes (estmd); results are cached in DIR/synth_cache/. --stages limits
the search to some stages.

The clip is INPUT (video, image folder or glob, .npy) or a synthetic --stimulus (default: {pix}
for pixel-emd, {est} for estmd) of --width x --height x --length. A budget the starting formats
already miss is an error (exit 2). Writes config.toml, optimize.json, evaluations.csv (every
configuration evaluated) and pareto_*.png (cost against accuracy of those, the result starred)
into --out."""

EPILOG = """\
examples:
  emdfx optimize pixel-emd --min-sqnr 40 --out out/opt-pixel
  emdfx optimize estmd --min-sqnr 35 --stimulus small_target --width 64 --height 48 --length 60
  emdfx optimize pixel-emd clip.mp4 --frames 0:60 --min-sqnr 45 --out out/opt-clip
  emdfx optimize pixel-emd --min-sqnr 40 --objective luts --device ecp5-25k --synth-size 16x12
  emdfx optimize estmd clip.mp4 --fps 60 --config rist.toml --truth track.csv --frames 0:120 --min-hit-rate 0.8

exit status: 0 on success, 2 on bad input or parameters (an unreachable budget included)."""


def add_parser(sub):
    # Imported here, not at module level: the CLI starts without numba for other commands.
    from studies.optimize import DEFAULT_DEVICE, DEFAULT_SYNTH_SIZE, DSP_LUT4_WEIGHT, OBJECTIVES
    DESCRIPTION = _DESCRIPTION.format(
        pix=pipelines.PIXEL_EMD.default_stimulus, est=pipelines.ESTMD.default_stimulus, dspw=DSP_LUT4_WEIGHT,
        device=DEFAULT_DEVICE, size="x".join(map(str, DEFAULT_SYNTH_SIZE)))
    p = sub.add_parser(
        "optimize", help="narrowest formats meeting an SQNR budget (greedy word-length search)",
        description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pipeline", choices=pipelines.NAMES, help="which motion detector")
    add_clip_source(p, "video file, image folder or glob, or .npy clip (instead of --stimulus)")
    p.add_argument("--min-sqnr", type=float, default=None, metavar="DB", help="least SQNR in dB of every main output")
    p.add_argument("--min-hit-rate", type=float, default=None, metavar="H",
                   help="estmd: least hit rate (fraction of scored frames) on --truth, or on a stimulus's own target")
    p.add_argument("--objective", choices=OBJECTIVES, default="bits", help="cost to minimise (default bits)")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default optimize-PIPELINE)")
    p.add_argument("--config", metavar="FILE", default=None, help="starting configuration (TOML, as to_toml writes)")
    add_clip_options(p)
    add_truth_options(p)
    p.add_argument("--no-bisect", action="store_true", help="lower fraction bits one at a time only")
    p.add_argument("--stages", metavar="LIST", default=None, help="comma-separated stages to narrow (default all)")
    p.add_argument("--device", default=DEFAULT_DEVICE, metavar="DEVICE",
                   help=f"--objective luts: device synthesised for (default {DEFAULT_DEVICE})")
    p.add_argument("--synth-size", default="x".join(map(str, DEFAULT_SYNTH_SIZE)), metavar="WxH",
                   help="--objective luts: frame size synthesised (default %(default)s)")
    p.add_argument("--dsp-weight", type=float, default=DSP_LUT4_WEIGHT, metavar="N",
                   help=f"--objective luts: LUT4 one DSP block counts for (default {DSP_LUT4_WEIGHT})")
    p.add_argument("--no-progress", action="store_true", help="no progress (video reading bar, one line per stage searched)")
    return p


def _json_float(v):
    return v if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")


def _json_value(v):
    return None if v is None else _json_float(float(v))


def run(args):
    from studies.optimize import SynthOptions, optimize, write_history
    from fpga.synth import DEVICES
    if args.min_sqnr is None and args.min_hit_rate is None:
        raise ParameterError("give a budget: --min-sqnr DB, --min-hit-rate H or both")
    _check_bounds(args)
    out = check_out_dir(args.out or f"optimize-{args.pipeline}")
    truth = read_truth_arg(args)
    frames, stim_track, clip_fps, source = _clip(args)
    scoring = hit_scoring(args, truth, frames.shape[0], stim_track)
    if args.min_hit_rate is not None and scoring["track"] is None:
        raise ParameterError("--min-hit-rate needs a target track: --truth FILE (or a --stimulus with a target)")
    params, fps_source = golden_params(args.pipeline, config_path=args.config, fps=args.fps, clip_fps=clip_fps)
    start = _fixed_config(args.pipeline, params, args.config, None, fps_source)
    size = parse_size(args.synth_size)
    if args.device not in DEVICES:
        raise ParameterError(f"--device {args.device!r}: expected one of {', '.join(DEVICES)}")
    stages = None if args.stages is None else [s.strip() for s in args.stages.split(",")]
    if scoring["text"]:
        print(scoring["text"])
    hit_kwargs = {} if scoring["track"] is None else {
        "track": scoring["track"], "radius": scoring["radius"], "norm": scoring["norm"]}
    res = optimize(args.pipeline, frames, args.min_sqnr, start=start, objective=args.objective,
                   bisect=not args.no_bisect, stages=stages, min_hit_rate=args.min_hit_rate, warmup=args.warmup,
                   progress=None if args.no_progress else (lambda line: print(line, file=sys.stderr, flush=True)),
                   synth_options=SynthOptions(device=args.device, size=size, dsp_weight=args.dsp_weight,
                                              cache_dir=os.path.join(out, "synth_cache")), **hit_kwargs)

    os.makedirs(out, exist_ok=True)
    doc = {
        "pipeline": args.pipeline, "clip": source, "shape": "x".join(map(str, frames.shape)),
        "frames": args.frames or "all",
        "min_sqnr_db": res.min_sqnr_db, "min_hit_rate": res.min_hit_rate, "objective": res.objective,
        "start_config": args.config or "default formats",
        "sqnr_db": {k: _json_float(v) for k, v in res.sqnr_db.items()},
        "start_sqnr_db": {k: _json_float(v) for k, v in res.start_sqnr_db.items()},
        "mask_identical": res.mask_identical,
        "memory_bits_per_pixel": res.memory_bits_per_pixel,
        "start_memory_bits_per_pixel": res.start_memory_bits_per_pixel,
        "width_sum": res.width_sum, "start_width_sum": res.start_width_sum,
        "evaluations": res.evaluations, "passes": res.passes,
        "stages": res.stage_rows(),
    }
    if scoring["track"] is not None:
        doc.update({"truth": args.truth or "stimulus track", "scoring": scoring["text"],
                    "radius": scoring["radius"], "norm": scoring["norm"], "warmup": args.warmup,
                    "hit_rate": _json_value(res.hit_rate), "start_hit_rate": _json_value(res.start_hit_rate),
                    "golden_hit_rate": _json_value(res.golden_hit_rate)})
    if res.synth is not None:
        doc.update({"synth": res.synth, "start_synth": res.start_synth, "syntheses": res.syntheses,
                    "device": args.device, "synth_size": "x".join(map(str, size)), "dsp_weight": args.dsp_weight})
    pictures = write_history(res, out)
    doc["pictures"] = sorted(n for n in pictures["files"] if n.endswith(".png"))
    json_path = os.path.join(out, "optimize.json")
    with atomic_write(json_path, "w") as fh:
        json.dump(doc, fh, indent=1, allow_nan=False)
        fh.write("\n")
    toml_path = os.path.join(out, "config.toml")
    res.config.to_toml(toml_path)

    print(f"{'stage':<14} {'default':>12} {'optimised':>12} {'width':>9}")
    for r in res.stage_rows():
        print(f"{r['stage']:<14} {r['default']:>12} {r['optimised']:>12} {r['default_width']:>4} -> {r['width']:<3}")
    sq = ", ".join(f"{k} {v:.2f}" for k, v in res.sqnr_db.items())
    budget = "none" if res.min_sqnr_db is None else f"{res.min_sqnr_db:g}"
    print(f"SQNR dB (budget {budget}): {sq}")
    if res.hit_rate is not None:
        need = "" if res.min_hit_rate is None else f", budget {res.min_hit_rate:g}"
        print(f"hit rate {res.start_hit_rate:.3f} (start) -> {res.hit_rate:.3f} (optimised{need}); "
              f"golden model {res.golden_hit_rate:.3f}")
    print(f"memory bits/pixel {res.start_memory_bits_per_pixel} -> {res.memory_bits_per_pixel}; "
          f"sum of widths {res.start_width_sum} -> {res.width_sum}; {res.evaluations} runs, {res.passes} passes")
    if res.synth is not None:
        print(f"LUT4 {res.start_synth['lut4']} -> {res.synth['lut4']}, DSP {res.start_synth['dsp']} -> "
              f"{res.synth['dsp']} ({args.device} at {args.synth_size}; {res.syntheses} syntheses)")
    print(f"wrote {toml_path}, {json_path}, {len(pictures['files'])} history files (evaluations.csv, pareto_*.png)")
    return 0
