"""Histogram estimate of the mutual information between two signals, in bits.

The estimator of the appendix "Estimation of mutual information" of the optic-flow study listed
in ``docs/models.md`` (SPEC section 6 there), used to say how many bits of the float
model's output survive in the integer model's output.

``M.I.(discrete)`` is computed from a joint histogram with ``NBIN x NBIN`` cells and its two
marginals, over the cells that hold at least one sample::

    MI_d = sum_ij f_ij log2(f_ij / (f_i f_j))

It is biased upwards for a finite sample, the more so the more bins. The paper brackets the bias
between two estimates, both ``/ (2 N_D)`` with ``N_D`` the number of samples:

``BIAS_HG = (MBIN_joint - 2 MBIN_a - 2 MBIN_b + 1) / (2 N_D)``
    after Herzel and Grosse (1995), ``MBIN_*`` the numbers of *occupied* joint and marginal bins;
    the paper finds it under-corrects.
``BIAS_A = (NBIN^2 - 4 NBIN + 1) / (2 N_D)``
    the same expression with every bin occupied; the paper finds it over-corrects.

and interpolates: ``MI ~= MI_d - b BIAS_A - (1 - b) BIAS_HG``, with ``b`` chosen so that the
corrected estimate takes the same value at two large ``NBIN``, ``n1 < n2`` (the paper: 2^9 and
2^10). Writing ``C(n) = MI_d(n) - BIAS_HG(n)`` and ``D(n) = BIAS_A(n) - BIAS_HG(n)``,
``C(n1) - b D(n1) = C(n2) - b D(n2)`` gives ``b = (C(n2) - C(n1)) / (D(n2) - D(n1))``.

Choices where the paper is silent or that differ from it (documented here, checked by
``tests/test_studies_mutual_information.py``):

- **Units.** The histogram sums use ``log2`` (bits), as the paper's M.I.(discrete). The bias
  terms are Miller-Madow / Herzel-Grosse expressions ``(M - 1) / (2 N)``, which are in *nats*
  (they come from the expansion of the natural logarithm); they are divided by ``ln 2`` here so
  that every quantity in :class:`MIResult` is in bits.
- **The formulas as printed.** ``BIAS_HG`` is used exactly as printed, with its factors 2, and it
  is consistent with the printed ``BIAS_A`` (which is ``BIAS_HG`` with ``MBIN_joint = NBIN^2``
  and ``MBIN_a = MBIN_b = NBIN``). Both are positive amounts *subtracted* from ``MI_d``. (The
  textbook Miller-Madow correction of the MI would be ``(MBIN_joint - MBIN_a - MBIN_b + 1)/(2N)``;
  the interpolation weight ``b`` absorbs the difference.)
- **Binning.** Equal-width bins over each variable's own range ``[min, max]`` (the maximum goes
  in the last bin; a constant variable puts every sample in one bin, so its MI is 0). The paper
  used a two-resolution partition (70 % of the samples in a finely binned centre, 30 % in coarser
  tails); that is not implemented. Equal width makes the estimate exactly invariant to affine
  rescaling of either variable and only approximately invariant to other monotonic maps.
- **Small samples.** The bias terms are first-order expansions that hold while the joint cells
  hold several samples each, so the pair ``nbins = (n1, n2)`` is scaled down by one common factor
  when the finer histogram would hold fewer than two samples per cell on average
  (``n2^2 > N / 2``): ``n2' = floor(sqrt(N / 2))``, ``n1' = max(2, round(n1 n2' / n2))``
  (``n1' < n2'`` kept). The paper's own cases bracket this: 7.3 samples per cell at NBIN 1024 with
  ``N_D = 7.68e6``, 0.6 at NBIN 182 with ``N_D = 2e4``. The paper's (512, 1024) is used unchanged
  from ``N = 2 * 1024^2`` samples on; at ``N = 2e5`` the pair becomes (158, 316), where the
  corrected estimate of correlated Gaussians is within 0.03 bits of the analytic value and that
  of two independent uniforms (every cell occupied: the hardest case for the bias terms) within
  0.03 bits of 0. Pass ``adapt=False`` to use ``nbins`` as given. At least :data:`MIN_SAMPLES`
  samples are required.
- **b outside [0, 1].** ``b`` is clipped to ``[0, 1]`` (the paper requires ``b`` in (0, 1)); the
  unclipped value is reported as ``b_raw``. The estimate returned is the mean of the corrected
  values at ``n1`` and ``n2`` (they are equal unless ``b`` was clipped). When ``D(n2) <= D(n1)``
  (no information to choose ``b``) ``b = 0`` is used, i.e. Herzel-Grosse alone.
- **Constant signals.** When either signal is constant, ``MI_d = 0`` at every NBIN and the
  estimate is exactly 0 (``b = 0``, ``b_raw = NaN``): no bias correction is applied to a value
  that has no histogram bias.
"""

