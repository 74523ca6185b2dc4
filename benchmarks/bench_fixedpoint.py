"""Throughput of the bit-exact integer models on one core, at 480x270, after JIT.

Usage::

    python benchmarks/bench_fixedpoint.py [--frames 30] [--repeats 5] [--width 480] [--height 270]
                                          [--only pixel_emd|estmd]

Runs ``fixedpoint.pixel_emd`` (both filter kinds, the 26 neighbourhood and the causal 8 one) and
``fixedpoint.estmd`` (when it is implemented; skipped with a note otherwise) on three clips:

- ``panning_texture``: a 1/f texture panning at 1 px/frame (moving edges everywhere, the mask
  sparse as in real footage);
- ``moving_bar``: one bar on a flat background (most pixels idle);
- ``noise``: uniform random grey levels every frame, the worst case (the mask is ~90 % set, so
  every pixel runs the products and both square roots).

Each case is run once on a tiny clip (JIT compile, or load from numba's cache), then
``--repeats`` times on the full clip; the best wall time is reported (the least disturbed by
other processes) as frames/s and Mpx/s (input pixels per second), with the best CPU time of the
process beside it. Thread pools are pinned to one thread before numba is imported.
"""

import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

# Run from a checkout without installing: the repository root before site-packages.
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

import fixedpoint  # noqa: E402
import golden  # noqa: E402
from testvectors import stimuli  # noqa: E402


def best_time(fn, repeats):
    """(best wall s, best CPU s, median wall s) over ``repeats`` runs."""
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu), float(np.median(wall))


def clips(T, H, W):
    rng = np.random.default_rng(0)
    return {
        "panning_texture": stimuli.panning_texture(T=T, H=H, W=W, velocity=(0.0, 1.0)).frames,
        "moving_bar": stimuli.moving_bar(T=T, H=H, W=W, width=8).frames,
        "noise": rng.integers(0, 256, (T, H, W), dtype=np.uint8),
    }


def estmd_available():
    try:
        fixedpoint.estmd(np.zeros((2, 8, 8), np.uint8))
    except NotImplementedError:
        return False
    return True


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--only", choices=("pixel_emd", "estmd"), default=None)
    args = ap.parse_args(argv)

    P = golden.PixelEMDParams.streaming
    cases = []
    if args.only in (None, "pixel_emd"):
        for label, params in (("fir, 26", P()), ("fir, 8", P(neighborhood=8)),
                              ("recursive, 26", P(filters="recursive")),
                              ("recursive, 8", P(filters="recursive", neighborhood=8))):
            cases.append((f"pixel_emd ({label})", fixedpoint.pixel_emd, fixedpoint.PixelEMDConfig(params)))
    notes = []
    if args.only in (None, "estmd"):
        if estmd_available():
            for polarity in ("dark", "both"):
                cases.append((f"estmd ({polarity})", fixedpoint.estmd,
                              fixedpoint.ESTMDConfig(golden.ESTMDParams(polarity=polarity))))
        else:
            notes.append("estmd: fixedpoint.estmd is not implemented yet; skipped")

    data = clips(args.frames, args.height, args.width)
    T, H, W = args.frames, args.height, args.width
    print(f"integer models, {T} frames of {W}x{H}, best of {args.repeats} after JIT, 1 thread; "
          f"numpy {np.__version__}, Python {platform.python_version()}, {platform.processor() or platform.machine()}")
    print(f"{'model':26s} {'clip':16s} {'best s':>7s} {'cpu s':>7s} {'median s':>8s} {'frames/s':>9s} {'Mpx/s':>7s}")
    for name, fn, cfg in cases:
        fn(data["noise"][:3, :16, :16], cfg)  # JIT compile or cache load
        for clip_name, frames in data.items():
            best, cpu, med = best_time(lambda: fn(frames, cfg), args.repeats)
            print(f"{name:26s} {clip_name:16s} {best:7.3f} {cpu:7.3f} {med:8.3f} {T / best:9.1f} "
                  f"{T * H * W / best / 1e6:7.2f}")
    for note in notes:
        print(note)
    print("Mpx/s from the best wall time (input pixels). The pixelEMD writes 13 int64 arrays "
          "(104 bytes per pixel); pixels whose hx is 0 skip the products and square roots.")


if __name__ == "__main__":
    main()
