"""Scaling of the integer models over cores: Mpx/s on 1, 2, ... N numba threads (issue #18).

Usage::

    python benchmarks/bench_scaling.py [--frames 20] [--repeats 5] [--max-threads N] [--only TEXT]
    python benchmarks/bench_scaling.py --processes [--clip CLIP] [--pipelines estmd,pixel-emd]
        [--pictures no,yes] [--model fixed] [--repeats 3] [--max-threads N] [--loops 1,5] [--before DIR]

``--processes``: ``emdfx run`` end to end, every run a process of its own as a user starts it
(start-up, numba's cache, decoding, pictures and all), ``--jobs 1 .. N`` interleaved, the least
wall time of the repeats and its ratio to ``--jobs 1`` of the same round, ``uptime`` beside each
case; ``--before DIR`` runs another source tree (a ``git archive`` of a base) interleaved with it;
``--loops 1,5`` also runs the clip looped 5 times and prints the steady state, the time per frame
beyond the start-up, per ``--jobs`` (:func:`end_to_end`). Run it with the machine to itself
(``/work/notes/slot --all`` here).

Each thread runs a band of rows with its halo over every frame of a call
(:mod:`fixedpoint.bands`), so the threads meet once per call, not once per frame; every band count
gives the same words (``tests/test_fixedpoint_*::test_any_row_bands_give_the_one_band_words_and_counts``).
Cases: the integer ESTMD keeping ``output`` only on a panning texture, the integer pixelEMD on
full-frame noise (its worst case; also writing into the same ``out=`` arrays every call, without
the first touch of fresh memory), and ``emdfx run estmd --model fixed --jobs N`` end to end on the
texture (reading the ``.npy``, writing ``result.npz``; no pictures): ``--jobs 1`` all in one thread,
``--jobs N`` the kernel on N threads, each chunk's saving beside the next chunk's model and the
deflate in N threads. Its row "1, before" is the behaviour of before session 9 at ``--jobs 1``
(the kernel on one thread, the deflate in one thread beside it, the saving in turn:
``stream_run(deflate_threads=1, overlap=False)``, and zlib's default strategy), which used
1.4-1.5 cores; the speed-up column
is over ``--jobs 1``, the last column over "1, before". ``--only TEXT`` runs the cases whose name
holds TEXT. The thread counts are
interleaved (1, 2, ..., N, 1, 2, ...) and the best wall time of each kept, so that load from other
processes hits them alike; on a shared machine the speed-up is bounded by the cores actually
free: the load average is printed, and the process CPU time per frame beside the wall time
(equal CPU time on N threads means the work is split with nothing added).
"""

import os

os.environ.setdefault("NUMBA_NUM_THREADS", str(os.cpu_count() or 1))

import argparse  # noqa: E402
import contextlib  # noqa: E402
import functools  # noqa: E402
import re  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import zlib  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numba  # noqa: E402
import numpy as np  # noqa: E402