from dataclasses import dataclass
import math

import numpy as np

from emdfx_base.errors import InputError, ParameterError

__all__ = ["MIResult", "MIN_SAMPLES", "mutual_information", "mi_discrete", "bias_hg", "bias_a",
           "scaled_nbins"]

#: Fewest samples accepted (the histograms are then 4 x 4 and 7 x 7 bins).
MIN_SAMPLES = 100

_LN2 = math.log(2.0)


@dataclass(frozen=True)
class MIResult:
    """Bias-corrected mutual information and the numbers it was derived from (all in bits).

    Attributes
    ----------
    bits : float
        The estimate ``MI_d - b BIAS_A - (1 - b) BIAS_HG`` (mean over the two NBIN values).
    b : float
        Interpolation weight, clipped to [0, 1].
    b_raw : float
        The weight before clipping (NaN when it could not be computed).
    mi_discrete : tuple of float
        ``M.I.(discrete)`` at ``nbin[0]`` and ``nbin[1]``.
    bias_hg, bias_a : tuple of float
        The two bias estimates at ``nbin[0]`` and ``nbin[1]``, in bits.
    nbin : tuple of int
        The two bin counts per marginal actually used.
    n : int
        Number of samples.
    """

    bits: float
    b: float
    b_raw: float
    mi_discrete: tuple
    bias_hg: tuple
    bias_a: tuple
    nbin: tuple
    n: int


def _samples(a, b):
    """Validate and flatten the two signals to float64 vectors of the same length."""
    try:
        a = np.asarray(a)
        b = np.asarray(b)
    except (TypeError, ValueError) as exc:
        raise InputError(f"mutual information: inputs are not arrays ({exc})") from None
    if a.shape != b.shape:
        raise InputError(f"mutual information: the two signals have different shapes {a.shape} and {b.shape}")
    for name, v in (("a", a), ("b", b)):
        if not (np.issubdtype(v.dtype, np.number) or v.dtype == np.bool_):
            raise InputError(f"mutual information: signal {name} has non-numeric dtype {v.dtype}")
    a = a.astype(np.float64).ravel()
    b = b.astype(np.float64).ravel()
    for name, v in (("a", a), ("b", b)):
        bad = ~np.isfinite(v)
        if bad.any():
            raise InputError(f"mutual information: signal {name} has {int(bad.sum())} NaN or infinite samples")
    if a.size < MIN_SAMPLES:
        raise InputError(f"mutual information: needs at least {MIN_SAMPLES} samples, got {a.size}")
    return a, b


def _check_nbin(nbin):
    if isinstance(nbin, (bool, np.bool_)) or not isinstance(nbin, (int, np.integer)) or nbin < 2:
        raise ParameterError(f"mutual information: the number of bins must be an integer >= 2, got {nbin!r}")
    return int(nbin)


def _bin_index(v, nbin):
    """Equal-width bin of every sample over ``[min, max]``; the maximum goes in the last bin."""
    lo, hi = float(v.min()), float(v.max())
    if hi <= lo:
        return np.zeros(v.size, dtype=np.int64)
    idx = np.floor((v - lo) * (nbin / (hi - lo))).astype(np.int64)
    return np.minimum(idx, nbin - 1)


