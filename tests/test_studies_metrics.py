# amaranth: UnusedElaboratable=no
"""Accuracy and cost metrics on hand-computed cases."""

import math

import numpy as np
import pytest

import fixedpoint
import golden
from golden.estmd import peak_position
from fixedpoint import Format
from emdfx_base.errors import InputError, ParameterError
from studies.metrics import (
    HYSTERESIS_HISTORY_BITS, hit_rate, mask_agreement, max_abs_error_lsb, memory_bits_per_pixel,
    memory_breakdown, sqnr_db)


def test_sqnr_hand_computed():
    # signal 3^2 + 4^2 = 25, noise 0^2 + 1^2 = 1: 10 log10(25) dB.
    assert sqnr_db([3.0, 4.0], [3.0, 3.0]) == pytest.approx(13.979400086720377, abs=1e-12)
    # signal 1 + 4 + 9 = 14, noise 0.01 + 0.04 + 0 = 0.05: 10 log10(280) dB.
    ref = np.array([[1.0, -2.0, 3.0]])
    test = np.array([[1.1, -2.2, 3.0]])
    assert sqnr_db(ref, test) == pytest.approx(10 * math.log10(14 / 0.05), abs=1e-9)


def test_sqnr_edge_cases():
    assert sqnr_db([1.0, 2.0], [1.0, 2.0]) == math.inf
    assert sqnr_db(np.zeros(4), np.zeros(4)) == math.inf       # no noise, even without signal
    assert sqnr_db(np.zeros(4), [0, 0, 1e-9, 0]) == -math.inf  # no signal, some noise
    with pytest.raises(InputError, match="different shapes"):
        sqnr_db(np.zeros(3), np.zeros(4))
    with pytest.raises(InputError, match="NaN"):
        sqnr_db([1.0, np.nan], [1.0, 1.0])
    with pytest.raises(InputError, match="empty"):
        sqnr_db([], [])


def test_max_abs_error_in_lsbs():
    fmt = Format(False, 1, 2)  # LSB 0.25
    assert max_abs_error_lsb([0.0, 0.5, 1.0], [0.25, 0.5, 0.5], fmt) == pytest.approx(2.0)
    assert max_abs_error_lsb([0.0, 0.5], [0.25, 0.5], 0.125) == pytest.approx(2.0)
    # Stage gain: the word holds value * 2**2, so one LSB is 2**-(4 + 2) golden units.
    assert max_abs_error_lsb([0.0], [2.0 ** -5], Format(False, 0, 4, gain=2)) == pytest.approx(2.0)
    assert max_abs_error_lsb([1.0, 2.0], [1.0, 2.0], fmt) == 0.0
    for bad in (0.0, -1.0, "lsb", None, math.inf):
        with pytest.raises(ParameterError):
            max_abs_error_lsb([0.0], [0.0], bad)


def test_mask_agreement():
    int_mask = np.array([[1, 0], [1, 1]], dtype=np.int64)
    float_mask = np.ones((2, 2))
    assert mask_agreement(float_mask, int_mask) == 0.75
    assert mask_agreement(int_mask, int_mask) == 1.0
    with pytest.raises(InputError):
        mask_agreement(np.ones(3), np.ones(4))


def _frame_with_peak(y, x, shape=(10, 12), value=1.0):
    f = np.zeros(shape)
    f[y, x] = value
    f[0, 0] = value * 0.1  # a smaller response elsewhere
    return f


def test_hit_rate_hand_computed():
    track = np.array([[5.0, 5.0]] * 7)
    frames = [
        _frame_with_peak(9, 9),   # t=0: warm-up, ignored (it would miss)
        _frame_with_peak(5, 5),   # t=1: on target, hit
        _frame_with_peak(5, 8),   # t=2: distance exactly 3, hit (radius inclusive)
        _frame_with_peak(7, 8),   # t=3: distance sqrt(4 + 9) = 3.6, miss
        np.zeros((10, 12)),       # t=4: no response at all, miss
        _frame_with_peak(9, 9),   # t=5: track NaN below, not scored
        _frame_with_peak(6, 7),   # t=6: distance sqrt(1 + 4) = 2.24, hit
    ]
    track[5] = np.nan
    out = np.stack(frames)
    assert hit_rate(out, track, radius=3, warmup=1) == pytest.approx(3 / 5)
    assert hit_rate(out, track, radius=3.7, warmup=1) == pytest.approx(4 / 5)
    assert hit_rate(out, track, radius=3, warmup=0) == pytest.approx(3 / 6)
    # Same peak as golden.estmd.peak_position.
    assert peak_position(out[6]) == (6, 7)
    # No frame scored.
    assert math.isnan(hit_rate(out, track, warmup=7))


def test_hit_rate_subsampled_receptors():
    # Receptor (2, 3) of 2x2 blocks covers input pixels 4..5 x 6..7: centre (4.5, 6.5).
    out = np.stack([_frame_with_peak(2, 3, shape=(5, 6))] * 2)
    track = np.array([[4.5, 6.5], [4.5, 9.5]])
    assert hit_rate(out, track, radius=0.0, warmup=0, subsample=2) == pytest.approx(0.5)
    assert hit_rate(out, track, radius=3.0, warmup=0, subsample=2) == pytest.approx(1.0)