import fixedpoint  # noqa: E402
from emdfx_base import deflate_zip  # noqa: E402
import golden  # noqa: E402
from fixedpoint.pixel_emd import OUTPUTS as PIXEL_EMD_OUTPUTS  # noqa: E402
from testvectors import stimuli  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--max-threads", type=int, default=numba.config.NUMBA_NUM_THREADS)
    ap.add_argument("--only", default="", help="run only the cases whose name holds this text")
    ap.add_argument("--processes", action="store_true",
                    help="emdfx run end to end, each run a process of its own (see end_to_end)")
    ap.add_argument("--clip", default=None, help="--processes: the clip (default: the texture of --frames as .npy)")
    ap.add_argument("--pipelines", default="estmd,pixel-emd", help="--processes: the pipelines")
    ap.add_argument("--model", default="fixed", help="--processes: the model")
    ap.add_argument("--pictures", default="no,yes",
                    help="--processes: without pictures (no: --panels 0 --no-animation), with (yes: the defaults)")
    ap.add_argument("--loops", default="1", metavar="K,K,...",
                    help="--processes: the clip also looped K times (a long clip, made in a temporary folder: "
                         "a video by ffmpeg's -stream_loop without re-encoding, a .npy repeated), e.g. 1,5: "
                         "the clip as it is and 5 times over; with two or more the steady state (the time per "
                         "frame beyond the start-up) is printed too")
    ap.add_argument("--before", default=None, metavar="DIR",
                    help="--processes: also run the source tree DIR (e.g. a `git archive` of the base), "
                         "interleaved, as `PYTHONPATH=DIR python -m emdfx.cli`")
    args = ap.parse_args(argv)
    if args.processes:
        return end_to_end(args)
    T, H, W = args.frames, args.height, args.width
    texture = stimuli.panning_texture(T=T, H=H, W=W, velocity=(0.0, 1.0)).frames
    noise = np.random.default_rng(0).integers(0, 256, (T, H, W), dtype=np.uint8)
    ecfg = fixedpoint.ESTMDConfig(golden.ESTMDParams())
    pcfg = fixedpoint.PixelEMDConfig(golden.PixelEMDParams.streaming(neighborhood=8))
    tmp = tempfile.mkdtemp(prefix="bench_scaling_")
    clip = os.path.join(tmp, "texture.npy")
    np.save(clip, texture)

    def emdfx_run(n, before=False):
        from emdfx.cli import main as emdfx_main
        from emdfx.commands import run as run_cmd
        stream_run, strategy = run_cmd.stream_run, deflate_zip.STRATEGY
        if before:  # session 8's --jobs 1: the deflate in one thread beside the model, the rest in
            # turn, and zlib's default strategy
            run_cmd.stream_run = functools.partial(stream_run, deflate_threads=1, overlap=False)
            deflate_zip.STRATEGY = zlib.Z_DEFAULT_STRATEGY
        try:
            with open(os.devnull, "w") as null, contextlib.redirect_stdout(null), contextlib.redirect_stderr(null):
                rc = emdfx_main(["run", "estmd", clip, "--out", os.path.join(tmp, "out"), "--model", "fixed",
                                 "--jobs", str(n), "--no-animation", "--panels", "0"])
        finally:
            run_cmd.stream_run, deflate_zip.STRATEGY = stream_run, strategy
        if rc not in (0, None):
            raise SystemExit(f"emdfx run failed with exit code {rc}")

    reused = {name: np.empty((T, H, W), np.uint8 if name == "mask" else np.int64) for name in PIXEL_EMD_OUTPUTS}
    cases = [("integer ESTMD, output only, texture", lambda n: fixedpoint.estmd(texture, ecfg, outputs=("output",))),
             ("integer pixelEMD, noise (worst case)", lambda n: fixedpoint.pixel_emd(noise, pcfg)),
             ("integer pixelEMD, noise, out= reused", lambda n: fixedpoint.pixel_emd(noise, pcfg, out=reused)),
             ("emdfx run estmd --model fixed", emdfx_run)]
    cases = [case for case in cases if args.only in case[0]]
    counts = list(range(1, min(args.max_threads, numba.config.NUMBA_NUM_THREADS) + 1))
    print(f"{T} frames of {W}x{H}, best of {args.repeats}, threads {counts[0]}..{counts[-1]}, "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"{'model':40s} {'threads':>10s} {'Mpx/s':>7s} {'speed-up':>8s} {'CPU ms/frame':>12s} {'load':>5s} "
          f"{'over before':>11s}")
    for name, fn in cases:
        # (label, threads, call): every thread count, and for emdfx run the behaviour of before.
        variants = [(str(n), n, functools.partial(fn, n)) for n in counts]
        if fn is emdfx_run:
            variants.append(("1, before", 1, functools.partial(fn, 1, before=True)))
        fn(1)  # JIT compile or cache load
        best = {label: float("inf") for label, _, _ in variants}
        cpu = dict(best)
        for _ in range(args.repeats):
            for label, n, call in variants:
                numba.set_num_threads(n)
                t0, c0 = time.perf_counter(), time.process_time()
                call()
                best[label] = min(best[label], time.perf_counter() - t0)
                cpu[label] = min(cpu[label], time.process_time() - c0)
        for label, n, _ in variants:
            before = f"{best['1, before'] / best[label]:10.2f}x" if "1, before" in best else ""
            print(f"{name:40s} {label:>10s} {T * H * W / best[label] / 1e6:7.1f} {best['1'] / best[label]:7.2f}x "
                  f"{cpu[label] / T * 1e3:12.2f} {os.getloadavg()[0]:5.1f} {before}", flush=True)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    shutil.rmtree(tmp, ignore_errors=True)


def _uptime():
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return f"load average {os.getloadavg()[0]:.2f}"


def _looped(clip, k, tmp):
    """``clip`` played ``k`` times in a row, as a file in ``tmp`` (the clip itself for ``k = 1``): a
    video by ffmpeg's ``-stream_loop`` with the stream copied (decoded as the original is), a
    ``.npy`` repeated along time."""
    if k == 1:
        return clip
    if clip.endswith(".npy"):
        path = os.path.join(tmp, f"looped{k}.npy")
        np.save(path, np.concatenate([np.load(clip)] * k))
        return path
    import imageio_ffmpeg

    path = os.path.join(tmp, f"looped{k}" + os.path.splitext(clip)[1])
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-v", "error", "-y", "-stream_loop", str(k - 1),
                    "-i", clip, "-map", "0:v:0", "-c", "copy", path], check=True)
    return path


