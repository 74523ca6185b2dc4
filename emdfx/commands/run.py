"""``emdfx run``: one pipeline on one clip, results and pictures written atomically.

Writes into ``--out DIR``:

- ``result.npz``: the attributes named by ``--save`` (default: the final outputs, ``c, d, dh, dv``
  for the pixelEMD and ``output`` for the ESTMD; ``--save all`` for every SPEC attribute), float32
  ``(T, H, W)`` in golden units unless ``--dtype float64``; the fixed model's integer words
  ``<name>_int`` when named (``--save output_int``); ``frames`` (the uint8 input) when named; for
  the ESTMD always ``peak`` (``(T, 2)`` output peak ``(y, x)`` in input pixels, NaN where the
  output is all zero; with ``--truth`` also for the pixelEMD, the peak of ``d``); and ``metadata`` (a JSON string: input, frame range, fps and its source,
  parameters, timing, saved names, overflow counts for the fixed model). Deflate-compressed;
  loads with ``np.load`` without pickles.
- ``panel_NNNN.png``: one panel per chosen frame (``--panels N`` evenly spaced, default 4, or
  ``--panel-frames 3,10,20``): for the ESTMD the output on a per-frame log scale with a zoom
  around the peak, for the pixelEMD the direction as optic-flow colours beside ``c`` and ``d``
  (:mod:`emdfx.pictures`).
- ``animation.mp4`` (``animation.gif`` when ffmpeg cannot write MP4): the outputs beside the input.
- ``summary.txt``: the summary printed at the end; with ``--truth FILE`` (a truth track CSV,
  :mod:`emdfx_base.truth`) also the hit rate, frames scored and distances of the peak
  (:func:`studies.score.score`), the target being marked on the ESTMD panels and animation too.

Memory does not grow with the clip's length: the clip is read in chunks of frames
(:func:`emdfx.io.open_clip`), the model carries its state from chunk to chunk
(:func:`emdfx.models.open_model`), each saved array is appended to a file of its own, each chunk
deflated at once, and ``result.npz`` written from the deflated pieces at the end
(:class:`NpzStream`, :mod:`emdfx_base.deflate_zip`).

``--jobs N`` is the number of cores the run uses (default: the cores this process may run on,
``os.sched_getaffinity``). ``--jobs 1`` does everything in one thread: the model, then the chunk's
saving (the float32 copies, the summary's sums and maxima, the peak search) and its deflate, then
the next chunk; no helper
thread, so a cluster task of one core is not oversubscribed. ``--jobs N > 1``: the integer
models' kernels run their row bands on ``N`` threads, the saving of a chunk runs in a thread
beside the model's next chunk (the kernels' parallel regions release the GIL), and the deflate
in ``N`` threads (zlib releases it too); the clip is read a chunk ahead in a thread (the decoder
and the grey kernel leave the GIL); the ESTMD animation is drawn and encoded in a process of its
own as the chunks come, and the ESTMD panels of the frames chosen from the frame count known up
front in another (:mod:`emdfx.movie_worker`; the drawing holds the GIL; a panel whose frame the
count got wrong is drawn after the pass); the pixelEMD animation's frames are drawn in ``N`` threads after
the pass and the panels beside it. At most two chunks are in flight (one in the model, one being
saved), and the results are the same bytes for every ``N``. The pictures need the clip-wide
maximum of the outputs (the pixelEMD's colour scales; the ESTMD's movie needs none), known only
after the last chunk, so they are drawn in a second pass that reads the clip again beside the
saved outputs, a chunk at a time. The thesis preset is whole-clip by
nature (relative thresholds, 26-connected regions over the whole clip): it holds the clip in
memory.

Everything is staged in a temporary sibling folder and moved in only when complete, with
``result.npz`` last (:mod:`emdfx_base.atomic`): a failed run leaves no partial result behind.
"""

import argparse
import collections
import functools
import io
import json
import os
import queue
import shutil
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np

import pipelines
from emdfx_base.atomic import atomic_dir, atomic_write, check_out_dir
from emdfx_base.deflate_zip import DeflateZip
from emdfx_base.errors import InputError, ParameterError
from emdfx_base.truth import peak_track, read_truth, truth_track

from .. import pictures
from ..degenerate import MAIN, Degeneracy
from . import run_many
from ..io import ClipReader, open_clip, parse_frames
from ..movie_worker import read_raw
from ..numba_load import fast_cache_loads
from ..models import MODELS, PIPELINES, PRESETS, SPEC_ATTRIBUTES, check_config, chunk_frames, open_model
from ..overrides import SHORTCUTS, add_param_options, from_args

__all__ = ["add_parser", "run", "write_run", "stream_run", "estmd_peaks", "summarize", "Summary",
           "NpzStream", "parse_save", "DEFAULT_SAVE", "DTYPES", "Progress", "fps_line", "FPS_PRECEDENCE",
           "direction_line"]

#: The attributes saved by default: the final outputs (the ESTMD's peak track is always saved).
DEFAULT_SAVE = {pipelines.PIXEL_EMD.name: ("c", "d", "dh", "dv"), pipelines.ESTMD.name: ("output",)}
#: The outputs the pictures show.
DISPLAY = {pipelines.PIXEL_EMD.name: ("c", "d", "dh", "dv"), pipelines.ESTMD.name: ("output",)}
DTYPES = ("float32", "float64")

DESCRIPTION = """\
Run the pixelEMD or the ESTMD on a clip and write result.npz, panel PNGs and an animation of
the outputs beside the input (ESTMD: output on a per-frame log scale, a zoom around the peak;
pixelEMD: the direction as optic-flow colours with the colour wheel, c and d), and summary.txt
(with a WARNING line when the result looks degenerate).

INPUT is a video file (mp4, mov, avi, mkv, ...), a folder of images or a quoted glob of images
(png, jpg, bmp, tif; sorted naturally by name), or a .npy array (T, H, W) uint8 (also
(T, H, W, 3) RGB or (T, H, W, 4) RGBA colour, alpha dropped, or float in [0, 1] converted with
rint(255 x)). Colour is made grey with 0.2989 R + 0.5870 G + 0.1140 B, rounded to uint8.

The clip is processed in chunks of frames with the model's state carried from one to the next,
so memory does not grow with the clip's length (except for the whole-clip thesis preset).

Parameters: the defaults, then --config's [params], then --set NAME=VALUE (and --subsample,
--polarity), then --preset. `emdfx config` writes a commented config with every parameter.

The frame rate is --fps if given, else --set fps=, else the config file's fps, else the video's
own, else the parameter default (30); the summary says which one won."""

