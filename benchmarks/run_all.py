"""Every software speed figure in one table, each as a ratio to a plain numpy reference of the same
model measured in the same run (issue #18); optionally rewrites the README's speed table.

Usage::

    python benchmarks/run_all.py [--frames 20] [--repeats 5] [--width 480] [--height 270]
                                 [--threads N] [--readme README.md]

Cases (480x270 by default): the ESTMD on a panning 1/f texture beside
:func:`benchmarks.references.numpy_estmd` (the golden model, the integer model keeping every
stage, keeping only ``output`` as ``emdfx run`` does, on one core and on ``--threads`` cores);
the pixelEMD (8-neighbourhood, FIR) on full-frame noise (every pixel moving: the worst case;
every output, and only ``c`` and ``d`` as the reference returns) and on the panning texture, beside
:func:`benchmarks.references.numpy_pixel_emd`.

The machine may be shared and loaded: each case runs ``--repeats`` times interleaved with its
reference (reference, model, reference, model, ...) and the best wall time of each is kept, so a
burst of load hits both; the ratio is what to compare between machines. ``--readme`` replaces
the table between ``<!-- speed-table:begin -->`` and ``<!-- speed-table:end -->``.
Thread pools other than numba's are pinned to one thread before numpy is imported.
"""

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
             "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"
os.environ.setdefault("NUMBA_NUM_THREADS", str(os.cpu_count() or 1))

import argparse  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

import numba  # noqa: E402
import numpy as np  # noqa: E402

import fixedpoint  # noqa: E402
import golden  # noqa: E402
from benchmarks.references import numpy_estmd, numpy_pixel_emd  # noqa: E402
from testvectors import stimuli  # noqa: E402

BEGIN, END = "<!-- speed-table:begin -->", "<!-- speed-table:end -->"

#: Mpx/s of issue #18 (its own run: 120 frames of the 480x270 real clip, one thread), beside ours.
#: Its numpy ESTMD ran at 3.86 Mpx/s, about a third of :func:`numpy_estmd`'s speed (which does
#: its convolutions by shifted adds), so our ratios are against a faster yardstick.
ISSUE_FIGURES = {"golden ESTMD (every stage)": 7.68, "integer ESTMD, every stage, 1 core": 9.61,
                 "integer pixelEMD, panning texture, 1 core": 42.9}
ISSUE_NOTE = ("Issue #18 measured the public Small-Target-Motion-Detectors toolbox's ESTMD at 9.45 Mpx/s "
              "and a numpy ESTMD at 3.86 Mpx/s in its run (the 480x270 real clip, one thread).")


def threads(n):
    """A callable that runs ``fn`` on ``n`` numba threads."""
    def wrap(fn):
        def run():
            numba.set_num_threads(n)
            return fn()
        return run
    return wrap


def interleaved(ref, fn, repeats):
    """Best wall seconds and best process CPU seconds of ``ref`` and of ``fn``, run alternately
    ``repeats`` times each: ``(wall_ref, wall, cpu_ref, cpu)``."""
    best = [float("inf")] * 4
    for _ in range(repeats):
        for i, f in enumerate((ref, fn)):
            t0, c0 = time.perf_counter(), time.process_time()
            f()
            best[i] = min(best[i], time.perf_counter() - t0)
            best[2 + i] = min(best[2 + i], time.process_time() - c0)
    return tuple(best)


