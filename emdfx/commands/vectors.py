"""``emdfx vectors``: export a pipeline's hardware, stimulus and expected outputs as a test-vector folder.

The folder (:mod:`testvectors.vectors`) holds ``dut.v`` (AXI4-Stream ports), a self-checking
``tb.v``, the stimulus and the integer model's expected outputs as ``.hex`` / ``.coe`` / ``.mif``
/ ``.npz``, ``config.toml``, ``run_verilator.sh``, ``run_iverilog.sh`` and ``manifest.json`` (with
the sha256 of every file; ``emdfx verify DIR`` re-checks them). Written atomically.

Also :func:`check_verilator`, the ``--backend verilator`` branch of ``emdfx check``.
"""

import argparse
import os
import tempfile

import pipelines
from emdfx_base.errors import ParameterError

from . import add_clip_source, clip_from_args
from ..models import integer_config

__all__ = ["add_parser", "run", "check_verilator"]

DESCRIPTION = """\
Export the streaming hardware of a pipeline as Verilog (AXI4-Stream port names) with a
self-checking testbench and bit-exact test vectors from the integer model. The clip is --stimulus
NAME (generated at --width x --height, --frames frames; default 16 x 12, 6 frames) or INPUT (video,
image folder or glob, .npy), exported at its own size and length unless --width, --height or
--frames ask for a crop (its first frames, its top-left pixels). --external-stores leaves the
frame stores out of dut.v as memory ports (docs/hardware-interface.md); tb.v then models them."""

EPILOG = """\
examples:
  emdfx vectors pixel-emd --stimulus moving_bar --out vec/
  emdfx vectors pixel-emd clip.mp4 --frames 8 --out vec480/      # the clip's own size, 8 frames
  emdfx vectors pixel-emd clip.mp4 --width 64 --height 48 --out crop/   # top-left 64 x 48
  emdfx vectors pixel-emd --stimulus moving_bar --width 480 --height 270 --external-stores --out ext/
  emdfx vectors estmd --stimulus small_target --stall 0.2 --seed 7 --out vec_estmd/
  emdfx vectors pixel-emd+estmd --stimulus small_target --out vec_both/   # both outputs, one input
  sh vec/run_verilator.sh          # or run_iverilog.sh; plusargs +seed=N +stall_in=N +stall_out=N

exit status: 0 written, 2 on bad input or parameters."""


def add_parser(sub):
    p = sub.add_parser("vectors", help="export Verilog, a self-checking testbench and test vectors",
                       description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pipeline", choices=pipelines.DESIGN_NAMES,
                   help="which design (pixel-emd+estmd: both on one input stream, two output streams)")
    add_clip_source(p, "clip (video, image folder or glob, .npy), exported whole unless cropped; or use --stimulus")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output folder (created; an existing emdfx output folder is replaced as a whole; "
                   "a non-empty folder that is not one is refused)")
    p.add_argument("--config", metavar="FILE", default=None, help="integer-model TOML config (default: the default config)")
    p.add_argument("--width", type=int, default=None, metavar="W",
                   help="frame width (default: the clip's; 16 with --stimulus); smaller crops INPUT")
    p.add_argument("--height", type=int, default=None, metavar="H",
                   help="frame height (default: the clip's; 12 with --stimulus); smaller crops INPUT")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="number of frames (default: all of INPUT; 6 with --stimulus)")
    p.add_argument("--external-stores", action="store_true",
                   help="frame stores as memory ports of dut.v (for an external memory) instead of on chip")
    p.add_argument("--stall", type=float, default=0.0, metavar="P",
                   help="testbench default probability of an input gap and of output back-pressure per cycle (default 0)")
    p.add_argument("--seed", type=int, default=1, metavar="S", help="testbench default LFSR seed (default 1)")
    return p


def _config(args):
    design = pipelines.get_design(args.pipeline, "pipeline")
    if isinstance(design, pipelines.CombinedDesign):
        if args.config:
            raise ParameterError(f"--config: the {design.name} design is exported with its parts' default configs")
        return tuple(p.config_class.default() for p in design.parts)
    return integer_config(args.pipeline, args.config)


def _check_frame(config, width, height):
    for c in config if isinstance(config, tuple) else (config,):
        c.check_frame(width, height)