EPILOG = """\
examples:
  emdfx run pixel-emd clip.mp4 --out out/bar
  emdfx run pixel-emd clip.mp4 --out out/thesis --preset thesis --frames 0:60
  emdfx run estmd 'frames/*.png' --out out/estmd --fps 30 --panel-frames 10,20,30
  emdfx run estmd clip.npy --out out/fixed --model fixed --config estmd.toml --save output,output_int
  emdfx run pixel-emd clip.mp4 --out out/all --save all,frames --dtype float64
  emdfx run estmd clip.mp4 --out out/k3 --fps 60 --subsample 3 --set blur_size=1 --polarity light
  emdfx run estmd clip.npy --out out/f --model fixed --set formats.li.frac_bits=18
  emdfx run estmd clip.mp4 --out out/fast --model fixed --jobs 2
  emdfx run estmd videos/ --out out/many --model fixed --jobs 2 --no-animation
  emdfx run pixel-emd --inputs clips.txt --out out/many --scheduler tcp://10.0.0.5:8786

exit status: 0 on success, 2 on bad input or parameters (one-line message, nothing written)."""


def add_parser(sub):
    p = sub.add_parser(
        "run", help="run a pipeline on a clip, write result.npz and pictures",
        description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("pipeline", choices=PIPELINES, help="which motion detector")
    p.add_argument("input", metavar="INPUT", nargs="?", default=None,
                   help="video file, image folder or glob, or .npy clip; or a folder of videos (one "
                        "result subfolder each)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created; an existing emdfx output folder is replaced as a whole; "
                   "a non-empty folder that is not one is refused)")
    p.add_argument("--model", choices=MODELS, default="golden",
                   help="float golden model (default) or the bit-exact integer model")
    with_presets = ", ".join(n for n, q in pipelines.PIPELINES.items() if q.presets)
    p.add_argument("--preset", choices=PRESETS, default=None,
                   help=f"{with_presets} only: streaming (default; what the hardware does) or thesis (the MATLAB "
                        "appendix; whole-clip, so the clip is held in memory)")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="TOML parameters ([params] table; the fixed model also reads [formats]); "
                        "`emdfx config` writes a commented one to start from")
    add_param_options(p)
    p.add_argument("--fps", type=float, default=None, metavar="F",
                   help="frame rate; wins over --set fps=, the config's fps and the video's own rate")
    p.add_argument("--frames", metavar="A:B", default=None,
                   help="frame range, half-open, either side optional (e.g. 10:50, :100, 200:); a single "
                   "number N is frame N alone (too short for a motion model: use N:M)")
    p.add_argument("--save", metavar="NAMES", default=None,
                   help="comma-separated arrays for result.npz: SPEC attributes, 'all' (every one), "
                        "<name>_int (fixed model words), 'frames' (the input); default c,d,dh,dv "
                        "(pixel-emd) or output (estmd; peak is always saved)")
    p.add_argument("--dtype", choices=DTYPES, default="float32",
                   help="float type of the saved attributes (default float32)")
    p.add_argument("--chunk", type=int, default=None, metavar="N",
                   help="frames per chunk (default: from the frame size, so a chunk needs ~256 MiB)")
    p.add_argument("--panels", type=int, default=4, metavar="N",
                   help="number of evenly spaced panel PNGs (default 4; 0 for none)")
    p.add_argument("--panel-frames", metavar="LIST", default=None,
                   help="comma-separated frame numbers for the panels (overrides --panels)")
    p.add_argument("--no-animation", action="store_true", help="skip the MP4/GIF")
    p.add_argument("--truth", metavar="FILE", default=None,
                   help="truth track CSV frame,row,col (clip frame numbers, input pixels): scored in summary.txt "
                        "(hit: peak within 6 px in both row and column, frames >= 10 of the run; estmd: the output "
                        "peak, pixel-emd: the peak of d) and marked on the estmd panels and animation")
    run_many.add_options(p)
    return p


def parse_save(text, pipeline, model):
    """The ``--save`` list as ``(model array names, save frames)``.

    ``None`` gives :data:`DEFAULT_SAVE`. ``all`` stands for every SPEC attribute; ``peak`` is
    accepted for the ESTMD (it is always saved).

    Raises
    ------
    ParameterError
        For an unknown name, with the valid ones listed.
    """
    spec = SPEC_ATTRIBUTES[pipeline]
    if text is None:
        return DEFAULT_SAVE[pipeline], False
    words = [w.strip() for w in str(text).split(",") if w.strip()]
    ints = tuple(f"{n}_int" for n in spec) if model == "fixed" else ()
    extra = ("frames",) + (("peak",) if pipeline == pipelines.ESTMD.name else ())
    valid = ("all",) + spec + ints + extra
    bad = [w for w in words if w not in valid]
    if bad or not words:
        raise ParameterError(f"--save {text!r}: " + (f"unknown name(s) {', '.join(bad)}" if bad else "no names")
                             + f"; valid for {pipeline} ({model} model): {', '.join(valid)}")
    names = []
    for w in words:
        for n in (spec if w == "all" else (w,)):
            if n not in names and n not in extra:
                names.append(n)
    return tuple(names), "frames" in words


def estmd_peaks(output, subsample=1):
    """Per-frame output peak ``(y, x)`` in input pixels; NaN where a frame's output is all zero.

    Ties go to the first maximum in raster order (as ``golden.estmd.peak_position``). With receptor
    subsampling ``k`` the peak is the centre ``k i + (k - 1) / 2`` of the receptor's block
    (:func:`emdfx_base.truth.peak_track`).
    """
    return peak_track(output, subsample)


def _fmt(v):
    return f"{v:.4g}"


