"""``emdfx check``: run the streaming hardware on a small clip and compare it with the integer model.

The clip is a named stimulus (``--stimulus NAME``, made at ``--width x --height``, ``--frames``
frames) or an INPUT clip (anything :func:`emdfx.io.read_clip` reads) cropped to its first frames
and its top-left ``--width x --height`` pixels. The hardware runs in the Amaranth simulator with
random input gaps and output back-pressure (``--stall P``: the probability of each), and every
output sample is compared with the integer model on the same clip and config
(:func:`testvectors.check.check_hardware`).

Prints per-output mismatch counts and the first mismatches, and ``mismatches: N`` last; exit
status 0 when the hardware is bit-exact, 1 on any mismatch (or a framing error), 2 on bad input
or parameters.
"""

import argparse

import pipelines
from emdfx_base.atomic import atomic_path, check_out_file
from emdfx_base.errors import ParameterError

from . import add_clip_source, clip_from_args
from ..models import integer_config

__all__ = ["add_parser", "run", "BACKENDS"]

BACKENDS = ("amaranth", "verilator")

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
    p.add_argument("pipeline", choices=pipelines.NAMES, help="which design")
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


def run(args):
    if args.vcd is not None:
        check_out_file(args.vcd, "--vcd")  # before the clip is simulated, not after
    clip, source = clip_from_args(args)
    if args.backend == "verilator":  # export + Verilator co-simulation (testvectors.verilator)
        from .vectors import check_verilator
        return check_verilator(args, clip, source)
    config = integer_config(args.pipeline, args.config)
    config.check_frame(clip.shape[2], clip.shape[1])   # what the hardware can build, before simulating
    if args.pipeline == pipelines.ESTMD.name:
        k = config.params.subsample
        if clip.shape[2] // k < 2:
            raise ParameterError(f"{source}: {clip.shape[2]} pixels wide give fewer than 2 receptors at subsample={k}")
    from testvectors.check import check_hardware

    T, H, W = clip.shape
    print(f"emdfx check {args.pipeline}: {source}, {W}x{H}, {T} frames, "
          f"config {args.config or 'default'}, backend {args.backend}, stall {args.stall:g}, seed {args.seed}")
    if args.vcd is not None:
        with atomic_path(args.vcd) as tmp:
            result = check_hardware(args.pipeline, config, clip, stall=args.stall, seed=args.seed, vcd=tmp)
    else:
        result = check_hardware(args.pipeline, config, clip, stall=args.stall, seed=args.seed)
    return _report(args, result)


def _report(args, result):
    """Print the :class:`testvectors.check.Check` and return the exit status."""
    hw, d = result.hw, result.hw.design
    print(f"hardware: {hw.arrays[result.names[0]].shape[0]} of {result.n_out} output frames in {hw.cycles} cycles "
          f"(flush {d.flush} beats per frame, latency {d.latency} beats)")
    errors = result.framing_errors
    print(f"framing status: {', '.join(errors) if errors else 'ok'}")
    for name in result.names:
        print(f"  {name}: {result.counts[name]} mismatches of {result.want[name].size}")
    if result.first:
        print("first mismatches:")
        for name, t, y, x, g, w in result.first:
            print(f"  {name}[t={t}, y={y}, x={x}]: hardware {g}, model {w}")
    if args.vcd is not None:
        print(f"wrote {args.vcd}")
    print(f"mismatches: {result.mismatches}")
    return 1 if result.mismatches or errors else 0
