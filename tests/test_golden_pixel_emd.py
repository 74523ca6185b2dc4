"""Tests of golden/pixel_emd.py against independent references written here.

- the thesis preset against a line-by-line port of the MATLAB appendix (in MATLAB's (h, w, n)
  layout, scipy lfilter for ``filter``, ndimage.label for ``imfill``, np.roll for ``circshift``);
- the streaming preset against per-voxel Python loops written from SPEC section 2;
- direction signs on moving bars, pooling variants, hand-computed stage cases, the exactness of the
  thresholds against the integer rule ``|dp| > floor(255 t)``, parameter and input validation.
"""

import dataclasses
import math

import numpy as np
import pytest
from scipy import ndimage
from scipy.signal import lfilter

from emdfx_base.errors import InputError, ParameterError
from golden.pixel_emd import (
    PixelEMDParams, PixelEMDResult, box_blur, emd_products, fir, fir_taps, hg_filters, histeq,
    hysteresis, hysteresis_thesis, neighbour_shift, pixel_emd, pooling, relative_thresholds,
    temporal_derivative,
)

ALL_ATTRIBUTES = ("mask", "hx", "gx", "yr", "yl", "yd", "yu", "dh", "dv", "ch", "cv", "c", "d")


# ---------------------------------------------------------------------------------------------
# Clips


