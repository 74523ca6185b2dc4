"""The ESTMD animation drawn and encoded in a process of its own, during the model's pass
(``emdfx run estmd --jobs N > 1``).

The ESTMD movie's drawing is many small numpy calls and matplotlib's caption strips, held by the
GIL: threads beside the model gain nothing from it (``docs/benchmarks.md``, session 10). Each
movie frame needs only its own clip frame, output frame, peak and truth (the output on the
frame's own log scale, no clip-wide maximum), so the frames can be drawn as the chunks come out
of the model: :class:`MovieProcess` starts ``python -m emdfx.movie_worker`` (its imports overlap
the model's first chunks), sends it each chunk as it is saved (the frames, the saved output
words as ``result.npz`` holds them, the peaks, the truth rows), and the worker draws every frame
with :func:`emdfx.pictures.estmd_movie` and pipes it to its own libx264 encoder
(:func:`emdfx.pictures.write_mp4`): the same frames, in the same order, into the same encoder
command as ``--jobs 1`` draws after the pass, so the same MP4 bytes.

The protocol on the worker's stdin: one JSON line (path, fps, frame and output shape, output
dtype, subsampling, whether peaks and a truth come, the two raw files), then per chunk a JSON
line ``{"n": n, "bytes": b}`` followed by ``b`` bytes of the chunk's peaks and truth rows
(float64), and ``{"end": true}``; the frames and the outputs the worker reads from the raw files,
as far as the messages said (the run never waits for the drawing). The worker answers one JSON
line on stdout: ``{"ok": true}`` or ``{"ok": false, "error": ...}`` (the run then draws the movie
itself, with the GIF fallback).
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
    """A worker process drawing and encoding the ESTMD animation at ``path`` (see the module).

    The frames go to a raw file ``frames_path`` written here, the outputs are read by the worker
    from the raw file the run saves them to (``output_path``, :class:`emdfx.commands.run.NpzStream`),
    each as far as :meth:`add` has said; so the run never waits for the drawing (the worker
    reads its messages in a thread of its own, and they are a few bytes a frame).
    """

    def __init__(self, path, fps, frame_shape, output_shape, output_dtype, scale, peaks, truth,
                 frames_path, output_path):
        import emdfx

        env = dict(os.environ)
        # The worker imports this very emdfx (an editable tree, a PYTHONPATH one), not one that
        # the current folder happens to hold (-P).
        root = os.path.dirname(os.path.dirname(os.path.abspath(emdfx.__file__)))
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self._log = tempfile.TemporaryFile()
        self._frames = open(frames_path, "wb")
        self._proc = subprocess.Popen([sys.executable, "-P", "-m", "emdfx.movie_worker"], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, stderr=self._log, env=env)
        self._peaks, self._truth = bool(peaks), bool(truth)
        self.error = None
        self._send_line({"path": os.path.abspath(path), "fps": float(fps), "frame_shape": list(frame_shape),
                         "output_shape": list(output_shape), "dtype": np.dtype(output_dtype).str,
                         "scale": int(scale), "peaks": self._peaks, "truth": self._truth,
                         "frames_path": os.path.abspath(frames_path), "output_path": os.path.abspath(output_path)})

    def _send_line(self, obj, data=b""):
        if self.error is not None:
            return
        try:
            self._proc.stdin.write(json.dumps(obj).encode() + b"\n" + data)
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError) as exc:   # the worker died: the caller draws the movie
            self.error = f"the drawing process stopped ({exc})"

    def add(self, frames, output_file, peaks=None, truth=None):
        """The next chunk: its ``n`` frames (uint8 ``(n, H, W)``), written to the frames file
        here; ``output_file``, the file the outputs were appended to (flushed here, so the
        worker reads them); the chunk's peaks and truth rows (``(n, 2)`` float64)."""
        self._frames.write(np.ascontiguousarray(frames, np.uint8).data)
        self._frames.flush()
        output_file.flush()
        data = b"".join(np.ascontiguousarray(a, np.float64).tobytes() for a, kept in
                        ((peaks, self._peaks), (truth, self._truth)) if kept)
        self._send_line({"n": int(frames.shape[0]), "bytes": len(data)}, data)

    def finish(self):
        """Wait for the movie; True when it was written, else False with :attr:`error` set."""
        self._frames.close()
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
        return bool(reply.get("ok")) and self.error is None

    def abort(self):
        """The run failed or was interrupted: end the worker (it kills its encoder, its partial
        file removed) and wait for it."""
        for stream in (self._proc.stdin, self._proc.stdout, self._frames):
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
    """The chunks of the run as ``(frames, output, peaks, truth)``, until its end message."""
    import queue
    import threading

    H, W = head["frame_shape"]
    h, w = head["output_shape"]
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
        frames = read_raw(head["frames_path"], np.uint8, (H, W), t, n)
        output = read_raw(head["output_path"], head["dtype"], (h, w), t, n)
        rows = np.frombuffer(data, np.float64).reshape(-1, n, 2) if data else None
        peaks = rows[0] if head["peaks"] else None
        truth = rows[-1] if head["truth"] else None
        t += n
        yield frames, output, peaks, truth


def main():
    from emdfx import pictures

    stream = sys.stdin.buffer
    head = json.loads(stream.readline())
    chunks = _chunks(stream, head)

    try:
        pictures.write_mp4(head["path"], pictures.estmd_movie_chunks(chunks, head["scale"]), head["fps"])
        reply = {"ok": True}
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
