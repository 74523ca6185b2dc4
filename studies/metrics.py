"""Accuracy and cost metrics of an integer configuration against the float model (SPEC section 6).

Plain functions over arrays: the sweep (:mod:`studies.sweep`) calls them per configuration,
and so can anyone comparing two runs.

- :func:`sqnr_db`: signal-to-quantisation-noise ratio of one output.
- :func:`max_abs_error_lsb`: worst error in units of the output format's LSB.
- :func:`mask_agreement`: fraction of equal samples (the pixelEMD hysteresis mask).
- :func:`hit_rate`: ESTMD detection, the output peak within ``radius`` px of the true target
  (:func:`distance`: Euclidean or box); :func:`track_hit_rate` the same from per-frame peaks.
- :func:`memory_bits_per_pixel` (and :func:`memory_breakdown`): the frame-store cost of a config,
  read off the word layouts of the hardware's frame stores (``hdl.PixelEMD.store_layouts``,
  ``hdl.ESTMD.store_layouts``), so the study counts what the hardware stores.
- :func:`width_sum`: the sum of every stage's word width, a proxy of the datapath's logic (it
  also falls when a stage that is not stored, such as the output, narrows).

The metrics of the ESTMD's response that stay informative on real footage (peak agreement, peak
distance, SQNR and mutual information over the response region) are in :mod:`studies.response`.

The mutual information between float and integer outputs is in
:mod:`studies.mutual_information`.
"""

import math

import numpy as np
from amaranth.hdl import Shape

import pipelines
from emdfx_base.errors import InputError, ParameterError
from emdfx_base.truth import peak_track
from golden.pixel_emd import NEIGHBORHOODS
from hdl import ESTMD, PixelEMD
from hdl.hysteresis import history_layout

__all__ = ["sqnr_db", "max_abs_error_lsb", "mask_agreement", "hit_rate", "track_hit_rate", "check_tracks",
           "distance", "NORMS", "SPEC_NORM", "SPEC_RADIUS", "TRUTH_NORM", "TRUTH_RADIUS", "memory_breakdown",
           "memory_bits_per_pixel", "width_sum", "HYSTERESIS_HISTORY_BITS"]

#: Hysteresis bits stored per pixel, per neighbourhood, as the hardware stores them
#: (:func:`hdl.hysteresis.history_layout`). 26: output frame ``t`` is made while input ``t + 1``
#: arrives (its ``strong`` is computed on the fly), so ``strong[t-1]``, ``strong[t]`` and
#: ``weak[t]`` are kept; 18: only ``strong[t-1]`` (frame ``t`` is the current one); 8: nothing
#: (frame ``t`` alone). The 3x3 spatial window itself lives in line buffers, which are not
#: per-pixel frame storage and are not counted.
HYSTERESIS_HISTORY_BITS = {n: Shape.cast(history_layout(n)).width for n in NEIGHBORHOODS}


def _pair(ref, test, what):
    ref = np.asarray(ref)
    test = np.asarray(test)
    if ref.shape != test.shape:
        raise InputError(f"{what}: reference and test have different shapes {ref.shape} and {test.shape}")
    if ref.size == 0:
        raise InputError(f"{what}: empty arrays")
    return ref, test


def _finite(v, what, name):
    v = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        raise InputError(f"{what}: {name} has NaN or infinite samples")
    return v


def sqnr_db(ref, test):
    """Signal-to-quantisation-noise ratio ``10 log10(sum ref^2 / sum (ref - test)^2)`` in dB.

    Parameters
    ----------
    ref : array_like
        The float (golden) output.
    test : array_like
        The integer model's output in the same (golden) units, same shape.

    Returns
    -------
    float
        ``+inf`` when ``test`` equals ``ref`` exactly (no noise, whatever the signal, including
        an all-zero ``ref``); ``-inf`` when ``ref`` is all zero and ``test`` is not (no signal,
        some noise). A finite value otherwise.

    Raises
    ------
    InputError
        Different shapes, empty arrays, NaN or infinite samples.
    """
    ref, test = _pair(ref, test, "sqnr_db")
    r = _finite(ref, "sqnr_db", "ref")
    t = _finite(test, "sqnr_db", "test")
    noise = float(np.sum((r - t) ** 2))
    signal = float(np.sum(r ** 2))
    if noise == 0.0:
        return math.inf
    if signal == 0.0:
        return -math.inf
    return 10.0 * math.log10(signal / noise)