def cases(T, H, W, n_threads):
    texture = stimuli.panning_texture(T=T, H=H, W=W, velocity=(0.0, 1.0)).frames
    noise = np.random.default_rng(0).integers(0, 256, (T, H, W), dtype=np.uint8)
    ep = golden.ESTMDParams()
    ecfg = fixedpoint.ESTMDConfig(ep)
    pp = golden.PixelEMDParams.streaming(neighborhood=8)
    pcfg = fixedpoint.PixelEMDConfig(pp)
    one = threads(1)
    many = threads(n_threads)
    e_ref = ("numpy ESTMD", lambda: numpy_estmd(texture, ep))
    out = [
        ("golden ESTMD (every stage)", e_ref, one(lambda: golden.estmd(texture, ep))),
        ("integer ESTMD, every stage, 1 core", e_ref, one(lambda: fixedpoint.estmd(texture, ecfg))),
        ("integer ESTMD, output only, 1 core", e_ref, one(lambda: fixedpoint.estmd(texture, ecfg, outputs=("output",)))),
    ]
    if n_threads > 1:
        out.append((f"integer ESTMD, output only, {n_threads} cores", e_ref,
                    many(lambda: fixedpoint.estmd(texture, ecfg, outputs=("output",)))))
    p_ref = ("numpy pixelEMD", lambda: numpy_pixel_emd(noise, pp))
    t_ref = ("numpy pixelEMD", lambda: numpy_pixel_emd(texture, pp))
    out += [
        ("integer pixelEMD, noise (worst case), 1 core", p_ref, one(lambda: fixedpoint.pixel_emd(noise, pcfg))),
        ("integer pixelEMD, noise, c and d only, 1 core", p_ref,
         one(lambda: fixedpoint.pixel_emd(noise, pcfg, outputs=("c", "d")))),
        ("integer pixelEMD, panning texture, 1 core", t_ref, one(lambda: fixedpoint.pixel_emd(texture, pcfg))),
    ]
    if n_threads > 1:
        out.append((f"integer pixelEMD, noise (worst case), {n_threads} cores", p_ref,
                    many(lambda: fixedpoint.pixel_emd(noise, pcfg))))
    # JIT compile (or load from the cache) before timing
    fixedpoint.estmd(noise[:3, :16, :16], ecfg)
    fixedpoint.estmd(noise[:3, :16, :16], ecfg, outputs=("output",))
    fixedpoint.pixel_emd(noise[:3, :16, :16], pcfg)
    fixedpoint.pixel_emd(noise[:3, :16, :16], pcfg, outputs=("c", "d"))
    return out


def table(rows, T, H, W):
    """The markdown table, with the machine's load average when it was measured."""
    lines = [f"| model ({T} frames of {W}x{H}) | Mpx/s | reference | reference Mpx/s | ratio | CPU-time ratio "
             "| issue #18 Mpx/s |",
             "|---|---|---|---|---|---|---|"]
    for name, ref_name, mpx_ref, mpx, cpu_ratio in rows:
        issue = ISSUE_FIGURES.get(name)
        cpu = "" if "cores" in name else f"{cpu_ratio:.2f}x"  # CPU time says nothing of a spread over cores
        lines.append(f"| {name} | {mpx:.1f} | {ref_name} | {mpx_ref:.1f} | {mpx / mpx_ref:.2f}x | {cpu} | "
                     f"{'' if issue is None else f'{issue:.2f}'} |")
    lines.append("")
    lines.append(ISSUE_NOTE + " The CPU-time ratio (process CPU seconds of the reference over the model's, "
                 "one thread each) is the steadier figure on a loaded machine.")
    lines.append("")
    lines.append(f"Load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs at the end of the run "
                 f"(`python benchmarks/run_all.py`, {time.strftime('%Y-%m-%d', time.gmtime())}).")
    return "\n".join(lines)


def rewrite_readme(path, text):
    with open(path, encoding="utf-8") as fh:
        readme = fh.read()
    pattern = re.compile(re.escape(BEGIN) + r".*?" + re.escape(END), re.S)
    if not pattern.search(readme):
        raise SystemExit(f"{path}: no {BEGIN} ... {END} markers")
    readme = pattern.sub(lambda _: f"{BEGIN}\n{text}\n{END}", readme)
    with open(path + ".tmp", "w", encoding="utf-8") as fh:
        fh.write(readme)
    os.replace(path + ".tmp", path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=numba.config.NUMBA_NUM_THREADS,
                    help="cores of the multi-core rows (default: NUMBA_NUM_THREADS, the CPU count)")
    ap.add_argument("--readme", default=None, metavar="FILE", help="rewrite the speed table of this README")
    args = ap.parse_args(argv)
    T, H, W = args.frames, args.height, args.width
    px = T * H * W
    rows = []
    print(f"{T} frames of {W}x{H}, best of {args.repeats} interleaved with the reference; numpy {np.__version__}, "
          f"numba {numba.__version__}, Python {platform.python_version()}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}", file=sys.stderr)
    for name, (ref_name, ref), fn in cases(T, H, W, min(args.threads, numba.config.NUMBA_NUM_THREADS)):
        t_ref, t, c_ref, c = interleaved(ref, fn, args.repeats)
        rows.append((name, ref_name, px / t_ref / 1e6, px / t / 1e6, c_ref / c))
        print(f"  {name}: {px / t / 1e6:.1f} Mpx/s, {t_ref / t:.2f}x {ref_name} (CPU time {c_ref / c:.2f}x)",
              file=sys.stderr, flush=True)
    text = table(rows, T, H, W)
    print(text)
    if args.readme:
        rewrite_readme(args.readme, text)
        print(f"rewrote the speed table of {args.readme}", file=sys.stderr)


if __name__ == "__main__":
    main()
