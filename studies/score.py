"""Scoring a detector's per-frame peaks against a truth track: hit rate, distances, lag.

Peaks and truth are ``(T, 2)`` arrays of ``(row, col)`` in full-resolution input pixels (the
convention of :mod:`emdfx_base.truth`: a receptor's peak is the centre of its block), NaN where a
frame has no peak or no known target.

- :func:`score`: hit rate within a radius, the frames scored, mean and median distance, the
  per-frame distances (:data:`DEFAULT_RADIUS`, :data:`DEFAULT_NORM`: the real clips' rule, a hit
  within 6 px in both row and column).
- :func:`track_lag`: by how many frames the peak trails the target along its path.

``emdfx score`` and ``emdfx run --truth`` print them; :mod:`studies.tune` maximises the hit rate.
"""

import math

import numpy as np

from emdfx_base.errors import InputError, ParameterError

from .metrics import NORMS, check_tracks, distance, track_hit_rate

__all__ = ["score", "track_lag", "scored_frames", "distance_plot", "DEFAULT_RADIUS", "DEFAULT_NORM", "DEFAULT_WARMUP",
           "MAX_LAG", "LAG_STEP"]

#: Hit radius in px (the data README's rule: within 6 px in both row and column).
DEFAULT_RADIUS = 6.0
#: ``"box"``: the larger of the row and the column distance (see :func:`studies.metrics.distance`).
DEFAULT_NORM = "box"
#: Frames ignored at the start of the processed range while the filters settle.
DEFAULT_WARMUP = 10
#: Largest lag searched by :func:`track_lag`, in frames, and its resolution.
MAX_LAG = 10.0
LAG_STEP = 0.05


def scored_frames(truth, warmup=DEFAULT_WARMUP, select=None):
    """Boolean ``(T,)``: frames ``>= warmup`` with a known target (and ``select``, if given)."""
    truth = np.asarray(truth, dtype=np.float64)
    if isinstance(warmup, bool) or not isinstance(warmup, (int, np.integer)) or warmup < 0:
        raise ParameterError(f"warmup must be an integer >= 0, got {warmup!r}")
    mask = (np.arange(truth.shape[0]) >= warmup) & np.all(np.isfinite(truth), axis=1)
    if select is not None:
        select = np.asarray(select, dtype=bool)
        if select.shape != mask.shape:
            raise InputError(f"score: select must have shape {mask.shape}, got {select.shape}")
        mask &= select
    return mask


def score(peaks, truth, *, radius=DEFAULT_RADIUS, norm=DEFAULT_NORM, warmup=DEFAULT_WARMUP, select=None):
    """Hit rate and distances of per-frame peaks against a truth track.

    Parameters
    ----------
    peaks, truth : array_like, shape (T, 2)
        ``(row, col)`` in input pixels; NaN: no peak (a miss) / no known target (not scored).
    radius : float
        A hit is a peak within ``radius`` px of the target (inclusive).
    norm : {"box", "euclidean"}
        ``"box"``: within ``radius`` in both row and column; ``"euclidean"``: in a disc.
    warmup : int
        Frames at the start not scored.
    select : array_like of bool (T,), optional
        Score only these frames (the tuner's search and holdout frames).

    Returns
    -------
    dict
        ``hit_rate`` (NaN when no frame is scored), ``hits``, ``scored`` (frame count),
        ``no_peak`` (scored frames without a peak), ``mean_distance`` and ``median_distance``
        (px in ``norm``, over the scored frames with a peak; NaN when there are none),
        ``radius``, ``norm``, ``warmup``, and ``distance``: the ``(T,)`` per-frame distance
        (NaN where either track is NaN).
    """
    peaks, truth = check_tracks(peaks, truth, "score")
    if norm not in NORMS:
        raise ParameterError(f"norm must be one of {', '.join(NORMS)}, got {norm!r}")
    mask = scored_frames(truth, warmup, select)
    # Frames outside the selection are hidden from the hit rate by a NaN truth.
    hidden = np.where(mask[:, None], truth, np.nan)
    rate = track_hit_rate(peaks, hidden, radius=radius, warmup=0, norm=norm)
    d = distance(peaks, truth, norm)
    have = mask & np.isfinite(d)
    n = int(np.count_nonzero(mask))
    return {
        "hit_rate": rate,
        "hits": 0 if not n else int(round(rate * n)),
        "scored": n,
        "no_peak": int(np.count_nonzero(mask & ~np.all(np.isfinite(peaks), axis=1))),
        "mean_distance": float(np.mean(d[have])) if have.any() else math.nan,
        "median_distance": float(np.median(d[have])) if have.any() else math.nan,
        "radius": float(radius), "norm": norm, "warmup": int(warmup),
        "distance": d,
    }