def structured_clip(shape, seed, noise=3):
    """A blocky texture drifting right, a textured square moving down, and a little noise."""
    t_len, h, w = shape
    rng = np.random.default_rng(seed)
    texture = np.kron(rng.integers(40, 216, (h // 3 + 2, w // 3 + 2)), np.ones((3, 3)))[:h, :w]
    square = np.kron(rng.integers(0, 256, (3, 3)), np.ones((2, 2)))
    clip = np.empty(shape)
    for t in range(t_len):
        frame = np.roll(texture, t, axis=1)
        y0 = 2 + t
        rows, cols = max(0, min(6, h - y0)), max(0, min(6, w - 5))
        frame[y0:y0 + rows, 5:5 + cols] = square[:rows, :cols]
        clip[t] = frame
    clip += rng.integers(-noise, noise + 1, shape)
    return np.clip(clip, 0, 255).astype(np.uint8)


def stepped_clip(shape, seed, steps=(0, 0, 5, -5, 20, -20, 40, -40, 80, -80)):
    """Random start frame plus per-pixel steps that fall below, between and above the thresholds."""
    rng = np.random.default_rng(seed)
    p = np.empty(shape, dtype=np.int64)
    p[0] = rng.integers(80, 176, shape[1:])
    for t in range(1, shape[0]):
        p[t] = p[t - 1] + rng.choice(steps, shape[1:])
    return np.clip(p, 0, 255).astype(np.uint8)


def bar_clip(direction, t_len=16, h=24, w=32, width=3):
    """A bright bar on black moving one pixel a frame; "right"/"left" vertical, "down"/"up" horizontal."""
    clip = np.zeros((t_len, h, w), dtype=np.uint8)
    for t in range(t_len):
        pos = 4 + t
        if direction in ("right", "left"):
            clip[t, :, pos:pos + width] = 255
        else:
            clip[t, pos:pos + width, :] = 255
    if direction == "left":
        clip = clip[:, :, ::-1]
    if direction == "up":
        clip = clip[:, ::-1, :]
    return np.ascontiguousarray(clip)


# ---------------------------------------------------------------------------------------------
# 1. Thesis preset against a port of the MATLAB appendix


def matlab_hysteresis3d(array, t1, t2):
    """Port of hysteresis3d(array, t1, t2, 26)."""
    if t1 > t2:
        t1, t2 = t2, t1
    minv = array.min()
    maxv = array.max()
    t1v = t1 * (maxv - minv) + minv
    t2v = t2 * (maxv - minv) + minv
    abovet1 = array > t1v
    seeds = array > t2v
    # imfill(~abovet1, seeds, 26) fills the 26-connected background regions of ~abovet1 (that
    # is, regions of abovet1) that contain a seed.
    bw = ~abovet1
    labels, _ = ndimage.label(~bw, structure=np.ones((3, 3, 3)))
    seed_labels = np.unique(labels[seeds])
    filled = bw | np.isin(labels, seed_labels[seed_labels > 0])
    return (filled & abovet1).astype(np.float64)


def matlab_pixel_emd(x_thw, tl=0.08, th=0.5, hh=5, gg=10, delay=2, shift=1):
    """Port of pixelEMD.m's model section, in MATLAB's (h, w, n) layout."""
    x = np.transpose(np.asarray(x_thw, dtype=np.float64), (1, 2, 0))
    dx = lfilter([1.0, -1.0], [1.0], x, axis=2)
    dx_hat = matlab_hysteresis3d(np.abs(dx), tl, th)
    G = np.zeros(gg + delay)
    H = np.arange(hh, -1, -1) / np.sum(np.arange(1, hh + 1))
    G[delay - 1:] = np.arange(gg, -1, -1) / np.sum(np.arange(1, gg + 1))
    GX = lfilter(G, [1.0], dx_hat, axis=2)
    HX = lfilter(H, [1.0], dx_hat, axis=2)
    GLX = np.roll(GX, -shift, axis=0)
    GRX = np.roll(GX, shift, axis=0)
    GUX = np.roll(GX, -shift, axis=1)
    GDX = np.roll(GX, shift, axis=1)
    YL, YR, YU, YD = HX * GLX, HX * GRX, HX * GUX, HX * GDX
    Ch, Dh = YL * YR, YL - YR
    Cv, Dv = YU * YD, YU - YD
    D = np.sqrt(Dh ** 2 + Dv ** 2)
    C = np.sqrt(Ch ** 2 + Cv ** 2)
    out = dict(mask=dx_hat, hx=HX, gx=GX, yl=YL, yr=YR, yu=YU, yd=YD,
               ch=Ch, dh=Dh, cv=Cv, dv=Dv, d=D, c=C)
    return {k: np.transpose(v, (2, 0, 1)) for k, v in out.items()}


THESIS_CLIPS = {
    "noise": lambda: np.random.default_rng(1).integers(0, 256, (12, 20, 24), dtype=np.uint8),
    "structured": lambda: structured_clip((12, 20, 24), seed=2),
    "structured_float": lambda: structured_clip((12, 20, 24), seed=3) / 255.0 * 0.9 + 0.05,
}


@pytest.mark.parametrize("shift", [1, 2])
@pytest.mark.parametrize("clip_name", sorted(THESIS_CLIPS))
def test_thesis_matches_matlab_port(clip_name, shift):
    clip = THESIS_CLIPS[clip_name]()
    result = pixel_emd(clip, PixelEMDParams.thesis(shift=shift))
    x = clip / 255.0 if clip.dtype == np.uint8 else clip
    ref = matlab_pixel_emd(x, shift=shift)
    # The clips must exercise the correlators, not compare zeros.
    assert np.count_nonzero(ref["c"]) > 0.02 * ref["c"].size
    assert np.count_nonzero(ref["d"]) > 0.02 * ref["d"].size
    assert ref["c"].max() > 0.05 and ref["d"].max() > 0.05
    np.testing.assert_array_equal(result.mask, ref["mask"])
    for name in ref:
        np.testing.assert_allclose(getattr(result, name), ref[name], rtol=0, atol=1e-9, err_msg=name)


def test_thesis_uint8_and_float_input_agree():
    clip = structured_clip((10, 16, 18), seed=4)
    a = pixel_emd(clip, PixelEMDParams.thesis())
    b = pixel_emd(clip / 255.0, PixelEMDParams.thesis())
    for name in ALL_ATTRIBUTES:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# ---------------------------------------------------------------------------------------------
# 2. Streaming preset against per-voxel loops


def loop_reference(frames, p):
    """SPEC section 2, streaming preset, one voxel at a time."""
    t_len, h, w = frames.shape
    if frames.dtype == np.uint8:
        pix = frames.astype(np.int64)
        dx = np.zeros(frames.shape)
        for t in range(1, t_len):
            for y in range(h):
                for x in range(w):
                    dx[t, y, x] = (pix[t, y, x] - pix[t - 1, y, x]) / 255.0
    else:
        dx = np.zeros(frames.shape)
        for t in range(1, t_len):
            for y in range(h):
                for x in range(w):
                    dx[t, y, x] = frames[t, y, x] - frames[t - 1, y, x]
    a = np.abs(dx)
    strong = a > p.th
    weak = a > p.tl
    frames_in_window = {26: (-1, 0, 1), 18: (-1, 0), 8: (0,)}[p.neighborhood]
    mask = np.zeros(frames.shape)
    for t in range(t_len):
        for y in range(h):
            for x in range(w):
                near = False
                for dt in frames_in_window:
                    for dy in (-1, 0, 1):
                        for dxx in (-1, 0, 1):
                            tt, yy, xx = t + dt, y + dy, x + dxx
                            if 0 <= tt < t_len and 0 <= yy < h and 0 <= xx < w and strong[tt, yy, xx]:
                                near = True
                mask[t, y, x] = 1.0 if strong[t, y, x] or (weak[t, y, x] and near) else 0.0

    hx = np.zeros(frames.shape)
    gx = np.zeros(frames.shape)
    if p.filters == "fir":
        s_h = p.h_len * (p.h_len + 1) / 2
        s_g = p.g_len * (p.g_len + 1) / 2
        H = [(p.h_len - k) / s_h for k in range(p.h_len)]
        G = [0.0] * p.g_delay + [(p.g_len - k) / s_g for k in range(p.g_len)]
        for t in range(t_len):
            for y in range(h):
                for x in range(w):
                    hx[t, y, x] = sum(H[k] * mask[t - k, y, x] for k in range(len(H)) if t - k >= 0)
                    gx[t, y, x] = sum(G[k] * mask[t - k, y, x] for k in range(len(G)) if t - k >= 0)
    else:
        def coef(tau):
            return 1.0 - math.exp(-(1000.0 / p.fps) / tau)

        def lp(seq, a_):
            out = [seq[0]]
            for v in seq[1:]:
                out.append(out[-1] + a_ * (v - out[-1]))
            return out

        for y in range(h):
            for x in range(w):
                b = list(mask[:, y, x])
                hh = lp(lp(b, coef(p.tau_l)), coef(p.tau_h))
                gg = lp(lp(lp(b, coef(p.tau_l)), coef(p.tau_h)), coef(p.tau_lp))
                hx[:, y, x] = hh
                gx[:, y, x] = gg

    def g_at(t, y, x):
        return gx[t, y, x] if 0 <= y < h and 0 <= x < w else 0.0

    s = p.shift
    out = {name: np.zeros(frames.shape) for name in ALL_ATTRIBUTES}
    for t in range(t_len):
        for y in range(h):
            for x in range(w):
                yr = hx[t, y, x] * g_at(t, y, x - s)
                yl = hx[t, y, x] * g_at(t, y, x + s)
                yd = hx[t, y, x] * g_at(t, y - s, x)
                yu = hx[t, y, x] * g_at(t, y + s, x)
                dh, dv, ch, cv = yr - yl, yd - yu, yl * yr, yu * yd
                if p.c_pool == "vector":
                    c = math.sqrt(ch * ch + cv * cv)
                elif p.c_pool == "sum":
                    c = ch + cv
                else:
                    c = ch * cv
                values = dict(mask=mask[t, y, x], hx=hx[t, y, x], gx=gx[t, y, x], yr=yr, yl=yl,
                              yd=yd, yu=yu, dh=dh, dv=dv, ch=ch, cv=cv, c=c,
                              d=math.sqrt(dh * dh + dv * dv))
                for name, v in values.items():
                    out[name][t, y, x] = v
    return out


def assert_matches_loop(clip, params):
    result = pixel_emd(clip, params)
    ref = loop_reference(clip, params)
    for name in ALL_ATTRIBUTES:
        np.testing.assert_allclose(getattr(result, name), ref[name], rtol=0, atol=1e-12, err_msg=name)
    return result, ref


@pytest.mark.parametrize("filters", ["fir", "recursive"])
@pytest.mark.parametrize("neighborhood", [26, 18, 8])
def test_streaming_matches_loop_reference(neighborhood, filters):
    clip = stepped_clip((8, 6, 7), seed=10 + neighborhood)
    params = PixelEMDParams.streaming(neighborhood=neighborhood, filters=filters)
    result, ref = assert_matches_loop(clip, params)
    # The clip must exercise the hysteresis: weak-only voxels both kept and dropped.
    a = np.abs(temporal_derivative(clip))
    weak_only = (a > params.tl) & ~(a > params.th)
    assert np.any(weak_only & (ref["mask"] == 1)) and np.any(weak_only & (ref["mask"] == 0))
    assert np.count_nonzero(ref["c"]) > 0 and np.count_nonzero(ref["dh"]) > 0


@pytest.mark.parametrize("overrides", [
    dict(shift=2),
    dict(shift=2, neighborhood=18, filters="recursive", fps=60.0),
    dict(c_pool="sum"),
    dict(c_pool="product", neighborhood=8),
    dict(h_len=3, g_len=6, g_delay=0, tl=0.1, th=0.2),
    dict(h_len=2, g_len=4, g_delay=3),
])
def test_streaming_variants_match_loop_reference(overrides):
    assert_matches_loop(stepped_clip((8, 6, 7), seed=30), PixelEMDParams.streaming(**overrides))


def test_streaming_float_input_matches_loop_reference():
    rng = np.random.default_rng(40)
    clip = np.clip(0.5 + np.cumsum(rng.normal(0, 0.12, (8, 6, 7)), axis=0), 0.0, 1.0)
    assert_matches_loop(clip, PixelEMDParams.streaming())


def test_hysteresis_function_matches_loop_reference_on_larger_clip():
    """The vectorised window against the loop one on more voxels (stage function alone)."""
    clip = stepped_clip((9, 11, 13), seed=50)
    a = np.abs(temporal_derivative(clip))
    for nb in (26, 18, 8):
        p = PixelEMDParams.streaming(neighborhood=nb)
        ref = loop_reference(clip, dataclasses.replace(p, h_len=1, g_len=1))["mask"]
        np.testing.assert_array_equal(hysteresis(a, p.tl, p.th, nb), ref == 1)


# ---------------------------------------------------------------------------------------------
# 3. Direction signs


@pytest.mark.parametrize("filters", ["fir", "recursive"])
def test_direction_signs_streaming(filters):
    params = PixelEMDParams.streaming(filters=filters)
    r = {k: pixel_emd(bar_clip(k), params) for k in ("right", "left", "down", "up")}
    for k in r:
        assert r[k].d.max() > 0.1
    # Horizontal motion: dh carries the sign, dv cancels (full-height bar).
    assert r["right"].dh.sum() > 0 and r["left"].dh.sum() < 0
    assert abs(r["right"].dv.sum()) < 1e-9 * r["right"].dh.sum()
    # Vertical motion.
    assert r["down"].dv.sum() > 0 and r["up"].dv.sum() < 0
    assert abs(r["down"].dh.sum()) < 1e-9 * r["down"].dv.sum()
    # Where the response is strong, its sign is the motion's almost everywhere.
    strong = r["right"].d > 0.5 * r["right"].d.max()
    assert np.mean(r["right"].dh[strong] > 0) > 0.9
    strong = r["down"].d > 0.5 * r["down"].d.max()
    assert np.mean(r["down"].dv[strong] > 0) > 0.9


def test_direction_signs_thesis_matlab_naming():
    """MATLAB's Dh compares neighbours along rows: negative for downward motion; Dv along columns:
    negative for rightward motion."""
    params = PixelEMDParams.thesis()
    down, up = pixel_emd(bar_clip("down"), params), pixel_emd(bar_clip("up"), params)
    right, left = pixel_emd(bar_clip("right"), params), pixel_emd(bar_clip("left"), params)
    assert down.dh.sum() < 0 and up.dh.sum() > 0
    assert right.dv.sum() < 0 and left.dv.sum() > 0
    assert abs(right.dh.sum()) < 1e-9 * abs(right.dv.sum())


@pytest.mark.parametrize("preset", ["streaming", "thesis"])
def test_image_motion_of_bars_in_both_presets(preset):
    """image_motion undoes the thesis naming: (u, v) is rightward/downward for both presets."""
    from golden.pixel_emd import image_motion

    params = getattr(PixelEMDParams, preset)()
    expect = {"right": (1, 0), "left": (-1, 0), "down": (0, 1), "up": (0, -1)}
    for direction, (su, sv) in expect.items():
        r = pixel_emd(bar_clip(direction), params)
        u, v = (float(np.sum(a)) for a in image_motion(r.dh, r.dv, preset))
        main, other = (u, v) if su else (v, u)
        assert np.sign(main) == (su or sv), (direction, u, v)
        assert abs(other) < 1e-9 * abs(main)
    with pytest.raises(ParameterError, match="preset must be one of"):
        image_motion(0.0, 0.0, "matlab")


# ---------------------------------------------------------------------------------------------
# 4. Stages by hand, pooling, options


def test_fir_taps_by_hand():
    H, G = fir_taps(PixelEMDParams())
    np.testing.assert_array_equal(H, np.array([5, 4, 3, 2, 1]) / 15)
    np.testing.assert_array_equal(G, np.array([0, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1]) / 55)
    H, G = fir_taps(PixelEMDParams(h_len=1, g_len=2, g_delay=0))
    np.testing.assert_array_equal(H, [1.0])
    np.testing.assert_allclose(G, [2 / 3, 1 / 3], rtol=0, atol=1e-15)
    H, G = fir_taps(PixelEMDParams(h_len=4, g_len=3, g_delay=2))
    np.testing.assert_allclose(H, [0.4, 0.3, 0.2, 0.1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(G, [0, 0, 0.5, 1 / 3, 1 / 6], rtol=0, atol=1e-15)


def test_fir_equals_lfilter():
    rng = np.random.default_rng(5)
    b = (rng.random((20, 4, 5)) > 0.6).astype(np.float64)
    for taps in fir_taps(PixelEMDParams()) + fir_taps(PixelEMDParams(g_delay=25)):
        np.testing.assert_allclose(fir(b, taps), lfilter(taps, [1.0], b, axis=0), rtol=0, atol=1e-14)


def test_fir_impulse_response_is_the_taps():
    b = np.zeros((15, 1, 1))
    b[0] = 1.0
    hx, gx = hg_filters(b, PixelEMDParams())
    H, G = fir_taps(PixelEMDParams())
    np.testing.assert_allclose(hx[:5, 0, 0], H, rtol=0, atol=1e-15)
    np.testing.assert_allclose(gx[:11, 0, 0], G, rtol=0, atol=1e-15)
    assert np.all(hx[5:] == 0) and np.all(gx[11:] == 0)


def test_recursive_filters_by_hand():
    """Step input: first output equals the input (y[0] = x[0]), then the cascade by hand."""
    params = PixelEMDParams(filters="recursive", fps=50.0, tau_l=10.0, tau_h=20.0, tau_lp=40.0)
    b = np.zeros((3, 1, 1))
    b[1:] = 1.0
    hx, gx = hg_filters(b, params)
    al, ah, alp = (1 - math.exp(-20 / 10), 1 - math.exp(-20 / 20), 1 - math.exp(-20 / 40))
    l1 = [0.0, al, al + al * (1 - al)]
    h1 = [0.0, ah * l1[1], ah * l1[1] + ah * (l1[2] - ah * l1[1])]
    g1 = [0.0, alp * h1[1], alp * h1[1] + alp * (h1[2] - alp * h1[1])]
    np.testing.assert_allclose(hx[:, 0, 0], h1, rtol=0, atol=1e-15)
    np.testing.assert_allclose(gx[:, 0, 0], g1, rtol=0, atol=1e-15)


def test_temporal_derivative_by_hand():
    p = np.array([10, 30, 25], dtype=np.uint8).reshape(3, 1, 1)
    np.testing.assert_allclose(temporal_derivative(p)[:, 0, 0], [0, 20 / 255, -5 / 255], rtol=0, atol=0)
    np.testing.assert_allclose(temporal_derivative(p, "x0")[:, 0, 0], [10 / 255, 20 / 255, -5 / 255],
                               rtol=0, atol=0)
    x = np.array([0.25, 0.5, 0.125]).reshape(3, 1, 1)
    np.testing.assert_array_equal(temporal_derivative(x)[:, 0, 0], [0, 0.25, -0.375])
    with pytest.raises(ParameterError, match="start"):
        temporal_derivative(x, "first")


def test_hysteresis_windows_by_hand():
    # Space: a strong pixel keeps weak pixels next to it, not two columns away.
    a = np.array([[[0.1, 0.3, 0.1, 0.0, 0.1]]])
    for nb in (26, 18, 8):
        np.testing.assert_array_equal(hysteresis(a, 0.05, 0.25, nb)[0, 0], [1, 1, 1, 0, 0])
    # Time: weak before and after a strong voxel.
    a = np.array([0.1, 0.3, 0.1, 0.1]).reshape(4, 1, 1)
    np.testing.assert_array_equal(hysteresis(a, 0.05, 0.25, 26)[:, 0, 0], [1, 1, 1, 0])
    np.testing.assert_array_equal(hysteresis(a, 0.05, 0.25, 18)[:, 0, 0], [0, 1, 1, 0])
    np.testing.assert_array_equal(hysteresis(a, 0.05, 0.25, 8)[:, 0, 0], [0, 1, 0, 0])
    # Thresholds are strict.
    a = np.array([0.05, 0.25, 0.05]).reshape(3, 1, 1)
    np.testing.assert_array_equal(hysteresis(a, 0.05, 0.25, 26)[:, 0, 0], [0, 0, 0])
    with pytest.raises(ParameterError, match="neighborhood"):
        hysteresis(a, 0.05, 0.25, 6)


def test_hysteresis_thesis_follows_whole_components():
    """A diagonal chain of weak voxels through time, seeded by one strong voxel."""
    a = np.zeros((5, 5, 5))
    a[0, 0, 0] = 0.9
    for k in range(1, 5):
        a[k, k, k] = 0.3
    a[2, 4, 0] = 0.3                       # weak, isolated: dropped by every rule
    full = hysteresis_thesis(a, 0.2, 0.5, relative=False)
    expected = np.zeros(a.shape, bool)
    for k in range(5):
        expected[k, k, k] = True
    np.testing.assert_array_equal(full, expected)
    # The one-step streaming rule keeps only the neighbour of the strong voxel.
    one_step = hysteresis(a, 0.2, 0.5, 26)
    assert one_step.sum() == 2 and one_step[0, 0, 0] and one_step[1, 1, 1]
    # Diagonal links break under 6- and 18-connectivity.
    assert hysteresis_thesis(a, 0.2, 0.5, relative=False, connectivity=6).sum() == 1
    assert hysteresis_thesis(a, 0.2, 0.5, relative=False, connectivity=18).sum() == 1
    # Relative: range [0, 0.9] -> thresholds 0.18 and 0.45, the same mask.
    np.testing.assert_array_equal(hysteresis_thesis(a, 0.2, 0.5), full)


def test_relative_thresholds_by_hand():
    a = np.array([0.1, 0.3, 0.5])
    t1, t2 = relative_thresholds(a, 0.25, 0.5)
    assert t1 == pytest.approx(0.2, abs=1e-15) and t2 == pytest.approx(0.3, abs=1e-15)


def test_neighbour_shift_by_hand():
    g = np.arange(12.0).reshape(3, 4)
    np.testing.assert_array_equal(neighbour_shift(g, 0, 1), [[1, 2, 3, 0], [5, 6, 7, 0], [9, 10, 11, 0]])
    np.testing.assert_array_equal(neighbour_shift(g, -1, 0), [[0, 0, 0, 0], [0, 1, 2, 3], [4, 5, 6, 7]])
    np.testing.assert_array_equal(neighbour_shift(g, 0, -2, wrap=True),
                                  [[2, 3, 0, 1], [6, 7, 4, 5], [10, 11, 8, 9]])
    np.testing.assert_array_equal(neighbour_shift(g, 3, 0), np.zeros((3, 4)))
    np.testing.assert_array_equal(neighbour_shift(g, 1, 0, wrap=True), np.roll(g, -1, axis=0))


def test_emd_products_by_hand():
    """One hx pixel between gx neighbours of known values, in both conventions."""
    hx = np.zeros((1, 3, 3))
    hx[0, 1, 1] = 0.5
    gx = np.array([[[0.0, 0.1, 0.0], [0.2, 0.0, 0.3], [0.0, 0.4, 0.0]]])
    p = emd_products(hx, gx, 1)
    assert p.yr[0, 1, 1] == 0.5 * 0.2 and p.yl[0, 1, 1] == 0.5 * 0.3
    assert p.yd[0, 1, 1] == 0.5 * 0.1 and p.yu[0, 1, 1] == 0.5 * 0.4
    assert p.dh[0, 1, 1] == pytest.approx(0.1 - 0.15) and p.dv[0, 1, 1] == pytest.approx(0.05 - 0.2)
    assert p.ch[0, 1, 1] == pytest.approx(0.1 * 0.15) and p.cv[0, 1, 1] == pytest.approx(0.05 * 0.2)
    m = emd_products(hx, gx, 1, wrap=True, convention="matlab")
    assert m.yl[0, 1, 1] == 0.5 * 0.4 and m.yr[0, 1, 1] == 0.5 * 0.1      # along rows
    assert m.yu[0, 1, 1] == 0.5 * 0.3 and m.yd[0, 1, 1] == 0.5 * 0.2      # along columns
    assert m.dh[0, 1, 1] == pytest.approx(0.2 - 0.05)
    with pytest.raises(ParameterError, match="convention"):
        emd_products(hx, gx, 1, convention="python")


def test_pooling_by_hand():
    dh, dv, ch, cv = (np.array([v]) for v in (0.3, -0.4, 0.6, 0.8))
    for c_pool, expected in (("vector", 1.0), ("sum", 1.4), ("product", 0.48)):
        c, d = pooling(dh, dv, ch, cv, c_pool)
        assert c[0] == pytest.approx(expected, abs=1e-15) and d[0] == pytest.approx(0.5, abs=1e-15)
    with pytest.raises(ParameterError, match="c_pool"):
        pooling(dh, dv, ch, cv, "max")


def test_c_pool_variants_on_a_clip():
    clip = structured_clip((14, 20, 24), seed=6)
    base = pixel_emd(clip)
    assert np.any(base.ch * base.cv > 0)           # both axes respond somewhere
    s = pixel_emd(clip, PixelEMDParams(c_pool="sum"))
    p = pixel_emd(clip, PixelEMDParams(c_pool="product"))
    np.testing.assert_allclose(base.c, np.hypot(base.ch, base.cv), rtol=0, atol=1e-15)
    np.testing.assert_allclose(s.c, base.ch + base.cv, rtol=0, atol=1e-15)
    np.testing.assert_allclose(p.c, base.ch * base.cv, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(s.d, base.d)


def test_shift_two_reaches_two_pixels():
    """With shift 2, a gx two pixels left of the hx pixel feeds yr, one pixel away does not."""
    hx = np.zeros((1, 1, 5))
    hx[0, 0, 2] = 1.0
    gx = np.zeros((1, 1, 5))
    gx[0, 0, 0] = 0.5
    gx[0, 0, 1] = 0.25
    p = emd_products(hx, gx, 2)
    assert p.yr[0, 0, 2] == 0.5 and p.yl[0, 0, 2] == 0.0 and p.dh[0, 0, 2] == 0.5


def test_ranges():
    r = pixel_emd(structured_clip((14, 20, 24), seed=7))
    for name in ("hx", "gx", "yr", "yl", "yd", "yu"):
        v = getattr(r, name)
        assert v.min() >= 0 and v.max() <= 1 + 1e-12, name
    assert np.abs(r.dh).max() <= 1 and np.abs(r.dv).max() <= 1
    assert r.c.max() <= math.sqrt(2) and r.d.max() <= math.sqrt(2)
    assert set(np.unique(r.mask)) <= {0.0, 1.0}


def test_histeq_by_hand_and_in_pipeline():
    frame = np.array([[[0, 0, 128, 255]]], dtype=np.uint8)
    np.testing.assert_array_equal(histeq(frame), [[[0.5, 0.5, 0.75, 1.0]]])
    np.testing.assert_array_equal(histeq(frame / 255.0), histeq(frame))
    clip = structured_clip((8, 10, 12), seed=8)
    for preset in ("streaming", "thesis"):
        with_eq = pixel_emd(clip, PixelEMDParams(preset=preset, histeq=True))
        by_hand = pixel_emd(histeq(clip), PixelEMDParams(preset=preset))
        np.testing.assert_array_equal(with_eq.c, by_hand.c)
        np.testing.assert_array_equal(with_eq.mask, by_hand.mask)


def test_display_blur_is_zero_padded_box_mean():
    clip = structured_clip((8, 10, 12), seed=9)
    plain = pixel_emd(clip, PixelEMDParams.thesis())
    blurred = pixel_emd(clip, PixelEMDParams.thesis(display_blur=5))
    for name in ("c", "d"):
        src = getattr(plain, name)
        padded = np.pad(src, ((0, 0), (2, 2), (2, 2)))
        ref = np.zeros_like(src)
        for t in range(src.shape[0]):
            for y in range(src.shape[1]):
                for x in range(src.shape[2]):
                    ref[t, y, x] = padded[t, y:y + 5, x:x + 5].sum() / 25
        np.testing.assert_allclose(getattr(blurred, name), ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(blurred.dh, plain.dh)       # only the display figures change
    np.testing.assert_array_equal(box_blur(plain.c, 1), plain.c)
    with pytest.raises(ParameterError, match="odd"):
        box_blur(plain.c, 4)


def test_result_arrays_and_types():
    clip = structured_clip((6, 8, 9), seed=11)
    r = pixel_emd(clip)
    assert isinstance(r, PixelEMDResult) and r.params == PixelEMDParams()
    arrays = r.arrays()
    assert tuple(arrays) == ("mask", "hx", "gx", "dh", "dv", "ch", "cv", "c", "d")
    for name in ALL_ATTRIBUTES:
        v = getattr(r, name)
        assert v.dtype == np.float64 and v.shape == clip.shape, name
    # The 26-neighbourhood result still has T frames (frame T is zero padding).
    assert r.mask.shape[0] == clip.shape[0]


# ---------------------------------------------------------------------------------------------
# 5. Threshold exactness against the integer rule |dp| > floor(255 t)


def integer_mask(p, tl, th, neighborhood):
    """The integer model's mask, written with padding and explicit window offsets."""
    dp = np.zeros(p.shape, dtype=np.int64)
    dp[1:] = p[1:].astype(np.int64) - p[:-1]
    ad = np.abs(dp)
    strong = ad > math.floor(255 * th)
    weak = ad > math.floor(255 * tl)
    padded = np.pad(strong, 1)
    t_len, h, w = p.shape
    near = np.zeros(p.shape, bool)
    for dt in {26: (-1, 0, 1), 18: (-1, 0), 8: (0,)}[neighborhood]:
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                near |= padded[1 + dt:1 + dt + t_len, 1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
    return strong | (weak & near)


@pytest.mark.parametrize("tl,th", [(0.05, 0.25), (0.1, 0.2), (0.2, 0.25), (0.05, 0.1)])
def test_streaming_mask_equals_integer_thresholds(tl, th):
    # Steps right at the integer thresholds, one below and one above, so ties are common.
    critical = sorted({math.floor(255 * t) + k for t in (tl, th) for k in (-1, 0, 1)})
    steps = tuple(critical) + tuple(-s for s in critical) + (0,)
    for seed in range(3):
        clip = stepped_clip((10, 12, 14), seed=100 + seed, steps=steps)
        assert np.any(np.abs(np.diff(clip.astype(int), axis=0)) == math.floor(255 * th))
        for nb in (26, 18, 8):
            r = pixel_emd(clip, PixelEMDParams.streaming(tl=tl, th=th, neighborhood=nb))
            np.testing.assert_array_equal(r.mask, integer_mask(clip, tl, th, nb))


def test_float_threshold_equals_integer_threshold_everywhere():
    """``|dp| / 255 > t`` and ``|dp| > floor(255 t)`` agree for every step and every threshold at
    which either side can change (k/255 and its two float neighbours), plus a dense grid."""
    dp = np.arange(-255, 256)
    p = np.zeros((2, 1, dp.size), dtype=np.uint8)
    p[0, 0] = np.where(dp < 0, -dp, 0)
    p[1, 0] = np.where(dp > 0, dp, 0)
    a = np.abs(temporal_derivative(p))[1, 0]
    ks = np.arange(256) / 255.0
    thresholds = np.concatenate([ks, np.nextafter(ks, 2.0), np.nextafter(ks, -1.0)[1:],
                                 np.linspace(0.0, 1.0, 2001), [0.05, 0.08, 0.1, 0.2, 0.25, 0.5]])
    for t in thresholds:
        np.testing.assert_array_equal(a > t, np.abs(dp) > math.floor(255 * t), err_msg=repr(t))


# ---------------------------------------------------------------------------------------------
# Parameters and inputs


def test_presets():
    assert PixelEMDParams() == PixelEMDParams.streaming()
    s = PixelEMDParams.streaming()
    assert (s.tl, s.th, s.neighborhood, s.filters, s.c_pool) == (0.05, 0.25, 26, "fir", "vector")
    assert (s.relative_thresholds, s.wrap, s.derivative_start, s.convention) == (False, False, "zero", "ours")
    t = PixelEMDParams.thesis()
    assert (t.tl, t.th, t.h_len, t.g_len, t.g_delay, t.shift) == (0.08, 0.5, 5, 10, 1, 1)
    assert (t.relative_thresholds, t.wrap, t.derivative_start, t.convention) == (True, True, "x0", "matlab")
    assert (t.histeq, t.display_blur) == (False, 0)
    assert PixelEMDParams.thesis(tl=0.1).tl == 0.1
    assert dataclasses.replace(t, fps=60).fps == 60.0 and t.with_fps(25).fps == 25.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.tl = 0.2
    with pytest.raises(ParameterError, match="fps"):
        dataclasses.replace(s, fps=0)


@pytest.mark.parametrize("overrides,name", [
    (dict(tl=-0.01), "tl"),
    (dict(tl=0.3), "tl"),                 # tl >= th (0.25)
    (dict(tl=0.25), "tl"),
    (dict(th=1.5), "th"),
    (dict(tl=float("nan")), "tl"),
    (dict(th="0.3"), "th"),
    (dict(h_len=0), "h_len"),
    (dict(g_len=-2), "g_len"),
    (dict(g_len=2.5), "g_len"),
    (dict(g_delay=-1), "g_delay"),
    (dict(shift=-1), "shift"),
    (dict(neighborhood=6), "neighborhood"),
    (dict(neighborhood=26.5), "neighborhood"),
    (dict(filters="iir"), "filters"),
    (dict(c_pool="max"), "c_pool"),
    (dict(preset="fast"), "preset"),
    (dict(tau_l=0), "tau_l"),
    (dict(tau_h=-20), "tau_h"),
    (dict(tau_lp=float("inf")), "tau_lp"),
    (dict(fps=0), "fps"),
    (dict(fps=-30), "fps"),
    (dict(fps=float("nan")), "fps"),
    (dict(display_blur=-1), "display_blur"),
    (dict(display_blur=4), "display_blur"),
    (dict(histeq="yes"), "histeq"),
])
def test_parameter_errors_name_the_parameter(overrides, name):
    with pytest.raises(ParameterError, match=name):
        PixelEMDParams(**overrides)


def test_thesis_preset_refuses_other_neighbourhoods():
    with pytest.raises(ParameterError, match="neighborhood"):
        PixelEMDParams.thesis(neighborhood=8)


def test_params_object_is_checked():
    with pytest.raises(ParameterError, match="PixelEMDParams"):
        pixel_emd(np.zeros((3, 4, 4), np.uint8), params={"tl": 0.1})


@pytest.mark.parametrize("frames,match", [
    (np.zeros((4, 4), np.uint8), "3 dimensions"),
    (np.zeros((2, 4, 4, 3), np.uint8), "3 dimensions"),
    (np.zeros((3, 4, 4), np.int32), "int32"),
    (np.full((3, 4, 4), np.nan), "NaN"),
    (np.zeros((0, 4, 4), np.uint8), "empty"),
    (np.zeros((3, 0, 4), np.uint8), "empty"),
    (np.zeros((1, 4, 4), np.uint8), "frame"),
    (np.full((3, 4, 4), 1.5), r"\[0, 1\]"),
])
def test_bad_inputs(frames, match):
    for params in (PixelEMDParams.streaming(), PixelEMDParams.thesis()):
        with pytest.raises(InputError, match=match):
            pixel_emd(frames, params)


def test_shift_must_fit_the_frame():
    import golden
    from emdfx_base.errors import ParameterError

    frames = np.zeros((3, 2, 8), np.uint8)
    golden.pixel_emd(frames, golden.PixelEMDParams(shift=6))      # 6 <= 8 - 2; the height does not matter
    for shift in (7, 8, 100):
        with pytest.raises(ParameterError, match=f"shift={shift} needs a frame"):
            golden.pixel_emd(frames, golden.PixelEMDParams(shift=shift))


# ---------------------------------------------------------------------------------------------
# Chunked runs (PixelEMDStepper): any chunk boundaries give the whole-clip result


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from golden.pixel_emd import PixelEMDStepper  # noqa: E402

from .stream_helpers import cuts, run_chunks  # noqa: E402

_STREAM_OPTIONS = [
    {}, {"neighborhood": 18}, {"neighborhood": 8}, {"filters": "recursive"},
    {"filters": "recursive", "neighborhood": 8, "fps": 60.0}, {"histeq": True, "display_blur": 3},
    {"c_pool": "sum", "g_delay": 0, "shift": 2, "h_len": 1}, {"c_pool": "product", "g_len": 14},
]


@settings(max_examples=60, deadline=None)
@given(options=st.sampled_from(_STREAM_OPTIONS), seed=st.integers(0, 2 ** 16), data=st.data(),
       floats=st.booleans())
def test_stepper_any_chunks_equal_whole_clip(options, seed, data, floats):
    clip = structured_clip((17, 10, 13), seed)
    if floats:
        clip = clip / 255.0
    params = PixelEMDParams.streaming(**options)
    whole = pixel_emd(clip, params)
    got = run_chunks(PixelEMDStepper(params), clip, data.draw(cuts(17)), ALL_ATTRIBUTES)
    for name in ALL_ATTRIBUTES:
        # Bit for bit: the state carry repeats the whole-clip arithmetic exactly.
        np.testing.assert_array_equal(got[name], getattr(whole, name), err_msg=f"{options} {name}")


def test_stepper_lag_and_flush():
    clip = structured_clip((6, 8, 9), 3)
    whole = pixel_emd(clip)
    st26 = PixelEMDStepper(PixelEMDParams.streaming())
    assert st26.lag == 1
    first = st26.process(clip[:1])
    assert first.mask.shape == (0, 8, 9)             # frame 0 waits for frame 1
    rest = st26.process(clip[1:])
    assert rest.mask.shape == (5, 8, 9)
    last = st26.flush()                              # frame 5, decided with nothing after the clip
    np.testing.assert_array_equal(last.mask, whole.mask[5:])
    with pytest.raises(ParameterError, match="flushed"):
        st26.process(clip[:2])
    st8 = PixelEMDStepper(PixelEMDParams.streaming(neighborhood=8))
    assert st8.lag == 0 and st8.process(clip[:1]).mask.shape == (1, 8, 9)
    assert st8.flush().mask.shape == (0, 8, 9)


def test_stepper_refuses_thesis_and_bad_chunks():
    with pytest.raises(ParameterError, match="thesis preset cannot run in chunks"):
        PixelEMDStepper(PixelEMDParams.thesis())
    st = PixelEMDStepper()
    with pytest.raises(InputError, match="no frame"):
        st.flush()
    st.process(np.zeros((2, 4, 5), np.uint8))
    with pytest.raises(InputError, match="chunk of 4x5 pixels after chunks of 5x4"):
        st.process(np.zeros((2, 5, 4), np.uint8))
    with pytest.raises(InputError, match="empty"):
        st.process(np.zeros((0, 4, 5), np.uint8))
