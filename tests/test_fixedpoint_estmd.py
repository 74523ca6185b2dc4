"""Tests of the bit-exact integer ESTMD (fixedpoint/estmd.py, docs/integer-model.md).

1. Hand-computed cases per stage, with the integers written out and derived in comments.
2. Bit-for-bit equality with the plain-numpy reference tests/int_reference_estmd.py on random
   clips and random valid configs.
3. Accuracy against the float golden model on the synthetic stimuli (SQNR, detection, widening).
4. Refusals, and the config checks the kernel relies on (62-bit intermediates, table, address).
"""

import dataclasses
import math

import numpy as np
import pytest

import golden
from emdfx_base.errors import InputError, ParameterError
from golden.estmd import lateral_inhibition as golden_li
from studies.metrics import hit_rate as metrics_hit_rate
from golden.estmd import peak_position
from fixedpoint import ESTMDConfig, Format, IntResult, estmd
from fixedpoint.config import _gaussian_kernel, _weights_summing_to
from fixedpoint.estmd import (
    COUNTERS, fdsr_step, format_code, lateral_inhibition, lipetz_divide, lobula, lp_update, retina_blur,
)
from fixedpoint.estmd import _lipetz_divide_row
from fixedpoint.formats import OVERFLOWS, ROUNDINGS
from testvectors import stimuli

from .int_reference_estmd import reference_estmd

GREY = 1.0 / 255.0


def sqnr(ref, x):
    """``10 log10(sum ref^2 / sum (ref - x)^2)`` in dB (inf when equal)."""
    err = float(np.sum((ref - x) ** 2))
    return math.inf if err == 0.0 else 10.0 * math.log10(float(np.sum(ref ** 2)) / err)


def hit_rate(output, track, warmup=10, tol=3.0):
    """Fraction of frames after ``warmup`` whose output peak is within ``tol`` px of the target."""
    hits = [math.hypot(*(np.array(peak_position(output[t])) - track[t])) <= tol
            for t in range(warmup, output.shape[0])]
    return float(np.mean(hits))


def simple_config(**formats):
    """blur_size 1 (weight 2**16, so I = R) on grey-level words without fraction bits."""
    params = golden.ESTMDParams(blur_size=1, **formats.pop("params", {}))
    base = {"retina": Format(False, 8, 0, unit=GREY), "adapt_state": Format(False, 8, 0, unit=GREY)}
    base.update(formats)
    return ESTMDConfig(params, base)


# --- 1. hand-computed stages --------------------------------------------------------------------


def test_gauss_weights_by_hand_and_exact_sums():
    # 3x3, sigma 1: g(0) = 1, g(1) = e^-1/2 = 0.606531, g(sqrt 2) = e^-1 = 0.367879; sum 4.897640.
    # corner 0.367879 / 4.897640 * 65536 = 4922.6 -> 4923, edge 0.606531 / 4.897640 * 65536 =
    # 8116.1 -> 8116, centre 65536 - 4 * 4923 - 4 * 8116 = 13380.
    w = ESTMDConfig.default().gauss_weights
    np.testing.assert_array_equal(w, [[4923, 8116, 4923], [8116, 13380, 8116], [4923, 8116, 4923]])
    for size, sigma in [(1, 1.0), (3, 1.0), (3, 0.6), (5, 1.5), (7, 3.0)]:
        for bits in (6, 8, 12, 16, 20):
            words = _weights_summing_to(_gaussian_kernel(size, sigma), bits)
            assert int(words.sum()) == 1 << bits
            np.testing.assert_array_equal(words, words[::-1])
            np.testing.assert_array_equal(words, words.T)


def test_uniform_clip_gives_p_shifted_inside_and_partial_sums_at_the_border():
    frames = np.full((2, 5, 5), 100, np.uint8)
    r = estmd(frames)  # retina u8.6: I = p << 6 where the whole 3x3 window is inside
    I = r.retina[1]
    np.testing.assert_array_equal(I[1:4, 1:4], np.full((3, 3), 100 << 6))
    # corner: weights inside 13380 + 2 * 8116 + 4923 = 34535; 100 * 34535 / 2**10 = 3372.56 -> 3373
    assert I[0, 0] == I[0, 4] == I[4, 0] == I[4, 4] == 3373
    # edge: two rows inside, 2 * 8116 + 13380 + 2 * 4923 + 8116 = 47574; 4757400 / 2**10 = 4645.9 -> 4646
    assert I[0, 2] == I[2, 0] == I[4, 2] == I[2, 4] == 4646
    # blur_size 1: I = p << 6 everywhere.
    cfg = ESTMDConfig.default(golden.ESTMDParams(blur_size=1))
    np.testing.assert_array_equal(estmd(frames, cfg).retina, np.full((2, 5, 5), 100 << 6))


def test_receptor_sampling_sums_blocks_and_drops_partial_ones():
    # 3 x 5 pixels, k = 2: one row of two blocks; row 2 and column 4 are dropped.
    frames = np.zeros((2, 3, 5), np.uint8)
    frames[:, :2, :4] = [[1, 2, 3, 4], [5, 6, 7, 8]]
    frames[:, 2, :] = 200
    frames[:, :, 4] = 200
    cfg = ESTMDConfig.default(golden.ESTMDParams(subsample=2, blur_size=1))
    r = estmd(frames, cfg)
    assert r.retina.shape == (2, 1, 2)
    # R = 1 + 2 + 5 + 6 = 14 and 3 + 4 + 7 + 8 = 22; retina u10.6: I = R << 6.
    np.testing.assert_array_equal(r.retina[0], [[14 << 6, 22 << 6]])
    # unit 1/(255 * 4): the float view is the block mean / 255.
    np.testing.assert_allclose(r.to_float().retina[0], [[3.5 / 255, 5.5 / 255]], rtol=1e-15)


