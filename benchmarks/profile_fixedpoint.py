"""Per-stage CPU time of the integer ESTMD (``fixedpoint.estmd``), each stage alone, one thread.

Usage::

    python benchmarks/profile_fixedpoint.py [--frames 12] [--repeats 5] [--width 480] [--height 270]

The panning texture runs once through ``fixedpoint.estmd`` keeping every stage; then each stage's
kernel (the row functions that the fused front row calls one after another, the inhibition and
the lobula) runs alone over every row of every frame on those words, in a numba loop of its own,
``--repeats`` times, and the least process CPU time is printed as ms per frame. Beside them:
the fused front row (retina blur to FDSR, the state words in place), the whole kernel keeping
``output`` only (as ``emdfx run`` and ``benchmarks/run_all.py`` call it) and the numpy reference
(:func:`benchmarks.references.numpy_estmd`), with the ratio. A stage alone reads its input rows
from whole-clip arrays, the fused row from registers and the cache, so the stages add up to more
than the fused row.
"""

import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import importlib  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numba  # noqa: E402
import numpy as np  # noqa: E402

import fixedpoint  # noqa: E402
import golden  # noqa: E402
from benchmarks.references import numpy_estmd  # noqa: E402
from testvectors import stimuli  # noqa: E402

E = importlib.import_module("fixedpoint.estmd")  # the module (``fixedpoint.estmd`` is also the function)


@numba.njit
def _blur(R, wts, gs, FR, out):
    for t in range(R.shape[0]):
        for y in range(R.shape[1]):
            E._retina_blur_row(R[t], y, wts, gs, FR, out[t, y])


@numba.njit
def _adapt(I, L, a, a_scale, sh, FA):
    for t in range(I.shape[0]):
        for y in range(I.shape[1]):
            E._adapt_row(I[t, y], L[y], t == 0, a, a_scale, sh, FA)


@numba.njit
def _power(I, L, table, FR, FA, FPA, iu, lu):
    for t in range(I.shape[0]):
        for y in range(I.shape[1]):
            E._power_row(I[t, y], L[t, y], table, FR, FA, FPA, iu[t, y], lu[t, y])


@numba.njit
def _divide(iu, lu, scale, by_float, FP, P):
    for t in range(iu.shape[0]):
        for y in range(iu.shape[1]):
            E._divide_row(iu[t, y], lu[t, y], scale, by_float, FP, P[t, y])


@numba.njit
def _lamina(P, X, Lc, a_delay, a_lmc, a_scale, sh, FLAM, FL, Y):
    for t in range(P.shape[0]):
        for y in range(P.shape[1]):
            E._lamina_row(P[t, y], X[y], Lc[y], t == 0, a_delay, a_lmc, a_scale, sh, FLAM, FL, Y[t, y])


@numba.njit
def _split(Y, FL, on, off):
    for t in range(Y.shape[0]):
        for y in range(Y.shape[1]):
            E._split_row(Y[t, y], FL, on[t, y], off[t, y])


@numba.njit
def _fdsr(on, off, S_on, S_off, a_fast, a_slow, a_scale, abar, abar_scale, FL, FS, FF, f_on, f_off):
    for t in range(on.shape[0]):
        for y in range(on.shape[1]):
            E._fdsr_row(on[t, y], S_on[y], f_on[t, y], t == 0, a_fast, a_slow, a_scale, abar, abar_scale, FL, FS, FF)
            E._fdsr_row(off[t, y], S_off[y], f_off[t, y], t == 0, a_fast, a_slow, a_scale, abar, abar_scale, FL, FS, FF)


@numba.njit
def _front(R, wts, gs, table, alphas, a_scale, abar, abar_scale, by_float, FR, FA, FPA, FP, FLAM, FL, FS, FF,
           state, f_on, f_off, rows):
    cnt = np.zeros(16, np.int64)
    empty = np.empty((0, R.shape[2]), np.int32)
    for t in range(R.shape[0]):
        for y in range(R.shape[1]):
            E._front_row(y, R[t], wts, gs, t == 0, table, alphas, a_scale, abar, abar_scale, by_float,
                         FR, FA, FPA, FP, FLAM, FL, FS, FF, state[0], state[1], state[2], state[3], state[4],
                         empty, empty, empty, empty, f_on[y], f_off[y], cnt, rows)


@numba.njit
def _inhibition(f_on, f_off, centre, ring, FF, FLI, g_on, g_off):
    hs = np.zeros((0, 0), np.int64)
    for t in range(f_on.shape[0]):
        E._li_rows(f_on[t], 1, centre, ring, FF, FLI, g_on[t], 0, f_on.shape[1], hs, hs)
        E._li_rows(f_off[t], 1, centre, ring, FF, FLI, g_off[t], 0, f_on.shape[1], hs, hs)


@numba.njit
def _lobula(g_on, g_off, polarity, a, a_scale, FLI, FD, FO, D_on, D_off, out):
    for t in range(g_on.shape[0]):
        E.lobula(g_on[t], g_off[t], t == 0, polarity, a, a_scale, FLI, FD, FO, D_on, D_off, out[t])


