"""``emdfx check``: run the streaming hardware on a small clip and compare it with the integer model.

The clip is a named stimulus (``--stimulus NAME``, made at ``--width x --height``, ``--frames``
frames) or an INPUT clip (anything :func:`emdfx.io.read_clip` reads) cropped to its first frames
and its top-left ``--width x --height`` pixels. The hardware runs in the Amaranth simulator with
random input gaps and output back-pressure (``--stall P``: the probability of each), and every
output sample is compared with ``fixedpoint.pixel_emd`` (or ``fixedpoint.estmd``) on the same clip
and config.

Prints per-output mismatch counts and the first mismatches, and ``mismatches: N`` last; exit
status 0 when the hardware is bit-exact, 1 on any mismatch (or a framing error), 2 on bad input
or parameters.
"""

import argparse

import numpy as np

import fixedpoint
from emdfx_base.errors import ParameterError
from testvectors import stimuli

from . import add_clip_source
from emdfx_base.atomic import atomic_path
from ..io import read_clip
from ..models import integer_config

__all__ = ["add_parser", "run", "compare", "BACKENDS", "PIPELINES"]

BACKENDS = ("amaranth", "verilator")
PIPELINES = ("pixel-emd", "estmd")
FIRST = 10  # mismatches listed

DESCRIPTION = """\
Run a pipeline's streaming hardware on a small clip and compare every output sample with the
bit-exact integer model. The clip is --stimulus NAME (generated at --width x --height, --frames
frames) or INPUT (video, image folder or glob, .npy), cropped to its first --frames frames and its
top-left --width x --height pixels."""

EPILOG = """\
examples:
  emdfx check pixel-emd --stimulus moving_bar --backend amaranth
  emdfx check pixel-emd --stimulus panning_texture --stall 0.3 --seed 4 --config narrow.toml
  emdfx check pixel-emd clip.mp4 --width 24 --height 16 --frames 5 --vcd check.vcd
  emdfx check estmd --stimulus small_target --stall 0.3

exit status: 0 bit-exact, 1 on any mismatch, 2 on bad input or parameters."""