def _histograms(a, b, nbin):
    """``(MI_d in bits, MBIN_joint, MBIN_a, MBIN_b)`` for validated vectors."""
    n = a.size
    ia = _bin_index(a, nbin)
    ib = _bin_index(b, nbin)
    joint = np.bincount(ia * nbin + ib, minlength=nbin * nbin)
    na = np.bincount(ia, minlength=nbin)
    nb = np.bincount(ib, minlength=nbin)
    cells = np.flatnonzero(joint)
    nj = joint[cells].astype(np.float64)
    # f_ij / (f_i f_j) = n_ij N / (n_i n_j): counts only, one division per occupied cell.
    ratio = nj * n / (na[cells // nbin].astype(np.float64) * nb[cells % nbin])
    # The plug-in MI is a KL divergence, >= 0; the clamp only removes a -1e-17 of rounding.
    mi = max(float(np.sum(nj * np.log2(ratio)) / n), 0.0)
    return mi, int(cells.size), int(np.count_nonzero(na)), int(np.count_nonzero(nb))


def mi_discrete(a, b, nbin):
    """``M.I.(discrete)`` in bits from an ``nbin x nbin`` joint histogram (no bias correction).

    Parameters
    ----------
    a, b : array_like
        Two signals of the same shape (flattened; sample ``k`` of ``a`` pairs with sample ``k``
        of ``b``), finite, at least :data:`MIN_SAMPLES` samples.
    nbin : int
        Equal-width bins per marginal over each signal's range.

    Returns
    -------
    float
    """
    a, b = _samples(a, b)
    return _histograms(a, b, _check_nbin(nbin))[0]


def bias_hg(m_joint, m_a, m_b, n):
    """Herzel-Grosse bias ``(MBIN_joint - 2 MBIN_a - 2 MBIN_b + 1) / (2 N)``, converted to bits."""
    return (m_joint - 2.0 * m_a - 2.0 * m_b + 1.0) / (2.0 * n) / _LN2


def bias_a(nbin, n):
    """All-bins bias ``(NBIN^2 - 4 NBIN + 1) / (2 N)``, converted to bits."""
    return (float(nbin) ** 2 - 4.0 * nbin + 1.0) / (2.0 * n) / _LN2


def scaled_nbins(nbins, n):
    """The bin pair actually used for ``n`` samples (see the module docstring's rule)."""
    n1, n2 = nbins
    limit = int(math.floor(math.sqrt(n / 2.0)))
    if n2 <= limit:
        return n1, n2
    m2 = max(limit, 3)
    m1 = min(max(2, int(round(n1 * m2 / n2))), m2 - 1)
    return m1, m2


def mutual_information(a, b, *, nbins=(512, 1024), adapt=True):
    """Bias-corrected histogram estimate of the mutual information of ``a`` and ``b``, in bits.

    Parameters
    ----------
    a, b : array_like
        Two signals of the same shape, paired sample by sample (flattened), finite, at least
        :data:`MIN_SAMPLES` samples.
    nbins : (int, int)
        The two NBIN values per marginal, ``n1 < n2``, at which the corrected estimate is made
        equal (the paper: 2^9, 2^10).
    adapt : bool
        Scale ``nbins`` down for small samples (``n2^2 <= N / 2``; module docstring). The pair used
        is reported in :attr:`MIResult.nbin`.

    Returns
    -------
    MIResult

    Raises
    ------
    InputError
        Shapes differ, a sample is NaN or infinite, fewer than :data:`MIN_SAMPLES` samples.
    ParameterError
        ``nbins`` is not two integers ``2 <= n1 < n2``.
    """
    try:
        n1, n2 = nbins
    except (TypeError, ValueError):
        raise ParameterError(f"mutual information: nbins must be a pair (n1, n2), got {nbins!r}") from None
    n1, n2 = _check_nbin(n1), _check_nbin(n2)
    if n1 >= n2:
        raise ParameterError(f"mutual information: nbins must satisfy n1 < n2, got ({n1}, {n2})")
    a, b = _samples(a, b)
    n = a.size
    if adapt:
        n1, n2 = scaled_nbins((n1, n2), n)
    mi, hg, ba = [], [], []
    for nbin in (n1, n2):
        m, mj, ma, mb = _histograms(a, b, nbin)
        mi.append(m)
        hg.append(bias_hg(mj, ma, mb, n))
        ba.append(bias_a(nbin, n))
    if a.min() == a.max() or b.min() == b.max():
        # A constant signal carries no information and MI_d is exactly 0 at every NBIN: there is
        # no histogram bias to remove, and "correcting" 0 would only add the bias terms' noise.
        return MIResult(bits=0.0, b=0.0, b_raw=float("nan"), mi_discrete=tuple(mi), bias_hg=tuple(hg),
                        bias_a=tuple(ba), nbin=(n1, n2), n=int(n))
    corrected = [m - h for m, h in zip(mi, hg)]          # C(n)
    spread = [x - h for x, h in zip(ba, hg)]             # D(n)
    denom = spread[1] - spread[0]
    if denom > 0:
        b_raw = (corrected[1] - corrected[0]) / denom
        weight = min(max(b_raw, 0.0), 1.0)
    else:
        b_raw, weight = float("nan"), 0.0
    estimates = [c - weight * d for c, d in zip(corrected, spread)]
    return MIResult(bits=float(0.5 * (estimates[0] + estimates[1])), b=float(weight), b_raw=float(b_raw),
                    mi_discrete=tuple(mi), bias_hg=tuple(hg), bias_a=tuple(ba), nbin=(n1, n2), n=int(n))
