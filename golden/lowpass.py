"""The first-order lowpass recursion of SPEC section 1, shared by every recursive stage."""

import math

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
    x = np.moveaxis(np.asarray(x, dtype=np.float64), axis, 0)
    y = np.empty_like(x)
    if x.shape[0] == 0:
        return np.moveaxis(y, 0, axis)
    if zi is None:
        y[0] = x[0]
    else:
        y[0] = zi + a * (x[0] - zi)
    for n in range(1, x.shape[0]):
        y[n] = y[n - 1] + a * (x[n] - y[n - 1])
    return np.moveaxis(y, 0, axis)
