"""``emdfx sweep``: accuracy of the integer model against the float model, over bit widths.

Builds the configurations (``--vary STAGE=LIST`` one stage at a time, or ``--frac-bits LIST`` for
every stage at once), runs :func:`studies.sweep.run_sweep` on one clip and writes
:func:`studies.sweep.write_report`'s ``results.csv``, ``results.json``, plots and
``report.md`` into ``--out`` atomically. Configurations the config class refuses are listed with
their error instead of stopping the sweep.
"""

import argparse
import math

import pipelines
from emdfx_base.atomic import check_out_dir
from emdfx_base.errors import ParameterError

from . import add_clip_source
from ..io import parse_frames, read_clip
from ..models import _fixed_config, golden_params

__all__ = ["add_parser", "run", "DEFAULT_FRAC_BITS", "DEFAULT_SYNTH_SIZE", "parse_size", "parse_int_list",
           "parse_vary"]

#: --frac-bits default when neither --vary nor --frac-bits is given.
DEFAULT_FRAC_BITS = "-8,-4,0,4"
#: --synth-size default (small: synthesis time grows with the line buffers and stores).
DEFAULT_SYNTH_SIZE = "16x12"

DESCRIPTION = """\
Run the bit-exact integer model once per fixed-point configuration and compare it with the float
golden model on the same clip: SQNR per output, maximum error in output LSBs, mask agreement
(pixel-emd), mutual information float/integer in bits (pixel-emd: d, c; estmd: output), overflow
counts, and frame-store memory bits per pixel and the sum of word widths as the hardware cost.
The estmd adds metrics that stay informative on real footage, where almost all of the output is
exactly 0: peak agreement with the golden model (same receptor; within 1), mean distance between
the integer and the golden peak in input pixels, and SQNR and mutual information (of log values)
over the response region (samples above 1 % of their frame's golden maximum); and, with a target
track, the detection hit rate beside the golden model's: --truth FILE (CSV frame,row,col; frame =
the clip's frame number, also under --frames; scored by default within --radius 6 px in both row
and column, --norm box) or a stimulus's own target (SPEC: Euclidean, 3 px). The rule used is
printed. --min-hit-rate H and --min-sqnr DB mark the cheapest configuration meeting them (with a
track and neither given: the golden model's hit rate). With --synth DEVICE, every configuration's hardware is also
synthesised (Yosys, as `emdfx synth`) at a small frame size, --synth-size WxH (default {synth}:
logic and DSP barely depend on the frame size, synthesis time does), adding the columns
cost_lut4, cost_ff, cost_dsp, cost_bram and cost_external_stores (frame stores too big for the
device's block RAMs, synthesised as external ports); the headline cost-versus-accuracy plot is
then LUT4. Synthesis takes seconds to minutes per configuration (ESTMD much more than pixel-emd):
results are cached per (pipeline, config, size, device) in memory and in DIR/synth_cache/, so a
rerun into the same --out or a repeated configuration is not synthesised again.

Configurations:
  --vary STAGE=LIST   set that stage's frac_bits to each value (repeat --vary for several
                      stages: each is swept on its own from the base config, not as a grid)
  --frac-bits LIST    shift every stage's frac_bits by each value relative to the base config
                      (a stage stops at 0 fraction bits); with --absolute, set every stage's
                      frac_bits to the value
  LIST is comma-separated integers and inclusive ranges A:B[:STEP], e.g. 8,10,12 or 8:16:2.
  A LIST that starts with a minus sign needs the = form: --frac-bits=-8,-4,0,4.
  Without either, --frac-bits={default}. The base config is the default formats, or --config.

The clip is INPUT (video, image folder or glob, .npy) or a synthetic --stimulus (default: {pix}
for pixel-emd, {est} for estmd) of --width x --height x --length.

Writes into --out: results.csv, results.json, accuracy.png (SQNR, hit rate and peak agreement
against bits, one column per varied stage), pareto_<cost>.png (memory bits per pixel, sum of word
widths, LUT4 and DSP with --synth, against the hit rate or the SQNR; Pareto front red, the choice
starred), one PNG per metric against bit width, and report.md embedding them (written last).""".format(
    default=DEFAULT_FRAC_BITS, pix=pipelines.PIXEL_EMD.default_stimulus, est=pipelines.ESTMD.default_stimulus,
    synth=DEFAULT_SYNTH_SIZE)

