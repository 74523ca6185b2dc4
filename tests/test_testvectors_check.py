"""testvectors.check: hardware against the integer model (the library half of ``emdfx check``)."""

import numpy as np

import fixedpoint
from testvectors import stimuli
from testvectors.check import FIRST, check_hardware, compare


def test_compare_counts_missing_frames():
    want = {"d": np.zeros((3, 2, 2), np.int64)}
    counts, first = compare({"d": np.zeros((2, 2, 2), np.int64)}, want)
    assert counts == {"d": 4} and first == []


def test_compare_lists_the_first_mismatches_in_frame_order():
    want = {"a": np.zeros((4, 3, 3), np.int64), "b": np.zeros((4, 3, 3), np.int64)}
    got = {"a": np.zeros((4, 3, 3), np.int64), "b": np.zeros((4, 3, 3), np.int64)}
    got["b"][0, 1, 2] = 5
    got["a"][3, 0, 0] = -1
    got["a"][:2, 2, :] = 7          # 6 more, frames 0 and 1
    counts, first = compare(got, want)
    assert counts == {"a": 7, "b": 1}
    assert len(first) == min(FIRST, 8)
    assert first[0] == ("b", 0, 1, 2, 5, 0)           # frame 0, row 1 comes before row 2
    assert first[1] == ("a", 0, 2, 0, 7, 0)
    assert first[-1] == ("a", 3, 0, 0, -1, 0)


def test_pixel_emd_hardware_is_bit_exact():
    frames = stimuli.make("moving_bar", T=3, H=4, W=6).frames
    config = fixedpoint.PixelEMDConfig.default()
    result = check_hardware("pixel-emd", config, frames, stall=0.2, seed=3)
    assert result.n_out == 3 - result.hw.design.frame_delay
    assert result.mismatches == 0 and result.framing_errors == []
    ref = fixedpoint.pixel_emd(frames, config)
    for name in result.names:
        np.testing.assert_array_equal(result.want[name], getattr(ref, name)[:result.n_out])
        np.testing.assert_array_equal(result.hw.arrays[name], result.want[name])
