"""The response metrics of the ESTMD studies on hand-computed small cases."""

import math

import numpy as np
import pytest

from emdfx_base.errors import InputError, ParameterError
from studies.metrics import sqnr_db
from studies.mutual_information import mutual_information
from studies.response import (
    peak_agreement, peak_distance, peaks, region_mutual_information, region_sqnr_db, response_region)


def _frames(*spots, shape=(4, 5)):
    """One frame per spot: ``(row, col, value)`` on zeros (None: an all-zero frame)."""
    out = np.zeros((len(spots),) + shape)
    for t, s in enumerate(spots):
        if s is not None:
            out[t, s[0], s[1]] = s[2]
    return out


def test_peaks_first_maximum_and_silent_frames():
    a = _frames((1, 2, 5.0), None, (3, 4, 0.5))
    a[0, 2, 0] = 5.0          # a tie later in raster order: the first one wins
    a[2, 0, 0] = -1.0         # negative samples do not matter
    idx, responds = peaks(a)
    assert idx.tolist() == [[1, 2], [0, 0], [3, 4]]
    assert responds.tolist() == [True, False, True]


def test_peak_agreement_hand_computed():
    ref = _frames((1, 1, 1.0), (1, 1, 1.0), (1, 1, 1.0), None, None, (2, 2, 1.0))
    test = _frames((1, 1, 2.0), (2, 2, 2.0), (1, 4, 2.0), None, (0, 0, 1.0), None)
    # frame 0 same; 1 one receptor off in row and column; 2 three columns off; 3 neither responds
    # (agrees); 4 and 5 only one of them responds (disagree).
    assert peak_agreement(ref, test, warmup=0) == pytest.approx(2 / 6)
    assert peak_agreement(ref, test, tolerance=1, warmup=0) == pytest.approx(3 / 6)
    assert peak_agreement(ref, test, tolerance=3, warmup=0) == pytest.approx(4 / 6)
    assert peak_agreement(ref, test, warmup=3) == pytest.approx(1 / 3)   # frames 3, 4, 5
    assert math.isnan(peak_agreement(ref, test, warmup=6))
    assert peak_agreement(ref, ref, warmup=0) == 1.0


def test_peak_distance_in_input_pixels():
    ref = _frames((1, 1, 1.0), (1, 1, 1.0), (0, 0, 1.0), None)
    test = _frames((2, 1, 1.0), (2, 2, 1.0), None, (0, 0, 1.0))
    # Receptor sampling 2: one receptor is 2 input pixels. Frames 2 and 3: one side silent, left out.
    assert peak_distance(ref, test, subsample=2, warmup=0) == pytest.approx((2 + 2 * math.sqrt(2)) / 2)
    assert peak_distance(ref, test, subsample=2, warmup=0, norm="box") == pytest.approx(2.0)
    assert peak_distance(ref, test, subsample=2, warmup=1, norm="box") == pytest.approx(2.0)
    assert math.isnan(peak_distance(ref, test, warmup=2))


def test_response_region_hand_computed():
    ref = np.array([[[10.0, 1.0, 0.5]], [[0.0, 0.0, 0.0]], [[2.0, 0.03, 0.01]]])
    region, floor = response_region(ref, rel_floor=0.1, warmup=0)
    assert floor.tolist() == [1.0, 0.0, 0.2]
    assert region.tolist() == [[[True, False, False]], [[False, False, False]], [[True, False, False]]]
    region, floor = response_region(ref, rel_floor=0.01, warmup=1)
    assert floor.tolist() == [0.0, 0.0, 0.02]
    assert region.tolist() == [[[False] * 3], [[False] * 3], [[True, True, False]]]
    for bad in (1.0, -0.1, "0.1", True):
        with pytest.raises(ParameterError, match="rel_floor"):
            response_region(ref, rel_floor=bad)


def test_region_sqnr_counts_the_region_only():
    ref = np.array([[[4.0, 3.0, 0.0, 0.0]]])
    test = np.array([[[4.0, 2.0, 0.0, 5.0]]])     # the 5 lies outside the region
    region, _ = response_region(ref, warmup=0)
    # signal 16 + 9, noise 0 + 1 over the region: 10 log10(25)
    assert region_sqnr_db(ref, test, region) == pytest.approx(10 * math.log10(25.0))
    assert sqnr_db(ref, test) < region_sqnr_db(ref, test, region)
    assert math.isnan(region_sqnr_db(ref, test, np.zeros_like(region)))
    with pytest.raises(InputError, match="region"):
        region_sqnr_db(ref, test, region[0])


def test_region_mutual_information_on_log_values():
    rng = np.random.default_rng(1)
    ref = np.zeros((4, 30, 30))
    ref[:, 5:25, 5:25] = 10.0 ** rng.uniform(-4, 0, (4, 20, 20))   # four decades, as on real footage
    test = ref * (1 + 0.01 * rng.standard_normal(ref.shape))
    test[0, 5, 5] = 0.0                                            # one rounded to zero
    region, floor = response_region(ref, warmup=0)
    mi = region_mutual_information(ref, test, region, floor)
    # The same estimator on log2 values, raised to the lowest frame floor first (a straight reference).
    lo = floor.min()
    want = mutual_information(np.log2(np.maximum(ref[region], lo)), np.log2(np.maximum(test[region], lo)))
    assert mi.bits == pytest.approx(want.bits, rel=1e-12)
    assert mi.bits > 2.0
    # A silent integer output carries nothing; the golden output with itself the most.
    assert region_mutual_information(ref, np.zeros_like(ref), region, floor).bits == 0.0
    assert region_mutual_information(ref, ref, region, floor).bits >= mi.bits
    # Too few samples: no estimate.
    small = np.zeros_like(region)
    small[0, 5, 5:10] = True
    assert region_mutual_information(ref, test, small, floor) is None


def test_bad_arguments():
    a = np.zeros((2, 3, 3))
    with pytest.raises(InputError, match="different shapes"):
        peak_agreement(a, np.zeros((2, 3, 4)))
    with pytest.raises(InputError, match=r"\(T, H, W\)"):
        peaks(np.zeros((3, 3)))
    with pytest.raises(ParameterError, match="tolerance"):
        peak_agreement(a, a, tolerance=-1)
    with pytest.raises(ParameterError, match="subsample"):
        peak_distance(a, a, subsample=0)
    with pytest.raises(ParameterError, match="warmup"):
        peak_agreement(a, a, warmup=-1)
    with pytest.raises(InputError, match="NaN"):
        peaks(np.full((1, 2, 2), np.nan))
