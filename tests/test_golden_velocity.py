"""Tests of the golden-only velocity lateral inhibition (golden/velocity.py, SPEC section 3)."""

import numpy as np
import pytest
from scipy import ndimage

from emdfx_base.clip import to_unit
from emdfx_base.errors import ParameterError
from golden.estmd import ESTMDParams, estmd, gaussian_kernel, retina_blur
from golden.velocity import (
    block_matching, displacement_order, motion_field, surround_kernel, velocity_difference,
    velocity_inhibition,
)

from .test_golden_estmd import clutter_clip


def texture(shape, seed, sigma=1.5):
    rng = np.random.default_rng(seed)
    t = ndimage.gaussian_filter(rng.random(shape), sigma)
    return (t - t.min()) / (t.max() - t.min())


def ref_block_matching(prev, cur, block, search):
    """Per pixel: every displacement's SAD over the zero-extended block, then the tie rule."""
    H, W = cur.shape
    r = block // 2

    def px(img, y, x):
        return img[y, x] if 0 <= y < H and 0 <= x < W else 0.0

    u = np.zeros((H, W), np.int64)
    v = np.zeros((H, W), np.int64)
    raster = [(dv, du) for dv in range(-search, search + 1) for du in range(-search, search + 1)]
    for y in range(H):
        for x in range(W):
            cands = []
            for idx, (dv, du) in enumerate(raster):
                sad = sum(abs(px(cur, y + i, x + j) - px(prev, y + i - dv, x + j - du))
                          for i in range(-r, r + 1) for j in range(-r, r + 1))
                cands.append((sad, abs(du) + abs(dv), idx, du, dv))
            _, _, _, u[y, x], v[y, x] = min(cands)
    return u, v


def test_displacement_order():
    order = displacement_order(1)
    assert order[0] == (0, 0)
    assert order[1:5] == [(-1, 0), (0, -1), (0, 1), (1, 0)]  # |d| = 1 in raster order (v outer)
    assert order[5:] == [(-1, -1), (-1, 1), (1, -1), (1, 1)]
    assert sorted(displacement_order(4)) == [(v, u) for v in range(-4, 5) for u in range(-4, 5)]
    assert displacement_order(0) == [(0, 0)]


@pytest.mark.parametrize("du,dv", [(2, -3), (-1, 0), (0, 1), (4, 4), (-4, 2), (0, 0)])
def test_block_matching_recovers_integer_shift(du, dv):
    big = texture((60, 70), seed=abs(3 * du + dv) + 11)
    prev = big[10:50, 10:60]
    cur = big[10 - dv:50 - dv, 10 - du:60 - du]   # content moved by (du, dv): cur[y, x] = prev[y - dv, x - du]
    u, v = block_matching(prev, cur, block=5, search=4)
    m = 2 + 4  # the block half-width plus the search range: no zero padding inside
    assert np.all(u[m:-m, m:-m] == du)
    assert np.all(v[m:-m, m:-m] == dv)


def test_block_matching_constant_image_ties_to_zero():
    frame = np.full((9, 11), 0.4)
    u, v = block_matching(frame, frame, block=3, search=3)
    assert np.all(u == 0) and np.all(v == 0)


@pytest.mark.parametrize("seed,block,search", [(0, 3, 1), (1, 3, 2), (2, 5, 2)])
def test_block_matching_against_loop_with_ties(seed, block, search):
    # Integer grey levels in {0, 1, 2}: sums are exact, so ties really occur and the tie rule is
    # what decides many pixels (borders included).
    rng = np.random.default_rng(seed)
    prev = rng.integers(0, 3, (7, 8)).astype(np.float64)
    cur = np.roll(prev, (1, -1), axis=(0, 1))
    cur[rng.random(cur.shape) < 0.2] = 1.0
    u, v = block_matching(prev, cur, block, search)
    ru, rv = ref_block_matching(prev, cur, block, search)
    np.testing.assert_array_equal(u, ru)
    np.testing.assert_array_equal(v, rv)


def test_motion_field_first_frame_is_zero():
    big = texture((30, 40), seed=3)
    clip = np.stack([big[5:25, 5 + t:25 + t] for t in range(4)])  # content moves left by 1
    U, V = motion_field(clip, block=5, search=2)
    assert np.all(U[0] == 0) and np.all(V[0] == 0)
    assert np.all(U[1:, 4:-4, 4:-4] == -1) and np.all(V[1:, 4:-4, 4:-4] == 0)