def test_lipetz_divide_by_hand():
    assert lipetz_divide(3, 1, 4) == 12      # 3 * 16 / 4 = 12 exactly
    assert lipetz_divide(1, 2, 4) == 5       # 16 / 3 = 5.33 -> floor 5
    assert lipetz_divide(2, 1, 4) == 10      # 32 / 3 = 10.67 -> floor 10 (not rounded up)
    assert lipetz_divide(0, 0, 4) == 8       # 0/0 -> one half = 2**3
    assert lipetz_divide(0, 7, 4) == 0
    assert lipetz_divide(5, 0, 4) == 16      # Lu = 0: P = 1 = 2**4, the (scale + 1)-th bit
    assert lipetz_divide(9, 9, 19) == 1 << 18
    assert lipetz_divide(1, (1 << 19) - 1, 19) == 1  # 2**19 / 2**19
    assert lipetz_divide(1, 1 << 19, 19) == 0


def test_lipetz_divide_row_equals_floor_division():
    rng = np.random.default_rng(5)
    for scale in (1, 4, 19, 30):
        iu = rng.integers(0, 1 << 18, 300)
        lu = rng.integers(0, 1 << 18, 300)
        iu[:20] = 0
        lu[10:30] = 0  # 0/0 at 10..19, Lu = 0 at 20..29
        q, rem, den = (np.empty(300, np.int64) for _ in range(3))
        _lipetz_divide_row(iu, lu, scale, q, rem, den)
        d = iu + lu
        expect = np.where(d == 0, 1 << (scale - 1), (iu << scale) // np.maximum(d, 1))
        np.testing.assert_array_equal(q, expect)
        assert [lipetz_divide(int(a), int(b), scale) for a, b in zip(iu[:40], lu[:40])] == list(expect[:40])


def test_photoreceptor_is_one_half_on_black_and_on_the_first_frame():
    # Black: I = L = 0, table[0] = 0, 0/0 -> 2**18. First frame: L = I, so Iu = Lu -> 2**18.
    black = np.zeros((3, 4, 5), np.uint8)
    np.testing.assert_array_equal(estmd(black).photoreceptor, np.full((3, 4, 5), 1 << 18))
    clip = np.random.default_rng(2).integers(0, 256, (2, 4, 5), dtype=np.uint8)
    np.testing.assert_array_equal(estmd(clip).photoreceptor[0], np.full((4, 5), 1 << 18))


@pytest.mark.parametrize("rounding,expect", [
    # a = 1 at scale 2 (0.25). Steps from z towards x: a (x - z) / 4 =
    #   (0 -> 6) 1.5 (tie), (0 -> 10) 2.5 (tie), (0 -> 7) 1.75, (10 -> 0) -2.5 (tie), (0 -> 5) 1.25
    ("floor", [1, 2, 1, 10 - 3, 1]),
    ("half_up", [2, 3, 2, 10 - 2, 1]),     # ties toward +inf: 1.5 -> 2, 2.5 -> 3, -2.5 -> -2
    ("half_even", [2, 2, 2, 10 - 2, 1]),   # ties to even: 1.5 -> 2, 2.5 -> 2, -2.5 -> -2
])
def test_lp_step_with_each_rounding(rounding, expect):
    Z = format_code(Format(True, 8, 0, rounding=rounding))
    got = [int(lp_update(z, x, 1, 2, Z)[0]) for z, x in [(0, 6), (0, 10), (0, 7), (10, 0), (0, 5)]]
    assert got == expect
    assert not any(lp_update(z, x, 1, 2, Z)[1] for z, x in [(0, 6), (10, 0)])


def test_adapt_lowpass_in_the_pipeline_by_hand():
    # alpha u1.2; tau_adapt = (1000/30) / ln 2 makes alpha(tau_adapt) = 0.5 -> word 2. blur_size 1,
    # retina u8.0 (I = p), adapt_state u8.2: x' = I << 2.
    # frame 0: L = x' = 0.  frame 1 (p = 100, 10, 1): L = 0 + rs(2 * (400, 40, 4), 2) = 200, 20, 2.
    # frame 2 (same p): L = 200 + rs(2 * 200, 2) = 300, 20 + rs(2 * 20, 2) = 30, 2 + rs(2 * 2, 2) = 3.
    # frame 3 (same p): 300 + rs(2 * 100, 2) = 350, 30 + rs(20, 2) = 35, 3 + rs(2, 2) = 3 + 1 (0.5 up).
    cfg = simple_config(params={"tau_adapt": (1000.0 / 30.0) / math.log(2.0)},
                        alpha=Format(False, 1, 2), adapt_state=Format(False, 8, 2, unit=GREY))
    assert cfg.alphas["a_adapt"] == 2
    frames = np.zeros((4, 1, 3), np.uint8)
    frames[1:] = [100, 10, 1]
    r = estmd(frames, cfg)
    np.testing.assert_array_equal(r.retina[:, 0], [[0, 0, 0], [100, 10, 1], [100, 10, 1], [100, 10, 1]])
    np.testing.assert_array_equal(r.adapt[:, 0], [[0, 0, 0], [200, 20, 2], [300, 30, 3], [350, 35, 4]])


def test_fdsr_comparator_chooses_fast_or_slow():
    # lmc, fdsr_state at scale 4 (v' = v); alpha scale 2: a_fast = 3 (0.75), a_slow = 1 (0.25);
    # abar = 1 at scale 2 (0.25), fdsr at scale 2 + 4 = 6 so f = abar * d exactly.
    FL = format_code(Format(True, 3, 4))
    FS = format_code(Format(False, 3, 4))
    FF = format_code(Format(False, 3, 6))
    step = lambda v, first, s: tuple(int(u) for u in fdsr_step(v, first, s, 3, 1, 2, 1, 2, FL, FS, FF))
    assert step(16, True, 0) == (0, 16, 0, 0)        # frame 0: S = v, f = 0
    # rising, d = 48 - 16 = 32 > 0: fast, S = 16 + 3 * 32 / 4 = 40, f = 1 * 32 (0.5 = 0.25 * 2.0)
    assert step(48, False, 16) == (32, 40, 0, 0)
    # falling, d = 0 - 40: slow, S = 40 - 40 / 4 = 30, f = 0
    assert step(0, False, 40) == (0, 30, 0, 0)
    # equal, d = 0: slow (d > 0 is strict), S unchanged, f = 0
    assert step(30, False, 30) == (0, 30, 0, 0)
    # rising by one LSB: fast, S = 30 + rs(3, 2) = 30 + 1 (0.75 half_up), f = 1
    assert step(31, False, 30) == (1, 31, 0, 0)


def _li(f, FF=None, FLI=None):
    FF = FF or format_code(Format(False, 16, 0))
    FLI = FLI or format_code(Format(False, 16, 0))
    g = np.empty_like(f)
    n = lateral_inhibition(f, 1, 2, -1, FF, FLI, g)
    return g, n


def test_lateral_inhibition_on_impulses():
    f = np.zeros((9, 9), np.int64)
    f[4, 4] = 10
    g, n = _li(f)
    # one impulse: 2f at the centre; its outer ring sees -f and is clipped to 0; inner ring 0
    expect = np.zeros((9, 9), np.int64)
    expect[4, 4] = 20
    np.testing.assert_array_equal(g, expect)
    assert n == 0
    # a second impulse B = 8 on A's outer ring (two columns right): each inhibits the other.
    f[4, 6] = 8
    g, _ = _li(f)
    assert g[4, 4] == 2 * 10 - 8 == 12
    assert g[4, 6] == 2 * 8 - 10 == 6
    assert g[4, 5] == 0                                   # inner ring of both: weight 0, and f = 0
    assert np.count_nonzero(g) == 2
    # an inner neighbour does not inhibit: B = 8 one column right.
    f[4, 6] = 0
    f[4, 5] = 8
    g, _ = _li(f)
    assert (g[4, 4], g[4, 5]) == (20, 16)
    # zero padding: an impulse in the corner keeps 2f, nothing wraps round.
    f = np.zeros((6, 7), np.int64)
    f[0, 0] = 7
    g, _ = _li(f)
    assert g[0, 0] == 14 and np.count_nonzero(g) == 1


def test_scaled_lateral_inhibition_by_hand():
    # s = 2: the kernel is 10x10, anchored at 4: the centre block of (y, x) is rows y..y+1, cols
    # x..x+1; the outer blocks start 4 cells up/left (rows y-4..y-3) and end 5 down/right.
    FF = format_code(Format(False, 16, 0))
    f = np.zeros((16, 16), np.int64)
    f[8, 8] = 10
    g = np.empty_like(f)
    assert lateral_inhibition(f, 2, 2, -1, FF, FF, g) == 0
    # the impulse lies in the centre block of (7..8, 7..8): 2 * 10 each; elsewhere ring or 0
    expect = np.zeros((16, 16), np.int64)
    expect[7:9, 7:9] = 20
    np.testing.assert_array_equal(g, expect)
    # a second impulse of 8 in the outer ring of (8, 8) (4 columns right: block column +2)
    f[8, 12] = 8
    lateral_inhibition(f, 2, 2, -1, FF, FF, g)
    # column offsets of the blocks: -4..-3 outer, -2..-1 zero, 0..1 centre, 2..3 zero, 4..5 outer
    assert g[8, 8] == 2 * 10 - 8                  # 8 at +4: outer
    assert g[8, 7] == 2 * 10 - 8                  # 8 at +5: outer (the even kernel reaches one further right)
    assert g[8, 11] == 2 * 8 - 10                 # 10 at -3: outer
    assert g[8, 12] == 2 * 8 - 10                 # 10 at -4: outer
    assert g[8, 13] == 0                          # 8 at -1 (zero ring), 10 at -5: outside; centre empty
    # a 2x2 target filling the centre block of (3, 3): 2 * (5 + 6 + 7 + 8), the corner (0, 0) pads
    f = np.zeros((12, 12), np.int64)
    f[3:5, 3:5] = [[5, 6], [7, 8]]
    lateral_inhibition(f, 2, 2, -1, FF, FF, g := np.empty_like(f))
    assert g[3, 3] == 52 and g[0, 0] == 0
    # equal to golden's float kernel on random words (exact: small integers)
    rng = np.random.default_rng(9)
    for s in (2, 3, 4):
        f = rng.integers(0, 50, (5 * s + 2, 5 * s + 5)).astype(np.int64)
        f[rng.random(f.shape) < 0.6] = 0
        g = np.empty_like(f)
        lateral_inhibition(f, s, 2, -1, FF, FF, g)
        np.testing.assert_array_equal(g, golden_li(f.astype(np.float64), s).astype(np.int64))


def test_lateral_inhibition_requantises_and_counts():
    # li two bits coarser than fdsr, half_up: 2 * 5 = 10 -> 10 / 4 = 2.5 -> 3; li u0.1 holds 0..1,
    # so 3 saturates to 1 and counts once.
    f = np.zeros((5, 5), np.int64)
    f[2, 2] = 5
    g, n = _li(f, format_code(Format(False, 8, 2)), format_code(Format(False, 1, 0)))
    assert g[2, 2] == 1 and n == 1
    g, n = _li(f, format_code(Format(False, 8, 2)), format_code(Format(False, 2, 0)))
    assert g[2, 2] == 3 and n == 0


@pytest.mark.parametrize("polarity,expect", [
    # a_lobula = 2 at scale 2 (0.5), half_up; li, lobula_state at scale 0, output at scale 0 (exact).
    # frame 0: D = g. frame 1: D = D + rs(2 (g - D), 2).
    #   dark:  D_off = (0, 8, 2) -> (0 + 2.5 -> 3, 8 - 4, 2 + 1) = (3, 4, 3); out = g_on * D_off
    #   light: D_on  = (4, 0, 2) -> (4 + 1, 0 + 1.5 -> 2, 2 - 1) = (5, 2, 1); out = g_off * D_on
    ("dark", [[0, 0, 4], [6 * 3, 3 * 4, 0 * 3]]),
    ("light", [[0, 0, 4], [5 * 5, 0 * 2, 4 * 1]]),
    ("both", [[0, 0, 8], [18 + 25, 12 + 0, 0 + 4]]),
])
def test_lobula_per_polarity(polarity, expect):
    g_on = np.array([[[4, 0, 2]], [[6, 3, 0]]], np.int64)
    g_off = np.array([[[0, 8, 2]], [[5, 0, 4]]], np.int64)
    FLI = format_code(Format(False, 8, 0))
    FD = format_code(Format(False, 8, 0))
    FO = format_code(Format(False, 16, 0))
    code = {"dark": 0, "light": 1, "both": 2}[polarity]
    D_on, D_off = np.zeros((1, 3), np.int64), np.zeros((1, 3), np.int64)
    out = np.empty((2, 1, 3), np.int64)
    for t in range(2):
        assert lobula(g_on[t], g_off[t], t == 0, code, 2, 2, FLI, FD, FO, D_on, D_off, out[t]) == (0, 0)
    np.testing.assert_array_equal(out[:, 0], expect)


@pytest.mark.parametrize("overflow,expect_p", [
    # address u7.0 (a 128-entry table). Frame 0 is black, and a_adapt quantises to 0 in alpha u1.2
    # (0.0435 * 4 = 0.17), so L stays 0 and Lu = table[0] = 0 for ever. Frames 1-2, p = (0, 10, 128):
    #   saturate: addresses (0, 10, 127) -> P = (0/0 -> 1/2, 1, 1) = (2**18, 2**19, 2**19)
    #   wrap:     addresses (0, 10, 128 & 127 = 0) -> P = (1/2, 1, 0/0 -> 1/2)
    ("saturate", [1 << 18, 1 << 19, 1 << 19]),
    ("wrap", [1 << 18, 1 << 19, 1 << 18]),
])
def test_overflow_in_both_modes_is_counted(overflow, expect_p):
    cfg = simple_config(alpha=Format(False, 1, 2),
                        pow_addr=Format(False, 7, 0, overflow=overflow, unit=GREY))
    assert cfg.alphas["a_adapt"] == 0 and len(cfg.power_table) == 128
    frames = np.zeros((3, 1, 3), np.uint8)
    frames[1:] = [0, 10, 128]
    r = estmd(frames, cfg)
    np.testing.assert_array_equal(r.photoreceptor[0, 0], [1 << 18] * 3)
    np.testing.assert_array_equal(r.photoreceptor[1:, 0], [expect_p, expect_p])
    # one I address (the 128) per frame for two frames; L (= 0) never overflows
    assert r.overflow["pow_addr"] == 2
    assert sum(r.overflow.values()) == 2
    word = "saturated" if overflow == "saturate" else "wrapped"
    assert r.overflow_report() == f"pow_addr: 2 samples {word} (u7.0 half_up {overflow})"


def test_result_names_formats_and_float_view():
    clip = np.random.default_rng(3).integers(0, 256, (4, 6, 7), dtype=np.uint8)
    cfg = ESTMDConfig.default()
    r = estmd(clip, cfg)
    assert isinstance(r, IntResult)
    assert set(golden.ESTMDResult.FIELDS) <= set(r.names)
    assert {"retina", "adapt"} <= set(r.names)
    assert tuple(r.overflow) == COUNTERS
    expect = {"retina": "retina", "adapt": "adapt_state", "photoreceptor": "photoreceptor", "lmc": "lmc",
              "f_on": "fdsr", "f_off": "fdsr", "li_on": "li", "li_off": "li", "output": "output"}
    for name, stage in expect.items():
        a = getattr(r, name)
        assert a.dtype == (np.int64 if name == "output" else np.int32) and a.shape == clip.shape
        assert r.formats[name] == cfg.formats[stage]
    # the float view divides scale, gain (FDSR gain 16 at 30 fps) and unit out
    f = r.to_float()
    g = ESTMDConfig.fdsr_gain(cfg.params)
    assert g == 16
    np.testing.assert_array_equal(f.f_on, r.f_on * 2.0 ** -(20 + g))
    np.testing.assert_array_equal(f.output, r.output * 2.0 ** -(32 + 2 * g))
    np.testing.assert_allclose(f.retina, r.retina * 2.0 ** -6 / 255.0, rtol=1e-15)


# --- 2. equal to the plain-numpy reference ------------------------------------------------------


def random_config(rng):
    """A random valid ESTMDConfig: parameters, every format's fraction bits, rounding, overflow."""
    while True:
        params = golden.ESTMDParams(
            polarity=str(rng.choice(["dark", "light", "both"])),
            subsample=int(rng.integers(1, 3)),
            li_scale=int(rng.choice([1, 1, 2, 3])),
            blur_size=int(rng.choice([1, 3, 5])),
            blur_sigma=float(rng.uniform(0.5, 2.0)),
            fps=float(rng.choice([20.0, 30.0, 60.0, 250.0])),
            tau_adapt=float(rng.uniform(100, 1000)), tau_delay=float(rng.uniform(2, 20)),
            tau_lmc=float(rng.uniform(20, 100)), tau_fast=float(rng.uniform(2, 10)),
            tau_slow=float(rng.uniform(30, 200)), tau_lobula=float(rng.uniform(10, 60)),
            u=float(rng.uniform(0.4, 1.0)))
        formats = {}
        for stage, f in ESTMDConfig.default_formats(params).items():
            formats[stage] = dataclasses.replace(
                f, frac_bits=max(0, f.frac_bits + int(rng.integers(-8, 3))),
                rounding=str(rng.choice(ROUNDINGS)), overflow=str(rng.choice(OVERFLOWS)))
        # The address is the one stage allowed to overflow: narrow its integer bits now and then,
        # and keep the table small.
        a = formats["pow_addr"]
        formats["pow_addr"] = dataclasses.replace(a, int_bits=a.int_bits - int(rng.integers(0, 3)),
                                                  frac_bits=int(rng.integers(0, 3)), gain=0)
        try:
            return ESTMDConfig(params, formats)
        except ParameterError:
            continue  # e.g. an alpha near 1 that rounds to 1 in too few bits: draw again


def test_kernel_equals_reference_on_default_configs():
    rng = np.random.default_rng(11)
    clips = [rng.integers(0, 256, (8, 9, 10), dtype=np.uint8),
             stimuli.small_target(T=10, H=12, W=16, seed=4).frames]
    for polarity, li_scale in (("dark", 1), ("light", 1), ("both", 1), ("dark", 2), ("both", 3)):
        for k in (1, 2):
            cfg = ESTMDConfig.default(golden.ESTMDParams(polarity=polarity, subsample=k, li_scale=li_scale))
            for clip in clips:
                r = estmd(clip, cfg)
                ref, overflow = reference_estmd(clip, cfg)
                for name, words in ref.items():
                    np.testing.assert_array_equal(getattr(r, name), words, err_msg=f"{polarity} k={k} s={li_scale} {name}")
                assert dict(r.overflow) == overflow


def test_kernel_equals_reference_on_random_configs():
    rng = np.random.default_rng(2024)
    overflowed = set()
    for trial in range(24):
        cfg = random_config(rng)
        clip = rng.integers(0, 256, (8, 9, 10), dtype=np.uint8)
        if trial % 3 == 0:  # smooth content too, so the later stages see small signals
            clip = stimuli.small_target(T=8, H=9, W=10, size=2, seed=trial, contrast=0.4).frames
        r = estmd(clip, cfg)
        ref, overflow = reference_estmd(clip, cfg)
        for name, words in ref.items():
            np.testing.assert_array_equal(getattr(r, name), words, err_msg=f"trial {trial} {name}: {cfg!r}")
        assert dict(r.overflow) == overflow, trial
        overflowed |= {s for s, n in overflow.items() if n}
    assert "pow_addr" in overflowed  # the narrowed addresses did overflow somewhere


# --- 3. accuracy against the golden model -------------------------------------------------------


@pytest.fixture(scope="module")
def cases():
    """(name, clip, track, params, golden result) on the synthetic stimuli."""
    out = []
    for seed in range(3):
        s = stimuli.small_target(target_velocity=(0.0, 1.5), seed=seed)  # dark 2x2 px target over clutter
        out.append((f"dark target seed {seed}", s, golden.ESTMDParams(fps=s.fps)))
    s = stimuli.small_target(polarity="light", target_velocity=(0.0, 1.5), seed=1)
    out.append(("light target", s, golden.ESTMDParams(polarity="light", fps=s.fps)))
    s = stimuli.small_target(target_velocity=(0.0, 1.5), seed=2)
    out.append(("both polarities", s, golden.ESTMDParams(polarity="both", fps=s.fps)))
    s = stimuli.moving_bar(T=20, H=32, W=48, width=2, contrast=-0.15, background=0.6)  # a dark bar
    out.append(("dark bar", s, golden.ESTMDParams(fps=s.fps)))
    return [(name, s, p, golden.estmd(s.frames, p)) for name, s, p in out]


def _sqnrs(result, ref):
    f = result.to_float()
    return {n: sqnr(getattr(ref, n), getattr(f, n)) for n in golden.ESTMDResult.FIELDS}


def test_default_formats_reach_40_db_on_every_stage(cases):
    for name, s, params, ref in cases:
        r = estmd(s.frames, ESTMDConfig.default(params))
        assert r.total_overflow == 0 and r.overflow_report() == ""
        db = _sqnrs(r, ref)
        assert min(db.values()) >= 40.0, (name, db)


@pytest.mark.parametrize("size, fps", [(4, 30.0), (8, 60.0), (13, 30.0)])
def test_scaled_kernel_default_formats_reach_40_db_and_the_golden_hits(size, fps):
    # for_target: size 4 -> li_scale 2; 8 -> 3; 13 -> subsample 2, li_scale 3 (the li gain lowered
    # by 2 and 4 bits): every stage within 40 dB of golden, no overflow, the same detections.
    s = stimuli.small_target(T=30, H=48, W=72, size=size, target_velocity=(0.5, 2.0), fps=fps, seed=1)
    params = golden.ESTMDParams.for_target(size, fps=fps)
    assert params.li_scale > 1
    ref = golden.estmd(s.frames, params)
    r = estmd(s.frames, ESTMDConfig.default(params))
    assert r.total_overflow == 0
    db = _sqnrs(r, ref)
    assert min(db.values()) >= 40.0, (size, db)
    # the peak sits on the target's trailing edge: a radius of about half the target, in input px
    hits = [metrics_hit_rate(x, s.track, radius=size / 2 + 1, subsample=params.subsample)
            for x in (ref.output, r.to_float().output)]
    assert hits[0] >= 0.9 and hits[1] == hits[0], hits


def test_detection_passes_on_the_integer_output(cases):
    dark = [(s, ref) for name, s, p, ref in cases if name.startswith("dark target")]
    gold = np.mean([hit_rate(ref.output, s.track) for s, ref in dark])
    integer = np.mean([hit_rate(estmd(s.frames).output, s.track) for s, ref in dark])
    assert gold >= 0.8  # the stimulus is one the golden model solves
    assert integer >= 0.8, (integer, gold)


def test_widening_by_4_bits_never_lowers_sqnr(cases):
    for name, s, params, ref in cases[::2]:
        cfg = ESTMDConfig.default(params)
        base = _sqnrs(estmd(s.frames, cfg), ref)
        wide = _sqnrs(estmd(s.frames, cfg.widen(4)), ref)
        for stage in base:
            assert wide[stage] >= base[stage], (name, stage, base[stage], wide[stage])


def test_narrowing_grows_the_error_and_the_overflow_report_says_so(cases):
    name, s, params, ref = cases[0]
    cfg = ESTMDConfig.default(params)
    db = [_sqnrs(estmd(s.frames, cfg.widen(-n)), ref)["output"] for n in (0, 4, 8)]
    assert db[0] > db[1] > db[2], db
    # Narrow the table address to 6 integer bits: grey levels above 63 saturate.
    narrow = cfg.replace_format("pow_addr", int_bits=6)
    r = estmd(s.frames, narrow)
    bright = np.count_nonzero(r.retina >= 64 << 6)
    assert r.overflow["pow_addr"] >= bright > 0
    assert "pow_addr" in r.overflow_report() and "saturated" in r.overflow_report()
    assert _sqnrs(r, ref)["output"] < 40.0


# --- 4. refusals and config checks ------------------------------------------------------------


@pytest.mark.parametrize("frames,match", [
    (np.zeros((3, 4, 5)), "dtype float64"),
    (np.zeros((3, 4, 5), np.float32) + 0.5, "dtype float32"),
    (np.zeros((3, 4, 5), np.int16), "dtype int16"),
    (np.full((3, 4, 5), np.nan), "dtype float64"),
    (np.zeros((4, 5), np.uint8), "3 dimensions"),
    (np.zeros((2, 3, 4, 5), np.uint8), "3 dimensions"),
    (np.zeros((1, 4, 5), np.uint8), "at least 2"),
    (np.zeros((0, 4, 5), np.uint8), "empty"),
])
def test_bad_clips_raise_input_error(frames, match):
    with pytest.raises(InputError, match=match):
        estmd(frames)


def test_clip_smaller_than_a_receptor_block_is_input_error():
    cfg = ESTMDConfig.default(golden.ESTMDParams(subsample=4))
    with pytest.raises(InputError, match="subsample=4"):
        estmd(np.zeros((2, 3, 8), np.uint8), cfg)


def test_velocity_inhibition_and_wrong_config_are_parameter_errors():
    with pytest.raises(ParameterError, match="velocity"):
        ESTMDConfig(golden.ESTMDParams(lateral_inhibition="velocity"))
    with pytest.raises(ParameterError, match="ESTMDConfig"):
        estmd(np.zeros((2, 4, 4), np.uint8), golden.ESTMDParams())


def test_default_intermediates_stay_below_62_bits_and_wide_products_are_refused():
    for params in (golden.ESTMDParams(), golden.ESTMDParams(polarity="both", subsample=16)):
        bounds = ESTMDConfig.default(params).intermediate_bounds()
        assert max(bounds.values()) < 1 << 62
        assert bounds["output_product"] == (2 if params.polarity == "both" else 1) * (2 ** 21 - 1) * (2 ** 25 - 1)
    cfg = ESTMDConfig.default()
    with pytest.raises(ParameterError, match="'output_product'.* 66 bits.*2\\*\\*62"):
        cfg.replace_format("li", frac_bits=40)  # a 41-bit g times a 25-bit D
    with pytest.raises(ParameterError, match="'lamina_product'"):
        cfg.replace_format("lamina_state", frac_bits=40)  # 24-bit alpha times a 42-bit difference
    with pytest.raises(ParameterError, match="'lobula_product'"):
        cfg.replace_format("lobula_state", frac_bits=40)


def test_address_and_photoreceptor_formats_are_checked():
    cfg = ESTMDConfig.default()
    with pytest.raises(ParameterError, match="pow_addr.*unsigned"):
        cfg.replace_format("pow_addr", signed=True)
    with pytest.raises(ParameterError, match="pow_addr.*at most 20"):
        cfg.replace_format("pow_addr", frac_bits=13)
    assert len(cfg.widen(6).power_table) == 1 << 20  # the widest variant a bit-width study gets
    with pytest.raises(ParameterError, match="pow_addr.*21 address bits"):
        cfg.widen(7)
    with pytest.raises(ParameterError, match="photoreceptor.*1/2"):
        cfg.replace_format("photoreceptor", frac_bits=0)


@pytest.mark.parametrize("rounding", ROUNDINGS)
def test_power_table_is_the_quantised_power(rounding):
    cfg = simple_config(pow_addr=Format(False, 8, 0, unit=GREY), pow_data=Format(False, 0, 10, rounding=rounding))
    table = cfg.power_table
    data = cfg.formats["pow_data"]
    assert len(table) == 256 and table[0] == 0
    a = np.arange(256) / 256.0
    expect = [data.quantize_const(float(v)) if v < data.value_range()[1] else data.hi for v in a ** cfg.params.u]
    np.testing.assert_array_equal(table, expect)
    assert np.all(np.diff(table) >= 0)


# --- chunked runs (ESTMDStepper): bit for bit the whole-clip result, any chunk boundaries -----

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from fixedpoint import ESTMDStepper  # noqa: E402
from fixedpoint.estmd import STATE_WORDS  # noqa: E402

from .stream_helpers import cuts, on_threads, run_chunks  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), data=st.data())
def test_stepper_any_chunks_equal_whole_clip(seed, data):
    rng = np.random.default_rng(seed)
    cfg = random_config(rng) if seed % 2 else ESTMDConfig.default(
        golden.ESTMDParams(polarity=str(rng.choice(["dark", "light", "both"]))))
    clip = (stimuli.small_target(T=13, H=12, W=16, seed=seed % 100).frames if seed % 3
            else rng.integers(0, 256, (13, 10, 12), dtype=np.uint8))
    whole = estmd(clip, cfg)
    stepper = ESTMDStepper(cfg)
    got = run_chunks(stepper, clip, data.draw(cuts(13)), whole.names)
    for name in whole.names:
        assert np.array_equal(got[name], getattr(whole, name)), name
    assert stepper.overflow == dict(whole.overflow)


