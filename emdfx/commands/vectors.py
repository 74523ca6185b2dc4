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
NAME (generated at --width x --height, --frames frames) or INPUT (video, image folder or glob,
.npy), cropped to its first --frames frames and its top-left --width x --height pixels."""

EPILOG = """\
examples:
  emdfx vectors pixel-emd --stimulus moving_bar --out vec/
  emdfx vectors pixel-emd clip.mp4 --width 480 --height 270 --frames 8 --out vec480/
  emdfx vectors estmd --stimulus small_target --stall 0.2 --seed 7 --out vec_estmd/
  sh vec/run_verilator.sh          # or run_iverilog.sh; plusargs +seed=N +stall_in=N +stall_out=N

exit status: 0 written, 2 on bad input or parameters."""


def add_parser(sub):
    p = sub.add_parser("vectors", help="export Verilog, a self-checking testbench and test vectors",
                       description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pipeline", choices=pipelines.NAMES, help="which design")
    add_clip_source(p, "clip to crop (video, image folder or glob, .npy); or use --stimulus")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument("--config", metavar="FILE", default=None, help="integer-model TOML config (default: the default config)")
    p.add_argument("--width", type=int, default=16, metavar="W", help="frame width (default 16)")
    p.add_argument("--height", type=int, default=12, metavar="H", help="frame height (default 12)")
    p.add_argument("--frames", type=int, default=6, metavar="N", help="number of frames (default 6)")
    p.add_argument("--stall", type=float, default=0.0, metavar="P",
                   help="testbench default probability of an input gap and of output back-pressure per cycle (default 0)")
    p.add_argument("--seed", type=int, default=1, metavar="S", help="testbench default LFSR seed (default 1)")
    return p


def _config(args):
    return integer_config(args.pipeline, args.config)


def run(args):
    from testvectors.vectors import write_vectors

    from emdfx_base.atomic import check_out_dir

    check_out_dir(args.out)
    if not 0 <= args.seed < 2**31:
        raise ParameterError(f"--seed must be in [0, 2**31), got {args.seed}")
    clip, source = clip_from_args(args)
    m = write_vectors(args.out, args.pipeline, clip, _config(args), stall=args.stall, seed=args.seed, source=source)
    o = m["output"]
    print(f"emdfx vectors {args.pipeline}: {source}, {clip.shape[2]}x{clip.shape[1]}, {clip.shape[0]} frames "
          f"-> {o['frames']} output frames of {o['width']}x{o['height']} ({o['beats']} beats), latency {m['latency']}")
    print(f"wrote {os.path.abspath(args.out)} ({len(m['files']) + 1} files); run: sh {os.path.join(args.out, 'run_verilator.sh')}")
    return 0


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
    print(f"verilator: build {run.build_seconds:.1f} s, run {run.run_seconds:.1f} s, "
          f"{o['frames']} output frames of {o['width']}x{o['height']}, latency {m['latency']} beats")
    total = run.mismatches if run.mismatches >= 0 else o["beats"]
    print(f"mismatches: {total}")
    return 0 if run.passed else 1
