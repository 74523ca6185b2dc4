"""studies/score.py: hit rate, distances and lag against hand-computed cases."""

import math

import numpy as np
import pytest

from emdfx_base.errors import InputError, ParameterError
from studies import score


def _line(T, start=(20.0, 5.0), v=(0.0, 1.5)):
    t = np.arange(T, dtype=np.float64)[:, None]
    return np.asarray(start) + np.asarray(v) * t


def test_hit_rate_and_distances_hand_computed():
    truth = np.full((6, 2), 10.0)
    truth[1] = np.nan                                  # unknown target: not scored
    peaks = np.array([[10, 10],                        # t0: warm-up, not scored
                      [0, 0],                          # t1: no truth
                      [13, 14],                        # t2: (3, 4): euclid 5, box 4
                      [10, 16],                        # t3: (0, 6): 6 and 6
                      [np.nan, np.nan],                # t4: no peak: a miss, no distance
                      [11, 10]], dtype=np.float64)     # t5: 1 and 1
    s = score.score(peaks, truth, radius=4.5, norm="box", warmup=1)
    assert (s["scored"], s["hits"], s["no_peak"]) == (4, 2, 1)
    assert s["hit_rate"] == pytest.approx(2 / 4)
    assert s["mean_distance"] == pytest.approx((4 + 6 + 1) / 3)
    assert s["median_distance"] == pytest.approx(4.0)
    e = score.score(peaks, truth, radius=4.5, norm="euclidean", warmup=1)
    assert e["hit_rate"] == pytest.approx(1 / 4)       # only t5: 5 > 4.5
    assert e["mean_distance"] == pytest.approx((5 + 6 + 1) / 3) and e["median_distance"] == pytest.approx(5.0)
    # the radius is inclusive; the defaults are the real clips' rule (6 px box, warm-up 10)
    assert score.score(peaks, truth, radius=6, warmup=1)["hit_rate"] == pytest.approx(3 / 4)
    assert (score.DEFAULT_RADIUS, score.DEFAULT_NORM, score.DEFAULT_WARMUP) == (6.0, "box", 10)
    # select: only t2 and t3
    sel = np.array([0, 0, 1, 1, 0, 0], dtype=bool)
    s = score.score(peaks, truth, radius=4.5, warmup=1, select=sel)
    assert (s["scored"], s["hits"]) == (2, 1)
    np.testing.assert_allclose(s["distance"], [0, np.nan, 4, 6, np.nan, 1])


def test_a_peak_d_px_away():
    truth = _line(30)
    for d in (0.0, 2.5, 6.0, 6.5):
        s = score.score(truth + [0.0, d], truth, warmup=0)
        assert s["mean_distance"] == pytest.approx(d) and s["median_distance"] == pytest.approx(d)
        assert s["hit_rate"] == (1.0 if d <= 6 else 0.0)


def test_nothing_scored_is_nan():
    truth = np.full((5, 2), np.nan)
    s = score.score(np.zeros((5, 2)), truth, warmup=0)
    assert math.isnan(s["hit_rate"]) and s["scored"] == 0 and math.isnan(s["median_distance"])


@pytest.mark.parametrize("delay", [2.0, 0.5, -1.0, 0.0])
def test_lag_of_a_delayed_peak(delay):
    truth = _line(60)
    peaks = _line(60, start=(20.0, 5.0 - 1.5 * delay))     # where the target was `delay` frames ago
    lag, n = score.track_lag(peaks, truth, warmup=0)
    assert lag == pytest.approx(delay, abs=1e-9)
    assert n == 60 - 2 * 10                                # frames with the truth known over +-10 frames


def test_lag_ignores_far_peaks_and_frames_without_peaks():
    truth = _line(60)
    peaks = np.roll(truth, 2, axis=0)                      # peak[t] = truth[t - 2]
    peaks[30] = [200.0, 200.0]                             # a peak on clutter far away
    peaks[31] = np.nan
    lag, n = score.track_lag(peaks, truth, warmup=0)
    assert lag == pytest.approx(2.0) and n == 60 - 2 * 10 - 2


def test_lag_with_no_usable_frame_is_nan():
    truth = _line(15)
    lag, n = score.track_lag(truth, truth, warmup=0)       # 15 frames: none has +-10 frames of truth
    assert math.isnan(lag) and n == 0


def test_validation():
    with pytest.raises(InputError, match="peaks must have shape"):
        score.score(np.zeros(3), np.zeros((3, 2)))
    with pytest.raises(InputError, match="track must have"):
        score.score(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(ParameterError, match="norm"):
        score.score(np.zeros((3, 2)), np.zeros((3, 2)), norm="manhattan")
    with pytest.raises(ParameterError, match="warmup"):
        score.score(np.zeros((3, 2)), np.zeros((3, 2)), warmup=-1)
    with pytest.raises(ParameterError, match="max_lag"):
        score.track_lag(np.zeros((3, 2)), np.zeros((3, 2)), max_lag=0)