def test_stepper_state_and_errors():
    assert STATE_WORDS == ("L", "X", "Lc", "S_on", "S_off", "D_on", "D_off")
    stepper = ESTMDStepper()
    with pytest.raises(InputError, match="no frame"):
        stepper.flush()
    with pytest.raises(InputError, match="smaller than one"):
        ESTMDStepper(ESTMDConfig.default(golden.ESTMDParams(subsample=4))).process(np.zeros((1, 3, 8), np.uint8))
    assert stepper.process(np.zeros((1, 6, 6), np.uint8)).output.shape == (1, 6, 6)
    assert stepper.flush().output.shape == (0, 6, 6)
    with pytest.raises(InputError, match="pixels after chunks"):
        stepper.process(np.zeros((1, 6, 7), np.uint8))
    with pytest.raises(ParameterError, match="ESTMDConfig"):
        ESTMDStepper(golden.ESTMDParams())


@pytest.mark.parametrize("polarity", ["dark", "both"])
def test_threads_give_the_same_words_and_counts(polarity):
    # Row bands run in parallel (numba prange): any thread count gives the one-thread result.
    import numba
    n = min(numba.config.NUMBA_NUM_THREADS, 4)
    if n < 2:
        pytest.skip("numba has one thread here")
    cfg = ESTMDConfig.default(golden.ESTMDParams(polarity=polarity))
    clip = np.random.default_rng(3).integers(0, 256, (5, 41, 23), dtype=np.uint8)  # 41 rows: 6 bands
    one, many = on_threads(lambda: estmd(clip, cfg), 1, n)
    for name in one.names:
        assert np.array_equal(getattr(one, name), getattr(many, name)), name
    assert dict(one.overflow) == dict(many.overflow)


