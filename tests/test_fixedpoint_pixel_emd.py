"""Tests of fixedpoint/pixel_emd.py, the bit-exact integer pixelEMD.

- hand-computed small clips for every stage (thresholds and their ties, the hysteresis window of
  each neighbourhood, the FIR tap sums, the recursive lowpass steps in each rounding mode, the
  product rounding ties, overflow in wrap and saturate mode), the integers worked out in comments;
- bit-exact agreement with the plain numpy reference ``tests/int_reference_pixel_emd.py`` on
  random clips and random configs (hypothesis), including unchecked narrow formats that overflow;
- accuracy against the float golden streaming model on synthetic stimuli: identical mask, SQNR of
  c, d, dh, dv >= 60 dB with the default formats, never worse with 4 more fraction bits, worse
  with far fewer, and an overflow report when the integer bits are too few;
- refusal of anything but a uint8 (T, H, W) clip.
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import golden
from fixedpoint import Format, IntResult, PixelEMDConfig, pixel_emd
from fixedpoint.pixel_emd import OUTPUTS, OVERFLOW_STAGES
from emdfx_base.errors import InputError, ParameterError
from testvectors import stimuli

from . import int_reference_pixel_emd as ref
from .stream_helpers import on_threads

ROUNDINGS = ("floor", "half_up", "half_even")


def params(**kw):
    return golden.PixelEMDParams.streaming(**kw)


def clip(columns):
    """A (T, 1, W) clip from per-pixel grey-level sequences (one list per column)."""
    return np.array(columns, dtype=np.uint8).T[:, None, :]


def rows(a):
    """(T, 1, W) -> list of per-frame rows, for readable comparisons with literal arrays."""
    return np.asarray(a)[:, 0, :].tolist()


# ---------------------------------------------------------------------------------------------
# Result structure


def test_result_names_formats_and_overflow_keys():
    frames = clip([[0, 200, 0], [0, 0, 200]])
    cfg = PixelEMDConfig.default()
    r = pixel_emd(frames, cfg)
    assert isinstance(r, IntResult)
    assert r.names == OUTPUTS
    for name in OUTPUTS:
        a = getattr(r, name)
        assert a.dtype == (np.uint8 if name == "mask" else np.int64) and a.shape == frames.shape
    f = cfg.formats
    assert r.formats["mask"] is None
    assert r.formats["hx"] == f["hx"] and r.formats["gx"] == f["gx"]
    assert all(r.formats[n] == f["y"] for n in ("yr", "yl", "yd", "yu"))
    assert r.formats["dh"] == r.formats["dv"] == f["direction"]
    assert r.formats["ch"] == r.formats["cv"] == f["correlation"]
    assert r.formats["c"] == f["c"] and r.formats["d"] == f["d"]
    assert tuple(r.overflow) == OVERFLOW_STAGES and r.total_overflow == 0
    assert r.overflow_report() == ""
    view = r.to_float()
    assert np.array_equal(view.hx, r.hx * 2.0 ** -16)
    assert r.config is cfg


def test_default_config_is_used_when_none():
    frames = np.random.default_rng(3).integers(0, 256, (4, 5, 6), dtype=np.uint8)
    a, b = pixel_emd(frames), pixel_emd(frames, PixelEMDConfig.default())
    assert all(np.array_equal(getattr(a, n), getattr(b, n)) for n in OUTPUTS)


# ---------------------------------------------------------------------------------------------
# Hand-computed stages

# Thresholds: tl = 0.05 -> T_low = floor(12.75) = 12, th = 0.25 -> T_high = floor(63.75) = 63.
# Five pixels in a row, four frames; dp per frame (p[t] - p[t-1]):
#   t1: [ 0, 13,  0,   0,  0]   x1 weak (13 > 12), no strong voxel in the frame
#   t2: [13,  0, 64,  13,  0]   x2 strong (64 > 63), x3 weak beside it, x0 weak two pixels away
#   t3: [ 0,  0, -12, -13, 63]  x2 |dp| = 12 == T_low: not weak; x3 weak; x4 63 == T_high: weak only
HYST_CLIP = clip([[100, 100, 113, 113], [100, 113, 113, 113], [100, 100, 164, 152],
                  [100, 100, 113, 100], [100, 100, 100, 163]])
HYST_MASKS = {
    # 3x3 of frame t: only x3 of t2 has the strong voxel beside it.
    8: [[0, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 1, 1, 0], [0, 0, 0, 0, 0]],
    # ... plus frame t-1: x3 of t3 sees the strong (t2, x2).
    18: [[0, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 1, 1, 0], [0, 0, 0, 1, 0]],
    # ... plus frame t+1: x1 of t1 sees it too. x0 (distance 2), x4 (63 is not strong, and the
    # strong voxel is two pixels away) and t3 x2 (12 is not weak) stay off.
    26: [[0, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 1, 1, 0], [0, 0, 0, 1, 0]],
}


@pytest.mark.parametrize("nb", [26, 18, 8])
def test_hysteresis_window_and_threshold_ties(nb):
    cfg = PixelEMDConfig(params(neighborhood=nb))
    assert cfg.thresholds == (12, 63)
    r = pixel_emd(HYST_CLIP, cfg)
    assert rows(r.mask) == HYST_MASKS[nb]


@pytest.mark.parametrize("nb", [26, 18, 8])
def test_last_frame_is_decided_with_an_empty_frame_after_it(nb):
    # Two frames; t1 dp = [13, 64, 0]: x1 strong, x0 weak beside it. The 26 window of the last
    # frame looks at a frame T that holds no strong voxel, so the frame is still emitted.
    r = pixel_emd(clip([[0, 13], [0, 64], [0, 0]]), PixelEMDConfig(params(neighborhood=nb)))
    assert rows(r.mask) == [[0, 0, 0], [1, 1, 0]]


def test_fir_taps_and_their_sums():
    cfg = PixelEMDConfig.default()
    H, G = cfg.taps
    # H[k] = round(65536 (5 - k) / 15): 21845.33, 17476.27, 13107.2, 8738.13, 4369.07
    assert H.tolist() == [21845, 17476, 13107, 8738, 4369]
    # G[0] = 0 (one frame of delay), G[1 + j] = round(65536 (10 - j) / 55): 11915.64, 10724.07,
    # 9532.51, 8340.95, 7149.38, 5957.82, 4766.25, 3574.69, 2383.13, 1191.56
    assert G.tolist() == [0, 11916, 10724, 9533, 8341, 7149, 5958, 4766, 3575, 2383, 1192]
    # One pixel flipping 0 <-> 200 every frame: mask = [0, 1, 1, ...]. hx, gx are the running
    # sums of the taps the mask selects (hx, gx have the taps' 16 fraction bits: no rounding).
    frames = np.array([0, 200] * 6 + [0], dtype=np.uint8)[:, None, None]
    r = pixel_emd(frames, cfg)
    assert r.mask[:, 0, 0].tolist() == [0] + [1] * 12
    assert r.hx[:, 0, 0].tolist() == [0, 21845, 39321, 52428, 61166] + [65535] * 8
    assert r.gx[:, 0, 0].tolist() == [0, 0, 11916, 22640, 32173, 40514, 47663, 53621, 58387,
                                      61962, 64345, 65537, 65537]
    # Steady state: sum H = 65535 (just under 1), sum G = 65537 (just over 1).
    assert H.sum() == 65535 and G.sum() == 65537


# Recursive filters with round numbers: alpha u0.2 (scale 2) at 30 fps,
#   tau_l = 40 ms:  1 - exp(-33.3/40)  = 0.5654 -> 2.26 -> a_l = 2
#   tau_h = 20 ms:  1 - exp(-33.3/20)  = 0.8111 -> 3.24 -> a_h = 3
#   tau_lp = 100 ms: 1 - exp(-33.3/100) = 0.2835 -> 1.13 -> a_lp = 1
# and state u1.3 (scale 3): the mask 1 enters as 8. One pixel 0, 200, 0, 0, 0: mask 0, 1, 1, 0, 0.
# Update z + rs(a (x - z), 2); in half_up:
#   t0 load: l1 = l2 = l3 = 0
#   t1: l1 = rs(2*8) = 4    l2 = rs(3*4) = 3            l3 = rs(1*3) = rs(3, 2) = 0.75 -> 1
#   t2: l1 = 4 + rs(8) = 6  l2 = 3 + rs(9) = 3 + 2 = 5  l3 = 1 + rs(4) = 2
#   t3: l1 = 6 + rs(-12) = 3  l2 = 5 + rs(-6) = 5 + (-1.5 -> -1) = 4  l3 = 2 + rs(2) = 2 + 1 = 3
#   t4: l1 = 3 + rs(-6) = 2   l2 = 4 + rs(-6) = 3                     l3 = 3 + rs(0) = 3
# floor: t1 l3 = 0; t2 l3 = 0 + floor(5/4) = 1; t3 l1 = 3, l2 = 5 + floor(-1.5) = 3,
#   l3 = 1 + floor(2/4) = 1; t4 l1 = 3 + floor(-1.5) = 1, l2 = 3 + floor(-6/4) = 1, l3 = 1.
# half_even: t1 l3 = 1; t2 l3 = 1 + rs(4) = 2; t3 l2 = 5 + (-1.5 -> -2) = 3, l3 = 2 + rs(1) = 2;
#   t4 l1 = 3 + (-1.5 -> -2) = 1, l2 = 3 + rs(3 (1 - 3)) = 3 - 2 = 1, l3 = 2 + rs(-1) = 2.
RECURSIVE_EXPECTED = {
    "half_up": ([0, 3, 5, 4, 3], [0, 1, 2, 3, 3]),
    "floor": ([0, 3, 5, 3, 1], [0, 0, 1, 1, 1]),
    "half_even": ([0, 3, 5, 3, 1], [0, 1, 2, 2, 2]),
}


@pytest.mark.parametrize("rounding", ROUNDINGS)
def test_recursive_lowpass_steps(rounding):
    p = params(filters="recursive", tau_l=40.0, tau_h=20.0, tau_lp=100.0, neighborhood=8)
    cfg = PixelEMDConfig(p, {"alpha": Format(False, 0, 2), "lp_state": Format(False, 1, 3, rounding),
                             "hx": Format(False, 1, 3), "gx": Format(False, 1, 3)})
    assert cfg.alphas == (2, 3, 1)
    r = pixel_emd(np.array([0, 200, 0, 0, 0], dtype=np.uint8)[:, None, None], cfg)
    assert r.mask[:, 0, 0].tolist() == [0, 1, 1, 0, 0]
    hx, gx = RECURSIVE_EXPECTED[rounding]
    assert r.hx[:, 0, 0].tolist() == hx
    assert r.gx[:, 0, 0].tolist() == gx


# Products with round numbers: taps u0.2 (scale 2) give H = round(4 (5-k)/15) = [1, 1, 1, 1, 0] and
# G = [0] + round(4 (10-j)/55) = [0, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0] (0.727 0.655 0.582 0.509 0.436 ..),
# so hx = m[t] + .. + m[t-3] and gx = m[t-1] + .. + m[t-4], words of u1.2. Three pixels (strong
# voxels only, so mask = strong in every neighbourhood):
#   x0: p 0 200 0 200 0 0   m 0 1 1 1 1 0   hx 0 1 2 3 4 3   gx 0 0 1 2 3 4
#   x1: p 0 0 0 200 0 200   m 0 0 0 1 1 1   hx 0 0 0 1 2 3   gx 0 0 0 0 1 2
#   x2: p 0 0 0 0 200 0     m 0 0 0 0 1 1   hx 0 0 0 0 1 2   gx 0 0 0 0 0 1
# yr = hx[x] gx[x-1], yl = hx[x] gx[x+1] at scale 4, re-quantised to y u1.1: v / 8 rounded.
#   yr x1: t3 1*2 = 2 (0.25)  t4 2*3 = 6 (0.75)  t5 3*4 = 12 (1.5, tie)
#   yr x2: t4 1*1 = 1 (0.125) t5 2*2 = 4 (0.5, tie)
#   yl x0: t4 4*1 = 4 (0.5, tie)  t5 3*2 = 6 (0.75);  yl x1: t5 3*1 = 3 (0.375)
PRODUCT_CLIP = clip([[0, 200, 0, 200, 0, 0], [0, 0, 0, 200, 0, 200], [0, 0, 0, 0, 200, 0]])
PRODUCT_FORMATS = {"taps": Format(False, 0, 2), "hx": Format(False, 1, 2), "gx": Format(False, 1, 2)}
Z3 = [0, 0, 0]
PRODUCT_EXPECTED = {  # (yr, yl), frames t0..t5
    "floor": ([Z3, Z3, Z3, Z3, [0, 0, 0], [0, 1, 0]], [Z3, Z3, Z3, Z3, [0, 0, 0], [0, 0, 0]]),
    "half_up": ([Z3, Z3, Z3, Z3, [0, 1, 0], [0, 2, 1]], [Z3, Z3, Z3, Z3, [1, 0, 0], [1, 0, 0]]),
    "half_even": ([Z3, Z3, Z3, Z3, [0, 1, 0], [0, 2, 0]], [Z3, Z3, Z3, Z3, [0, 0, 0], [1, 0, 0]]),
}


@pytest.mark.parametrize("rounding", ROUNDINGS)
def test_product_rounding_ties(rounding):
    cfg = PixelEMDConfig(params(neighborhood=8), {**PRODUCT_FORMATS, "y": Format(False, 1, 1, rounding)})
    H, G = cfg.taps
    assert H.tolist() == [1, 1, 1, 1, 0] and G.tolist() == [0, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0]
    r = pixel_emd(PRODUCT_CLIP, cfg)
    assert rows(r.hx) == [Z3, [1, 0, 0], [2, 0, 0], [3, 1, 0], [4, 2, 1], [3, 3, 2]]
    assert rows(r.gx) == [Z3, Z3, [1, 0, 0], [2, 0, 0], [3, 1, 0], [4, 2, 1]]
    yr, yl = PRODUCT_EXPECTED[rounding]
    assert rows(r.yr) == yr
    assert rows(r.yl) == yl
    assert not r.yd.any() and not r.yu.any()  # one row: the vertical neighbours are padding
    # dh at direction scale 16 from y scale 1: an exact left shift of yr - yl.
    assert np.array_equal(r.dh, (r.yr - r.yl) << 15)
    assert not r.dv.any()
    # ch = yl * yr at scale 2 -> correlation scale 24; cv = 0; c = isqrt(ch^2) = ch (c at 24 too).
    assert np.array_equal(r.ch, (r.yl * r.yr) << 22)
    assert np.array_equal(r.c, r.ch)
    assert r.total_overflow == 0


@pytest.mark.parametrize("overflow", ["wrap", "saturate"])
def test_overflow_unsigned_filter_outputs(overflow):
    # hx, gx in u0.2 hold 0..3 words; the product clip reaches 4 once each (hx x0 t4, gx x0 t5).
    fmt = Format(False, 0, 2, overflow=overflow)
    with pytest.raises(ParameterError, match="stage 'hx'"):
        PixelEMDConfig(params(neighborhood=8), {**PRODUCT_FORMATS, "hx": fmt, "gx": fmt})
    cfg = PixelEMDConfig(params(neighborhood=8), {**PRODUCT_FORMATS, "hx": fmt, "gx": fmt},
                         check_ranges=False)
    r = pixel_emd(PRODUCT_CLIP, cfg)
    top = 0 if overflow == "wrap" else 3  # 4 = 0b100 keeps its low two bits, or clips to 3
    assert rows(r.hx) == [Z3, [1, 0, 0], [2, 0, 0], [3, 1, 0], [top, 2, 1], [3, 3, 2]]
    assert rows(r.gx) == [Z3, Z3, [1, 0, 0], [2, 0, 0], [3, 1, 0], [top, 2, 1]]
    assert dict(r.overflow) == {**dict.fromkeys(OVERFLOW_STAGES, 0), "hx": 1, "gx": 1}
    report = r.overflow_report()
    word = "wrapped" if overflow == "wrap" else "saturated"
    assert f"hx: 1 samples {word}" in report and f"gx: 1 samples {word}" in report
    assert "y:" not in report


@pytest.mark.parametrize("overflow", ["wrap", "saturate"])
def test_overflow_signed_direction(overflow):
    # y u1.1 half_up as above: dh = yr - yl = t4 [-1, 1, 0], t5 [-1, 2, 1] (scale 1). direction
    # s0.1 holds words -2..1: 2 saturates to 1 or wraps to 0b10 = -2; -1 and 1 fit.
    formats = {**PRODUCT_FORMATS, "y": Format(False, 1, 1), "direction": Format(True, 0, 1, overflow=overflow)}
    with pytest.raises(ParameterError, match="stage 'direction'"):
        PixelEMDConfig(params(neighborhood=8), formats)
    r = pixel_emd(PRODUCT_CLIP, PixelEMDConfig(params(neighborhood=8), formats, check_ranges=False))
    top = -2 if overflow == "wrap" else 1
    assert rows(r.dh) == [Z3, Z3, Z3, Z3, [-1, 1, 0], [-1, top, 1]]
    assert r.overflow["direction"] == 1 and r.total_overflow == 1


# ---------------------------------------------------------------------------------------------
# Bit-exact against the plain reference


def random_clip(kind, seed, shape=(6, 7, 9)):
    rng = np.random.default_rng(seed)
    if kind == "noise":
        return rng.integers(0, 256, shape, dtype=np.uint8)
    if kind == "small_steps":  # steps near the thresholds, so weak-only voxels are common
        p = np.empty(shape, dtype=np.int64)
        p[0] = rng.integers(60, 196, shape[1:])
        for t in range(1, shape[0]):
            p[t] = p[t - 1] + rng.choice([0, 0, 5, -5, 12, -13, 20, -20, 63, -64, 90], shape[1:])
        return np.clip(p, 0, 255).astype(np.uint8)
    frames = np.full(shape, 40, dtype=np.uint8)  # a moving square
    for t in range(shape[0]):
        y0, x0 = rng.integers(0, 4, 2) + (0, t)
        frames[t, y0:y0 + 3, x0:x0 + 3] = 220
    return frames


@st.composite
def random_configs(draw):
    p = params(
        neighborhood=draw(st.sampled_from([26, 18, 8])),
        filters=draw(st.sampled_from(["fir", "recursive"])),
        c_pool=draw(st.sampled_from(["vector", "sum", "product"])),
        shift=draw(st.integers(1, 2)),
        tl=draw(st.floats(0.0, 0.2)),
        th=draw(st.floats(0.21, 0.6)),
        h_len=draw(st.integers(1, 7)), g_len=draw(st.integers(1, 12)), g_delay=draw(st.integers(0, 2)),
        tau_l=draw(st.floats(5.0, 60.0)), tau_h=draw(st.floats(5.0, 60.0)), tau_lp=draw(st.floats(5.0, 120.0)),
    )
    narrow = draw(st.booleans())  # unchecked narrow formats, so the overflow paths are compared too
    base = PixelEMDConfig.default(p)
    formats = {}
    for stage, fmt in base.formats.items():
        change = dict(frac_bits=draw(st.integers(8, 20)), rounding=draw(st.sampled_from(ROUNDINGS)),
                      overflow=draw(st.sampled_from(["wrap", "saturate"])))
        if stage in ("taps", "alpha"):
            change["int_bits"] = 1  # a tap or alpha near 1 may round up to 1.0 with few bits
        elif narrow:
            change["int_bits"] = draw(st.integers(-1, 1))
            change["signed"] = draw(st.booleans())
        formats[stage] = dataclasses.replace(fmt, **change)
    return PixelEMDConfig(p, formats, check_ranges=not narrow)


@settings(max_examples=150, deadline=None)
@given(cfg=random_configs(), kind=st.sampled_from(["noise", "small_steps", "square"]),
       seed=st.integers(0, 2 ** 32 - 1))
def test_kernel_equals_plain_reference(cfg, kind, seed):
    frames = random_clip(kind, seed)
    r = pixel_emd(frames, cfg)
    expected, counts = ref.pixel_emd(frames, cfg)
    for name in OUTPUTS:
        assert np.array_equal(getattr(r, name), expected[name]), name
    assert dict(r.overflow) == counts


@pytest.mark.parametrize("c_pool", ["vector", "sum"])
@pytest.mark.parametrize("overflow", ["wrap", "saturate"])
def test_reference_comparison_sees_overflow_in_every_stage(c_pool, overflow):
    # The comparison above is only as good as what it exercises: every stage here holds a
    # fraction of what its input can produce (24-bit words, each narrower than the last), so all
    # eight counters fire on noise, and the two implementations still agree.
    int_bits = {"lp_state": -1, "hx": -2, "gx": -2, "y": -5, "direction": -6, "correlation": -11,
                "d": -7, "c": -12}
    formats = {k: Format(k == "direction", i, 24 - i, "half_even", overflow) for k, i in int_bits.items()}
    cfg = PixelEMDConfig(params(filters="recursive", c_pool=c_pool), formats, check_ranges=False)
    frames = random_clip("noise", 7)
    r = pixel_emd(frames, cfg)
    expected, counts = ref.pixel_emd(frames, cfg)
    assert dict(r.overflow) == counts
    assert all(n > 0 for n in counts.values()), counts
    for name in OUTPUTS:
        assert np.array_equal(getattr(r, name), expected[name]), name


@pytest.mark.parametrize("shift", [0, 3, 9])
def test_kernel_equals_reference_for_other_shifts(shift):
    # shift 0 (the pixel itself), and shifts reaching (9 >= W) or nearly reaching past the frame.
    cfg = PixelEMDConfig(params(shift=shift, neighborhood=18))
    frames = random_clip("small_steps", shift)
    r = pixel_emd(frames, cfg)
    expected, counts = ref.pixel_emd(frames, cfg)
    for name in OUTPUTS:
        assert np.array_equal(getattr(r, name), expected[name]), name
    assert dict(r.overflow) == counts


def test_long_fir_uses_several_history_bytes():
    # 20-tap H and 40-tap G: the history is read through 3 and 5 byte tables.
    cfg = PixelEMDConfig(params(h_len=20, g_len=37, g_delay=3))
    frames = random_clip("small_steps", 11, shape=(45, 4, 5))
    r = pixel_emd(frames, cfg)
    expected, counts = ref.pixel_emd(frames, cfg)
    for name in OUTPUTS:
        assert np.array_equal(getattr(r, name), expected[name]), name


def test_recursive_filters_ignore_the_fir_lengths():
    # g_len 70 is too long for the FIR history but irrelevant to the recursive filters.
    cfg = PixelEMDConfig(params(filters="recursive", g_len=70))
    frames = random_clip("square", 2)
    r = pixel_emd(frames, cfg)
    expected, _ = ref.pixel_emd(frames, cfg)
    assert all(np.array_equal(getattr(r, n), expected[n]) for n in OUTPUTS)
    assert r.d.any()


# ---------------------------------------------------------------------------------------------
# Accuracy against the float golden streaming model


def sqnr(reference, approx):
    """10 log10(sum ref^2 / sum (ref - approx)^2), in dB (inf when exact)."""
    err = float(np.sum((reference - approx) ** 2))
    sig = float(np.sum(reference ** 2))
    return np.inf if err == 0 else 10.0 * np.log10(sig / err)


STIMULI = {
    "moving_bar": lambda: stimuli.moving_bar(T=16, H=32, W=32),
    "looming_boxes": lambda: stimuli.looming_boxes(T=20, H=60, W=100),
    "panning_texture": lambda: stimuli.panning_texture(T=16, H=48, W=64),
}
ACCURACY_OUTPUTS = ("c", "d", "dh", "dv")


@pytest.fixture(scope="module")
def stimulus_frames():
    return {name: make().frames for name, make in STIMULI.items()}


def accuracy(frames, cfg, golden_result=None):
    g = golden_result if golden_result is not None else golden.pixel_emd(frames, cfg.params)
    r = pixel_emd(frames, cfg)
    f = r.to_float()
    return g, r, {n: sqnr(getattr(g, n), getattr(f, n)) for n in ACCURACY_OUTPUTS}


@pytest.mark.parametrize("filters", ["fir", "recursive"])
@pytest.mark.parametrize("nb", [26, 18, 8])
def test_default_formats_match_golden(stimulus_frames, filters, nb):
    cfg = PixelEMDConfig(params(filters=filters, neighborhood=nb))
    for name, frames in stimulus_frames.items():
        g, r, db = accuracy(frames, cfg)
        assert g.mask.any(), name
        assert np.array_equal(r.mask, g.mask.astype(np.int64)), name
        assert r.total_overflow == 0, name
        for out, value in db.items():
            assert value >= 60.0, f"{name} {filters} {nb}: SQNR of {out} is {value:.1f} dB"


@pytest.mark.parametrize("filters", ["fir", "recursive"])
@pytest.mark.parametrize("c_pool", ["vector", "sum"])
def test_more_fraction_bits_never_lower_sqnr(stimulus_frames, filters, c_pool):
    cfg = PixelEMDConfig(params(filters=filters, c_pool=c_pool))
    for name, frames in stimulus_frames.items():
        g, _, base = accuracy(frames, cfg)
        _, _, wide = accuracy(frames, cfg.widen(4), g)
        _, r_narrow, narrow = accuracy(frames, cfg.widen(-10), g)
        for out in ACCURACY_OUTPUTS:
            assert wide[out] >= base[out], f"{name} {out}: {wide[out]:.1f} < {base[out]:.1f} dB"
            assert narrow[out] < base[out] - 20.0, f"{name} {out}: {narrow[out]:.1f} vs {base[out]:.1f} dB"


def test_words_wider_than_32_bits_are_kept_exact():
    # hx in u1.31 (32 bits, words up to 2**32 - 1): since hx is re-quantised from the taps' 16
    # fractional bits, its words are the u1.16 run's times 2**15, and every other output is the same.
    frames = np.random.default_rng(6).integers(0, 256, (5, 9, 11), dtype=np.uint8)
    cfg = PixelEMDConfig.default()
    wide = PixelEMDConfig(cfg.params, {**cfg.formats, "hx": Format(False, 1, 31)})
    r, rw = pixel_emd(frames, cfg), pixel_emd(frames, wide)
    assert rw.hx.dtype == np.int64 and rw.mask.dtype == np.uint8
    assert rw.hx.max() > 2 ** 16 * 2 ** 15 // 4
    assert np.array_equal(rw.hx, r.hx.astype(np.int64) << 15)
    for name in OUTPUTS:
        if name != "hx":
            assert np.array_equal(getattr(rw, name), getattr(r, name)), name


def test_too_few_integer_bits_overflow_and_are_reported(stimulus_frames):
    # y with int_bits -3 holds [0, 1/8): the correlator products of a moving bar exceed it.
    frames = stimulus_frames["moving_bar"]
    cfg = PixelEMDConfig.default()
    g, r0, base = accuracy(frames, cfg)
    assert g.yr.max() > 0.125 or g.yl.max() > 0.125
    with pytest.raises(ParameterError, match="stage 'y'"):
        cfg.replace_format("y", int_bits=-3, frac_bits=19)
    narrow = PixelEMDConfig(cfg.params, {**cfg.formats, "y": Format(False, -3, 19)}, check_ranges=False)
    assert narrow.replace_format("d", rounding="half_up").check_ranges is False  # derived copies keep it
    _, r, db = accuracy(frames, narrow, g)
    # Golden products clearly above 1/8 (by more than the quantisation error) must all overflow.
    n_big = sum(int(np.count_nonzero(getattr(g, n) > 0.125 + 1e-4)) for n in ("yr", "yl", "yd", "yu"))
    assert r.overflow["y"] >= n_big > 0
    assert r0.total_overflow == 0
    assert max(r.yr.max(), r.yl.max()) == narrow.formats["y"].hi  # saturated at the top word
    report = r.overflow_report()
    assert report.startswith(f"y: {r.overflow['y']} samples saturated (u-3.19")
    assert db["dh"] < base["dh"] and db["c"] < base["c"]


# ---------------------------------------------------------------------------------------------
# Refusals


@pytest.mark.parametrize("bad, match", [
    (np.zeros((3, 4, 5), dtype=np.float64), "dtype float64"),
    (np.zeros((3, 4, 5), dtype=np.int16), "dtype int16"),
    (np.full((3, 4, 5), np.nan), "dtype float64"),
    (np.zeros((4, 5), dtype=np.uint8), "3 dimensions"),
    (np.zeros((2, 3, 4, 5), dtype=np.uint8), "3 dimensions"),
    (np.zeros((1, 4, 5), dtype=np.uint8), "at least 2"),
    (np.zeros((3, 0, 5), dtype=np.uint8), "empty"),
])
def test_refuses_anything_but_uint8_clips(bad, match):
    with pytest.raises(InputError, match=match):
        pixel_emd(bad)


def test_refuses_a_config_of_the_wrong_kind():
    with pytest.raises(ParameterError, match="PixelEMDConfig"):
        pixel_emd(np.zeros((3, 4, 5), np.uint8), golden.PixelEMDParams.streaming())


# --- chunked runs (PixelEMDStepper): bit for bit the whole-clip result, any chunk boundaries --

from fixedpoint import PixelEMDStepper  # noqa: E402

from .stream_helpers import cuts, run_chunks  # noqa: E402


@settings(max_examples=80, deadline=None)
@given(cfg=random_configs(), kind=st.sampled_from(["noise", "small_steps", "square"]),
       seed=st.integers(0, 2 ** 32 - 1), data=st.data())
def test_stepper_any_chunks_equal_whole_clip(cfg, kind, seed, data):
    frames = random_clip(kind, seed)
    whole = pixel_emd(frames, cfg)
    stepper = PixelEMDStepper(cfg)
    assert stepper.lag == (1 if cfg.params.neighborhood == 26 else 0)
    got = run_chunks(stepper, frames, data.draw(cuts(frames.shape[0])), OUTPUTS)
    for name in OUTPUTS:
        assert np.array_equal(got[name], getattr(whole, name)), name
    assert stepper.overflow == dict(whole.overflow)   # the running totals of the chunks' counts


def test_stepper_chunk_results_and_errors():
    frames = random_clip("square", 5)
    cfg = PixelEMDConfig.default()
    stepper = PixelEMDStepper(cfg)
    r = stepper.process(frames[:1])
    assert isinstance(r, IntResult) and r.mask.shape == (0,) + frames.shape[1:]   # frame 0 waits for 1
    assert stepper.process(frames[1:3]).mask.shape == (2,) + frames.shape[1:]
    with pytest.raises(InputError, match="pixels after chunks"):
        stepper.process(frames[3:4, :, :-1])
    with pytest.raises(InputError, match="uint8"):
        stepper.process(frames[3:4].astype(np.float64))
    assert stepper.process(None, last=True).mask.shape == (1,) + frames.shape[1:]
    with pytest.raises(ParameterError, match="flushed"):
        stepper.flush()
    with pytest.raises(InputError, match="no frame"):
        PixelEMDStepper(cfg).flush()
    with pytest.raises(ParameterError, match="PixelEMDConfig"):
        PixelEMDStepper(golden.PixelEMDParams())


@pytest.mark.parametrize("filters,nb", [("fir", 26), ("recursive", 8)])
def test_threads_give_the_same_words_and_counts(filters, nb):
    # Rows run in parallel (numba prange): any thread count gives the one-thread result.
    import numba
    n = min(numba.config.NUMBA_NUM_THREADS, 4)
    if n < 2:
        pytest.skip("numba has one thread here")
    cfg = PixelEMDConfig(golden.PixelEMDParams.streaming(filters=filters, neighborhood=nb))
    frames = np.random.default_rng(4).integers(0, 256, (6, 37, 29), dtype=np.uint8)  # every pixel moving
    one, many = on_threads(lambda: pixel_emd(frames, cfg), 1, n)
    for name in OUTPUTS:
        assert np.array_equal(getattr(one, name), getattr(many, name)), name
    assert dict(one.overflow) == dict(many.overflow)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), data=st.data())
def test_any_row_bands_give_the_one_band_words_and_counts(seed, data):
    # Each band recomputes its halo rows (the neighbour shift's reach, the 3x3 dilation): any
    # band count, whole clip or chunked, gives the one-band words and counts.
    from .stream_helpers import cuts, run_chunks
    rng = np.random.default_rng(seed)
    params = golden.PixelEMDParams.streaming(
        filters=str(rng.choice(["fir", "recursive"])), neighborhood=int(rng.choice([8, 18, 26])),
        shift=int(rng.integers(1, 4)), c_pool=str(rng.choice(["vector", "sum", "product"])))
    cfg = PixelEMDConfig(params)
    h = int(rng.integers(1, 14))
    frames = rng.integers(0, 256, (7, h, int(rng.integers(2, 14))), dtype=np.uint8)
    one = pixel_emd(frames, cfg, bands=1)
    for n in (2, 3, h, h + 5):
        got = pixel_emd(frames, cfg, bands=n)
        for name in OUTPUTS:
            assert np.array_equal(getattr(got, name), getattr(one, name)), (n, name)
        assert dict(got.overflow) == dict(one.overflow), n
    stepper = PixelEMDStepper(cfg, bands=int(rng.integers(2, h + 3)))
    chunks = run_chunks(stepper, frames, data.draw(cuts(7)), OUTPUTS)
    for name in OUTPUTS:
        assert np.array_equal(chunks[name], getattr(one, name)), name
    assert stepper.overflow == dict(one.overflow)


def test_outputs_keeps_only_the_named_arrays_with_the_same_words():
    cfg = PixelEMDConfig(golden.PixelEMDParams.streaming(neighborhood=26))
    frames = np.random.default_rng(5).integers(0, 256, (6, 11, 13), dtype=np.uint8)
    whole = pixel_emd(frames, cfg)
    for keep in (("c", "d"), ("mask",), ("hx", "yu", "d")):
        for bands in (1, 3):
            got = pixel_emd(frames, cfg, outputs=keep, bands=bands)
            assert got.names == keep
            for name in keep:
                assert np.array_equal(getattr(got, name), getattr(whole, name)), name
            assert dict(got.overflow) == dict(whole.overflow)
    with pytest.raises(ParameterError, match="unknown pixelEMD output"):
        pixel_emd(frames, cfg, outputs=("nope",))


def _garbage_out(names, frames, shape, seed):
    """Output arrays holding random words (so every word the kernel leaves unwritten shows)."""
    rng = np.random.default_rng(seed)
    return {name: rng.integers(0, 256 if name == "mask" else 2 ** 40, (frames,) + shape,
                               dtype=np.uint8 if name == "mask" else np.int64) for name in names}


@settings(max_examples=40, deadline=None)
@given(cfg=random_configs(), kind=st.sampled_from(["noise", "small_steps", "square"]),
       seed=st.integers(0, 2 ** 32 - 1), data=st.data())
def test_out_arrays_reused_from_chunk_to_chunk_give_the_fresh_words(cfg, kind, seed, data):
    # Fresh outputs are zeroed and only their words that are not 0 written; arrays passed in
    # (here holding garbage, and reused by every chunk) get every word written: the same words.
    frames = random_clip(kind, seed)
    expected, counts = ref.pixel_emd(frames, cfg)
    bands = data.draw(st.sampled_from([1, 3]))
    whole = pixel_emd(frames, cfg, bands=bands, out=_garbage_out(OUTPUTS, frames.shape[0], frames.shape[1:], seed))
    for name in OUTPUTS:
        assert np.array_equal(getattr(whole, name), expected[name]), name
    assert dict(whole.overflow) == counts
    stepper = PixelEMDStepper(cfg, bands=bands)
    out = _garbage_out(OUTPUTS, frames.shape[0], frames.shape[1:], seed + 1)
    edges = [0] + list(data.draw(cuts(frames.shape[0]))) + [frames.shape[0]]
    parts = {name: [] for name in OUTPUTS}
    for i, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        r = stepper.process(frames[a:b], last=i == len(edges) - 2, out=out)
        for name in OUTPUTS:
            assert np.shares_memory(getattr(r, name), out[name]) or getattr(r, name).size == 0
            parts[name].append(getattr(r, name).copy())   # the next chunk overwrites them
    for name in OUTPUTS:
        assert np.array_equal(np.concatenate(parts[name]), expected[name]), name
    assert stepper.overflow == counts


def test_out_arrays_for_some_outputs_and_bad_ones_refused():
    cfg = PixelEMDConfig(golden.PixelEMDParams.streaming(neighborhood=8))
    frames = random_clip("noise", 3)
    shape = frames.shape
    whole = pixel_emd(frames, cfg)
    out = _garbage_out(("c", "d"), shape[0] + 2, shape[1:], 0)   # more frames than needed: the first used
    got = pixel_emd(frames, cfg, outputs=("c", "d"), out=dict(out, mask=np.zeros(3)))   # others are ignored
    for name in ("c", "d"):
        assert np.array_equal(getattr(got, name), getattr(whole, name)) and getattr(got, name).base is out[name]
    bad = [({"c": out["c"]}, "no array for the output 'd'"),
           (dict(out, d=out["d"].astype(np.int32)), r"out\['d'\].*int64"),
           (dict(out, d=out["d"][:shape[0] - 1]), r"out\['d'\].*>= 6"),
           (dict(out, d=out["d"][:, :, ::-1]), "C-contiguous"),
           (dict(out, d=out["d"][:, :-1]), "shape"),
           (dict(out, d=out["c"]), "must not overlap"),
           ([out["c"], out["d"]], "dict of output name")]
    for arg, match in bad:
        with pytest.raises(ParameterError, match=match):
            pixel_emd(frames, cfg, outputs=("c", "d"), out=arg)
    ro = out["d"].copy()
    ro.flags.writeable = False
    with pytest.raises(ParameterError, match="writeable"):
        pixel_emd(frames, cfg, outputs=("c", "d"), out=dict(out, d=ro))