def end_to_end(args):
    """``emdfx run PIPELINE CLIP --model M --jobs J`` as a user runs it: a process per run (start-up,
    imports, numba's cache, the clip's decoding, the pictures all counted), for J = 1 .. N, every
    (pipeline, pictures, J[, before]) interleaved in each of ``--repeats`` rounds, the least wall
    time kept; CPU is that run's user + system time with its children (ffmpeg). The speed-up is
    over ``--jobs 1`` of the same code in the same rounds; ``uptime`` is printed beside each case.

    ``--loops 1,K``: each case also on the clip looped ``K`` times; then the steady state, the
    time per frame beyond the start-up (the difference of the two lengths' best times over the
    difference of their frame counts), and its ratio to ``--jobs 1``'s, are printed per ``--jobs``.
    """
    tmp = tempfile.mkdtemp(prefix="bench_e2e_")
    clip = args.clip
    if clip is None:
        clip = os.path.join(tmp, "texture.npy")
        np.save(clip, stimuli.panning_texture(T=args.frames, H=args.height, W=args.width, velocity=(0.0, 1.0)).frames)
    loops = [int(k) for k in str(args.loops).split(",")]
    clips = {k: _looped(clip, k, tmp) for k in loops}
    counts = list(range(1, args.max_threads + 1))
    exe = os.path.join(os.path.dirname(sys.executable), "emdfx")
    trees = [("this tree", [exe], None)]   # the venv's editable install of this tree
    if args.before:
        # -P: not the current folder first on sys.path (it may be this tree); every run in tmp too
        trees.append(("before", [sys.executable, "-P", "-m", "emdfx.cli"], os.path.abspath(args.before)))
    flags = {"no": ["--panels", "0", "--no-animation"], "yes": []}
    print(f"emdfx run end to end: {clip}, --model {args.model}, best of {args.repeats} interleaved, "
          f"--jobs {counts[0]}..{counts[-1]}, loops {loops}, {os.cpu_count()} CPUs")
    print(f"{'pipeline':10s} {'pictures':8s} {'frames':>6s} {'code':9s} {'--jobs':>6s} {'best s':>7s} {'median s':>8s} "
          f"{'CPU s':>6s} {'over --jobs 1':>13s}")
    for pipeline in args.pipelines.split(","):
        for pictured in args.pictures.split(","):
            best = {}     # (tree, loops, jobs) -> (wall, CPU) of the least wall
            frames = {}   # loops -> frames of the clip (from the run's summary)
            for k in loops:
                runs = {(tree, n): [] for tree, _, _ in trees for n in counts}
                up = _uptime()

                def one(cmd, path, n):
                    env = dict(os.environ)
                    if path is not None:
                        env["PYTHONPATH"] = path + os.pathsep + env.get("PYTHONPATH", "")
                    out = os.path.join(tmp, "out")
                    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                    t0 = time.perf_counter()
                    done = subprocess.run(cmd + ["run", pipeline, clips[k], "--out", out, "--model", args.model,
                                                 "--jobs", str(n)] + flags[pictured],
                                          env=env, cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                    wall = time.perf_counter() - t0
                    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                    if done.returncode != 0:
                        raise SystemExit(f"emdfx run failed: {done.stderr[-2000:]}")
                    found = re.search(r"^clip: (\d+) frames", done.stdout, re.M)
                    if found:
                        frames[k] = int(found.group(1))
                    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)

                for tree, cmd, path in trees:
                    one(cmd, path, 1)  # numba's cache and the page cache warm
                for _ in range(args.repeats):
                    for n in counts:
                        for tree, cmd, path in trees:
                            runs[tree, n].append(one(cmd, path, n))
                for tree, _, _ in trees:
                    base = min(w for w, _ in runs[tree, 1])
                    for n in counts:
                        walls = [w for w, _ in runs[tree, n]]
                        best[tree, k, n] = min(runs[tree, n])
                        print(f"{pipeline:10s} {pictured:8s} {frames.get(k, 0):6d} {tree:9s} {n:6d} "
                              f"{best[tree, k, n][0]:7.2f} {statistics.median(walls):8.2f} "
                              f"{best[tree, k, n][1]:6.2f} {base / best[tree, k, n][0]:12.2f}x", flush=True)
                print(f"  uptime before: {up}\n  uptime after:  {_uptime()}", flush=True)
            if len(loops) > 1:
                short, long = min(loops), max(loops)
                extra = frames.get(long, 0) - frames.get(short, 0)
                for tree, _, _ in trees:
                    per = {n: (best[tree, long, n][0] - best[tree, short, n][0]) / max(extra, 1) for n in counts}
                    for n in counts:
                        print(f"{pipeline:10s} {pictured:8s} steady state ({frames.get(short)} -> {frames.get(long)} "
                              f"frames), {tree}, --jobs {n}: {per[n] * 1e3:.2f} ms a frame, "
                              f"{per[1] / per[n]:.2f}x --jobs 1's", flush=True)
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