class Summary:
    """The summary figures of a run, accumulated chunk by chunk (:meth:`add`), as :meth:`lines`."""

    def __init__(self, pipeline):
        self.pipeline = pipeline
        self.frames = 0
        self.peak = {}   # name -> (max, (t, y, x))
        self.sums = {}   # name -> sum of all values
        self.responding = 0

    def add(self, arrays):
        """Take the next output frames (a dict with the pipeline's displayed outputs)."""
        names = ("c", "d", "dh", "dv") if self.pipeline == pipelines.PIXEL_EMD.name else ("output",)
        n = arrays[names[0]].shape[0]
        for name in names:
            a = arrays[name]
            self.sums[name] = self.sums.get(name, 0.0) + float(np.sum(a, dtype=np.float64))
            if n and name in ("c", "d", "output"):
                t, y, x = np.unravel_index(int(np.argmax(a)), a.shape)
                if name not in self.peak or a[t, y, x] > self.peak[name][0]:   # the first maximum wins
                    self.peak[name] = (float(a[t, y, x]), (int(t) + self.frames, int(y), int(x)))
        if self.pipeline == pipelines.ESTMD.name and n:
            self.responding += int(np.sum(arrays["output"].reshape(n, -1).max(axis=1) > 0))
        self._size = arrays[names[0]].shape[1:]
        self.frames += n

    def maximum(self, name):
        return self.peak[name][0]

    def lines(self, info):
        count = max(self.frames * int(np.prod(self._size)), 1)
        lines = []
        if self.pipeline == pipelines.PIXEL_EMD.name:
            for name in ("c", "d"):
                m, (t, y, x) = self.peak[name]
                lines.append(f"{name}: max {_fmt(m)} at frame {t} (y {y}, x {x}); mean {_fmt(self.sums[name] / count)}")
            dh, dv = self.sums["dh"] / count, self.sums["dv"] / count
            lines.append(direction_line(dh, dv, (info.get("params") or {}).get("preset", "streaming")))
        else:
            m, (t, y, x) = self.peak["output"]
            lines.append(f"output: max {_fmt(m)} at frame {t} (y {y}, x {x} in receptors); "
                         f"{self.responding} of {self.frames} frames respond")
        if info.get("overflow") is not None:
            bad = {k: v for k, v in info["overflow"].items() if v}
            lines.append("overflow: " + (", ".join(f"{k} {v}" for k, v in bad.items()) if bad else "none"))
        return lines


def direction_line(dh, dv, preset="streaming"):
    """The mean ``dh``, ``dv`` with the image motion they mean under ``preset``
    (:func:`golden.pixel_emd.image_motion`: the thesis preset keeps MATLAB's naming)."""
    from golden.pixel_emd import image_motion

    u, v = (float(x) for x in image_motion(dh, dv, preset))
    words = [w for w in (("rightward" if u > 0 else "leftward" if u < 0 else ""),
                         ("downward" if v > 0 else "upward" if v < 0 else "")) if w]
    if preset == "thesis":
        naming = "thesis preset, MATLAB's naming: dh is vertical, > 0 upward; dv is horizontal, > 0 leftward"
    else:
        naming = "dh > 0 rightward, dv > 0 downward"
    return (f"mean dh {dh:+.4g}, mean dv {dv:+.4g} ({naming}): net image motion "
            f"{' and '.join(words) or 'none'}")


def summarize(pipeline, arrays, info, peaks=None):
    """Lines describing whole-clip outputs: where they peak and, for the pixelEMD, the mean direction."""
    s = Summary(pipeline)
    s.add(arrays)
    return s.lines(info)


class NpzStream:
    """``result.npz`` written a chunk at a time, in bounded memory.

    Each array is appended, chunk by chunk along axis 0, to a raw file of its own in ``folder``
    (:meth:`read` reads frames back: the pictures take the outputs from there), and each chunk is
    deflated at once, in ``threads`` threads beside the caller or, with ``threads=0``, in the
    caller's thread (:class:`emdfx_base.deflate_zip.DeflateZip`); :meth:`write` then writes the ``.npz``, each
    member's ``.npy`` header made from the final shape (the number of frames need not be known in
    advance) and stored before its deflated chunks.
    """

    def __init__(self, folder, threads=0):
        self.folder = folder
        os.makedirs(folder, exist_ok=True)
        self._parts = {}   # name -> [file, dtype, frame shape, frames]
        self._small = {}
        self._zip = DeflateZip(folder, threads=threads, level=1)

    def append(self, name, chunk, dtype=None, readable=True):
        """Append ``chunk`` (``(n, ...)``) to the array ``name``, cast to ``dtype`` (its first dtype);
        return the cast copy (what :meth:`read` reads back; not to be changed).

        ``readable=False`` (on the first chunk of ``name``): no raw file, so :meth:`read` cannot
        read it back (a run without pictures reads back only the peak track).
        """
        chunk = np.asarray(chunk)
        part = self._parts.get(name)
        if part is None:
            dt = np.dtype(dtype or chunk.dtype)
            fh = open(self.raw_path(name), "wb") if readable else None
            part = self._parts[name] = [fh, dt, chunk.shape[1:], 0]
        fh, dt, shape, _ = part
        if chunk.shape[1:] != shape:
            raise ValueError(f"{name}: chunk of shape {chunk.shape} after chunks of frames {shape}")
        data = np.ascontiguousarray(chunk, dtype=dt)
        if data is chunk:  # deflated later: a copy the caller cannot change meanwhile
            data = data.copy()
        if fh is not None:
            fh.write(data.data)
        self._zip.add(f"{name}.npy", data)
        part[3] += chunk.shape[0]
        return data

    def put(self, name, value):
        """A small array written whole (metadata, a track)."""
        self._small[name] = np.asanyarray(value)

    def raw_path(self, name):
        """The raw file ``name``'s frames are appended to (created at its first chunk)."""
        return os.path.join(self.folder, f"{name}.raw")

    def raw_file(self, name):
        """The open raw file of ``name`` (to flush it for a reader in another process)."""
        return self._parts[name][0]

    def shape(self, name):
        _, _, shape, n = self._parts[name]
        return (n,) + tuple(shape)

    def read(self, name, start=0, stop=None):
        """A copy of frames ``start .. stop - 1`` of what was appended to ``name``.

        Mapped for the copy and unmapped again (:func:`emdfx.movie_worker.read_raw`), so reading
        a long array piece by piece does not accumulate its pages in the process's resident memory.
        """
        fh, dt, shape, n = self._parts[name]
        if fh is None:
            raise ValueError(f"{name}: appended with readable=False, not kept for reading back")
        fh.flush()
        stop = n if stop is None else min(stop, n)
        return read_raw(fh.name, dt, shape, start, stop - start)

    def write(self, path, names):
        """Write the arrays ``names`` (appended or put) into the ``.npz`` at ``path``, in that order
        (atomically: :func:`emdfx_base.atomic.atomic_write`)."""
        heads = {}
        for name in names:
            buf = io.BytesIO()
            if name in self._small:
                np.lib.format.write_array(buf, self._small[name], allow_pickle=False)
            else:
                _, dt, shape, n = self._parts[name]
                np.lib.format.write_array_header_2_0(buf, {"descr": np.lib.format.dtype_to_descr(dt),
                                                           "fortran_order": False, "shape": (n,) + tuple(shape)})
            heads[f"{name}.npy"] = buf.getvalue()
        with atomic_write(path) as fh:
            self._zip.write(fh, [f"{name}.npy" for name in names], heads)

    def close(self):
        self._zip.close()
        for fh, *_ in self._parts.values():
            if fh is not None:
                fh.close()
        shutil.rmtree(self.folder, ignore_errors=True)