EPILOG = """\
examples:
  emdfx sweep pixel-emd --out out/sweep-y --vary y=6,8,10,12,14,16
  emdfx sweep pixel-emd clip.mp4 --frames 0:60 --out out/sweep --frac-bits=-8,-4,0,4 --jobs 2
  emdfx sweep estmd --stimulus small_target --out out/estmd --vary lmc=8:20:4 --vary output=8,12,16
  emdfx sweep estmd --out out/estmd --frac-bits 12,16,20 --absolute
  emdfx sweep estmd clip.mp4 --fps 60 --config rist.toml --truth track.csv --frames 0:100 \
      --out out/real --frac-bits=-12,-8,-4,0 --vary output=8,12,16,24 --min-hit-rate 0.9 --min-sqnr 30
  emdfx sweep pixel-emd --out out/sweep-luts --frac-bits=-8,-4,0 --synth ecp5-25k --jobs 2
  emdfx sweep estmd --out out/estmd --frac-bits=-8:4:2 --scheduler tcp://10.0.0.5:8786

exit status: 0 on success (refused configurations included), 2 on bad input or parameters."""


def add_parser(sub):
    p = sub.add_parser(
        "sweep", help="accuracy versus bit width of the integer model (csv, json, plots, report)",
        description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pipeline", choices=pipelines.NAMES, help="which motion detector")
    add_clip_source(p, "video file, image folder or glob, or .npy clip (instead of --stimulus)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created; an existing emdfx output folder is replaced as a whole; "
                   "a non-empty folder that is not one is refused)")
    p.add_argument("--vary", action="append", default=[], metavar="STAGE=LIST",
                   help="sweep one stage's frac_bits (repeatable)")
    p.add_argument("--frac-bits", metavar="LIST", default=None,
                   help=f"shift every stage's frac_bits (default {DEFAULT_FRAC_BITS} when no --vary)")
    p.add_argument("--absolute", action="store_true", help="--frac-bits values are absolute frac_bits, not shifts")
    p.add_argument("--config", metavar="FILE", default=None, help="base configuration (TOML, as to_toml writes)")
    add_clip_options(p)
    p.add_argument("--jobs", type=int, default=1, metavar="N", help="worker processes (default 1)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="Dask scheduler, e.g. tcp://host:8786 (needs the 'sweep' extra); overrides --jobs")
    add_truth_options(p)
    p.add_argument("--min-hit-rate", type=float, default=None, metavar="H",
                   help="estmd: mark the cheapest configuration with hit rate >= H (default: the golden model's)")
    p.add_argument("--min-sqnr", type=float, default=None, metavar="DB",
                   help="mark the cheapest configuration whose main outputs keep an SQNR >= DB")
    p.add_argument("--synth", metavar="DEVICE", default=None, choices=_devices(),
                   help=f"add synthesis cost columns for DEVICE ({', '.join(_devices())})")
    p.add_argument("--synth-size", metavar="WxH", default=DEFAULT_SYNTH_SIZE,
                   help=f"frame size synthesised with --synth (default {DEFAULT_SYNTH_SIZE})")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _devices():
    from fpga.synth import DEVICES
    return tuple(DEVICES)


def parse_size(text, what="--synth-size"):
    """``"16x12"`` -> ``(16, 12)`` (width, height; both >= 2)."""
    w, sep, h = str(text).lower().partition("x")
    try:
        size = (int(w), int(h)) if sep else None
    except ValueError:
        size = None
    if size is None or min(size) < 2:
        raise ParameterError(f"{what}: expected WxH with both at least 2, e.g. 16x12; got {text!r}")
    return size


def parse_int_list(text, what="list"):
    """``"8,10,12"`` -> ``[8, 10, 12]``; ``"8:16:2"`` -> ``[8, 10, 12, 14, 16]`` (inclusive).

    Items combine: ``"-8,-4:4:4"`` -> ``[-8, -4, 0, 4]``.
    """
    values = []
    for item in str(text).split(","):
        item = item.strip()
        if not item:
            raise ParameterError(f"{what}: empty item in {text!r}")
        try:
            parts = [int(p) for p in item.split(":")] if ":" in item[1:] else [int(item)]
        except ValueError:
            raise ParameterError(f"{what}: {item!r} is not an integer or an A:B[:STEP] range") from None
        if len(parts) == 1:
            values.append(parts[0])
            continue
        if len(parts) not in (2, 3):
            raise ParameterError(f"{what}: range {item!r} must be A:B or A:B:STEP")
        lo, hi = parts[0], parts[1]
        step = parts[2] if len(parts) == 3 else 1
        if step <= 0 or hi < lo:
            raise ParameterError(f"{what}: range {item!r} needs A <= B and STEP > 0")
        values.extend(range(lo, hi + 1, step))
    return values


def parse_vary(text):
    """``"y=8,10,12"`` -> ``("y", [8, 10, 12])`` (values as :func:`parse_int_list`)."""
    stage, sep, rest = str(text).partition("=")
    if not sep or not stage.strip() or not rest.strip():
        raise ParameterError(f"--vary: expected STAGE=LIST (e.g. y=8,10,12), got {text!r}")
    return stage.strip(), parse_int_list(rest, f"--vary {stage.strip()}")


def synth_cost_fn(args, out, base):
    """The sweep's ``cost_fn`` for --synth (None without it)."""
    import functools
    import os

    from studies.sweep import synth_cost
    from fpga.synth import plan
    if args.synth is None:
        return None
    width, height = parse_size(args.synth_size)
    plan(args.pipeline, base, width, height, args.synth)  # a size the hardware refuses fails here, not mid-sweep
    return functools.partial(synth_cost, device=args.synth, width=width, height=height,
                             cache_dir=os.path.join(out, "synth_cache"))


def add_clip_options(p):
    """The clip options :func:`_clip` reads (frame rate and range; stimulus size and seed)."""
    p.add_argument("--fps", type=float, default=None, metavar="F", help="frame rate, overriding the clip's")
    p.add_argument("--frames", metavar="A:B", default=None, help="frame range, half-open (e.g. 0:60); a single number N is frame N alone")
    p.add_argument("--width", type=int, default=None, metavar="W", help="stimulus width in pixels")
    p.add_argument("--height", type=int, default=None, metavar="H", help="stimulus height in pixels")
    p.add_argument("--length", type=int, default=None, metavar="T", help="stimulus length in frames")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="stimulus seed")


def add_truth_options(p):
    """The hit-rate options :func:`hit_scoring` reads: --truth, --radius, --norm, --warmup."""
    from studies.metrics import NORMS, SPEC_NORM, SPEC_RADIUS, TRUTH_NORM, TRUTH_RADIUS
    p.add_argument("--truth", metavar="FILE", default=None,
                   help="estmd: truth track CSV frame,row,col (frame = clip frame number, row/col = target centre "
                        "in input pixels) to score the hit rate on")
    p.add_argument("--radius", type=float, default=None, metavar="PX",
                   help=f"estmd hit rate: hit distance in px (default {TRUTH_RADIUS:g} with --truth, "
                        f"{SPEC_RADIUS:g} on a stimulus's own track)")
    p.add_argument("--norm", choices=NORMS, default=None,
                   help=f"estmd hit rate: distance measure; box = within RADIUS in both row and column "
                        f"(default {TRUTH_NORM} with --truth, {SPEC_NORM} on a stimulus's own track)")
    p.add_argument("--warmup", type=int, default=10, metavar="N", help="estmd scoring: frames skipped at the start (10)")


def read_truth_arg(args):
    """``(frames, positions)`` of --truth (None without it); refuses --truth for the pixel-emd."""
    from emdfx_base.truth import read_truth
    if args.truth is None:
        return None
    if args.pipeline != pipelines.ESTMD.name:
        raise ParameterError(f"--truth applies to {pipelines.ESTMD.name} only (a target track scores the "
                             "ESTMD's peak)")
    return read_truth(args.truth)


def hit_scoring(args, truth, n_frames, stimulus_track):
    """How the hit rate is scored: ``{"track", "radius", "norm", "text"}`` (``track`` None: no hit rate).

    The track is --truth's (its frame numbers are clip frame numbers: the start of --frames is frame
    ``first``) or else the stimulus's own. Radius and norm default to the real clips' rule (box,
    6 px) with --truth and to SPEC's (Euclidean, 3 px) on a stimulus's track.
    """
    import math

    import numpy as np

    from emdfx_base.truth import truth_track
    from studies.metrics import SPEC_NORM, SPEC_RADIUS, TRUTH_NORM, TRUTH_RADIUS
    if args.radius is not None and not (math.isfinite(args.radius) and args.radius >= 0):
        raise ParameterError(f"--radius must be a finite number of pixels >= 0, got {args.radius:g}")
    if args.warmup < 0:
        raise ParameterError(f"--warmup must be >= 0, got {args.warmup}")
    if truth is not None:
        rng = parse_frames(args.frames)
        first = 0 if rng is None or rng.start is None else rng.start
        if args.warmup >= n_frames:
            raise ParameterError(f"--warmup {args.warmup} leaves none of the clip's {n_frames} frames to score")
        track = truth_track(truth[0], truth[1], n_frames, first)
        scored = np.all(np.isfinite(track), axis=1) & (np.arange(n_frames) >= args.warmup)
        if not scored.any():
            raise ParameterError(f"--truth {args.truth}: no listed frame (it lists {truth[0][0]}..{truth[0][-1]}) "
                                 f"among the scored frames {first + args.warmup}..{first + n_frames - 1} of the clip "
                                 "(--frames, --warmup)")
        norm, radius = args.norm or TRUTH_NORM, TRUTH_RADIUS if args.radius is None else args.radius
        source = f"truth track {args.truth}, {int(scored.sum())} frames scored"
    elif stimulus_track is not None and args.pipeline == pipelines.ESTMD.name:
        track = stimulus_track
        norm, radius = args.norm or SPEC_NORM, SPEC_RADIUS if args.radius is None else args.radius
        source = "the stimulus's own target track"
    else:
        if args.norm is not None or args.radius is not None:
            raise ParameterError("--radius and --norm score a target track: give --truth FILE (estmd)")
        return {"track": None, "radius": None, "norm": None, "text": ""}
    what = "in both row and column (box norm)" if norm == "box" else "(Euclidean distance)"
    text = (f"hit rate: strongest output pixel within {radius:g} px {what} of {source}, "
            f"frames >= {args.warmup} of the run")
    return {"track": track, "radius": float(radius), "norm": norm, "text": text}


def _clip(args):
    """``(frames, track, clip_fps, description)`` from INPUT or the stimulus."""
    from testvectors import stimuli
    if args.input is not None:
        if args.stimulus is not None:
            raise ParameterError("give INPUT or --stimulus, not both")
        for opt in ("width", "height", "length", "seed"):
            if getattr(args, opt) is not None:
                raise ParameterError(f"--{opt} applies to --stimulus only")
        frames, fps = read_clip(args.input, frames=args.frames, progress=not args.no_progress)
        return frames, None, fps, str(args.input)
    name = args.stimulus or pipelines.get(args.pipeline).default_stimulus
    kwargs = {k: v for k, v in (("W", args.width), ("H", args.height), ("T", args.length), ("seed", args.seed))
              if v is not None}
    for opt, least in (("width", 2), ("height", 1), ("length", 2), ("seed", 0)):
        if getattr(args, opt) is not None and getattr(args, opt) < least:
            raise ParameterError(f"--{opt} must be >= {least}, got {getattr(args, opt)}")
    stim = stimuli.make(name, **kwargs)
    frames, track = stim.frames, stim.track
    rng = parse_frames(args.frames)
    if rng is not None:
        frames = frames[rng]
        track = None if track is None else track[rng]
        if frames.shape[0] < 2:
            raise ParameterError(f"--frames {args.frames}: selects {frames.shape[0]} frame(s) of {stim.frames.shape[0]}")
    return frames, track, stim.fps, f"stimulus {name}: {stim.description}"


def _variants(args, base):
    from studies import sweep
    variants = []
    for text in args.vary:
        stage, values = parse_vary(text)
        try:
            variants.extend(sweep.vary_stage(base, stage, values))
        except ParameterError as exc:
            raise ParameterError(f"--vary: {exc}") from None
    if args.frac_bits is not None or not args.vary:
        values = parse_int_list(args.frac_bits or DEFAULT_FRAC_BITS, "--frac-bits")
        variants.extend(sweep.vary_frac_bits(base, values, absolute=args.absolute))
    elif args.absolute:
        raise ParameterError("--absolute applies to --frac-bits")
    return variants


def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if math.isinf(v) and v > 0 else f"{v:.3g}")
    return str(v)


