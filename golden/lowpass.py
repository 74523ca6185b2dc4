"""The first-order lowpass recursion of SPEC section 1, shared by every recursive stage."""

import math

import numba
import numpy as np

from emdfx_base.errors import ParameterError

__all__ = ["alpha", "lowpass"]


def alpha(tau, fps):
    """Recursion coefficient ``1 - exp(-(1000 / fps) / tau)`` for ``tau`` in ms.

    The integer model quantises this same value; it is never recomputed elsewhere.
    """
    if not (fps > 0 and math.isfinite(fps)):
        raise ParameterError(f"fps must be a positive finite number, got {fps!r}")
    if not (tau > 0 and math.isfinite(tau)):
        raise ParameterError(f"time constant tau must be a positive finite number of ms, got {tau!r}")
    return 1.0 - math.exp(-(1000.0 / fps) / tau)


def lowpass(x, a, axis=0, zi=None):
    """``y[n] = y[n-1] + a (x[n] - y[n-1])`` along ``axis``, with ``y[0] = x[0]``.

    Parameters
    ----------
    x : array_like
    a : float
        Recursion coefficient (:func:`alpha`).
    axis : int
    zi : array_like, optional
        The output before ``x[0]`` (``y[-1]``, the last output of the previous chunk of a
        stream): then ``y[0] = zi + a (x[0] - zi)``, so chunks of a clip filtered one after the
        other give the whole clip's output exactly. ``None`` loads ``y[0] = x[0]`` (clip start).
    """
    x = np.asarray(x, dtype=np.float64)
    moved = axis not in (0, -x.ndim)
    if moved:
        x = np.moveaxis(x, axis, 0)
    y = np.empty(x.shape)
    if x.shape[0] > 0:
        # The recursion, as numpy over whole frames (the formula this function computes):
        #     y[0] = x[0] if zi is None else zi + a * (x[0] - zi)
        #     for n in range(1, len(x)): y[n] = y[n - 1] + a * (x[n] - y[n - 1])
        # run by _recursion, which does the same three IEEE operations per sample in the same
        # order (equal to the last bit), in one pass instead of three temporaries per frame.
        flat = np.ascontiguousarray(x).reshape(x.shape[0], -1)
        if zi is None:
            y0, start = flat[0], 1
        else:
            y0, start = _frame_state(zi, x.shape[1:]).reshape(-1), 0
        _recursion(flat, float(a), y0, start, y.reshape(flat.shape))
    return np.moveaxis(y, 0, axis) if moved else y


def _frame_state(zi, shape):
    """A new C-contiguous float64 array of one frame's ``shape`` holding the state ``zi``
    (broadcast), for a kernel to update in place."""
    return np.array(np.broadcast_to(np.asarray(zi, dtype=np.float64), shape))


@numba.njit(cache=True, nogil=True)
def _recursion(x, a, y0, start, y):
    """``y[n] = y[n-1] + a (x[n] - y[n-1])`` over rows ``n >= start`` of ``(T, N)`` arrays;
    ``y[-1]`` is ``y0``, and with ``start = 1`` row 0 is ``y0`` itself."""
    T, N = x.shape
    if start == 1:
        y[0, :] = y0
    prev = y0
    for n in range(start, T):
        row, out = x[n], y[n]
        for i in range(N):
            out[i] = prev[i] + a * (row[i] - prev[i])
        prev = out
