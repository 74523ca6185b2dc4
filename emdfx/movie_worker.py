"""The ESTMD animation and the panels drawn in processes of their own, during the model's pass
(``emdfx run --jobs N > 1``).

The ESTMD movie's drawing is many small numpy calls, and the panels are matplotlib figures
(0.6 s each), all held by the GIL: threads beside the model gain nothing from them
(``docs/benchmarks.md``, sessions 10-12). Each movie frame and each panel needs only its own clip
frame, output frame, peak and truth (the output on the frame's own log scale, no clip-wide
maximum; a panel also the truth track up to its frame), so they can be drawn as the chunks come
out of the model: a :class:`MovieProcess` starts ``python -m emdfx.movie_worker`` (its imports
overlap the model's first chunks) and is told of each chunk as it is saved. A movie worker draws
every frame with :func:`emdfx.pictures.estmd_movie_chunks` and pipes it to its own libx264 encoder
(:func:`emdfx.pictures.write_mp4`): the same frames, in the same order, into the same encoder
command as ``--jobs 1`` draws after the pass, so the same MP4 bytes. A panel worker draws the
panels it is given (the ESTMD's or the pixelEMD's: each on its frame's own scale) with
:func:`emdfx.pictures.run_panel` as their frames come, the same call as the run's, so the same
PNG bytes.

The protocol on the worker's stdin: one JSON line (``movie``: the MP4's path and ``fps``, or
``panels``: ``[[t, path], ...]``, ``title`` and ``preset``; frame and output shape, the
displayed outputs' raw files and dtypes, subsampling, whether peaks and a truth come, the two raw files), then per chunk a JSON line
``{"n": n, "bytes": b}`` followed by ``b`` bytes of the chunk's peaks and truth rows (float64),
and ``{"end": true}``; the frames and the outputs the worker reads from the raw files the run
writes (:func:`read_raw`), as far as the messages said (the run never waits for the drawing).
The worker answers one JSON line on stdout: ``{"ok": true, "panels": [[t, seconds], ...]}`` or
``{"ok": false, "error": ...}`` (the run then draws what is missing itself).
"""

import json
import os
import subprocess
import sys
import tempfile

import numpy as np

__all__ = ["MovieProcess", "read_raw"]

#: Seconds :meth:`MovieProcess.abort` waits for the worker after closing its input.
ABORT_TIMEOUT = 10.0