def run(args):
    from testvectors.vectors import write_vectors

    from emdfx_base.atomic import check_out_dir

    check_out_dir(args.out)
    if not 0 <= args.seed < 2**31:
        raise ParameterError(f"--seed must be in [0, 2**31), got {args.seed}")
    config = _config(args)
    if args.stimulus is not None:
        for name, default in STIMULUS_SIZE.items():
            if getattr(args, name) is None:
                setattr(args, name, default)
    clip, source = clip_from_args(args)
    if args.input is not None:
        _check_crop(args, clip)
    _check_frame(config, clip.shape[2], clip.shape[1])
    m = write_vectors(args.out, args.pipeline, clip, config, stall=args.stall, seed=args.seed, source=source,
                      external_stores=args.external_stores)
    T, H, W = clip.shape
    crop = "" if args.input is None else (" (cropped)" if any(getattr(args, n) is not None for n in STIMULUS_SIZE)
                                          else " (the whole clip)")
    stores = ", frame stores external" if args.external_stores else ""
    print(f"emdfx vectors {args.pipeline}: {source}, {W}x{H}, {T} frames{crop}{stores} "
          f"-> {', '.join(_stream_text(st) for st in m['streams'])}, latency {m['latency']}")
    print(simulation_estimate(m["input"]["beats"], T * m["flush"]))
    print(f"wrote {os.path.abspath(args.out)} ({len(m['files']) + 1} files); run: sh {os.path.join(args.out, 'run_verilator.sh')}")
    return 0


def _stream_text(st):
    name = f"{st['key']}: " if st["key"] else ""
    return f"{name}{st['frames']} output frames of {st['width']}x{st['height']} ({st['beats']} beats)"


STIMULUS_SIZE = {"width": 16, "height": 12, "frames": 6}
"""Size of a --stimulus clip when --width / --height / --frames are not given."""

# Measured simulation rates (bench_cosim.py and emdfx check): Verilator runs the exported
# testbench at about 2-3 M input pixels per second; the Amaranth simulator at about 1-10 k cycles
# per second, depending on the pipeline and the size.
VERILATOR_PX_PER_S = (2e6, 3e6)
AMARANTH_CYCLES_PER_S = (1e3, 1e4)


def _duration(seconds):
    if seconds < 90:
        return f"{seconds:.0f} s" if seconds >= 1 else "< 1 s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def simulation_estimate(pixels, flush_beats):
    """One line: roughly how long the exported testbench runs in Verilator and the design in Amaranth."""
    cycles = pixels + flush_beats
    fast, slow = (pixels / r for r in reversed(VERILATOR_PX_PER_S))
    afast, aslow = (cycles / r for r in reversed(AMARANTH_CYCLES_PER_S))
    return (f"simulation: {pixels} input pixels, {cycles} beats; about {_duration(fast)} to {_duration(slow)} in "
            f"Verilator (after a 20-40 s build), {_duration(afast)} to {_duration(aslow)} in the Amaranth simulator")


def _check_crop(args, clip):
    """An explicit --width / --height / --frames larger than INPUT is an error, not a silent shrink."""
    T, H, W = clip.shape
    for name, have in (("width", W), ("height", H), ("frames", T)):
        want = getattr(args, name)
        if want is not None and want > have:
            raise ParameterError(f"--{name} {want}: {args.input} has only {have}")


def check_verilator(args, clip, source):
    """``emdfx check --backend verilator``: export to a temporary folder, build, run the testbench.

    Prints the testbench's report and ``mismatches: N`` last; returns 0 on PASS, 1 otherwise.
    """
    from testvectors.verilator import run_verilator
    from testvectors.vectors import write_vectors

    if getattr(args, "vcd", None):
        raise ParameterError("--vcd is only available with --backend amaranth")
    config = _config(args)
    T, H, W = clip.shape
    config.check_frame(W, H)
    print(f"emdfx check {args.pipeline}: {source}, {W}x{H}, {T} frames, "
          f"config {args.config or 'default'}, backend verilator, stall {args.stall:g}, seed {args.seed}")
    with tempfile.TemporaryDirectory(prefix="emdfx-cosim-") as tmp:
        folder = os.path.join(tmp, "vectors")
        m = write_vectors(folder, args.pipeline, clip, config, stall=args.stall, seed=args.seed, source=source)
        run = run_verilator(folder)
    lines = [line for line in run.output.splitlines()
             if line.startswith(("tb:", "MISMATCH", "PASS", "FAIL", "TIMEOUT", "framing status", "overflow"))]
    if run.mismatches < 0:  # build failure: show everything
        lines = run.output.splitlines()[-40:]
    for line in lines:
        print(line)
    o = m["output"]
    print(f"verilator: simulated {run.netlist or 'dut.v'}, build {run.build_seconds:.1f} s, run {run.run_seconds:.1f} s, "
          f"{o['frames']} output frames of {o['width']}x{o['height']}, latency {m['latency']} beats")
    total = run.mismatches if run.mismatches >= 0 else o["beats"]
    print(f"mismatches: {total}")
    return 0 if run.passed else 1