def least_cpu(fn, repeats):
    best = float("inf")
    for _ in range(repeats):
        c0 = time.process_time()
        fn()
        best = min(best, time.process_time() - c0)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    args = ap.parse_args(argv)
    T, H, W = args.frames, args.height, args.width
    frames = stimuli.panning_texture(T=T, H=H, W=W, velocity=(0.0, 1.0)).frames
    params = golden.ESTMDParams()
    cfg = fixedpoint.ESTMDConfig(params)
    fm = cfg.formats
    c = {n: E.format_code(fm[n]) for n in fm}
    r = fixedpoint.estmd(frames, cfg)
    i64 = lambda a: np.ascontiguousarray(a, np.int64)  # noqa: E731  (the kernel's row words)
    I, L, P, Y = i64(r.retina), i64(r.adapt), i64(r.photoreceptor), i64(r.lmc)
    R = i64(frames)
    al = [np.int64(cfg.alphas[n]) for n in ("a_adapt", "a_delay", "a_lmc", "a_fast", "a_slow", "a_lobula")]
    a_scale, abar, abar_scale = fm["alpha"].scale, np.int64(cfg.constants["abar"].word), fm["abar"].scale
    by_float = (int(cfg.power_table.max()) << fm["photoreceptor"].scale) < (1 << 53)
    wts, gs, table = cfg.gauss_weights, fm["gauss"].scale, fixedpoint.ESTMDStepper(cfg)._table
    # every array allocated (and touched) once, outside the timing: no page faults in the figures
    scratch = {}

    def words(key, *shape):
        if key not in scratch:
            scratch[key] = np.ones(shape, np.int64)
        return scratch[key]

    def plane(key, n=0):
        return words((key, n), H, W)

    def clip(key, n=0):
        return words((key, n, "clip"), T, H, W)

    iu, lu, on, off = clip("iu"), clip("lu"), clip("on"), clip("off")
    f_on, f_off = i64(r.f_on), i64(r.f_off)
    g_on, g_off = clip("g_on"), clip("g_off")
    out = np.zeros((T, H, W), fm["output"].dtype)
    _power(I, L, table, c["retina"], c["adapt_state"], c["pow_addr"], iu, lu)
    _split(Y, c["lmc"], on, off)
    stages = [
        ("retina_blur", lambda: _blur(R, wts, gs, c["retina"], clip("s", 1))),
        ("photoreceptor: adapt", lambda: _adapt(I, plane("s", 2), al[0], a_scale, fm["retina"].scale - fm["adapt_state"].scale,
                                                c["adapt_state"])),
        ("photoreceptor: power table", lambda: _power(I, L, table, c["retina"], c["adapt_state"], c["pow_addr"],
                                                      iu, lu)),
        ("photoreceptor: divide", lambda: _divide(iu, lu, fm["photoreceptor"].scale, by_float, c["photoreceptor"],
                                                  clip("s", 3))),
        ("lamina", lambda: _lamina(P, plane("s", 4), plane("s", 5), al[1], al[2], a_scale,
                                   fm["photoreceptor"].scale - fm["lamina_state"].scale, c["lamina_state"], c["lmc"],
                                   clip("s", 6))),
        ("medulla_split", lambda: _split(Y, c["lmc"], clip("s", 7), clip("s", 8))),
        ("fdsr (both channels)", lambda: _fdsr(on, off, plane("s", 9), plane("s", 10), al[3], al[4], a_scale, abar, abar_scale,
                                               c["lmc"], c["fdsr_state"], c["fdsr"], clip("s", 11), clip("s", 12))),
        ("front row fused (blur to fdsr)", lambda: _front(
            R, wts, gs, table, tuple(al), a_scale, abar, abar_scale, by_float, c["retina"], c["adapt_state"],
            c["pow_addr"], c["photoreceptor"], c["lamina_state"], c["lmc"], c["fdsr_state"], c["fdsr"],
            words("state", 5, H, W), plane("s", 13), plane("s", 14), words("rows", 6, W))),
        ("lateral_inhibition (both)", lambda: _inhibition(f_on, f_off, E._LI_CENTRE, E._LI_RING, c["fdsr"], c["li"],
                                                          g_on, g_off)),
        ("lobula", lambda: _lobula(g_on, g_off, E._POLARITY[params.polarity], al[5], a_scale, c["li"],
                                   c["lobula_state"], c["output"], plane("s", 15), plane("s", 16), out)),
        ("whole kernel, output only", lambda: fixedpoint.estmd(frames, cfg, outputs=("output",))),
        ("numpy reference", lambda: numpy_estmd(frames, params)),
    ]
    print(f"integer ESTMD per stage, {T} frames of {W}x{H}, least CPU of {args.repeats}, 1 thread, "
          f"load {os.getloadavg()[0]:.1f}")
    print(f"{'stage':34s} {'CPU ms/frame':>12s}")
    times = {}
    for name, fn in stages:
        fn()  # compile
        times[name] = least_cpu(fn, args.repeats) / T * 1e3
        print(f"{name:34s} {times[name]:12.3f}", flush=True)
    ratio = times["numpy reference"] / times["whole kernel, output only"]
    print(f"whole kernel, output only: {ratio:.2f}x the numpy reference (CPU time); "
          f"load {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
