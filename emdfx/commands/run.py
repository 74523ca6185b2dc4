"""``emdfx run``: one pipeline on one clip, results and pictures written atomically.

Writes into ``--out DIR``:

- ``result.npz``: the SPEC attributes (float64 ``(T, H, W)``, golden units; the fixed model adds
  ``<name>_int`` integer words), ``frames`` (the uint8 input the model saw), for the ESTMD
  ``peak`` (``(T, 2)`` output peak ``(y, x)`` in input pixels, NaN where the output is all zero),
  and ``metadata`` (a JSON string: input, frame range, fps and its source, parameters, timing,
  overflow counts for the fixed model). Loads with ``np.load`` without pickles.
- ``panel_NNNN.png``: one jet-colormap panel per chosen frame (``--panels N`` evenly spaced,
  default 4, or ``--panel-frames 3,10,20``).
- ``animation.mp4`` (``animation.gif`` when ffmpeg cannot write MP4): the outputs beside the input.
- ``summary.txt``: the summary printed at the end.

Everything is staged in a temporary sibling folder and moved in only when complete, with
``result.npz`` last (:mod:`emdfx_base.atomic`): a failed run leaves no partial result behind.
"""

import argparse
import json
import os
import sys
import time

import numpy as np

import pipelines
from emdfx_base.atomic import atomic_dir, atomic_write, check_out_dir
from emdfx_base.errors import ParameterError

from .. import pictures
from ..io import parse_frames, read_clip
from ..models import MODELS, PIPELINES, PRESETS, run_model

__all__ = ["add_parser", "run", "write_run", "save_npz", "estmd_peaks", "summarize"]

DESCRIPTION = """\
Run the pixelEMD or the ESTMD on a clip and write result.npz, jet-colormap panel PNGs and an
animation of the outputs beside the input.

INPUT is a video file (mp4, mov, avi, mkv, ...), a folder of images or a quoted glob of images
(png, jpg, bmp, tif; sorted naturally by name), or a .npy array (T, H, W) uint8 (also
(T, H, W, 3) colour, or float in [0, 1] converted with rint(255 x)). Colour is made grey with
0.2989 R + 0.5870 G + 0.1140 B, rounded to uint8.

The frame rate is --fps if given, else the config file's fps, else the video's own, else the
parameter default (30)."""

EPILOG = """\
examples:
  emdfx run pixel-emd clip.mp4 --out out/bar
  emdfx run pixel-emd clip.mp4 --out out/thesis --preset thesis --frames 0:60
  emdfx run estmd 'frames/*.png' --out out/estmd --fps 30 --panel-frames 10,20,30
  emdfx run estmd clip.npy --out out/fixed --model fixed --config estmd.toml

exit status: 0 on success, 2 on bad input or parameters (one-line message, nothing written)."""


def add_parser(sub):
    p = sub.add_parser(
        "run", help="run a pipeline on a clip, write result.npz and pictures",
        description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pipeline", choices=PIPELINES, help="which motion detector")
    p.add_argument("input", metavar="INPUT", help="video file, image folder or glob, or .npy clip")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created; files of the same name replaced)")
    p.add_argument("--model", choices=MODELS, default="golden",
                   help="float golden model (default) or the bit-exact integer model")
    p.add_argument("--preset", choices=PRESETS, default=None,
                   help="pixel-emd only: streaming (default; what the hardware does) or thesis (the MATLAB appendix)")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="TOML parameters ([params] table; the fixed model also reads [formats])")
    p.add_argument("--fps", type=float, default=None, metavar="F", help="frame rate, overriding the clip's")
    p.add_argument("--frames", metavar="A:B", default=None,
                   help="frame range, half-open, either side optional (e.g. 10:50, :100, 200:)")
    p.add_argument("--panels", type=int, default=4, metavar="N",
                   help="number of evenly spaced panel PNGs (default 4; 0 for none)")
    p.add_argument("--panel-frames", metavar="LIST", default=None,
                   help="comma-separated frame numbers for the panels (overrides --panels)")
    p.add_argument("--no-animation", action="store_true", help="skip the MP4/GIF")
    return p


def estmd_peaks(output, subsample=1):
    """Per-frame output peak ``(y, x)`` in input pixels; NaN where a frame's output is all zero.

    Ties go to the first maximum in raster order (as ``golden.estmd.peak_position``). With receptor
    subsampling ``k`` the peak is the centre ``k i + (k - 1) / 2`` of the receptor's block.
    """
    T = output.shape[0]
    flat = output.reshape(T, -1)
    idx = np.argmax(flat, axis=1)
    y, x = np.unravel_index(idx, output.shape[1:])
    k = float(subsample)
    peaks = np.stack([y * k + (k - 1) / 2, x * k + (k - 1) / 2], axis=1).astype(np.float64)
    peaks[flat[np.arange(T), idx] <= 0] = np.nan
    return peaks


