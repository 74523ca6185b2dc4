"""Peak memory of ``emdfx run`` against the clip's length, and at 1080p.

Usage::

    python benchmarks/bench_memory.py [--frames 60] [--factor 4] [--width 480] [--height 270]
                                      [--hd-frames 4] [--input npy|mp4] [--no-animation]
                                      [--only pixel-emd|estmd] [--models golden,fixed]

For each pipeline (pixel-emd, estmd) and model (golden, fixed), runs the real command
``emdfx run PIPELINE CLIP --out DIR --model MODEL`` (default panels and animation) as a child
process on a synthetic clip of N frames and of ``factor * N`` frames (a smoothed random texture
panning 1 px/frame, written as ``.npy`` or, with ``--input mp4``, as an H.264 video), and on a
short 1920x1080 clip. The peak resident memory of the child is ``ru_maxrss`` from ``os.wait4``.

Printed per run: peak RSS (MiB), wall time per frame, and for the long clip the ratio of its
peak RSS to the short clip's. Exit status 1 when the long clip's peak RSS exceeds the short
one's by more than ``--growth`` (default 10 %: memory must not grow with the clip's length) or
any run exceeds ``--limit`` (default 1 GiB), else 0.
"""

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

# Run from a checkout without installing: the repository root before site-packages.
ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)


def write_clip(path, T, H, W, kind="npy", seed=0):
    """A smoothed random texture panning right 1 px/frame, written frame by frame (bounded memory)."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    tex = ndimage.gaussian_filter(rng.random((H, W + T)), 2.0, mode="wrap")
    tex = np.clip((tex - tex.min()) / (np.ptp(tex) or 1.0) * 255.0, 0, 255).astype(np.uint8)
    frames = (tex[:, T - t:T - t + W] for t in range(T))
    if kind == "npy":
        out = np.lib.format.open_memmap(path, mode="w+", dtype=np.uint8, shape=(T, H, W))
        for t, f in enumerate(frames):
            out[t] = f
        out.flush()
        del out
        return path
    import imageio_ffmpeg

    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "gray",
           "-s", f"{W}x{H}", "-r", "30", "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "20", path]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE)
    for f in frames:
        proc.stdin.write(np.ascontiguousarray(f).tobytes())
    proc.stdin.close()
    if proc.wait() != 0:
        raise SystemExit(f"ffmpeg could not write {path}")
    return path


def measure(argv):
    """Run ``emdfx`` with ``argv``; return (peak RSS in bytes, wall seconds, exit code, stderr tail)."""
    cmd = [sys.executable, "-c", "import sys; from emdfx.cli import main; sys.exit(main(sys.argv[1:]))"] + argv
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        tail = err.read().decode("utf-8", "replace").strip().splitlines()[-1:]
    return usage.ru_maxrss * 1024, wall, proc.returncode, (tail[0] if tail else "")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames of the short clip (default 60)")
    ap.add_argument("--factor", type=int, default=4, help="the long clip is factor x longer (default 4)")
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--hd-frames", type=int, default=4, help="frames of the 1920x1080 clip (0: skip)")
    ap.add_argument("--input", choices=("npy", "mp4"), default="npy")
    ap.add_argument("--no-animation", action="store_true", help="pass --no-animation to emdfx run")
    ap.add_argument("--only", choices=("pixel-emd", "estmd"), default=None)
    ap.add_argument("--models", default="golden,fixed")
    ap.add_argument("--growth", type=float, default=0.10, help="allowed peak RSS growth, long vs short")
    ap.add_argument("--limit", type=float, default=1.0, help="peak RSS limit in GiB")
    args = ap.parse_args(argv)

    pipelines = [args.only] if args.only else ["pixel-emd", "estmd"]
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    W, H, N = args.width, args.height, args.frames
    failures = []
    print(f"emdfx run peak RSS: {platform.python_implementation()} {platform.python_version()}, "
          f"{platform.machine()}; clips {W}x{H} of {N} and {args.factor * N} frames ({args.input})"
          + (f", 1920x1080 of {args.hd_frames} frames" if args.hd_frames else ""))
    print(f"{'pipeline':10s} {'model':7s} {'clip':>16s} {'peak MiB':>9s} {'s/frame':>8s} {'vs short':>9s}")
    with tempfile.TemporaryDirectory(prefix="bench_memory.") as tmp:
        clips = [(f"{W}x{H}x{N}", N, H, W), (f"{W}x{H}x{args.factor * N}", args.factor * N, H, W)]
        if args.hd_frames:
            clips.append((f"1920x1080x{args.hd_frames}", args.hd_frames, 1080, 1920))
        paths = {name: write_clip(os.path.join(tmp, f"{name}.{args.input}"), T, h, w, args.input)
                 for name, T, h, w in clips}
        for pipeline in pipelines:
            for model in models:
                short = None
                for i, (name, T, _, _) in enumerate(clips):
                    out = os.path.join(tmp, f"out-{pipeline}-{model}-{name}")
                    cmd = ["run", pipeline, paths[name], "--out", out, "--model", model]
                    if args.no_animation:
                        cmd.append("--no-animation")
                    rss, wall, code, tail = measure(cmd)
                    if code != 0:
                        failures.append(f"{pipeline} {model} {name}: exit {code} ({tail})")
                        print(f"{pipeline:10s} {model:7s} {name:>16s}  failed: {tail}")
                        continue
                    ratio = ""
                    if i == 0:
                        short = rss
                    elif i == 1 and short:
                        ratio = f"{rss / short:9.3f}"
                        if rss > short * (1 + args.growth):
                            failures.append(f"{pipeline} {model}: peak RSS grows {rss / short:.3f}x with "
                                            f"{args.factor}x the frames")
                    if rss > args.limit * 2 ** 30:
                        failures.append(f"{pipeline} {model} {name}: peak RSS {rss / 2 ** 20:.0f} MiB "
                                        f"> {args.limit:g} GiB")
                    print(f"{pipeline:10s} {model:7s} {name:>16s} {rss / 2 ** 20:9.0f} {wall / T:8.3f} {ratio:>9s}",
                          flush=True)
    print("s/frame: wall time of the whole command (decode, model, pictures, animation, zip) per frame,"
          " including the start-up (imports, numba cache load).")
    for f in failures:
        print("FAIL:", f)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