class Progress:
    """One line per chunk on stderr: ``label: done/total frames, frames/s``.

    On a terminal it is a tqdm bar; otherwise plain lines (at most one every ``interval`` s,
    and the last one), so logs of batch jobs show progress too.
    """

    def __init__(self, label, total, enabled=True, interval=1.0, stream=None):
        self.label, self.total, self.enabled, self.interval = label, total, enabled, interval
        self.stream = stream or sys.stderr
        self.done = 0
        self._printed = 0
        self.start = self._last = time.perf_counter()
        self._bar = None
        if enabled and getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm
            self._bar = tqdm(total=total, desc=label, unit="frame", file=self.stream, mininterval=0.5)

    def update(self, n, final=False):
        self.done += n
        if not self.enabled:
            return
        if self._bar is not None:
            if self.total is not None and self.done > self.total:
                self._bar.total = None  # the container's estimate was short
            self._bar.update(n)
            return
        now = time.perf_counter()
        if (final and self._printed != self.done) or now - self._last >= self.interval:
            self._last = now
            self._printed = self.done
            rate = self.done / max(now - self.start, 1e-9)
            total = self.total if self.total is not None and self.total >= self.done else "?"
            print(f"{self.label}: {self.done}/{total} frames, {rate:.1f} frames/s", file=self.stream, flush=True)

    def close(self):
        if self._bar is not None:
            self._bar.close()
        elif self.enabled:
            self.update(0, final=True)


def _movie(pipeline, reader, view, peaks, truth, k, maxima, chunk, bar, preset, ahead=False, threads=1):
    """RGB animation frames, reading the clip again beside the saved outputs (``view(name, a, b)``).

    ``ahead`` (``--jobs > 1``): the clip is read in a thread (:class:`_Ahead`) and the frames are
    drawn in ``threads`` threads, each frame by itself, a few ahead of the caller, which writes
    them to the video encoder in order (numpy leaves the GIL in its loops over a frame). Every
    frame is drawn from its own inputs and the run's fixed scales, so it is the same frame.
    """
    if not ahead:
        frames = _movie_frames(pipeline, reader.chunks(chunk), view, peaks, truth, k, maxima, preset)
    else:
        draws = _Ahead(_movie_draws(pipeline, reader.chunks(chunk), view, peaks, truth, k, maxima, preset))
        frames = _in_order(draws, threads, window=2 * threads + 2)
    try:
        for img in frames:
            bar.update(1)
            yield img
    finally:
        _close(frames)
        if ahead:
            draws.close()


def _in_order(calls, threads, window):
    """The results of ``calls`` (an iterator of callables), run in ``threads`` threads, at most
    ``window`` at a time, yielded in order; closing this stops them (the running ones finish)."""
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max(1, threads), thread_name_prefix="emdfx-run-draw")
    pending = collections.deque()
    try:
        for call in calls:
            pending.append(pool.submit(call))
            if len(pending) >= window:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _movie_draws(pipeline, chunks, view, peaks, truth, k, maxima, preset):
    """One callable per animation frame, drawing it alone (:func:`_movie_frames` a frame at a time)."""
    t = 0
    try:
        for frames in chunks:
            n = frames.shape[0]
            if pipeline == pipelines.PIXEL_EMD.name:
                arrays = [view(name, t, t + n) for name in ("c", "d", "dh", "dv")]
                for i in range(n):
                    yield functools.partial(_first, pictures.pixel_emd_movie, frames[i:i + 1],
                                            *(a[i:i + 1] for a in arrays), c_max=maxima["c"], d_max=maxima["d"],
                                            preset=preset)
            else:
                output = view("output", t, t + n)
                for i in range(n):
                    sl = slice(t + i, t + i + 1)
                    yield functools.partial(_first, pictures.estmd_movie, frames[i:i + 1], output[i:i + 1],
                                            peaks=peaks[sl], truth=None if truth is None else truth[sl], scale=k)
            t += n
    finally:
        _close(chunks)


def _first(movie, *args, **kwargs):
    """The first frame of ``movie(*args, **kwargs)`` (a movie of one frame)."""
    return next(iter(movie(*args, **kwargs)))


def _movie_frames(pipeline, chunks, view, peaks, truth, k, maxima, preset):
    t = 0
    try:
        for frames in chunks:
            n = frames.shape[0]
            sl = slice(t, t + n)
            if pipeline == pipelines.PIXEL_EMD.name:
                yield from pictures.pixel_emd_movie(frames, view("c", t, t + n), view("d", t, t + n),
                                                    view("dh", t, t + n), view("dv", t, t + n), c_max=maxima["c"],
                                                    d_max=maxima["d"], preset=preset)
            else:
                yield from pictures.estmd_movie_chunks(
                    [(frames, view("output", t, t + n), peaks[sl], None if truth is None else truth[sl])], k)
            t += n
    finally:
        _close(chunks)   # a video's decoder stopped when the movie is


class _Inline:
    """:class:`_Beside`'s interface, calling ``fn`` at once in the caller's thread (``--jobs 1``)."""

    def __init__(self, fn):
        self.submit = fn

    def finish(self):
        pass

    def abort(self):
        pass


class _Beside:
    """``fn(*item)`` for each submitted item, in order, in one thread beside the caller.

    :meth:`submit` first waits until the item before has been done, so at most one item is
    being worked on here while the caller makes the next one (memory: two chunks in flight).
    An exception in ``fn`` is raised in the caller at its next :meth:`submit` or :meth:`finish`
    (the items after it are dropped); :meth:`abort` (the caller failed or was interrupted)
    drops what is left and waits for the thread.
    """

    def __init__(self, fn):
        self._fn = fn
        self._items = queue.Queue()
        self._error = None
        self._stop = False
        self._thread = threading.Thread(target=self._work, name="emdfx-run-save", daemon=True)
        self._thread.start()

    def _work(self):
        while True:
            item = self._items.get()
            try:
                if item is None:
                    return
                if self._error is None and not self._stop:
                    self._fn(*item)
            except BaseException as exc:   # handed to the caller's thread
                self._error = exc
            finally:
                self._items.task_done()

    def _check(self):
        if self._error is not None:
            error, self._error = self._error, None
            self._stop = True
            raise error

    def submit(self, *item):
        self._items.join()
        self._check()
        self._items.put(item)

    def finish(self):
        self._items.put(None)
        self._thread.join()
        self._check()

    def abort(self):
        self._stop = True
        self._items.put(None)
        self._thread.join()