def _fmt(v):
    return f"{v:.4g}"


def summarize(pipeline, arrays, info, peaks=None):
    """Lines describing the outputs: where they peak and, for the pixelEMD, the mean direction."""
    lines = []
    if pipeline == pipelines.PIXEL_EMD.name:
        for name in ("c", "d"):
            a = arrays[name]
            t, y, x = np.unravel_index(int(np.argmax(a)), a.shape)
            lines.append(f"{name}: max {_fmt(a.max())} at frame {t} (y {y}, x {x}); mean {_fmt(a.mean())}")
        dh, dv = float(arrays["dh"].mean()), float(arrays["dv"].mean())
        lines.append(f"mean dh {dh:+.4g} ({'rightward' if dh > 0 else 'leftward' if dh < 0 else 'none'}), "
                     f"mean dv {dv:+.4g} ({'downward' if dv > 0 else 'upward' if dv < 0 else 'none'})")
    else:
        out = arrays["output"]
        t, y, x = np.unravel_index(int(np.argmax(out)), out.shape)
        lines.append(f"output: max {_fmt(out.max())} at frame {t} (y {y}, x {x} in receptors); "
                     f"{int(np.sum(out.reshape(out.shape[0], -1).max(axis=1) > 0))} of {out.shape[0]} frames respond")
    if info.get("overflow") is not None:
        bad = {k: v for k, v in info["overflow"].items() if v}
        lines.append("overflow: " + (", ".join(f"{k} {v}" for k, v in bad.items()) if bad else "none"))
    return lines


def save_npz(path, arrays):
    """``np.savez``-compatible archive, deflating (level 1) only the mostly-zero arrays.

    Model outputs are often sparse (the pixelEMD mask and everything after it, the ESTMD after the
    LMC): deflate makes them ~70x smaller at no cost in time. Dense arrays (photoreceptor, LMC) hardly
    compress and deflate would take several times longer than storing them, so they are stored.
    ``np.load`` reads the file as any ``.npz``.
    """
    import zipfile

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1, allowZip64=True) as zf:
        for name, value in arrays.items():
            value = np.asanyarray(value)
            sparse = value.size > 0 and np.count_nonzero(value) < value.size // 2
            # A name opens a member with the archive's deflate level; a ZipInfo sets "stored".
            member = f"{name}.npy"
            if not sparse:
                member = zipfile.ZipInfo(member, date_time=time.localtime()[:6])
                member.compress_type = zipfile.ZIP_STORED
            with zf.open(member, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, value, allow_pickle=False)


def write_run(out, pipeline, frames, arrays, info, *, panels=4, panel_frames=None, truth=None,
              animate=True, summary_lines=(), extra=None, progress=True):
    """Write ``result.npz``, panels, animation and ``summary.txt`` into ``out`` atomically.

    Parameters
    ----------
    out : str
        Output folder.
    pipeline : {"pixel-emd", "estmd"}
    frames : ndarray of uint8 (T, H, W)
        The clip the model saw.
    arrays, info : as returned by :func:`emdfx.models.run_model`
    panels, panel_frames : see :func:`emdfx.pictures.select_frames`
    truth : ndarray (T, 2) or None
        True target centre per frame, marked on the ESTMD pictures (the demo knows it).
    animate : bool
    summary_lines : sequence of str
        Text for ``summary.txt``.
    extra : dict, optional
        More arrays to save in ``result.npz``.

    Returns
    -------
    dict
        ``{"result": path, "panels": [paths], "animation": path or None, "summary": path}``, the
        final paths.
    """
    from tqdm import tqdm

    T = frames.shape[0]
    chosen = pictures.select_frames(T, panels, panel_frames)
    fps = info.get("fps") or 30.0
    written = {"panels": [], "animation": None}
    save = dict(arrays)
    peaks = None
    if pipeline == pipelines.ESTMD.name:
        k = int(info.get("params", {}).get("subsample", 1) or 1)
        peaks = estmd_peaks(arrays["output"], k)
        save["peak"] = peaks
    if extra:
        save.update(extra)
    steps = len(chosen) + (T if animate else 0)
    with atomic_dir(out) as stage, tqdm(total=steps, desc="pictures", unit="img",
                                        disable=None if progress else True, file=sys.stderr) as bar:
        if pipeline == pipelines.PIXEL_EMD.name:
            c, d = arrays["c"], arrays["d"]
            c_max, d_max = float(c.max()), float(d.max())
            for t in chosen:
                name = f"panel_{t:04d}.png"
                pictures.pixel_emd_panel(os.path.join(stage, name), frames[t], c[t], d[t], t=t,
                                         c_max=c_max, d_max=d_max, title=f"pixelEMD ({info['model']} model)")
                written["panels"].append(name)
                bar.update(1)

            def movie():
                for img in pictures.pixel_emd_movie(frames, c, d, c_max=c_max, d_max=d_max):
                    bar.update(1)
                    yield img
        else:
            o = arrays["output"]
            o_max = float(o.max())
            k = int(info.get("params", {}).get("subsample", 1) or 1)
            for t in chosen:
                name = f"panel_{t:04d}.png"
                pk = None if np.isnan(peaks[t, 0]) else peaks[t]
                tr = None if truth is None else truth[t]
                # Scaled to the frame's own maximum: the output is sparse and its peak varies by
                # orders of magnitude between frames, so a clip-wide scale often shows nothing.
                pictures.estmd_panel(os.path.join(stage, name), frames[t], o[t], t=t, peak=pk, truth=tr,
                                     scale=k, out_max=None, title=f"ESTMD ({info['model']} model)")
                written["panels"].append(name)
                bar.update(1)

            def movie():
                for img in pictures.estmd_movie(frames, o, peaks=peaks, truth=truth, scale=k, out_max=o_max):
                    bar.update(1)
                    yield img
        if animate:
            path = pictures.animation(os.path.join(stage, "animation.mp4"), movie, fps)
            written["animation"] = os.path.basename(path)
        with atomic_write(os.path.join(stage, "summary.txt"), "w", encoding="utf-8") as fh:
            fh.write("\n".join(summary_lines) + "\n")
        listed = written["panels"] + ([written["animation"]] if written["animation"] else []) + ["summary.txt"]
        meta = dict(info, panels=chosen, files=sorted(listed))
        save["frames"] = frames
        save["metadata"] = np.array(json.dumps(meta, sort_keys=True))
        # The commit marker: written last, and atomic_dir moves it into place last.
        save_npz(os.path.join(stage, "result.npz"), save)
    final = os.path.abspath(out)
    return {
        "result": os.path.join(final, "result.npz"),
        "panels": [os.path.join(final, n) for n in written["panels"]],
        "animation": None if written["animation"] is None else os.path.join(final, written["animation"]),
        "summary": os.path.join(final, "summary.txt"),
    }