class MovieProcess:
    """A worker process drawing the ESTMD animation at ``movie`` or the ``panels`` (see the module).

    Parameters
    ----------
    movie : str or None
        The MP4 to draw and encode (``fps`` its rate); None with ``panels``.
    fps : float
    frame_shape, output_shape : tuple of int
        ``(H, W)`` of a clip frame and ``(h, w)`` of an output frame.
    outputs : dict of str -> (str, numpy dtype)
        The displayed outputs (the ESTMD's ``output``; the pixelEMD's ``c, d, dh, dv``): the raw
        file each is appended to by the run, and its dtype.
    scale : int
        The receptor subsampling.
    peaks, truth : bool
        Whether :meth:`add` sends peaks and truth rows.
    frames_path : str
        The raw file of the clip's frames, written by the run. It and the outputs' are read here
        as far as :meth:`add` has said; so the run never waits for the drawing (the worker reads
        its messages in a thread of its own, and they are a few bytes a frame).
    panels : sequence of (int, str), optional
        The panels to draw: frame index and PNG path.
    title : str, optional
        The panels' title.
    preset : str
        The pixelEMD's preset (its panels' direction words).
    """

    def __init__(self, movie, fps, frame_shape, output_shape, outputs, scale, peaks, truth, frames_path,
                 panels=(), title=None, preset="streaming"):
        from .child import spawn_python

        self._log = tempfile.TemporaryFile()
        self._proc = spawn_python(["-m", "emdfx.movie_worker"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=self._log)
        self._peaks, self._truth = bool(peaks), bool(truth)
        self.error = None
        #: ``[[t, seconds], ...]``: the panels drawn (after :meth:`finish`).
        self.panels = []
        self._send_line({"movie": None if movie is None else os.path.abspath(movie), "fps": float(fps),
                         "panels": [[int(t), os.path.abspath(path)] for t, path in panels], "title": title,
                         "preset": preset, "frame_shape": list(frame_shape), "output_shape": list(output_shape),
                         "outputs": {name: [os.path.abspath(path), np.dtype(dt).str]
                                     for name, (path, dt) in outputs.items()},
                         "scale": int(scale), "peaks": self._peaks, "truth": self._truth,
                         "frames_path": os.path.abspath(frames_path)})

    def _send_line(self, obj, data=b""):
        if self.error is not None:
            return
        try:
            self._proc.stdin.write(json.dumps(obj).encode() + b"\n" + data)
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError) as exc:   # the worker died: the caller draws the movie
            self.error = f"the drawing process stopped ({exc})"

    def add(self, n, peaks=None, truth=None):
        """The next chunk: its ``n`` frames and outputs are in the raw files (flushed by the
        caller); its peaks and truth rows (``(n, 2)`` float64)."""
        data = b"".join(np.ascontiguousarray(a, np.float64).tobytes() for a, kept in
                        ((peaks, self._peaks), (truth, self._truth)) if kept)
        self._send_line({"n": int(n), "bytes": len(data)}, data)

    def finish(self):
        """Wait for the drawing; True when all of it was done (:attr:`panels` lists the panels
        drawn), else False with :attr:`error` set."""
        self._send_line({"end": True})
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        answer = self._proc.stdout.read()
        self._proc.stdout.close()
        rc = self._proc.wait()
        self._log.seek(0)
        log = self._log.read().decode("utf-8", "replace").strip()
        self._log.close()
        try:
            reply = json.loads(answer.decode().strip().splitlines()[-1])
        except (ValueError, IndexError):
            reply = {"ok": False, "error": f"exit code {rc}" + (f": {log.splitlines()[-1]}" if log else "")}
        if not reply.get("ok"):
            self.error = self.error or reply.get("error") or "failed"
        self.panels = [(int(t), float(sec)) for t, sec in reply.get("panels", ())]
        return bool(reply.get("ok")) and self.error is None

    def abort(self):
        """The run failed or was interrupted: end the worker (it kills its encoder, its partial
        file removed) and wait for it."""
        for stream in (self._proc.stdin, self._proc.stdout):
            try:
                stream.close()
            except OSError:
                pass
        try:
            self._proc.wait(timeout=ABORT_TIMEOUT)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._log.close()


def _messages(stream, out):
    """Every message of the run into the queue ``out`` as ``(header, data)``, then ``None`` (read
    in a thread, so the run's pipe never fills while the drawing is behind)."""
    try:
        while True:
            line = stream.readline()
            if not line:
                out.put(("eof", None))
                return
            msg = json.loads(line)
            data = stream.read(msg.get("bytes", 0)) if msg.get("bytes") else b""
            out.put((msg, data))
            if msg.get("end"):
                return
    except Exception as exc:   # handed to the drawing thread
        out.put(("error", exc))