def test_hit_rate_validation():
    out = np.zeros((3, 4, 4))
    with pytest.raises(InputError):
        hit_rate(out, np.zeros((2, 2)))
    with pytest.raises(InputError):
        hit_rate(np.zeros((4, 4)), np.zeros((4, 2)))
    with pytest.raises(ParameterError):
        hit_rate(out, np.zeros((3, 2)), warmup=-1)
    with pytest.raises(ParameterError):
        hit_rate(out, np.zeros((3, 2)), subsample=0)
    with pytest.raises(ParameterError):
        hit_rate(out, np.zeros((3, 2)), radius=-1)


@pytest.mark.parametrize("neighborhood, hyst", [(26, 3), (18, 1), (8, 0)])
def test_memory_pixel_emd_fir(neighborhood, hyst):
    params = golden.PixelEMDParams(neighborhood=neighborhood, h_len=5, g_len=10, g_delay=1)
    cfg = fixedpoint.PixelEMDConfig(params)
    # 8 (previous pixel) + hysteresis + max(5, 1 + 10) - 1 = 10 mask bits.
    assert HYSTERESIS_HISTORY_BITS[neighborhood] == hyst
    assert memory_breakdown(cfg) == {"previous_pixel": 8, "hysteresis": hyst, "mask_history": 10}
    assert memory_bits_per_pixel(cfg) == 8 + hyst + 10


def test_memory_pixel_emd_fir_long_direct_arm():
    params = golden.PixelEMDParams(h_len=14, g_len=6, g_delay=2, neighborhood=18)
    cfg = fixedpoint.PixelEMDConfig(params)
    assert memory_bits_per_pixel(cfg) == 8 + 1 + (14 - 1)  # max(14, 2 + 6) - 1 = 13


def test_memory_pixel_emd_recursive():
    params = golden.PixelEMDParams(filters="recursive", neighborhood=26)
    cfg = fixedpoint.PixelEMDConfig(params).replace_format("lp_state", int_bits=1, frac_bits=20)
    # 8 + 3 + three 21-bit state words.
    assert memory_bits_per_pixel(cfg) == 8 + 3 + 3 * 21
    assert memory_bits_per_pixel(cfg.replace_format("lp_state", frac_bits=12)) == 8 + 3 + 3 * 13


@pytest.mark.parametrize("polarity, lobula_words", [("dark", 1), ("light", 1), ("both", 2)])
def test_memory_estmd(polarity, lobula_words):
    cfg = fixedpoint.ESTMDConfig(golden.ESTMDParams(polarity=polarity))
    cfg = cfg.replace_format("adapt_state", int_bits=8, frac_bits=16)    # 24 bits
    cfg = cfg.replace_format("lamina_state", int_bits=1, frac_bits=24)   # 25 bits
    cfg = cfg.replace_format("fdsr_state", int_bits=1, frac_bits=20)     # 21 bits
    cfg = cfg.replace_format("lobula_state", int_bits=1, frac_bits=18)   # 19 bits
    assert memory_breakdown(cfg) == {"adapt_state": 24, "lamina_state": 50, "fdsr_state": 42,
                                     "lobula_state": 19 * lobula_words}
    assert memory_bits_per_pixel(cfg) == 24 + 50 + 42 + 19 * lobula_words


@pytest.mark.parametrize("pipeline, overrides, narrow", [
    ("pixel-emd", {"neighborhood": 26}, None), ("pixel-emd", {"neighborhood": 8, "h_len": 14}, None),
    ("pixel-emd", {"filters": "recursive", "neighborhood": 18}, ("lp_state", 11)),
    ("estmd", {"polarity": "dark"}, None), ("estmd", {"polarity": "both"}, ("fdsr_state", 13)),
])
def test_memory_is_what_the_hardware_stores(pipeline, overrides, narrow):
    # The study's cost and the designs' frame stores are one number: the bits per pixel of every
    # frame-store word of an elaborated-size design.
    from hdl import ESTMD, PixelEMD
    if pipeline == "pixel-emd":
        cfg, design = fixedpoint.PixelEMDConfig(golden.PixelEMDParams(**overrides)), PixelEMD
    else:
        cfg, design = fixedpoint.ESTMDConfig(golden.ESTMDParams(**overrides)), ESTMD
    if narrow:
        cfg = cfg.replace_format(narrow[0], frac_bits=narrow[1])
    d = design(cfg, 8, 4)
    assert memory_bits_per_pixel(cfg) == sum(d.store_bits.values())
    if pipeline == "pixel-emd":
        assert HYSTERESIS_HISTORY_BITS[cfg.params.neighborhood] + 8 == d.store_bits["pixel_store"]


def test_memory_rejects_other_objects():
    with pytest.raises(ParameterError):
        memory_bits_per_pixel(golden.PixelEMDParams())