@pytest.mark.parametrize("n", [3, 5, 7, 9])
def test_surround_kernel(n):
    k = surround_kernel(n)
    assert k.shape == (n, n)
    assert k[n // 2, n // 2] == 1.0
    ring = np.ones((n, n), bool)
    ring[1:-1, 1:-1] = False
    assert np.all(k[ring] == -1.0 / (4 * (n - 1)))
    inner = ~ring
    inner[n // 2, n // 2] = False
    assert np.all(k[inner] == 0.0)
    assert abs(k.sum()) < 1e-15


def test_velocity_difference_is_zero_padded_convolution():
    rng = np.random.default_rng(4)
    U = rng.integers(-4, 5, (2, 9, 10)).astype(np.float64)
    V = rng.integers(-4, 5, (2, 9, 10)).astype(np.float64)
    hk = surround_kernel(5)
    du = ndimage.convolve(U, hk[None], mode="constant")
    dv = ndimage.convolve(V, hk[None], mode="constant")
    np.testing.assert_allclose(velocity_difference(U, V, 5), np.hypot(du, dv), rtol=1e-13, atol=1e-14)


def test_uniform_shift_passes_k1_only():
    big = texture((60, 80), seed=5, sigma=2.0)
    clip = np.stack([big[20 - t:50 - t, 10 + 2 * t:60 + 2 * t] for t in range(3)])  # down 1, left 2
    U, V = motion_field(clip)
    w = velocity_difference(U, V, 7)
    m = 2 + 4 + 3  # block half-width + search + surround half-width
    assert np.all(w[1:, m:-m, m:-m] == 0.0)
    f = np.random.default_rng(6).random(clip.shape)
    g = velocity_inhibition(f, w, k1=0.5, k2=3.0)
    np.testing.assert_array_equal(g[1:, m:-m, m:-m], 0.5 * f[1:, m:-m, m:-m])


def test_velocity_inhibition_formula():
    f = np.array([0.0, 1.0, 2.0, 3.0])
    w = np.array([5.0, 0.0, 1.0, 2.0])
    np.testing.assert_array_equal(velocity_inhibition(f, w, 1.0, 1.0), [0.0, 1.0, 4.0, 9.0])
    np.testing.assert_array_equal(velocity_inhibition(f, w, -1.0, 0.5), [0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(velocity_inhibition(f, w, -1.0, 2.0), [0.0, 0.0, 2.0, 9.0])


def test_target_moving_against_background_is_enhanced():
    clip, centres = clutter_clip(size=3, seed=0)
    I = retina_blur(to_unit(clip), gaussian_kernel())
    U, V = motion_field(I)
    w = velocity_difference(U, V)
    m = 10
    # The background moves (u, v) = (-1, +1) and is recovered almost everywhere inside.
    assert np.mean(U[1:, m:-m, m:-m] == -1) > 0.85 and np.mean(V[1:, m:-m, m:-m] == 1) > 0.85
    at_target, elsewhere = [], []
    for t in range(5, clip.shape[0]):
        cy, cx = np.round(centres[t]).astype(int)
        at_target.append(w[t, cy - 1:cy + 2, cx - 1:cx + 2].mean())
        mask = np.zeros(w.shape[1:], bool)
        mask[m:-m, m:-m] = True  # away from the zero-padded borders
        mask[cy - 8:cy + 9, cx - 8:cx + 9] = False
        elsewhere.append(np.median(w[t][mask]))
    assert min(at_target) > 0.3       # the target always differs from its surround
    assert max(elsewhere) == 0.0      # most of the background moves with its surround: w = 0
    # In the pipeline: g over f is 1 + w; the ESTMD with velocity LI still finds the target.
    r = estmd(clip, ESTMDParams(lateral_inhibition="velocity"))
    np.testing.assert_allclose(r.li_off, np.maximum(r.f_off * (1.0 + w), 0.0), rtol=1e-15)
    t = 20
    cy, cx = np.round(centres[t]).astype(int)
    win = (t, slice(cy - 2, cy + 3), slice(cx - 3, cx + 3))
    assert r.li_off[win].max() > 1.3 * r.f_off[win].max()
    hits = 0
    for t in range(10, clip.shape[0]):
        y, x = np.unravel_index(np.argmax(r.output[t]), r.output[t].shape)
        hits += np.hypot(y - centres[t][0], x - centres[t][1]) <= 3
    assert hits >= 0.8 * (clip.shape[0] - 10)


@pytest.mark.parametrize("call,name", [
    (lambda: block_matching(np.zeros((4, 4)), np.zeros((4, 4)), block=4), "block"),
    (lambda: block_matching(np.zeros((4, 4)), np.zeros((4, 4)), search=-1), "search"),
    (lambda: surround_kernel(2), "surround"),
    (lambda: velocity_difference(np.zeros((3, 3)), np.zeros((3, 3)), 6), "surround"),
])
def test_bad_parameters(call, name):
    with pytest.raises(ParameterError, match=name):
        call()