class _Ahead:
    """The items of the iterator ``items``, each made in a thread beside the caller one ahead of
    its use (``--jobs > 1``: the next chunk is decoded and made grey while the model runs).

    At most one item waits made; an exception in ``items`` is raised in the caller where it
    takes that item, as when it read them itself. :meth:`close` (at the end, on an error or an
    interrupt) stops the thread and closes ``items`` there (a video's decoder is killed).
    """

    def __init__(self, items):
        self._source = items
        self._items = queue.Queue(maxsize=1)
        self._stop = threading.Event()
        self._done = False
        self._thread = threading.Thread(target=self._work, name="emdfx-run-read", daemon=True)
        self._thread.start()

    def _put(self, item):
        while not self._stop.is_set():
            try:
                self._items.put(item, timeout=0.05)
                return True
            except queue.Full:
                pass
        return False

    def _work(self):
        try:
            for item in self._source:
                if not self._put(("item", item)):
                    return
            self._put(("end", None))
        except BaseException as exc:   # handed to the caller's thread
            self._put(("error", exc))
        finally:
            _close(self._source)

    def __iter__(self):
        return self

    def __next__(self):
        if self._done:
            raise StopIteration
        kind, value = self._items.get()
        if kind == "item":
            return value
        self._done = True
        if kind == "error":
            raise value
        raise StopIteration

    def close(self):
        self._stop.set()
        # Bounded: a decoder that hangs mid-read must not hang an interrupted run on its way out
        # (the thread only reads the input; it is a daemon, and stops at its next item).
        self._thread.join(timeout=CLOSE_TIMEOUT)


#: ``--jobs > 1``: the ESTMD animation drawn and encoded in a process of its own during the model's
#: pass, and the ESTMD panels in another (:mod:`emdfx.movie_worker`); False draws them after the
#: pass in this process.
MOVIE_PROCESS = True
#: With :data:`MOVIE_PROCESS`: the panels drawn during the pass in a process of their own; False
#: draws them after the pass in this process.
PANEL_PROCESS = True

#: Seconds :meth:`_Ahead.close` waits for its thread.
CLOSE_TIMEOUT = 10.0


def _close(items):
    """Close an iterator that can be (a generator: its ``finally`` runs now, e.g. a decoder killed)."""
    close = getattr(items, "close", None)
    if close is not None:
        close()


def _chunks(reader, size, ahead):
    """``reader.chunks(size)``, read ahead in a thread (:class:`_Ahead`) when ``ahead``."""
    return _Ahead(reader.chunks(size)) if ahead else reader.chunks(size)