def _check_bounds(args):
    """--min-hit-rate in [0, 1] (estmd with a track) and a finite --min-sqnr."""
    if getattr(args, "min_hit_rate", None) is not None:
        if args.pipeline != pipelines.ESTMD.name:
            raise ParameterError(f"--min-hit-rate applies to {pipelines.ESTMD.name} only")
        if not 0.0 <= args.min_hit_rate <= 1.0:
            raise ParameterError(f"--min-hit-rate must be a fraction of frames in [0, 1], got {args.min_hit_rate:g}")
    if getattr(args, "min_sqnr", None) is not None and not math.isfinite(args.min_sqnr):
        raise ParameterError(f"--min-sqnr must be a finite number of dB, got {args.min_sqnr}")


def run(args):
    from studies import sweep
    from studies.scheduling import check_dask
    if args.jobs < 1:
        raise ParameterError(f"--jobs must be >= 1, got {args.jobs}")
    _check_bounds(args)
    out = check_out_dir(args.out)
    if args.scheduler is not None:
        check_dask()   # fail before any work
    truth = read_truth_arg(args)
    frames, stim_track, clip_fps, source = _clip(args)
    scoring = hit_scoring(args, truth, frames.shape[0], stim_track)
    if args.min_hit_rate is not None and scoring["track"] is None:
        raise ParameterError("--min-hit-rate needs a target track: --truth FILE (or a --stimulus with a target)")
    params, fps_source = golden_params(args.pipeline, config_path=args.config, fps=args.fps, clip_fps=clip_fps)
    base = _fixed_config(args.pipeline, params, args.config, None, fps_source)
    cost_fn = synth_cost_fn(args, out, base)
    variants = _variants(args, base)
    if scoring["text"]:
        print(scoring["text"])
    rows = sweep.run_sweep(args.pipeline, frames, variants, track=scoring["track"], jobs=args.jobs,
                           scheduler=args.scheduler, progress=not args.no_progress, warmup=args.warmup,
                           radius=3.0 if scoring["radius"] is None else scoring["radius"],
                           norm=scoring["norm"] or "euclidean", cost_fn=cost_fn)
    meta = {"pipeline": args.pipeline, "clip": source, "shape": "x".join(map(str, frames.shape)),
            "frames": args.frames or "all",
            "fps": base.params.fps,
            # golden_params calls any clip's own rate "video"; a stimulus carries its rate too.
            "fps_source": "stimulus" if fps_source == "video" and args.input is None else fps_source, "base_config": args.config or "default formats",
            "base_formats": " ".join(f"{k}={f.label()}" for k, f in base.formats.items())}
    if scoring["text"]:
        meta.update(truth=args.truth or "stimulus track", scoring=scoring["text"])
    if cost_fn is not None:
        meta["synth"] = f"{args.synth} at {args.synth_size} pixels (yosys, no place and route)"
    paths = sweep.write_report(rows, out, meta=meta, min_hit_rate=args.min_hit_rate, min_sqnr_db=args.min_sqnr)
    _print_table(args, rows, cost_fn is not None)
    chosen = sweep.choose(rows, min_hit_rate=args.min_hit_rate, min_sqnr_db=args.min_sqnr)
    req = sweep.requirement(rows, min_hit_rate=args.min_hit_rate, min_sqnr_db=args.min_sqnr)
    if req is not None:
        print(f"cheapest meeting {req['text']}: " + (rows[chosen]["label"] if chosen is not None else "none"))
    n_err = sum(1 for r in rows if r["error"])
    print(f"{len(rows)} configurations ({n_err} refused); report: {paths['report.md']}")
    return 0