def max_abs_error_lsb(ref, test, fmt):
    """Largest ``|ref - test|`` in LSBs of the integer output's format.

    Parameters
    ----------
    ref, test : array_like
        Float output and integer output in golden units, same shape.
    fmt : Format or float
        The output's :class:`fixedpoint.Format` (its ``lsb`` in golden units, stage gain
        included), or the LSB itself as a positive number.

    Returns
    -------
    float
    """
    ref, test = _pair(ref, test, "max_abs_error_lsb")
    lsb = getattr(fmt, "lsb", fmt)
    if isinstance(lsb, bool) or not isinstance(lsb, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(lsb) and lsb > 0):
        raise ParameterError(f"max_abs_error_lsb: fmt must be a Format or a positive LSB, got {fmt!r}")
    r = _finite(ref, "max_abs_error_lsb", "ref")
    t = _finite(test, "max_abs_error_lsb", "test")
    return float(np.max(np.abs(r - t)) / float(lsb))


def mask_agreement(a, b):
    """Fraction of samples where ``a == b`` (1.0 for identical masks).

    Values are compared as numbers, so a float 0/1 mask and an integer 0/1 mask compare as equal.
    """
    a, b = _pair(a, b, "mask_agreement")
    return float(np.count_nonzero(a == b)) / a.size


def hit_rate(output, track, *, radius=3, warmup=10, subsample=1, norm="euclidean"):
    """Fraction of frames whose output peak lies within ``radius`` px of the true target.

    Parameters
    ----------
    output : array_like, shape (T, H', W')
        ESTMD output (any units: only the position of the maximum matters).
    track : array_like, shape (T, 2)
        True target centre ``(y, x)`` per frame in input pixels, NaN where there is no target.
    radius : float
        Hit when the Euclidean distance between peak and target is ``<= radius`` px (SPEC: 3).
    warmup : int
        Frames ignored at the start, while the filters settle.
    subsample : int
        The ESTMD's receptor sampling ``k``: a peak at receptor ``i`` is at input pixel
        ``k i + (k - 1) / 2``, the centre of its block.
    norm : {"euclidean", "box"}
        How the distance is measured: ``"euclidean"`` (SPEC) or ``"box"``, the larger of the row
        and the column distance (a hit lies within ``radius`` px in both row and column, as the
        real clips' ``track_dev.csv`` are scored).

    Returns
    -------
    float
        Hits / frames scored; frames before ``warmup`` and frames with a NaN track are not scored.
        A frame whose output is all zero (or negative) has no peak and counts as a miss. NaN when
        no frame is scored.

    Notes
    -----
    The peak is the first maximum in raster order, as :func:`golden.estmd.peak_position`.
    """
    out = np.asarray(output)
    track = np.asarray(track, dtype=np.float64)
    if out.ndim != 3 or out.size == 0:
        raise InputError(f"hit_rate: output must be a non-empty (T, H, W) array, got shape {out.shape}")
    if track.shape != (out.shape[0], 2):
        raise InputError(f"hit_rate: track must have shape ({out.shape[0]}, 2), got {track.shape}")
    if isinstance(subsample, bool) or not isinstance(subsample, (int, np.integer)) or subsample < 1:
        raise ParameterError(f"hit_rate: subsample must be an integer >= 1, got {subsample!r}")
    return track_hit_rate(peak_track(out, subsample), track, radius=radius, warmup=warmup, norm=norm)


def track_hit_rate(peaks, track, *, radius=3, warmup=10, norm="euclidean"):
    """:func:`hit_rate` from per-frame peaks ``(T, 2)`` in input pixels (NaN: no peak, a miss).

    The peaks are :func:`emdfx_base.truth.peak_track` of an output (or any detector's); the rest
    as :func:`hit_rate`.
    """
    peaks, track = check_tracks(peaks, track, "hit_rate")
    if isinstance(warmup, bool) or not isinstance(warmup, (int, np.integer)) or warmup < 0:
        raise ParameterError(f"hit_rate: warmup must be an integer >= 0, got {warmup!r}")
    if isinstance(radius, bool) or not isinstance(radius, (int, float, np.integer, np.floating)) or not radius >= 0:
        raise ParameterError(f"hit_rate: radius must be a number >= 0, got {radius!r}")
    if norm not in NORMS:
        raise ParameterError(f"hit_rate: norm must be one of {NORMS}, got {norm!r}")
    scored = (np.arange(peaks.shape[0]) >= warmup) & np.all(np.isfinite(track), axis=1)
    if not scored.any():
        return math.nan
    with np.errstate(invalid="ignore"):
        hits = scored & (distance(peaks, track, norm) <= radius)   # a NaN peak is no hit
    return float(np.count_nonzero(hits)) / float(np.count_nonzero(scored))