def test_outputs_keeps_only_the_named_arrays_with_the_same_words():
    cfg = ESTMDConfig.default(golden.ESTMDParams(polarity="both"))
    clip = stimuli.small_target(T=6, H=12, W=16, seed=2).frames
    whole = estmd(clip, cfg)
    for keep in (("output",), ("lmc", "li_off"), ("retina", "f_on", "output")):
        got = estmd(clip, cfg, outputs=keep)
        assert got.names == keep
        for name in keep:
            assert np.array_equal(getattr(got, name), getattr(whole, name)), name
        assert dict(got.overflow) == dict(whole.overflow)
    with pytest.raises(ParameterError, match="unknown ESTMD output"):
        estmd(clip, cfg, outputs=("nope",))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), data=st.data())
def test_any_row_bands_give_the_one_band_words_and_counts(seed, data):
    # Each band recomputes its halo rows (blur, inhibition reach at any li_scale, subsample):
    # the words and the counts of any band count, whole clip or chunked, are the one-band ones.
    rng = np.random.default_rng(seed)
    cfg = random_config(rng)
    k = cfg.params.subsample
    h = int(rng.integers(1, 14))
    clip = rng.integers(0, 256, (7, h * k + int(rng.integers(0, k)), int(rng.integers(3, 14)) * k), dtype=np.uint8)
    one = estmd(clip, cfg, bands=1)
    for n in (2, 3, h, h + 5):
        got = estmd(clip, cfg, bands=n)
        for name in one.names:
            assert np.array_equal(getattr(got, name), getattr(one, name)), (n, name)
        assert dict(got.overflow) == dict(one.overflow), n
    stepper = ESTMDStepper(cfg, bands=int(rng.integers(2, h + 3)))
    chunks = run_chunks(stepper, clip, data.draw(cuts(7)), one.names)
    for name in one.names:
        assert np.array_equal(chunks[name], getattr(one, name)), name
    assert stepper.overflow == dict(one.overflow)