def stream_run(out, pipeline, reader, model_run, *, save=None, save_frames=False, dtype="float32",
               panels=4, panel_frames=None, truth=None, animate=True, head_lines=(), figures=True,
               extra=None, meta=None, chunk=None, progress=True, score_lines=None, threads=1,
               deflate_threads=None, overlap=None):
    """Run ``model_run`` over ``reader`` chunk by chunk and write a result folder atomically.

    Parameters
    ----------
    out : str
        Output folder.
    pipeline : {"pixel-emd", "estmd"}
    reader : emdfx.io.ClipReader
        The clip; read once for the model and once more for the pictures.
    model_run : emdfx.models.ModelRun
        The opened model (its ``names`` must include the saved and the displayed outputs).
    save : sequence of str, optional
        Model arrays for ``result.npz`` (default :data:`DEFAULT_SAVE`).
    save_frames : bool
        Also save the input frames.
    dtype : {"float32", "float64"}
        Float type of the saved float arrays (integer words keep the model's exact type, int32 or int64).
    panels, panel_frames : see :func:`emdfx.pictures.select_frames`
    truth : ndarray (T, 2), callable, or None
        True target centre per frame, marked on the ESTMD pictures (the demo knows it); a
        callable is called as ``truth(frames)`` after the model's pass (``emdfx run --truth``).
        With a truth the pixelEMD's ``peak`` (of ``d``) is saved too.
    animate : bool
    head_lines : sequence of str, or callable
        Lines before the summary figures in ``summary.txt``; a callable is called as
        ``head_lines(frames, info)`` after the model's pass (when the frame count and the
        model time are known).
    figures : bool
        Append the summary figures (:class:`Summary`) to ``summary.txt``.
    extra : dict, optional
        More (small) arrays to save in ``result.npz``.
    meta : dict, optional
        More metadata (merged into ``model_run.info``).
    chunk : int, optional
        Frames per chunk (default :func:`emdfx.models.chunk_frames`).
    progress : bool
        Progress lines on stderr.
    score_lines : callable, optional
        ``score_lines(peaks, truth) -> lines`` appended to the summary when there is a truth.
    threads : int
        Cores the run uses (``--jobs``; the numba thread count is set by the caller). 1: one
        thread does everything in turn; more: each chunk is saved (float32 copies, summary,
        peak search) in a thread beside the model's next chunk, and deflated in ``threads``
        threads. The same results for any value.
    deflate_threads, overlap : optional
        Override what ``threads`` implies (deflating threads, 0 for the caller's thread; the
        saving beside the model): ``benchmarks/bench_scaling.py`` reproduces the behaviour of
        before session 9 (``deflate_threads=1, overlap=False``) with them.

    Returns
    -------
    paths : dict
        ``{"result", "panels", "animation", "summary"}``, the final paths.
    lines : list of str
        The summary (``head_lines`` and the figures).
    frames : int
        Number of frames processed.
    """
    if dtype not in DTYPES:
        raise ParameterError(f"--dtype must be one of {', '.join(DTYPES)}, got {dtype!r}")
    save = tuple(DEFAULT_SAVE[pipeline] if save is None else save)
    H, W = reader.height, reader.width
    chunk = chunk_frames(pipeline, model_run.model, H, W) if chunk is None else int(chunk)
    if chunk < 1:
        raise ParameterError(f"--chunk must be >= 1 frames, got {chunk}")
    known = reader.n_frames if reader.n_frames_exact else None
    if known is not None:
        if known < 2:
            raise InputError(f"{reader.path}: {known} frame(s); at least 2 are needed for motion")
        if panel_frames is not None:
            pictures.select_frames(known, panel_frames=panel_frames)  # fail before the model runs
    # Frames kept for the panels: chosen from the frame count known up front (re-chosen at the
    # end if the container's count was wrong; the missing frames are read in the pictures pass).
    guess = reader.n_frames
    wanted = set(pictures.select_frames(guess, panels, panel_frames if known else None)) if guess else set()
    if panel_frames is not None and not known:
        wanted = set(int(i) for i in panel_frames)
    captured = {}
    k = int(model_run.params.subsample) if pipeline == pipelines.ESTMD.name else 1
    info = model_run.info
    fps = info.get("fps") or 30.0
    written = {"panels": [], "animation": None}
    summary = Summary(pipeline)
    out_stage = MAIN[pipeline]
    lsb = model_run.config.formats[out_stage].lsb if getattr(model_run, "config", None) is not None else None
    degenerate = Degeneracy(pipeline, model_run.model, model_run.params, lsb=lsb)
    display = DISPLAY[pipeline]
    # The ESTMD's output peak is always kept; the pixelEMD's (of d) to be scored against a truth.
    peaked = pipeline == pipelines.ESTMD.name or truth is not None

    track = []

    def truth_rows(t0, n):
        """Rows ``t0 .. t0 + n - 1`` of the truth track during the pass. A callable truth is
        built once, for the frame count known up front (again, twice as long, only when the
        container's count was short): a track's rows do not depend on the clip's length."""
        if not track or (callable(truth) and track[0].shape[0] < t0 + n):
            length = max(t0 + n, known or 0, 2 * track[0].shape[0] if track else 0)
            track[:] = [np.asarray(truth(length) if callable(truth) else truth, dtype=np.float64)]
        return track[0][t0:t0 + n]

    def shown(name):
        """The array of ``npz`` the pictures read the displayed output ``name`` from: the saved
        one, or a float32 copy ``.name`` kept for the pictures alone."""
        return name if name in save else f".{name}"

    def note(line):
        if progress:
            print(line, file=sys.stderr, flush=True)

    if deflate_threads is None:
        deflate_threads = 0 if threads <= 1 else threads
    if overlap is None:
        overlap = threads > 1
    counted = {"frames": 0}
    # The pictures read the displayed outputs back from the raw files; without pictures only the
    # peak track is read back, and the other arrays go to the deflate alone.
    pictured = bool(animate or panels or panel_frames)

    def save_chunk(frames, arrays):
        """Everything a chunk's outputs go to: result.npz's parts, the summary, the checks (and,
        at ``--jobs > 1``, the drawing processes)."""
        if save_frames:
            npz.append("frames", frames, readable=False)
        n = arrays[model_run.names[0]].shape[0]
        if drawing:   # the drawing processes read the clip's frames and the outputs from the raw files
            drawing["frames"].write(np.ascontiguousarray(frames, np.uint8).data)   # (the outputs may lag)
            drawing["frames"].flush()
        if n:
            for name in save:
                a = arrays[name]
                npz.append(name, a, dtype if a.dtype.kind == "f" else None, readable=pictured and name in display)
            for name in display:
                if name not in save and pictured:
                    npz.append(shown(name), arrays[name], np.float32)
            summary.add(arrays)
            degenerate.add(arrays)
            peak = None
            if peaked:
                peak = estmd_peaks(arrays["output" if pipeline == pipelines.ESTMD.name else "d"], k)
                npz.append("peak", peak)
            t0 = counted["frames"]
            counted["frames"] += n
            if drawing:
                for name in display:
                    npz.raw_file(shown(name)).flush()
                rows = None if truth is None else truth_rows(t0, n)
                for worker in (movie, panel_worker):
                    if worker is not None:
                        worker.add(n, peak, rows)

    title = f"{'pixelEMD' if pipeline == pipelines.PIXEL_EMD.name else 'ESTMD'} ({model_run.model} model)"
    preset = getattr(model_run.params, "preset", "streaming")
    with atomic_dir(out) as stage:
        npz = NpzStream(os.path.join(stage, ".parts"), threads=deflate_threads)
        movie = panel_worker = None
        drawing = {}
        estmd = pipeline == pipelines.ESTMD.name
        if MOVIE_PROCESS and overlap and ((animate and estmd) or (wanted and PANEL_PROCESS)) \
                and not getattr(model_run, "whole_clip", False):
            # --jobs > 1: the ESTMD movie drawn and encoded in a process of its own as the chunks
            # come, and the panels chosen up front in another (GIL-bound drawing; emdfx.movie_worker),
            # the same frames and bytes. (The pixelEMD movie's colour scales are the clip's maxima,
            # known only after the pass; its panels' are each frame's own.)
            from ..movie_worker import MovieProcess

            frames_path = os.path.join(npz.folder, "movie_frames.raw")
            drawing["frames"] = open(frames_path, "wb")
            outputs = {name: (npz.raw_path(shown(name)), np.dtype(dtype) if name in save else np.float32)
                       for name in display}
            common = ((H, W), (H // k, W // k), outputs, k, peaked, truth is not None, frames_path)
            if animate and estmd:
                movie = MovieProcess(os.path.join(stage, "animation.mp4"), fps, *common)
            if wanted and PANEL_PROCESS:
                panel_worker = MovieProcess(None, fps, *common, title=title, preset=preset,
                                            panels=[(t, os.path.join(stage, _panel_name(t))) for t in sorted(wanted)])
        try:
            bar = Progress(f"{pipeline} ({model_run.model})", reader.n_frames, enabled=progress)
            t_in = 0
            chunks = _chunks(reader, chunk, overlap)
            try:
                pending = next(chunks)
                saver = _Beside(save_chunk) if overlap else _Inline(save_chunk)
            except BaseException:
                _close(chunks)
                raise
            try:
                while pending is not None:
                    frames = pending
                    pending = next(chunks, None)
                    last = pending is None
                    for i in wanted & set(range(t_in, t_in + frames.shape[0])):
                        captured[i] = frames[i - t_in].copy()
                    t_in += frames.shape[0]
                    if last and t_in < 2:
                        raise InputError(f"{reader.path}: {t_in} frame(s); at least 2 are needed for motion")
                    if last and getattr(model_run, "whole_clip", False):
                        note(f"{pipeline} ({model_run.model}): the whole clip of {t_in} frames at once (thesis preset)")
                    arrays = model_run.process(frames, last=last)
                    # Saved beside the next chunk's model (--jobs > 1), or now (--jobs 1).
                    saver.submit(frames, arrays)
                    bar.update(frames.shape[0], final=last)
                saver.finish()
            except BaseException:
                saver.abort()
                raise
            finally:
                _close(chunks)
            t_out = counted["frames"]
            bar.close()
            T = t_out
            chosen = pictures.select_frames(T, panels, panel_frames)

            def view(name, start, stop):
                return npz.read(shown(name), start, stop)

            peaks = npz.read("peak") if peaked else None
            maxima = {name: summary.maximum(name) for name in display if name in summary.peak}
            if callable(truth):
                truth = truth_rows(0, T)
            if truth is not None:
                truth = np.asarray(truth, dtype=np.float64)
            missing = set(chosen) - set(captured)
            if missing:   # the frame count known up front was wrong: fetch those frames again
                t = 0
                for frames in reader.chunks(chunk):
                    for i in missing & set(range(t, t + frames.shape[0])):
                        captured[i] = frames[i - t].copy()
                    t += frames.shape[0]
            stop_panels = threading.Event()

            def draw_panels():
                nonlocal panel_worker
                drawn = {}
                if panel_worker is not None:   # drawn during the pass: the frames chosen up front
                    done = panel_worker.finish()   # (interrupted here: aborted at the end of stream_run)
                    worker, panel_worker = panel_worker, None
                    if done:
                        drawn = dict(worker.panels)
                    else:
                        note(f"panels: the drawing process failed ({worker.error}); drawing them here")
                    for t in set(drawn) - set(chosen):   # the container's frame count was wrong
                        os.remove(os.path.join(stage, _panel_name(t)))
                for i, t in enumerate(chosen, 1):
                    if stop_panels.is_set():
                        return
                    if t in drawn:
                        written["panels"].append(_panel_name(t))
                        note(f"panel {i}/{len(chosen)}: {_panel_name(t)} ({drawn[t]:.1f} s, during the pass)")
                    else:
                        draw_panel(i, t)

            def draw_panel(i, t):
                name = _panel_name(t)
                t_panel = time.perf_counter()
                pictures.run_panel(os.path.join(stage, name), captured[t], {n: view(n, t, t + 1)[0] for n in display}, t,
                                   peaks=peaks, truth=truth, scale=k, title=title, preset=preset)
                written["panels"].append(name)
                note(f"panel {i}/{len(chosen)}: {name} ({time.perf_counter() - t_panel:.1f} s)")

            # --jobs > 1: the panels (matplotlib, 0.3-0.6 s each) in a thread beside the animation,
            # whose main thread mostly waits for the video encoder; beside the movie's process, in
            # this thread.
            panels_beside = _Beside(draw_panels) if overlap and animate and chosen and movie is None \
                else _Inline(draw_panels)
            try:
                panels_beside.submit()
                if movie is not None:
                    done = movie.finish()   # (interrupted here: aborted at the end of this function)
                    worker, movie = movie, None
                    if done:
                        movie_bar = Progress("animation", T, enabled=progress)
                        movie_bar.update(T, final=True)
                        movie_bar.close()
                        written["animation"] = "animation.mp4"
                    else:
                        note(f"animation: the drawing process failed ({worker.error}); "
                             "drawing it here")
                if animate and written["animation"] is None:
                    movie_bar = Progress("animation", T, enabled=progress)
                    path = pictures.animation(
                        os.path.join(stage, "animation.mp4"),
                        lambda: _movie(pipeline, reader, view, peaks, truth, k, maxima, chunk, movie_bar, preset,
                                       overlap, threads), fps)
                    movie_bar.close()
                    written["animation"] = None if path is None else os.path.basename(path)
                panels_beside.finish()
            except BaseException:
                stop_panels.set()
                panels_beside.abort()
                raise
            lines = list(head_lines(T, info) if callable(head_lines) else head_lines)
            lines += summary.lines(info) if figures else []
            lines += score_lines(peaks, truth) if score_lines is not None and truth is not None else []
            if figures and degenerate.responding and model_run.model != "fixed" and pipeline == pipelines.ESTMD.name:
                note("checking the output against the noise floor (the model on a small synthetic target)")
            warnings = degenerate.warnings() if figures else []
            for line in warnings:
                print(line, file=sys.stderr)
            lines += warnings
            with atomic_write(os.path.join(stage, "summary.txt"), "w", encoding="utf-8") as fh:
                fh.write("\n".join(lines) + "\n")
            listed = written["panels"] + ([written["animation"]] if written["animation"] else []) + ["summary.txt"]
            names = list(save) + (["frames"] if save_frames else []) + (["peak"] if peaked else [])
            for name, value in (extra or {}).items():
                npz.put(name, value)
                names.append(name)
            metadata = dict(info, **(meta or {}), panels=chosen, files=sorted(listed), saved=names,
                            dtype=dtype, chunk_frames=chunk, shape=[T, H, W])
            npz.put("metadata", np.array(json.dumps(metadata, sort_keys=True)))
            # The commit marker: written last, and atomic_dir moves it into place last.
            note(f"writing result.npz ({', '.join(names)})")
            t_npz = time.perf_counter()
            npz.write(os.path.join(stage, "result.npz"), names + ["metadata"])
            note(f"wrote result.npz ({os.path.getsize(os.path.join(stage, 'result.npz')) / 2 ** 20:.1f} MiB, "
                 f"{time.perf_counter() - t_npz:.1f} s)")
        finally:
            for worker in (movie, panel_worker):
                if worker is not None:   # failed or interrupted before its drawing was finished
                    worker.abort()
            if drawing:
                drawing["frames"].close()
            npz.close()
    final = os.path.abspath(out)
    paths = {
        "result": os.path.join(final, "result.npz"),
        "panels": [os.path.join(final, n) for n in written["panels"]],
        "animation": None if written["animation"] is None else os.path.join(final, written["animation"]),
        "summary": os.path.join(final, "summary.txt"),
    }
    return paths, lines, T


def _panel_name(t):
    return f"panel_{t:04d}.png"


class _Computed:
    """A finished whole-clip run posing as a :class:`~emdfx.models.ModelRun` of one chunk."""

    def __init__(self, arrays, info):
        self.arrays, self.info = arrays, info
        self.model = info["model"]
        self.names = tuple(arrays)
        self.params = SimpleNamespace(subsample=int(info.get("params", {}).get("subsample", 1) or 1))

    def process(self, frames, last=False):
        return self.arrays


def write_run(out, pipeline, frames, arrays, info, *, panels=4, panel_frames=None, truth=None,
              animate=True, summary_lines=(), extra=None, progress=True, save=None, save_frames=False,
              dtype="float32"):
    """Write the result folder of a whole-clip run already in memory (the demo's stimuli).

    ``arrays, info`` are as returned by :func:`emdfx.models.run_model`; the rest as
    :func:`stream_run`. ``summary_lines`` is the complete text of ``summary.txt``.
    """

    reader = ClipReader.from_array(frames, fps=info.get("fps"))
    paths, _, _ = stream_run(out, pipeline, reader, _Computed(arrays, info), save=save, save_frames=save_frames,
                             dtype=dtype,
                             panels=panels, panel_frames=panel_frames, truth=truth, animate=animate,
                             head_lines=summary_lines, figures=False, extra=extra, chunk=max(frames.shape[0], 1),
                             progress=progress)
    return paths


def run(args):
    # The cached kernels load without numba's whole-target refresh (0.25 s of a run's start-up:
    # :mod:`emdfx.numba_load`).
    with fast_cache_loads():
        return _run(args)


def _run(args):
    start = time.perf_counter()
    if getattr(args, "jobs", None) is None:
        args.jobs = run_many.default_jobs()
    if args.jobs < 1:
        raise ParameterError(f"--jobs must be >= 1, got {args.jobs}")
    clips = run_many.clip_list(args) if hasattr(args, "inputs") else None
    if clips is not None:
        return run_many.run_many(args, clips)
    threads = run_many.set_threads(args.jobs)
    out = check_out_dir(args.out)
    rng = parse_frames(args.frames)
    panel_frames = pictures.parse_panel_frames(args.panel_frames)
    if args.panels < 0:
        raise ParameterError(f"--panels must be >= 0, got {args.panels}")
    if args.chunk is not None and args.chunk < 1:
        raise ParameterError(f"--chunk must be >= 1 frames, got {args.chunk}")
    save, save_frames = parse_save(args.save, args.pipeline, args.model)
    overrides = from_args(args, args.pipeline, args.model)
    # Every check that needs no clip, before a long video is opened.
    check_config(args.pipeline, args.model, preset=args.preset, config_path=args.config, fps=args.fps,
                 overrides=overrides)
    truth = read_truth(args.truth) if args.truth is not None else None
    reader = open_clip(args.input, frames=rng)
    # The model returns what is saved, shown, and summed up for the summary.
    summed = ("dh", "dv") if args.pipeline == pipelines.PIXEL_EMD.name else ()
    needed = tuple(dict.fromkeys(save + DISPLAY[args.pipeline] + summed))
    model_run = open_model(args.pipeline, args.model, preset=args.preset, config_path=args.config, fps=args.fps,
                           clip_fps=reader.fps, names=needed, overrides=overrides)
    chunk = args.chunk or chunk_frames(args.pipeline, args.model, reader.height, reader.width)
    count = f"{reader.n_frames}" if reader.n_frames_exact else (
        f"~{reader.n_frames}" if reader.n_frames is not None else "an unknown number of")
    print(f"emdfx run {args.pipeline}: {args.input}: {count} frames of {reader.width}x{reader.height}"
          + (f" at {reader.fps:g} fps" if reader.fps else "")
          + (f", in chunks of {chunk} frames" if not model_run.whole_clip else
             "; the thesis preset is whole-clip, the clip is held in memory"), file=sys.stderr)
    info = model_run.info
    head = (f"emdfx run {args.pipeline} ({args.model} model"
            + (f", {info['params'].get('preset')} preset" if pipelines.get(args.pipeline).presets else "")
            + f"): {args.input}")
    meta = {"input": os.path.abspath(args.input) if os.path.exists(args.input) else args.input,
            "frame_range": args.frames, "clip_fps": reader.fps, "command": "emdfx run " + " ".join(_argv(args))}
    first = 0 if rng is None or rng.start is None else int(rng.start)
    if truth is not None:
        meta["truth"] = os.path.abspath(args.truth)
        meta["first_frame"] = first

    rate = fps_line(info, reader.fps)
    print(rate, file=sys.stderr)

    def head_lines(T, info):
        return [head,
                f"clip: {T} frames of {reader.width}x{reader.height}"
                + (f", frames {args.frames}" if args.frames else ""),
                rate]\
            + ([f"set on the command line: {', '.join(info['set'])}"] if info.get("set") else [])\
            + [f"model time: {info['seconds']:.2f} s ({T / max(info['seconds'], 1e-9):.1f} frames/s)"]

    paths, lines, T = stream_run(out, args.pipeline, reader, model_run, save=save, save_frames=save_frames,
                                 dtype=args.dtype, panels=args.panels, panel_frames=panel_frames,
                                 animate=not args.no_animation, head_lines=head_lines, meta=meta, chunk=chunk,
                                 truth=None if truth is None else (lambda T: truth_track(*truth, T, first_frame=first)),
                                 score_lines=None if truth is None else _truth_lines(args.pipeline, first),
                                 threads=threads)
    lines.append(f"wrote {out}: result.npz, {len(paths['panels'])} panel PNG(s)"
                 + (f", {os.path.basename(paths['animation'])}" if paths["animation"] else "")
                 + f", summary.txt ({time.perf_counter() - start:.1f} s in all)")
    print("\n".join(lines))
    return 0


def _truth_lines(pipeline, first):
    """The ``--truth`` lines of the summary (the hit rule of :mod:`studies.score`)."""
    def lines(peaks, truth):
        from studies import score
        s = score.score(peaks, truth)
        what = "output peak" if pipeline == pipelines.ESTMD.name else "peak of d (motion energy, not a target detector)"
        rule = (f"truth: {what} within {s['radius']:g} px of the target in both row and column (norm {s['norm']}; "
                f"receptor block centre in input pixels), frames >= {s['warmup']} of the run (clip frames "
                f">= {first + s['warmup']})")
        if not s["scored"]:
            return [rule, "truth: no truth frame in the run's frames after the warm-up: nothing scored"]
        return [rule, f"truth: hit rate {s['hit_rate']:.3f} ({s['hits']} of {s['scored']} frames scored; "
                      f"{s['no_peak']} without a peak); distance mean {s['mean_distance']:.2f} px, "
                      f"median {s['median_distance']:.2f} px"]
    return lines


#: Where the frame rate can come from, first wins (``info["fps_source"]`` names one).
FPS_PRECEDENCE = ("--fps", "--set", "config", "video", "default")
_FPS_SOURCE_WORDS = {"--fps": "--fps", "--set": "--set fps=", "config": "the config's fps", "video": "the video's own rate",
                     "default": "the default"}


def fps_line(info, clip_fps):
    """``fps 60 (the video's own rate; precedence: ...)``, with a note when a config's fps
    overrides a video's different rate."""
    src = info["fps_source"]
    line = (f"fps {info['fps']:g} (from {_FPS_SOURCE_WORDS[src]}; precedence: "
            + " > ".join(_FPS_SOURCE_WORDS[s] for s in FPS_PRECEDENCE) + ")")
    if src in ("config", "--set") and clip_fps and abs(clip_fps - info["fps"]) > 1e-6 * clip_fps:
        line += f"; note: the video says {clip_fps:g} fps"
    return line


def _argv(args):
    parts = [args.pipeline, args.input, "--out", args.out, "--model", args.model]
    for flag, value in (("--preset", args.preset), ("--config", args.config), ("--fps", args.fps),
                        *((f"--{n}", getattr(args, n, None)) for n in SHORTCUTS),
                        ("--target-size", getattr(args, "target_size", None)), ("--frames", args.frames), ("--panel-frames", args.panel_frames),
                        ("--save", args.save), ("--chunk", args.chunk), ("--truth", args.truth)):
        if value is not None:
            parts += [flag, str(value)]
    for text in getattr(args, "set", None) or ():
        parts += ["--set", text]
    if args.dtype != "float32":
        parts += ["--dtype", args.dtype]
    return parts
