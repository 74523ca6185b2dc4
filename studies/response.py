"""Metrics of the ESTMD's response that stay informative on real footage.

On a real clip about 95-98 % of the ESTMD output is exactly 0 and the rest spans four decades, so
metrics over every sample say little: the mutual information float/integer of
:mod:`studies.mutual_information` (equal-width histogram bins over the whole range) puts nearly
every sample in the first bin and gives about 0.01 bits for every configuration, good or broken
(measured figures: ``docs/studies.md``, "On real footage"). These metrics look where the
response is.

- :func:`peaks`: each frame's peak receptor (the first maximum in raster order, as
  :func:`golden.estmd.peak_position` and :func:`studies.metrics.hit_rate`) and whether the frame
  has a response at all (maximum ``> 0``).
- :func:`peak_agreement`: fraction of frames where the integer model's peak is the golden
  model's peak (``tolerance=0``), or within ``tolerance`` receptors of it in both row and column.
  What a detector's user sees: the same target reported.
- :func:`peak_distance`: mean distance in input pixels between the integer and the golden peak
  (receptor block centres, ``k i + (k - 1) / 2`` for receptor sampling ``k``), over the frames
  where both have a response. A few far jumps (a peak moving to clutter) raise it; 0 when every
  peak agrees.
- :func:`response_region`: the golden model's response region, the samples of each frame above
  ``rel_floor`` times that frame's golden maximum (:data:`REL_FLOOR` = 0.01: 40 dB below the
  peak). Frames without a response have no region.
- :func:`region_sqnr_db`: SQNR over the response region only (the zeros, exact in both models,
  neither add signal nor noise; what changes is that the noise *outside* the region, integer
  output where the golden is below the floor, no longer counts).
- :func:`region_mutual_information`: the mutual information float/integer over the response
  region, on log values. Within the region the response still spans about four decades (RIST:
  1.5e-11 to 1.3e-7, median 6e-10), so equal-width bins of the raw values crowd it into the
  lowest bins (golden with itself: 0.59 bits); on ``log2`` values the bins spread over the
  decades (3.7 bits). Integer samples below the lowest frame floor of the region (rounded to 0,
  say) are raised to it before the log: they land in the lowest bin rather than at ``-inf``.

Frames before ``warmup`` (the filters settling; default 10, as the hit rate) are not scored by
any of them.
"""

import math

import numpy as np

from emdfx_base.errors import InputError, ParameterError

from .metrics import distance, sqnr_db
from .mutual_information import MIN_SAMPLES, mutual_information

__all__ = ["REL_FLOOR", "peaks", "peak_agreement", "peak_distance", "response_region", "region_sqnr_db",
           "region_mutual_information"]

#: Default noise floor of :func:`response_region`, relative to each frame's golden maximum.
REL_FLOOR = 0.01


def _clip3(a, what):
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 3 or a.size == 0:
        raise InputError(f"{what}: output must be a non-empty (T, H, W) array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{what}: output has NaN or infinite samples")
    return a


def _pair3(ref, test, what):
    ref, test = _clip3(ref, what), _clip3(test, what)
    if ref.shape != test.shape:
        raise InputError(f"{what}: reference and test have different shapes {ref.shape} and {test.shape}")
    return ref, test


def _check_int(v, what, least):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
        raise ParameterError(f"{what} must be an integer >= {least}, got {v!r}")
    return int(v)


def _scored(T, warmup, what):
    return np.arange(T) >= _check_int(warmup, f"{what}: warmup", 0)


def peaks(output):
    """Each frame's peak receptor and whether the frame responds.

    Parameters
    ----------
    output : array_like, shape (T, H', W')
        ESTMD output (receptor grid).

    Returns
    -------
    index : ndarray of int64, shape (T, 2)
        ``(row, col)`` receptor of the first maximum in raster order.
    responds : ndarray of bool, shape (T,)
        The frame's maximum is ``> 0`` (an all-zero frame has no peak).
    """
    out = _clip3(output, "peaks")
    T = out.shape[0]
    flat = out.reshape(T, -1)
    idx = np.argmax(flat, axis=1)
    r, c = np.unravel_index(idx, out.shape[1:])
    return np.stack([r, c], axis=1).astype(np.int64), flat[np.arange(T), idx] > 0


def peak_agreement(ref, test, *, tolerance=0, warmup=10):
    """Fraction of frames where the test peak is the reference peak (within ``tolerance`` receptors).

    Parameters
    ----------
    ref, test : array_like, shape (T, H', W')
        Golden and integer output (same units or not: only positions matter).
    tolerance : int
        Receptors the peaks may differ by, in both row and column (0: the same receptor).
    warmup : int
        Frames not scored at the start.

    Returns
    -------
    float
        Agreeing frames / scored frames. A frame where neither output responds agrees; one where
        only one of them responds does not. NaN when no frame is scored.
    """
    ref, test = _pair3(ref, test, "peak_agreement")
    tolerance = _check_int(tolerance, "peak_agreement: tolerance", 0)
    scored = _scored(ref.shape[0], warmup, "peak_agreement")
    if not scored.any():
        return math.nan
    (pr, rr), (pt, rt) = peaks(ref), peaks(test)
    near = np.max(np.abs(pr - pt), axis=1) <= tolerance
    agree = np.where(rr & rt, near, rr == rt)
    return float(np.count_nonzero(agree & scored)) / float(np.count_nonzero(scored))