@pytest.mark.parametrize("li_scale,subsample", [(1, 1), (2, 1), (2, 2), (3, 1)])
def test_one_row_bands_equal_one_band(li_scale, subsample):
    cfg = ESTMDConfig.default(golden.ESTMDParams(polarity="both", li_scale=li_scale, subsample=subsample))
    clip = np.random.default_rng(li_scale).integers(0, 256, (6, 19 * subsample, 13 * subsample), dtype=np.uint8)
    one = estmd(clip, cfg, bands=1)
    got = estmd(clip, cfg, bands=19)  # 19 bands of one row
    for name in one.names:
        assert np.array_equal(getattr(got, name), getattr(one, name)), name
    assert dict(got.overflow) == dict(one.overflow)


def test_retina_blur_of_symmetric_and_of_any_3x3_weights():
    # The kernel sums a symmetric kernel (every Gaussian's) by three products, any other by
    # nine: both equal the zero-padded weighted sum, re-quantised, written out here.
    rng = np.random.default_rng(8)
    R = rng.integers(0, 256, (6, 9)).astype(np.int64)
    cfg = ESTMDConfig.default()
    fr, gauss_scale = cfg.formats["retina"], cfg.formats["gauss"].scale
    asymmetric = rng.integers(0, 2 ** 14, (3, 3)).astype(np.int64)
    for wts in (cfg.gauss_weights, asymmetric):
        padded = np.pad(R, 1)
        acc = sum(wts[i, j] * padded[i:i + 6, j:j + 9] for i in range(3) for j in range(3))
        expect, n = fr.convert(acc, gauss_scale)
        I = np.empty_like(R)
        assert retina_blur(R, wts, gauss_scale, fr.kernel_code(), I) == n
        assert np.array_equal(I, expect)