def _interp_track(truth, t):
    """The truth track at fractional frames ``t`` by linear interpolation between known frames
    (NaN outside the first and last known frame)."""
    known = np.flatnonzero(np.all(np.isfinite(truth), axis=1))
    out = np.full((t.size, 2), np.nan)
    if known.size == 0:
        return out
    inside = (t >= known[0]) & (t <= known[-1])
    for axis in range(2):
        out[inside, axis] = np.interp(t[inside], known, truth[known, axis])
    return out


def track_lag(peaks, truth, *, warmup=DEFAULT_WARMUP, inlier=3 * DEFAULT_RADIUS, max_lag=MAX_LAG, step=LAG_STEP,
              select=None):
    """Frames by which the peak trails the target along its path.

    The lag is the shift ``s`` minimising the mean Euclidean distance between ``peak[t]`` and
    ``truth(t - s)`` (the truth linearly interpolated between its frames), over ``s`` in
    ``-max_lag .. max_lag`` in steps of ``step``: a peak that shows where the target was two
    frames ago has lag 2, one ahead of it -1.

    Only frames that are comparable at every shift take part: scored frames (``warmup``,
    ``select``) with a peak within ``inlier`` px (Euclidean) of the target at zero shift (peaks on
    clutter far away would swamp the mean) and with the truth known over
    ``t - max_lag .. t + max_lag``.

    Returns
    -------
    lag : float
        NaN when no frame takes part.
    frames : int
        How many frames took part.
    """
    peaks, truth = check_tracks(peaks, truth, "score")
    for name, v in (("max_lag", max_lag), ("step", step), ("inlier", inlier)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not v > 0:
            raise ParameterError(f"track_lag: {name} must be a positive number, got {v!r}")
    n = int(math.floor(max_lag / step + 1e-9))
    shifts = np.round(np.arange(-n, n + 1) * step, 10)
    T = peaks.shape[0]
    t = np.arange(T, dtype=np.float64)
    mask = scored_frames(truth, warmup, select) & np.all(np.isfinite(peaks), axis=1)
    mask &= distance(peaks, truth, "euclidean") <= inlier
    for s in (-shifts[-1], shifts[-1]):
        mask &= np.all(np.isfinite(_interp_track(truth, t - s)), axis=1)
    if not mask.any():
        return math.nan, 0
    tt = t[mask]
    costs = np.array([np.mean(distance(peaks[mask], _interp_track(truth, tt - s), "euclidean")) for s in shifts])
    best = np.flatnonzero(costs <= costs.min() + 1e-12)
    # Among equal costs the shift nearest zero (then the smaller).
    s = shifts[best[np.argmin(np.abs(shifts[best]))]]
    return float(s), int(np.count_nonzero(mask))


def distance_plot(path, frames, series, *, radius, norm, title, shade=None):
    """PNG of per-frame distances: ``series`` is ``[(label, distances (T,), colour), ...]`` over
    ``frames`` (clip frame numbers); the radius as a dashed line; ``shade`` an optional
    ``(first, last, label)`` span of frames (the tuner's holdout). Symmetric-log y above 10 px."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 3.4), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for label, d, colour in series:
        ax.plot(frames, d, ".-", ms=3, lw=0.8, color=colour, label=label)
    if shade is not None:
        ax.axvspan(shade[0] - 0.5, shade[1] + 0.5, color="tab:green", alpha=0.12, label=shade[2])
    ax.axhline(radius, color="black", lw=0.8, ls="--", label=f"radius {radius:g} px")
    ax.set_yscale("symlog", linthresh=10)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("clip frame")
    ax.set_ylabel(f"peak to target ({norm}, px)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    fig.savefig(path, format="png")
