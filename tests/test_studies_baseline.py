"""studies/baseline.py: the frame-difference detector on hand-made clips and a moving blob."""

import numpy as np
import pytest

from emdfx_base.errors import ParameterError
from studies import baseline, score
from testvectors import stimuli


def test_one_changed_pixel_hand_computed():
    clip = np.full((4, 8, 10), 100, np.uint8)
    clip[2, 5, 7] = 160                      # changes in frame 2, changes back in frame 3
    peaks = baseline.frame_difference_peaks(clip, 1)
    assert np.isnan(peaks[0]).all()          # no previous frame
    assert np.isnan(peaks[1]).all()          # nothing changed: no peak
    assert peaks[2].tolist() == [5, 7] and peaks[3].tolist() == [5, 7]
    # 2x2 blocks: the change is in block (2, 3), reported at its centre (4.5, 6.5)
    assert baseline.frame_difference_peaks(clip, 2)[2].tolist() == [4.5, 6.5]


def test_block_average_before_the_difference():
    clip = np.zeros((2, 4, 4), np.uint8)
    clip[1, 0, 0] = 200                      # block (0, 0): mean change 50
    clip[1, 2:4, 2:4] = 60                   # block (1, 1): mean change 60, no pixel as large as 200
    assert baseline.frame_difference_peaks(clip, 2)[1].tolist() == [2.5, 2.5]
    assert baseline.frame_difference_peaks(clip, 1)[1].tolist() == [0, 0]


def test_moving_blob_on_a_static_background_is_found():
    stim = stimuli.small_target(T=20, H=24, W=40, size=3, background="uniform")
    for block in (1, 2, 3):
        peaks = baseline.frame_difference_peaks(stim.frames, block)
        s = score.score(peaks, stim.track, radius=3, norm="box", warmup=1)
        assert s["hit_rate"] == 1.0, block


def test_chunks_give_the_whole_clip():
    clip = stimuli.small_target(T=13, H=16, W=24).frames
    whole = baseline.frame_difference_peaks(clip, 2)
    fd = baseline.FrameDifference(2)
    parts = np.concatenate([fd.process(clip[a:b]) for a, b in ((0, 1), (1, 6), (6, 13))])
    np.testing.assert_array_equal(parts, whole)


def test_bad_block():
    with pytest.raises(ParameterError, match="block"):
        baseline.FrameDifference(0)
