"""The histogram MI estimator of the seed paper's appendix, against analytic mutual information.

Reference: two unit Gaussians with correlation rho have I = -0.5 log2(1 - rho^2) bits.

Tolerance: with N = 2e5 samples (bins scaled to 158 and 316) the bias-corrected estimate was
measured within 0.03 bits of the truth for every rho below and for independent uniforms (the
residual is a systematic bias, the seed-to-seed spread is about 0.002 bits), while the raw
estimate at NBIN = 1024 is off by 0.2 to 1 bit. 0.05 bits leaves a margin of more than 1.5x on the
worst residual and is still far tighter than the error being corrected.
"""

import math

import numpy as np
import pytest

from emdfx_base.errors import InputError, ParameterError
from studies.mutual_information import (
    MIN_SAMPLES, bias_a, bias_hg, mi_discrete, mutual_information, scaled_nbins)

N = 200_000
TOL = 0.05


def gaussian_pair(rho, n=N, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n)
    y = rho * x + math.sqrt(1.0 - rho * rho) * rng.standard_normal(n)
    return x, y


def truth(rho):
    return -0.5 * math.log2(1.0 - rho * rho)


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9, 0.99])
def test_correlated_gaussians(rho):
    x, y = gaussian_pair(rho, seed=int(rho * 100))
    res = mutual_information(x, y)
    assert abs(res.bits - truth(rho)) < TOL
    raw = mi_discrete(x, y, 1024)
    assert abs(res.bits - truth(rho)) < abs(raw - truth(rho))
    assert 0.0 <= res.b <= 1.0
    assert res.n == N and res.nbin == scaled_nbins((512, 1024), N)


@pytest.mark.parametrize("rho", [0.0, 0.9])
def test_paper_bins_unscaled_beat_raw(rho):
    # The paper's own pair (2^9, 2^10), not scaled down: still closer than the raw 1024 estimate.
    x, y = gaussian_pair(rho, seed=7)
    res = mutual_information(x, y, nbins=(512, 1024), adapt=False)
    assert res.nbin == (512, 1024)
    assert abs(res.bits - truth(rho)) < abs(res.mi_discrete[1] - truth(rho))
    assert res.mi_discrete[1] == pytest.approx(mi_discrete(x, y, 1024), rel=0, abs=1e-12)


def test_interpolation_makes_both_resolutions_agree():
    x, y = gaussian_pair(0.5, seed=3)
    r = mutual_information(x, y)
    assert 0.0 < r.b < 1.0 and r.b == r.b_raw  # not clipped here
    at = [r.mi_discrete[k] - r.b * r.bias_a[k] - (1 - r.b) * r.bias_hg[k] for k in range(2)]
    assert at[0] == pytest.approx(at[1], abs=1e-12)
    assert r.bits == pytest.approx(at[0], abs=1e-12)
    # The two brackets: Herzel-Grosse under-corrects, the all-bins bias over-corrects.
    assert all(r.bias_hg[k] < r.bias_a[k] for k in range(2))


def test_independent_uniforms_near_zero():
    rng = np.random.default_rng(11)
    a, b = rng.random(N), rng.random(N)
    assert abs(mutual_information(a, b).bits) < TOL


def test_affine_rescaling_is_exact_and_monotonic_is_approximate():
    x, y = gaussian_pair(0.9, seed=5)
    r = mutual_information(x, y)
    assert mutual_information(x, 3.0 * y - 7.0).bits == pytest.approx(r.bits, abs=1e-9)
    assert mutual_information(-2.0 * x + 1.0, y).bits == pytest.approx(r.bits, abs=1e-9)
    assert mutual_information(x, np.tanh(y / 2.0)).bits == pytest.approx(r.bits, abs=0.03)


def test_mi_discrete_hand_computed_table():
    # Joint counts n00=30, n01=10, n10=20, n11=40 (N=100), two bins per variable.
    a = np.repeat([0, 0, 1, 1], [30, 10, 20, 40])
    b = np.repeat([0, 1, 0, 1], [30, 10, 20, 40])
    joint = {(0, 0): 30, (0, 1): 10, (1, 0): 20, (1, 1): 40}
    na, nb = {0: 40, 1: 60}, {0: 50, 1: 50}
    expected = sum(n / 100 * math.log2((n / 100) / (na[i] / 100 * nb[j] / 100)) for (i, j), n in joint.items())
    assert mi_discrete(a, b, 2) == pytest.approx(expected, abs=1e-12)
    assert mi_discrete(a, b, 2) == pytest.approx(0.12451124978365313, abs=1e-12)
    # Three bins: 0 and 1 land in the outer bins, the empty middle one changes nothing.
    assert mi_discrete(a, b, 3) == pytest.approx(expected, abs=1e-12)


def test_bias_formulas_in_bits():
    # BIAS_A at the paper's NBIN = 1024, N_D = 7.68e6: 1044481 / 1.536e7 nats.
    assert bias_a(1024, 7.68e6) == pytest.approx(1044481 / 1.536e7 / math.log(2), rel=1e-12)
    assert bias_a(1024, 7.68e6) == pytest.approx(0.098103, abs=1e-6)
    # BIAS_HG with 50 occupied joint cells and 10 + 8 occupied marginal bins, N = 1000.
    assert bias_hg(50, 10, 8, 1000) == pytest.approx((50 - 20 - 16 + 1) / 2000 / math.log(2), rel=1e-12)
    # With every bin occupied the two coincide (the printed formulas are consistent).
    assert bias_hg(64 * 64, 64, 64, 5000) == pytest.approx(bias_a(64, 5000), rel=1e-12)


def test_constant_signal_has_no_information():
    x, _ = gaussian_pair(0.0, n=1000)
    r = mutual_information(x, np.full(1000, 0.25))
    assert r.mi_discrete == (0.0, 0.0)
    assert r.bits == 0.0 and r.b == 0.0 and math.isnan(r.b_raw)


def test_scaled_nbins_rule():
    assert scaled_nbins((512, 1024), 7_680_000) == (512, 1024)   # the paper's N_D: 1024^2 <= N/2
    assert scaled_nbins((512, 1024), 2 * 1024 ** 2) == (512, 1024)
    assert scaled_nbins((512, 1024), 200_000) == (158, 316)      # floor(sqrt(1e5)) = 316
    assert scaled_nbins((512, 1024), 100) == (4, 7)              # floor(sqrt(50)) = 7, round(3.5) = 4
    assert scaled_nbins((1000, 1001), 20_000) == (99, 100)       # n1 < n2 kept


def test_input_validation():
    x, y = gaussian_pair(0.5, n=1000)
    with pytest.raises(InputError, match="different shapes"):
        mutual_information(x, y[:-1])
    bad = y.copy()
    bad[3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        mutual_information(x, bad)
    bad[3] = np.inf
    with pytest.raises(InputError, match="NaN or infinite"):
        mi_discrete(bad, x, 16)
    with pytest.raises(InputError, match=f"at least {MIN_SAMPLES}"):
        mutual_information(x[:MIN_SAMPLES - 1], y[:MIN_SAMPLES - 1])
    with pytest.raises(InputError, match="non-numeric"):
        mutual_information(np.array(["a"] * 200), np.zeros(200))
    for nbins in [(1024, 512), (8, 8), (1, 4), (4.5, 8), 512, (True, 8)]:
        with pytest.raises(ParameterError):
            mutual_information(x, y, nbins=nbins)
    with pytest.raises(ParameterError):
        mi_discrete(x, y, 1)
