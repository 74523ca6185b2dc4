"""Throughput of the float golden models on one core, at 480x270 (the RIST clips' size).

Usage::

    python benchmarks/bench_golden.py [--frames 30] [--repeats 5] [--width 480] [--height 270]

The clip is ``testvectors.stimuli.panning_texture`` (a 1/f texture panning at 1 px/frame), so the
pixelEMD's mask is realistically dense. Each configuration is run once to warm up, then
``--repeats`` times; the best time is reported (the least disturbed by other processes), as
frames/s and Mpx/s (input pixels per second), beside the warm-up ("first") and median times. Thread pools are pinned to one thread before numpy
is imported, so the figures are single-core figures.
"""

import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import golden  # noqa: E402
from testvectors import stimuli  # noqa: E402


def best_time(fn, repeats):
    t0 = time.perf_counter()
    fn()  # warm-up: imports, caches, first touch of freshly mapped memory
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return first, min(times), float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    args = ap.parse_args(argv)

    stim = stimuli.panning_texture(T=args.frames, H=args.height, W=args.width, velocity=(0.0, 1.0))
    frames = stim.frames
    T, H, W = frames.shape
    cases = [
        ("pixel_emd streaming (fir, 26-nbhd)", lambda: golden.pixel_emd(frames, golden.PixelEMDParams.streaming())),
        ("pixel_emd streaming (recursive)", lambda: golden.pixel_emd(frames, golden.PixelEMDParams.streaming(filters="recursive"))),
        ("pixel_emd thesis", lambda: golden.pixel_emd(frames, golden.PixelEMDParams.thesis())),
        ("estmd (kernel inhibition)", lambda: golden.estmd(frames, golden.ESTMDParams())),
    ]
    print(f"golden models, {T} frames of {W}x{H} ({stim.name}), best of {args.repeats} after a warm-up, "
          f"1 thread; numpy {np.__version__}, Python {platform.python_version()}, {platform.processor() or platform.machine()}")
    print(f"{'model':38s} {'first s':>8s} {'best s':>8s} {'median s':>9s} {'frames/s':>9s} {'Mpx/s':>7s}")
    for name, fn in cases:
        first, best, med = best_time(fn, args.repeats)
        print(f"{name:38s} {first:8.3f} {best:8.3f} {med:9.3f} {T / best:9.1f} {T * H * W / best / 1e6:7.2f}")
    print("frames/s and Mpx/s from the best time; 'first' is the warm-up run (includes page faults "
          "on the output arrays, ~13 float64 arrays of T x H x W for the pixelEMD)")


if __name__ == "__main__":
    main()