def read_raw(path, dtype, frame_shape, start, count):
    """A copy of frames ``start .. start + count - 1`` of the raw file ``path``.

    Parameters
    ----------
    path : str
        A file of frames of ``frame_shape`` items of ``dtype`` appended one after another (the
        raw files of :class:`emdfx.commands.run.NpzStream`, the movie's frame file).
    dtype : numpy dtype
    frame_shape : tuple of int
    start, count : int
        The first frame and the number of frames.

    Returns
    -------
    ndarray ``(count,) + frame_shape``
        A writable copy. The file is mapped for the copy and unmapped again, so reading a long
        file piece by piece does not accumulate its pages in the process's resident memory.

    Raises
    ------
    EOFError
        The file holds fewer frames than asked for (its writer has not flushed them).
    """
    dtype = np.dtype(dtype)
    shape = (max(int(count), 0),) + tuple(int(n) for n in frame_shape)
    frame = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
    if shape[0] == 0 or frame == 0:
        return np.zeros(shape, dtype)
    if os.path.getsize(path) < (start + shape[0]) * frame:
        raise EOFError(f"{path}: shorter than its writer said")
    view = np.memmap(path, dtype=dtype, mode="r", offset=start * frame, shape=shape)
    out = np.array(view)
    del view
    return out


def _chunks(stream, head):
    """The chunks of the run as ``(t, n, peaks, truth)`` (its first frame, its length, its rows),
    until its end message."""
    import queue
    import threading

    inbox = queue.Queue()
    threading.Thread(target=_messages, args=(stream, inbox), daemon=True).start()
    t = 0
    while True:
        msg, data = inbox.get()
        if msg == "error":
            raise data
        if msg == "eof":
            raise EOFError("the run stopped sending frames")
        if msg.get("end"):
            return
        n = int(msg["n"])
        rows = np.frombuffer(data, np.float64).reshape(-1, n, 2) if data else None
        yield t, n, rows[0] if head["peaks"] else None, rows[-1] if head["truth"] else None
        t += n


def _frames(head, t, n):
    """Clip frames ``t .. t + n - 1`` and their outputs (name -> frames), from the run's raw files."""
    return (read_raw(head["frames_path"], np.uint8, head["frame_shape"], t, n),
            {name: read_raw(path, dt, head["output_shape"], t, n) for name, (path, dt) in head["outputs"].items()})


def _movie(head, chunks):
    for t, n, peaks, truth in chunks:
        frames, outputs = _frames(head, t, n)
        yield frames, outputs["output"], peaks, truth


def _panels(head, chunks):
    """Draw the panels of ``head["panels"]`` as their frames come; ``[[t, seconds], ...]``."""
    import time

    from emdfx import pictures

    wanted = {int(t): path for t, path in head["panels"]}
    rows = {"peaks": [], "truth": []}
    drawn = []
    for t0, n, peaks, truth in chunks:
        for name, part in (("peaks", peaks), ("truth", truth)):
            if part is not None:
                rows[name].append(part)
        for t in sorted(set(wanted) & set(range(t0, t0 + n))):
            start = time.perf_counter()
            frame, outputs = _frames(head, t, 1)
            peaks_so_far, track = (np.concatenate(rows[name]) if rows[name] else None for name in ("peaks", "truth"))
            pictures.run_panel(wanted[t], frame[0], {name: a[0] for name, a in outputs.items()}, t, peaks=peaks_so_far,
                               truth=track, scale=head["scale"], title=head["title"], preset=head["preset"])
            drawn.append([t, time.perf_counter() - start])
    return drawn


def main():
    from emdfx import pictures

    stream = sys.stdin.buffer
    head = json.loads(stream.readline())
    chunks = _chunks(stream, head)
    try:
        if head.get("movie"):
            pictures.write_mp4(head["movie"], pictures.estmd_movie_chunks(_movie(head, chunks), head["scale"]),
                               head["fps"])
            reply = {"ok": True}
        else:
            reply = {"ok": True, "panels": _panels(head, chunks)}
    except (OSError, RuntimeError, ValueError, StopIteration) as exc:
        reply = {"ok": False, "error": pictures._one_line(exc)}
        try:
            for _ in chunks:   # the rest of the run's chunks, read so that its writes never block
                pass
        except (EOFError, ValueError, OSError):
            pass
    sys.stdout.write(json.dumps(reply) + "\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except (EOFError, KeyboardInterrupt, BrokenPipeError):   # the run was interrupted: nothing to say
        sys.exit(1)