def run(args):
    start = time.perf_counter()
    out = check_out_dir(args.out)
    rng = parse_frames(args.frames)
    panel_frames = pictures.parse_panel_frames(args.panel_frames)
    if args.panels < 0:
        raise ParameterError(f"--panels must be >= 0, got {args.panels}")
    if args.preset is not None and not pipelines.get(args.pipeline).presets:
        raise ParameterError("--preset applies to pixel-emd only (the ESTMD has one parameter set)")
    frames, clip_fps = read_clip(args.input, frames=rng, progress=True)
    if panel_frames is not None:
        pictures.select_frames(frames.shape[0], panel_frames=panel_frames)  # fail before the model runs
    print(f"emdfx run {args.pipeline}: {args.input}: {frames.shape[0]} frames of "
          f"{frames.shape[2]}x{frames.shape[1]}" + (f" at {clip_fps:g} fps" if clip_fps else ""), file=sys.stderr)
    arrays, info = run_model(args.pipeline, args.model, frames, preset=args.preset,
                             config_path=args.config, fps=args.fps, clip_fps=clip_fps)
    info.update(input=os.path.abspath(args.input) if os.path.exists(args.input) else args.input,
                frame_range=args.frames, clip_fps=clip_fps, shape=list(frames.shape),
                command="emdfx run " + " ".join(_argv(args)))
    head = (f"emdfx run {args.pipeline} ({args.model} model"
            + (f", {info['params'].get('preset')} preset" if pipelines.get(args.pipeline).presets else "")
            + f"): {args.input}")
    lines = [head,
             f"clip: {frames.shape[0]} frames of {frames.shape[2]}x{frames.shape[1]}"
             + (f", frames {args.frames}" if args.frames else "")
             + f"; fps {info['fps']:g} ({info['fps_source']})",
             f"model time: {info['seconds']:.2f} s "
             f"({frames.shape[0] / max(info['seconds'], 1e-9):.1f} frames/s)"]
    lines += summarize(args.pipeline, arrays, info)
    paths = write_run(out, args.pipeline, frames, arrays, info, panels=args.panels, panel_frames=panel_frames,
                      animate=not args.no_animation, summary_lines=lines)
    lines.append(f"wrote {out}: result.npz, {len(paths['panels'])} panel PNG(s)"
                 + (f", {os.path.basename(paths['animation'])}" if paths["animation"] else "")
                 + f", summary.txt ({time.perf_counter() - start:.1f} s in all)")
    print("\n".join(lines))
    return 0


def _argv(args):
    parts = [args.pipeline, args.input, "--out", args.out, "--model", args.model]
    for flag, value in (("--preset", args.preset), ("--config", args.config), ("--fps", args.fps),
                        ("--frames", args.frames), ("--panel-frames", args.panel_frames)):
        if value is not None:
            parts += [flag, str(value)]
    return parts
