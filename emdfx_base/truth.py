"""Truth tracks: where the target really is, frame by frame.

The file format is CSV with the header ``frame,row,col``: one line per frame with a known target,
``frame`` the 0-based frame number in decoding order (of the whole clip, before any ``--frames``
range), ``row, col`` the target centre in full-resolution input pixels (row down, column right,
fractions allowed). Frames that are not listed have no known target and are not scored.

:func:`read_truth` reads and checks such a file; :func:`truth_track` turns it into the
``(T, 2)`` array the scoring and the pictures take (NaN where the target is unknown).
:func:`peak_track` puts a detector's output peaks in the same coordinates.

Coordinate convention (truth and peaks alike): ``(row, col)`` in full-resolution input pixels,
pixel centres at integers. A detector that samples the input in ``k x k`` receptor blocks (the
ESTMD's ``subsample``) reports receptor ``i`` at the centre of its block, input pixel
``k i + (k - 1) / 2``.
"""

import csv
import math

import numpy as np

from .errors import InputError, ParameterError

__all__ = ["HEADER", "read_truth", "truth_track", "write_truth", "peak_track"]

#: The header line of a truth file, in this order.
HEADER = ("frame", "row", "col")


def read_truth(path):
    """Read a truth track CSV.

    Parameters
    ----------
    path : str or os.PathLike
        A CSV file with the header ``frame,row,col``.

    Returns
    -------
    frames : ndarray of int64, shape (N,)
        Frame numbers, strictly increasing.
    positions : ndarray of float64, shape (N, 2)
        ``(row, col)`` of the target centre in input pixels.

    Raises
    ------
    InputError
        The file is missing or unreadable, the header is not ``frame,row,col``, a value is not a
        number (frame: an integer >= 0; row, col: finite), a frame is listed twice or out of order,
        or no frame is listed.
    """
    try:
        with open(path, newline="", encoding="utf-8") as f:
            lines = list(csv.reader(f))
    except FileNotFoundError:
        raise InputError(f"truth file {str(path)!r} does not exist") from None
    except IsADirectoryError:
        raise InputError(f"truth file {str(path)!r} is a folder, not a CSV file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"truth file {str(path)!r} cannot be read: {exc}") from None
    lines = [row for row in lines if any(cell.strip() for cell in row)]
    if not lines or tuple(cell.strip().lower() for cell in lines[0]) != HEADER:
        got = ",".join(lines[0]) if lines else "an empty file"
        raise InputError(f"truth file {str(path)!r}: the first line must be 'frame,row,col', got {got!r}")
    frames, positions = [], []
    for n, row in enumerate(lines[1:], start=2):
        if len(row) != 3:
            raise InputError(f"truth file {str(path)!r} line {n}: expected 3 values frame,row,col, got {len(row)}")
        try:
            frame = int(row[0])
            r, c = float(row[1]), float(row[2])
        except ValueError:
            raise InputError(f"truth file {str(path)!r} line {n}: not numbers: {','.join(row)!r}") from None
        if frame < 0 or not (math.isfinite(r) and math.isfinite(c)):
            raise InputError(f"truth file {str(path)!r} line {n}: frame must be >= 0 and row, col finite, "
                             f"got {','.join(row)!r}")
        if frames and frame <= frames[-1]:
            raise InputError(f"truth file {str(path)!r} line {n}: frame {frame} is not after frame {frames[-1]} "
                             "(frames must be listed once, in increasing order)")
        frames.append(frame)
        positions.append((r, c))
    if not frames:
        raise InputError(f"truth file {str(path)!r} lists no frame")
    return np.asarray(frames, dtype=np.int64), np.asarray(positions, dtype=np.float64)


def truth_track(frames, positions, n_frames, first_frame=0):
    """The ``(n_frames, 2)`` track of clip frames ``first_frame .. first_frame + n_frames - 1``.

    Parameters
    ----------
    frames, positions : as returned by :func:`read_truth`
    n_frames : int
        Length of the processed clip.
    first_frame : int
        Clip frame number of the first processed frame (the start of a ``--frames`` range).

    Returns
    -------
    ndarray of float64, shape (n_frames, 2)
        ``(row, col)`` per processed frame, NaN where the file lists no target.
    """
    for name, v in (("n_frames", n_frames), ("first_frame", first_frame)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ParameterError(f"truth_track: {name} must be an integer >= 0, got {v!r}")
    track = np.full((int(n_frames), 2), np.nan)
    t = np.asarray(frames, dtype=np.int64) - int(first_frame)
    keep = (t >= 0) & (t < n_frames)
    track[t[keep]] = np.asarray(positions, dtype=np.float64)[keep]
    return track


def write_truth(path, track, first_frame=0):
    """Write the finite rows of a ``(T, 2)`` track as a truth CSV (frame ``first_frame + t``).

    Not atomic by itself: callers writing into an output folder stage it like every other file.
    """
    track = np.asarray(track, dtype=np.float64)
    if track.ndim != 2 or track.shape[1] != 2:
        raise InputError(f"write_truth: track must have shape (T, 2), got {track.shape}")
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(HEADER)
        for t, (r, c) in enumerate(track):
            if math.isfinite(r) and math.isfinite(c):
                w.writerow((first_frame + t, repr(float(r)), repr(float(c))))


def peak_track(output, subsample=1):
    """Per-frame peak ``(row, col)`` of a ``(T, H', W')`` output in input pixels.

    Parameters
    ----------
    output : array_like, shape (T, H', W')
        A detector's output on a receptor grid of block side ``subsample`` (any units: only
        where the maximum lies matters).
    subsample : int
        Block side ``k``: output pixel ``(i, j)`` is reported at the centre of its block,
        ``(k i + (k - 1) / 2, k j + (k - 1) / 2)``.

    Returns
    -------
    ndarray of float64, shape (T, 2)
        NaN where a frame's maximum is not positive (an all-zero output has no peak). Ties go to
        the first maximum in raster order (as :func:`golden.estmd.peak_position`).
    """
    output = np.asarray(output)
    if output.ndim != 3:
        raise InputError(f"peak_track: output must be a (T, H, W) array, got shape {output.shape}")
    if isinstance(subsample, bool) or not isinstance(subsample, (int, np.integer)) or subsample < 1:
        raise ParameterError(f"peak_track: subsample must be an integer >= 1, got {subsample!r}")
    T = output.shape[0]
    flat = output.reshape(T, -1)
    if T == 0 or flat.shape[1] == 0:
        return np.full((T, 2), np.nan)
    idx = np.argmax(flat, axis=1)
    y, x = np.unravel_index(idx, output.shape[1:])
    k = float(subsample)
    peaks = np.stack([y * k + (k - 1) / 2, x * k + (k - 1) / 2], axis=1).astype(np.float64)
    peaks[~(flat[np.arange(T), idx] > 0)] = np.nan
    return peaks