# --- the fused row-by-row kernel (li_scale 1): the inhibition from a ring of rows --------------

from fixedpoint.estmd import F_RING, _ring_5x5_row  # noqa: E402


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1))
def test_inhibition_of_a_row_from_a_ring_of_rows_is_the_straightforward_sum(seed):
    # The kernel keeps only the last F_RING rows of f (frame row r in slot r % F_RING) and runs
    # the inhibition of row y after the front row y + 2: each row equals the 5x5 kernel of the
    # whole frame, written out here (2 f - the 16 outer cells, zero padded, clipped at 0, then
    # re-quantised two bits coarser with half_up and saturated to 12 bits).
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(1, 20)), int(rng.integers(1, 12))
    f = rng.integers(0, 1 << int(rng.integers(1, 16)), (h, w)).astype(np.int64)
    f[rng.random(f.shape) < 0.4] = 0
    FF = format_code(Format(False, 16, 2))
    FLI = format_code(Format(False, 12, 0))
    padded = np.pad(f, 2)
    box5 = sum(padded[i:i + h, j:j + w] for i in range(5) for j in range(5))
    box3 = sum(padded[i:i + h, j:j + w] for i in range(1, 4) for j in range(1, 4))
    acc = np.maximum(2 * f - (box5 - box3), 0)
    expect, n_expect = Format(False, 12, 0).convert(acc, 2)
    ring = np.full((F_RING, w), -12345, np.int64)  # stale words in the slots not yet written
    v35 = np.zeros((2, w + 4), np.int64)
    g = np.empty((h, w), np.int64)
    n = 0
    done = 0
    for y in range(h):
        ring[y % F_RING] = f[y]
        while done < h and min(done + 2, h - 1) <= y:
            n += _ring_5x5_row(ring, done, h, 2, -1, FF, FLI, v35, g[done])
            done += 1
    assert done == h
    np.testing.assert_array_equal(g, expect)
    assert n == n_expect


def test_state_words_scratch_and_table_are_int32_at_the_default_formats():
    # The state words, the FDSR rows and the power table fit int32 at the default formats (half
    # the memory traffic of int64); a wider state format keeps int64, with the same words.
    stepper = ESTMDStepper(outputs=("output",))
    clip = stimuli.small_target(T=5, H=12, W=16, seed=1).frames
    got = stepper.process(clip)
    assert stepper._state.dtype == np.int32 and stepper._table.dtype == np.int32
    wide = ESTMDConfig.default()
    fm = dict(wide.formats)
    fm["fdsr_state"] = dataclasses.replace(fm["fdsr_state"], int_bits=fm["fdsr_state"].int_bits + 8)
    wide_stepper = ESTMDStepper(ESTMDConfig(wide.params, fm), outputs=("output",))
    wide_out = wide_stepper.process(clip)
    assert wide_stepper._state.dtype == np.int64
    assert np.array_equal(wide_out.output, got.output)
    # the scratch is kept between calls and gives the same words as one call
    again = ESTMDStepper(outputs=("output",))
    parts = [again.process(clip[:2]).output, again.process(clip[2:]).output]
    assert np.array_equal(np.concatenate(parts), got.output)
