"""Benchmark (not a test): Verilator co-simulation speed at 480x270 for each pipeline.

Exports a panning-texture clip (default 8 frames), builds the testbench with Verilator and runs it;
prints export, build and run wall times and the simulated input pixel rate (run phase only, which
includes the testbench's $readmemh of the vector files). Target: >= 2 Mpx/s.

    /work/venv/bin/python benchmarks/bench_cosim.py [--frames N] [--pipeline pixel-emd|estmd|all] [--stall P]
"""

import argparse
import tempfile
import time

from testvectors import stimuli, vectors
from testvectors.verilator import run_verilator


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--pipeline", default="all", choices=("all", *vectors.PIPELINES))
    ap.add_argument("--stall", type=float, default=0.0)
    args = ap.parse_args()
    frames = stimuli.make("panning_texture", T=args.frames, H=args.height, W=args.width).frames
    pipelines = tuple(vectors.PIPELINES) if args.pipeline == "all" else (args.pipeline,)
    for name in pipelines:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            vectors.write_vectors(f"{tmp}/v", name, frames, stall=args.stall)
            export_s = time.perf_counter() - t0
            run = run_verilator(f"{tmp}/v")
            if not run.passed:
                raise SystemExit(f"{name}: co-simulation FAILED\n{run.output[-2000:]}")
            px = frames.size
            print(f"{name:10s} {args.width}x{args.height}x{args.frames}: export {export_s:6.1f} s, "
                  f"build {run.build_seconds:6.1f} s, run {run.run_seconds:6.2f} s -> "
                  f"{px / run.run_seconds / 1e6:5.2f} Mpx/s (target >= 2)")


if __name__ == "__main__":
    main()
