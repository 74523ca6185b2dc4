"""Throughput of the integer ESTMD (fixedpoint.estmd) on one core, after JIT.

Run: ``python benchmarks/bench_fixedpoint_estmd.py [--width 480 --height 270 --frames 30]``.
Prints megapixels per second (input pixels) for each polarity; the target is >= 10 Mpx/s at
480x270. Not a test: the number depends on the machine.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numba  # noqa: E402
import numpy as np  # noqa: E402

import golden  # noqa: E402
from fixedpoint import ESTMDConfig, estmd  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    numba.set_num_threads(1)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (args.frames, args.height, args.width), dtype=np.uint8)
    for polarity in ("dark", "both"):
        cfg = ESTMDConfig.default(golden.ESTMDParams(polarity=polarity))
        estmd(frames[:2, :8, :8], cfg)  # JIT (or load the cache)
        best = np.inf
        for _ in range(args.repeats):
            t0 = time.process_time()
            estmd(frames, cfg)
            best = min(best, time.process_time() - t0)
        mpx = frames.size / best / 1e6
        print(f"{polarity:5s} {args.width}x{args.height}x{args.frames}: {best * 1e3:.1f} ms, {mpx:.1f} Mpx/s")


if __name__ == "__main__":
    main()