def peak_distance(ref, test, *, subsample=1, warmup=10, norm="euclidean"):
    """Mean distance in input pixels between the test and the reference peak.

    Parameters
    ----------
    ref, test : array_like, shape (T, H', W')
    subsample : int
        Receptor sampling ``k``: receptor ``i`` is input pixel ``k i + (k - 1) / 2``.
    warmup : int
    norm : {"euclidean", "box"}
        As :func:`studies.metrics.distance`.

    Returns
    -------
    float
        Mean over the scored frames where both outputs respond; NaN when there is none.
    """
    ref, test = _pair3(ref, test, "peak_distance")
    k = _check_int(subsample, "peak_distance: subsample", 1)
    scored = _scored(ref.shape[0], warmup, "peak_distance")
    (pr, rr), (pt, rt) = peaks(ref), peaks(test)
    both = scored & rr & rt
    if not both.any():
        return math.nan
    d = distance(pr[both] * k, pt[both] * k, norm)   # the (k - 1) / 2 offset cancels
    return float(np.mean(d))


def response_region(ref, *, rel_floor=REL_FLOOR, warmup=10):
    """The golden response region: samples above ``rel_floor`` times their frame's maximum.

    Parameters
    ----------
    ref : array_like, shape (T, H', W')
        Golden output.
    rel_floor : float
        Noise floor relative to each frame's maximum, ``0 <= rel_floor < 1``.
    warmup : int
        Frames before it are outside the region.

    Returns
    -------
    region : ndarray of bool, shape (T, H', W')
        ``ref[t] > rel_floor * max(ref[t])`` for scored frames with ``max(ref[t]) > 0``.
    floor : ndarray of float64, shape (T,)
        The floor of each frame, ``rel_floor * max(ref[t])`` (0 for a frame without response).
    """
    ref = _clip3(ref, "response_region")
    if isinstance(rel_floor, bool) or not isinstance(rel_floor, (int, float, np.integer, np.floating)) \
            or not 0 <= rel_floor < 1:
        raise ParameterError(f"response_region: rel_floor must be a number in [0, 1), got {rel_floor!r}")
    T = ref.shape[0]
    fmax = ref.reshape(T, -1).max(axis=1)
    ok = _scored(T, warmup, "response_region") & (fmax > 0)
    floor = np.where(ok, float(rel_floor) * np.maximum(fmax, 0.0), 0.0)
    region = (ref > floor[:, None, None]) & ok[:, None, None]
    return region, floor


def region_sqnr_db(ref, test, region):
    """:func:`studies.metrics.sqnr_db` over the samples of ``region`` (NaN when it is empty)."""
    ref, test = _pair3(ref, test, "region_sqnr_db")
    region = np.asarray(region, dtype=bool)
    if region.shape != ref.shape:
        raise InputError(f"region_sqnr_db: region has shape {region.shape}, the outputs {ref.shape}")
    if not region.any():
        return math.nan
    return sqnr_db(ref[region], test[region])


def region_mutual_information(ref, test, region, floor):
    """Mutual information float/integer over ``region``, on ``log2`` values.

    Parameters
    ----------
    ref, test : array_like, shape (T, H', W')
    region, floor : from :func:`response_region`
        Integer samples below the lowest floor of the region's frames are raised to it before the
        log (with ``rel_floor = 0``: to the smallest golden sample of the region). One value for
        the whole clip: a silent integer output then is a constant, with 0 bits.

    Returns
    -------
    MIResult or None
        :func:`studies.mutual_information.mutual_information` of the log values; None when the
        region holds fewer than :data:`studies.mutual_information.MIN_SAMPLES` samples.
    """
    ref, test = _pair3(ref, test, "region_mutual_information")
    region = np.asarray(region, dtype=bool)
    floor = np.asarray(floor, dtype=np.float64)
    if region.shape != ref.shape or floor.shape != (ref.shape[0],):
        raise InputError(f"region_mutual_information: region {region.shape} / floor {floor.shape} do not match "
                         f"the outputs {ref.shape}")
    if np.count_nonzero(region) < MIN_SAMPLES:
        return None
    r = ref[region]
    # One clip value for every sample: a per-frame one would itself carry the golden frame maxima,
    # and a silent integer output would seem to share information with the golden one.
    frames = np.any(region, axis=(1, 2))
    lo = float(floor[frames].min()) if np.all(floor[frames] > 0) else float(r.min())
    return mutual_information(np.log2(np.maximum(r, lo)), np.log2(np.maximum(test[region], lo)))