def add_parser(sub):
    p = sub.add_parser(
        "check", help="compare the streaming hardware with the integer model on a small clip",
        description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pipeline", choices=PIPELINES, help="which design")
    add_clip_source(p, "clip to crop (video, image folder or glob, .npy); or use --stimulus")
    p.add_argument("--backend", choices=BACKENDS, default="amaranth",
                   help="simulator: amaranth (default) or verilator")
    p.add_argument("--stall", type=float, default=0.0, metavar="P",
                   help="probability of an input gap and of output back-pressure per cycle (default 0)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the stall patterns (default 0)")
    p.add_argument("--width", type=int, default=16, metavar="W", help="frame width (default 16)")
    p.add_argument("--height", type=int, default=12, metavar="H", help="frame height (default 12)")
    p.add_argument("--frames", type=int, default=6, metavar="N", help="number of frames (default 6)")
    p.add_argument("--config", metavar="FILE", default=None, help="integer-model TOML config (default: the default config)")
    p.add_argument("--vcd", metavar="FILE", default=None, help="write a VCD trace of the run")
    return p


def _clip(args):
    if (args.input is None) == (args.stimulus is None):
        raise ParameterError("give either INPUT or --stimulus NAME")
    for name, lo in (("width", 2), ("height", 1), ("frames", 2)):
        if getattr(args, name) < lo:
            raise ParameterError(f"--{name} must be >= {lo}, got {getattr(args, name)}")
    if not 0.0 <= args.stall < 1.0:
        raise ParameterError(f"--stall must be in [0, 1), got {args.stall}")
    if args.stimulus is not None:
        clip = stimuli.make(args.stimulus, T=args.frames, H=args.height, W=args.width).frames
        return clip, args.stimulus
    clip, _ = read_clip(args.input, frames=slice(0, args.frames))
    if clip.shape[0] < 2:
        raise ParameterError(f"{args.input}: needs at least 2 frames, got {clip.shape[0]}")
    clip = np.ascontiguousarray(clip[:, :args.height, :args.width])
    if clip.shape[2] < 2:
        raise ParameterError(f"{args.input}: frames must be at least 2 pixels wide")
    return clip, args.input


def compare(hw, ref):
    """Mismatches between hardware and model arrays ``{name: (T, H, W)}``.

    Frames the hardware did not deliver count as mismatching in full. Returns
    ``(counts, first)``: per-output mismatch counts and up to :data:`FIRST` tuples
    ``(name, t, y, x, hardware, model)`` in frame order.
    """
    counts, first = {}, []
    for name, want in ref.items():
        got = hw[name]
        n = min(got.shape[0], want.shape[0])
        bad = got[:n] != want[:n]
        counts[name] = int(np.count_nonzero(bad)) + int(want[n:].size) + int(got[n:].size)
        for t, y, x in np.argwhere(bad):
            first.append((int(t), int(y), int(x), name, int(got[t, y, x]), int(want[t, y, x])))
    first.sort()
    return counts, [(name, t, y, x, g, w) for t, y, x, name, g, w in first[:FIRST]]


def run(args):
    clip, source = _clip(args)
    if args.backend == "verilator":  # export + Verilator co-simulation (testvectors.verilator)
        from .vectors import check_verilator
        return check_verilator(args, clip, source)
    if args.pipeline == "estmd":
        return _run_estmd(args, clip, source)
    config = integer_config(args.pipeline, args.config)
    from hdl.simulate import RESULT_NAMES, run_pixel_emd

    T, H, W = clip.shape
    print(f"emdfx check {args.pipeline}: {source}, {W}x{H}, {T} frames, "
          f"config {args.config or 'default'}, backend {args.backend}, stall {args.stall:g}, seed {args.seed}")
    if args.vcd is not None:
        with atomic_path(args.vcd) as tmp:
            hw = run_pixel_emd(config, clip, stall=args.stall, seed=args.seed, vcd=tmp)
    else:
        hw = run_pixel_emd(config, clip, stall=args.stall, seed=args.seed)
    ref = fixedpoint.pixel_emd(clip, config)
    n_out = T - hw.design.frame_delay
    want = {name: getattr(ref, name)[:n_out] for name in RESULT_NAMES}
    return _report(args, hw, want, n_out, RESULT_NAMES)


def _report(args, hw, want, n_out, names):
    """Print the comparison of ``hw`` with ``want`` and return the exit status."""
    counts, first = compare(hw.arrays, want)
    d = hw.design
    print(f"hardware: {hw.arrays[names[0]].shape[0]} of {n_out} output frames in {hw.cycles} cycles "
          f"(flush {d.flush} beats per frame, latency {d.latency} beats)")
    errors = [k for k, v in hw.status.items() if v]
    print(f"framing status: {', '.join(errors) if errors else 'ok'}")
    for name in names:
        print(f"  {name}: {counts[name]} mismatches of {want[name].size}")
    if first:
        print("first mismatches:")
        for name, t, y, x, g, w in first:
            print(f"  {name}[t={t}, y={y}, x={x}]: hardware {g}, model {w}")
    if args.vcd is not None:
        print(f"wrote {args.vcd}")
    total = sum(counts.values())
    print(f"mismatches: {total}")
    return 1 if total or errors else 0


def _run_estmd(args, clip, source):
    """The estmd branch of :func:`run`: output, lmc, li_on and li_off against fixedpoint.estmd."""
    config = integer_config(args.pipeline, args.config)
    k = config.params.subsample
    if clip.shape[2] // k < 2:
        raise ParameterError(f"{source}: {clip.shape[2]} pixels wide give fewer than 2 receptors at subsample={k}")
    from hdl.simulate import ESTMD_DEBUG_NAMES, run_estmd

    T, H, W = clip.shape
    print(f"emdfx check {args.pipeline}: {source}, {W}x{H}, {T} frames, "
          f"config {args.config or 'default'}, backend {args.backend}, stall {args.stall:g}, seed {args.seed}")
    if args.vcd is not None:
        with atomic_path(args.vcd) as tmp:
            hw = run_estmd(config, clip, stall=args.stall, seed=args.seed, vcd=tmp, debug=True)
    else:
        hw = run_estmd(config, clip, stall=args.stall, seed=args.seed, debug=True)
    ref = fixedpoint.estmd(clip, config)
    want = {name: getattr(ref, name) for name in ESTMD_DEBUG_NAMES}
    return _report(args, hw, want, T, ESTMD_DEBUG_NAMES)
