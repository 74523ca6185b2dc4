"""Scaling of the integer models over cores: Mpx/s on 1, 2, ... N numba threads (issue #18).

Usage::

    python benchmarks/bench_scaling.py [--frames 20] [--repeats 5] [--max-threads N]

The rows of each frame run in parallel (``numba.prange``), the frames in order; every thread count
gives the same words (``tests/test_fixedpoint_*::test_threads_give_the_same_words_and_counts``).
Cases: the integer ESTMD keeping ``output`` only (as ``emdfx run`` does) on a panning texture,
and the integer pixelEMD on full-frame noise (its worst case). The thread counts are interleaved
(1, 2, ..., N, 1, 2, ...) and the best wall time of each kept, so that load from other processes
hits them alike; on a shared machine the speed-up is bounded by the cores actually free.
"""

import os

os.environ.setdefault("NUMBA_NUM_THREADS", str(os.cpu_count() or 1))

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numba  # noqa: E402
import numpy as np  # noqa: E402

import fixedpoint  # noqa: E402
import golden  # noqa: E402
from testvectors import stimuli  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--max-threads", type=int, default=numba.config.NUMBA_NUM_THREADS)
    args = ap.parse_args(argv)
    T, H, W = args.frames, args.height, args.width
    texture = stimuli.panning_texture(T=T, H=H, W=W, velocity=(0.0, 1.0)).frames
    noise = np.random.default_rng(0).integers(0, 256, (T, H, W), dtype=np.uint8)
    ecfg = fixedpoint.ESTMDConfig(golden.ESTMDParams())
    pcfg = fixedpoint.PixelEMDConfig(golden.PixelEMDParams.streaming(neighborhood=8))
    cases = [("integer ESTMD, output only, texture", lambda: fixedpoint.estmd(texture, ecfg, outputs=("output",))),
             ("integer pixelEMD, noise (worst case)", lambda: fixedpoint.pixel_emd(noise, pcfg))]
    counts = list(range(1, min(args.max_threads, numba.config.NUMBA_NUM_THREADS) + 1))
    print(f"{T} frames of {W}x{H}, best of {args.repeats}, threads {counts[0]}..{counts[-1]}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"{'model':40s} {'threads':>7s} {'Mpx/s':>7s} {'speed-up':>8s}")
    for name, fn in cases:
        fn()  # JIT compile or cache load
        best = dict.fromkeys(counts, float("inf"))
        for _ in range(args.repeats):
            for n in counts:
                numba.set_num_threads(n)
                t0 = time.perf_counter()
                fn()
                best[n] = min(best[n], time.perf_counter() - t0)
        for n in counts:
            print(f"{name:40s} {n:7d} {T * H * W / best[n] / 1e6:7.1f} {best[1] / best[n]:7.2f}x")


if __name__ == "__main__":
    main()