def _print_table(args, rows, synth):
    """The sweep's rows on stdout; the ESTMD adds the response metrics and, with a track, the hit
    rate and a first row for the golden model."""
    main = pipelines.get(args.pipeline).mi_outputs[0]
    cols = [("SQNR " + main + " dB", "sqnr_db_" + main, 12), ("MI " + main + " bits", "mi_bits_" + main, 12)]
    if args.pipeline == pipelines.ESTMD.name:
        cols = cols[:1] + [("region dB", "region_sqnr_db_output", 9), ("region MI", "region_mi_bits_output", 9),
                           ("peak=", "peak_agreement", 6), ("peak+-1", "peak_agreement_1", 7),
                           ("peak px", "peak_distance_px", 7)] + cols[1:]
        if any(r.get("hit_rate") is not None for r in rows):
            cols.insert(1, ("hit rate", "hit_rate", 8))
    cols += [("overflow", "overflow_total", 9), ("mem b/px", "memory_bits_per_pixel", 9),
             ("widths", "width_sum", 6)]
    if synth:
        cols += [("LUT4", "cost_lut4", 6), ("DSP", "cost_dsp", 4)]
    print(f"{'config':<22} " + " ".join(f"{h:>{w}}" for h, _, w in cols))
    golden = next((r["hit_rate_golden"] for r in rows if r.get("hit_rate_golden") is not None), None)
    if golden is not None:
        ref = {"hit_rate": golden, "peak_agreement": 1.0, "peak_agreement_1": 1.0, "peak_distance_px": 0.0,
               "region_mi_bits_output": next((r.get("region_mi_ref_bits_output") for r in rows
                                              if r.get("region_mi_ref_bits_output") is not None), None)}
        print(f"{'golden model (float)':<22} " + " ".join(f"{_fmt(ref.get(k)):>{w}}" for _, k, w in cols))
    for r in rows:
        if r["error"]:
            print(f"{r['label']:<22} refused: {r['error']}")
        else:
            print(f"{r['label']:<22} " + " ".join(f"{_fmt(r.get(k)):>{w}}" for _, k, w in cols))