def check_tracks(peaks, track, what):
    """Both as float64 ``(T, 2)`` arrays of the same shape, or an InputError naming ``what``."""
    peaks = np.asarray(peaks, dtype=np.float64)
    track = np.asarray(track, dtype=np.float64)
    if peaks.ndim != 2 or peaks.shape[1:] != (2,):
        raise InputError(f"{what}: peaks must have shape (T, 2), got {peaks.shape}")
    if track.shape != peaks.shape:
        raise InputError(f"{what}: track must have shape ({peaks.shape[0]}, 2), got {track.shape}")
    return peaks, track


NORMS = ("euclidean", "box")
#: Hit rule of SPEC (synthetic stimuli): Euclidean distance, 3 px.
SPEC_NORM, SPEC_RADIUS = "euclidean", 3.0
#: Hit rule of the real clips' truth tracks (``track_dev.csv``): within 6 px in both row and column.
TRUTH_NORM, TRUTH_RADIUS = "box", 6.0


def distance(a, b, norm="euclidean"):
    """Per-frame distance between two ``(T, 2)`` tracks of ``(row, col)``: ``"euclidean"``, or
    ``"box"`` (the larger of the row and column distances). NaN where either is NaN."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    dr, dc = np.abs(a[..., 0] - b[..., 0]), np.abs(a[..., 1] - b[..., 1])
    if norm == "euclidean":
        return np.hypot(dr, dc)
    if norm == "box":
        return np.maximum(dr, dc)
    raise ParameterError(f"distance: norm must be one of {NORMS}, got {norm!r}")


def memory_breakdown(config):
    """Frame-store bits per pixel of a configuration, item by item.

    Parameters
    ----------
    config : PixelEMDConfig or ESTMDConfig

    Returns
    -------
    dict of str -> int
        What each per-pixel store holds and its bits: the words of the hardware's frame stores
        (``store_layouts`` of :class:`hdl.PixelEMD` and :class:`hdl.ESTMD`):

        pixelEMD
            ``previous_pixel`` 8 (``p[t-1]`` for ``dp``); ``hysteresis`` per
            :data:`HYSTERESIS_HISTORY_BITS`; FIR filters: ``mask_history``
            ``max(h_len, g_delay + g_len) - 1`` bits (the current mask is computed on the fly,
            the older ones are read back); recursive filters: ``lp_state`` three words
            ``l1, l2, l3`` of the ``lp_state`` format.
        ESTMD, per receptor (per input pixel when ``subsample = 1``)
            ``adapt_state`` one word (``L``); ``lamina_state`` two (``X``, ``Lc``);
            ``fdsr_state`` two (``S`` of ON and OFF); ``lobula_state`` one (``D`` of the delayed
            channel), two for ``polarity = "both"``.

        Line buffers of the spatial windows (3x3 hysteresis, neighbour shifts, blur, the
        ``5 li_scale`` x ``5 li_scale`` inhibition) are per line, not per pixel, and are not
        counted here: the hardware reports them (``line_buffer_bits``; for the ESTMD by part,
        :meth:`hdl.ESTMD.line_buffer_bits_per_column` and ``line_buffer_breakdown``, printed by
        ``emdfx formats`` and ``emdfx synth``).
    """
    if not isinstance(config, pipelines.CONFIG_CLASSES):
        raise ParameterError(f"memory_bits_per_pixel: expected a PixelEMDConfig or ESTMDConfig, got {type(config).__name__}")
    # The words of the hardware's frame stores (hdl.PixelEMD / hdl.ESTMD.store_layouts), item by item.
    if isinstance(config, pipelines.PIXEL_EMD.config_class):
        layouts = PixelEMD.store_layouts(config)
        pixel = layouts["pixel_store"]
        filters = "mask_history" if config.params.filters == "fir" else "lp_state"
        return {"previous_pixel": _bits(pixel.members["prev"]), "hysteresis": _bits(pixel.members["past"]),
                filters: _bits(layouts["filter_store"])}
    layouts = ESTMD.store_layouts(config)
    return {item: _bits(layouts[store]) for item, store in (
        ("adapt_state", "adapt_store"), ("lamina_state", "lamina_store"),
        ("fdsr_state", "fdsr_store"), ("lobula_state", "lobula_store"))}


def _bits(shape):
    return Shape.cast(shape).width


def memory_bits_per_pixel(config):
    """Total frame-store bits per pixel (per receptor for the ESTMD): ``sum(memory_breakdown(config))``.

    The one definition of this cost in the project (see :func:`memory_breakdown` for what is
    counted).
    """
    return int(sum(memory_breakdown(config).values()))


def width_sum(config):
    """Sum of the word widths of every stage of ``config``."""
    return int(sum(f.width for f in config.formats.values()))
