"""Tests of testvectors.stimuli: determinism, geometry against straightforward references."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emdfx_base.errors import ParameterError
from testvectors import stimuli
from testvectors.stimuli import (STIMULI, Stimulus, describe, looming_boxes, make, moving_bar,
                                 panning_texture, small_target, target_size_series)

RANDOM = ("looming_boxes", "panning_texture", "small_target")


# ----------------------------------------------------------------------------- generic


@pytest.mark.parametrize("name", sorted(STIMULI))
def test_defaults_shape_dtype_and_metadata(name):
    s = make(name)
    assert isinstance(s, Stimulus) and s.name == name
    assert s.frames.dtype == np.uint8 and s.frames.ndim == 3 and s.frames.shape[0] >= 2
    assert s.fps == 30.0
    assert s.description and "\n" not in s.description
    if s.track is not None:
        assert s.track.shape == (s.frames.shape[0], 2) and s.track.dtype == np.float64
    # The params are the arguments that made it: they remake the same bytes.
    assert np.array_equal(make(name, **s.params).frames, s.frames)


@pytest.mark.parametrize("name", sorted(STIMULI))
def test_custom_shape_and_fps(name):
    s = make(name, T=3, H=21, W=37, fps=25.0)
    assert s.frames.shape == (3, 21, 37) and s.fps == 25.0 and s.params["fps"] == 25.0


@pytest.mark.parametrize("name", sorted(STIMULI))
def test_same_seed_same_bytes(name):
    a, b = make(name, seed=7), make(name, seed=7)
    assert a.frames.tobytes() == b.frames.tobytes()
    if a.track is not None:
        assert np.array_equal(a.track, b.track, equal_nan=True)


@pytest.mark.parametrize("name", RANDOM)
def test_different_seed_different_bytes(name):
    assert not np.array_equal(make(name, seed=1).frames, make(name, seed=2).frames)


def test_deterministic_ones_ignore_the_seed():
    assert np.array_equal(moving_bar(seed=1).frames, moving_bar(seed=2).frames)
    assert np.array_equal(small_target(background="uniform", seed=1).frames,
                          small_target(background="uniform", seed=2).frames)


def test_no_global_rng_use():
    np.random.seed(123)
    state = np.random.get_state()[1].copy()
    for name in STIMULI:
        make(name, T=2, H=16, W=16)
    assert np.array_equal(np.random.get_state()[1], state)


@pytest.mark.parametrize("name", ("panning_texture", "looming_boxes"))
def test_uses_the_full_range(name):
    f = make(name).frames
    assert f.min() <= 5 and f.max() >= 250


def test_describe_lists_every_name():
    text = describe()
    lines = text.splitlines()
    assert len(lines) == len(STIMULI)
    for name, line in zip(STIMULI, lines):
        assert line.startswith(name) and len(line.split(None, 1)[1]) > 10


def test_make_unknown_name_lists_valid_ones():
    with pytest.raises(ParameterError) as exc:
        make("moving_blob")
    for name in STIMULI:
        assert name in str(exc.value)


def test_make_unknown_argument():
    with pytest.raises(ParameterError, match="speeed"):
        make("moving_bar", speeed=2.0)


def test_stimulus_checks_its_fields():
    with pytest.raises(ParameterError, match="frames"):
        Stimulus("x", np.zeros((2, 3, 3), np.float64), 30.0, "d")
    with pytest.raises(ParameterError, match="track"):
        Stimulus("x", np.zeros((2, 3, 3), np.uint8), 30.0, "d", np.zeros((3, 2)))


@pytest.mark.parametrize("name, kwargs, word", [
    ("moving_bar", dict(T=1), "T"),
    ("moving_bar", dict(T=2.0), "T"),
    ("moving_bar", dict(H=0), "H"),
    ("moving_bar", dict(W=-3), "W"),
    ("moving_bar", dict(fps=0.0), "fps"),
    ("moving_bar", dict(fps=float("nan")), "fps"),
    ("moving_bar", dict(seed=-1), "seed"),
    ("moving_bar", dict(seed=True), "seed"),
    ("moving_bar", dict(speed=float("inf")), "speed"),
    ("moving_bar", dict(speed=-1.0), "speed"),
    ("moving_bar", dict(speed="fast"), "speed"),
    ("moving_bar", dict(direction="north"), "direction"),
    ("moving_bar", dict(width=0), "width"),
    ("moving_bar", dict(width=40), "width"),
    ("moving_bar", dict(direction="down", H=8, width=9), "width"),
    ("moving_bar", dict(background=1.5), "background"),
    ("moving_bar", dict(contrast=0.9), "contrast"),
    ("panning_texture", dict(velocity=(1.0,)), "velocity"),
    ("panning_texture", dict(velocity=(0.0, float("nan"))), "velocity"),
    ("panning_texture", dict(beta=-1.0), "beta"),
    ("small_target", dict(size=0), "size"),
    ("small_target", dict(size=200), "size"),
    ("small_target", dict(size=65, W=96, H=64), "size"),
    ("small_target", dict(height=80), "height"),
    ("small_target", dict(polarity="grey"), "polarity"),
    ("small_target", dict(background="stars"), "background"),
    ("small_target", dict(contrast=0.6), "contrast"),
    ("small_target", dict(clutter_contrast=-0.1), "clutter_contrast"),
    ("small_target", dict(target_velocity=3.0), "target_velocity"),
    ("small_target", dict(background_velocity=(0, "x")), "background_velocity"),
    ("small_target", dict(start=(0.0, 10.0)), "start"),
    ("small_target", dict(start=(10.0, 95.5)), "start"),
    ("small_target", dict(background_only="yes"), "background_only"),
    ("looming_boxes", dict(depths=()), "depths"),
    ("looming_boxes", dict(depths=(3.0, -1.0)), "depths"),
    ("looming_boxes", dict(depths=5.0), "depths"),
    ("looming_boxes", dict(approach_speed=-0.1), "approach_speed"),
    ("looming_boxes", dict(approach_speed=0.1), "approach_speed"),  # reaches the nearest box
    ("looming_boxes", dict(texture="plaid"), "texture"),
    ("looming_boxes", dict(ground=1), "ground"),
])
def test_argument_validation_names_the_argument(name, kwargs, word):
    with pytest.raises(ParameterError, match=word):
        make(name, **kwargs)


# ----------------------------------------------------------------------------- moving bar


def _centroid(weights, axis_len, axis):
    """Intensity-weighted centroid along one image axis, per frame: the reference measurement."""
    profile = weights.sum(axis=2 if axis == 0 else 1)           # (T, axis_len)
    i = np.arange(axis_len)
    return (profile * i).sum(1) / profile.sum(1)


@pytest.mark.parametrize("direction, axis, sign", [
    ("right", 1, 1), ("left", 1, -1), ("down", 0, 1), ("up", 0, -1)])
@pytest.mark.parametrize("speed", [1.0, 0.5, 0.3, 1.7])
def test_bar_centroid_advances_by_speed(direction, axis, sign, speed):
    s = moving_bar(T=12, H=40, W=40, speed=speed, width=3, direction=direction)
    assert s.frames.min() == 51 and s.frames.max() == 255    # background 0.2, bar 1.0
    w = s.frames.astype(np.float64) - 51.0
    c = _centroid(w, 40, axis)
    # An integer width keeps the area-weighted centroid exact up to 8-bit rounding.
    np.testing.assert_allclose(np.diff(c), sign * speed, atol=0.02)
    np.testing.assert_allclose(c, s.track[:, axis], atol=0.02)
    # The bar spans the whole other axis, uniformly.
    if axis == 1:
        assert np.all(s.frames == s.frames[:, :1, :])
    else:
        assert np.all(s.frames == s.frames[:, :, :1])


def test_bar_level_and_area_are_constant():
    s = moving_bar(T=10, W=50, speed=0.37, width=4.6, contrast=-0.15, background=0.6)
    w = 153.0 - s.frames[:, 0, :].astype(np.float64)       # 0.6 * 255 = 153, a dark bar
    np.testing.assert_allclose(w.sum(1), 4.6 * 0.15 * 255, atol=1.5)
    assert s.frames.min() == round(0.45 * 255)


@settings(max_examples=30, deadline=None)
@given(speed=st.floats(0.0, 2.5), width=st.floats(1.0, 6.0),
       direction=st.sampled_from(["right", "left", "down", "up"]))
def test_bar_track_matches_centroid_any_speed(speed, width, direction):
    s = moving_bar(T=8, H=36, W=36, speed=speed, width=width, direction=direction)
    axis = 1 if direction in ("right", "left") else 0
    c = _centroid(s.frames.astype(np.float64) - 51.0, 36, axis)
    # Box-filter sampling biases the centroid of a non-integer width by at most 1/(8 width).
    np.testing.assert_allclose(c, s.track[:, axis], atol=1.0 / (8.0 * width) + 0.02)


# ----------------------------------------------------------------------------- 1/f texture


def _spectral_slope(img, lo_cycles=6):
    """Slope of log radially averaged power against log frequency (Hann window, log bins)."""
    img = img.astype(np.float64) - img.mean()
    h, w = img.shape
    p = np.abs(np.fft.fft2(img * np.outer(np.hanning(h), np.hanning(w)))) ** 2
    f = np.hypot(np.fft.fftfreq(h)[:, None], np.fft.fftfreq(w)[None, :])
    edges = np.geomspace(lo_cycles / min(h, w), 0.4, 11)
    fm, pm = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        m = (f >= a) & (f < b)
        fm.append(f[m].mean())
        pm.append(p[m].mean())
    return np.polyfit(np.log(fm), np.log(pm), 1)[0]


@pytest.mark.parametrize("beta", [1.0, 2.0, 3.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_texture_power_spectrum_slope(beta, seed):
    s = panning_texture(T=2, H=128, W=160, beta=beta, velocity=(0.3, 0.7), seed=seed)
    for frame in s.frames:
        assert abs(_spectral_slope(frame) + beta) < 0.4


@pytest.mark.parametrize("velocity, t, shift", [
    ((0.0, 1.0), 1, (0, 1)), ((0.0, -2.0), 3, (0, -6)), ((1.0, 0.0), 2, (2, 0)),
    ((0.5, 0.0), 2, (1, 0)), ((0.25, -0.75), 4, (1, -3)), ((-1.5, 0.5), 2, (-3, 1))])
def test_texture_pans_by_velocity(velocity, t, shift):
    s = panning_texture(T=t + 1, H=40, W=50, velocity=velocity, seed=3)
    dy, dx = shift
    a = s.frames[0].astype(int)
    b = s.frames[t].astype(int)
    # frame_t(y, x) = frame_0(y - dy, x - dx) wherever both are inside the window.
    later = b[max(dy, 0):40 + min(dy, 0), max(dx, 0):50 + min(dx, 0)]
    earlier = a[max(-dy, 0):40 + min(-dy, 0), max(-dx, 0):50 + min(-dx, 0)]
    assert np.abs(later - earlier).max() <= 1
    assert np.abs(b - a).max() > 10   # and it did move


def test_texture_mean_grey():
    f = panning_texture(H=96, W=128).frames
    assert abs(f.mean() - 127.5) < 12


# ----------------------------------------------------------------------------- small target


def _blob_centroid(diff):
    """Centroid (y, x) per frame of |diff|, the target's own contribution."""
    w = np.abs(diff)
    yy, xx = np.mgrid[:diff.shape[1], :diff.shape[2]]
    tot = w.sum((1, 2))
    return np.stack([(w * yy).sum((1, 2)) / tot, (w * xx).sum((1, 2)) / tot], axis=1)


@pytest.mark.parametrize("background", ["clutter", "uniform"])
@pytest.mark.parametrize("polarity", ["dark", "light"])
@pytest.mark.parametrize("kwargs", [
    dict(),
    dict(size=1.3, target_velocity=(0.37, -1.21), seed=4),
    dict(size=3, target_velocity=(1.1, 3.3), T=60, seed=5),    # bounces off the edges
    dict(size=1, height=3, target_velocity=(-2.5, 1.7), background_velocity=(0.5, 0.5)),
])
def test_target_track_matches_rendered_blob(background, polarity, kwargs):
    s = small_target(background=background, polarity=polarity, **kwargs)
    ref = small_target(background=background, polarity=polarity, background_only=True, **kwargs)
    assert np.all(np.isnan(ref.track))
    diff = s.frames.astype(np.float64) - ref.frames
    np.testing.assert_array_less(np.hypot(*(_blob_centroid(diff) - s.track).T), 0.5)
    # Darkest (lightest) change is the target's, inside its footprint.
    sign = -1.0 if polarity == "dark" else 1.0
    assert np.all(sign * diff >= 0)
    h = s.params["height"]
    for t in range(s.frames.shape[0]):
        iy, ix = np.unravel_index(np.argmax(sign * diff[t]), diff[t].shape)
        assert abs(iy - s.track[t, 0]) <= h / 2 + 0.5 and abs(ix - s.track[t, 1]) <= s.params["size"] / 2 + 0.5


def test_target_stays_in_frame_and_moves_at_its_velocity():
    s = small_target(T=80, H=30, W=40, size=3, height=5, target_velocity=(0.9, 2.3))
    y, x = s.track.T
    assert np.all(y - 2.5 >= -0.5) and np.all(y + 2.5 <= 29.5)
    assert np.all(x - 1.5 >= -0.5) and np.all(x + 1.5 <= 39.5)
    # Speed is preserved between bounces; a step that hits a wall is reflected (shorter).
    steps = np.abs(np.diff(y))
    assert np.all(steps <= 0.9 + 1e-9) and np.mean(np.isclose(steps, 0.9)) > 0.8
    assert (np.diff(x) < 0).any() and (np.diff(x) > 0).any()


def test_target_start():
    s = small_target(start=(10.0, 20.0), target_velocity=(0.5, 1.0))
    np.testing.assert_allclose(s.track[:3], [[10.0, 20.0], [10.5, 21.0], [11.0, 22.0]])


def test_target_levels():
    s = small_target(background="uniform", size=4, contrast=0.3)
    assert s.frames.min() == round(0.2 * 255) and s.frames.max() == 128
    s = small_target(background="uniform", size=4, polarity="light", contrast=0.3)
    assert s.frames.max() == round(0.8 * 255)


def test_uniform_background_is_flat_and_clutter_moves():
    ref = small_target(background="uniform", background_only=True).frames
    assert np.all(ref == ref[0, 0, 0])
    clutter = small_target(background_only=True, background_velocity=(0.0, -1.0)).frames.astype(int)
    # Content moves left by one pixel per frame.
    assert np.abs(clutter[1, :, :-1] - clutter[0, :, 1:]).max() <= 1


def test_size_series():
    heights = list(range(1, 21))
    series = target_size_series(seed=3)
    assert [s.params["height"] for s in series] == heights
    ref = small_target(seed=3, background_only=True).frames.astype(int)
    base = {k: v for k, v in series[0].params.items() if k != "height"}
    contribution = []
    for h, s in zip(heights, series):
        assert s.params["size"] == 2.0
        assert {k: v for k, v in s.params.items() if k != "height"} == base
        np.testing.assert_array_equal(s.track, series[0].track)   # same motion
        diff = s.frames.astype(int) - ref
        changed = np.argwhere(diff != 0)                          # (t, y, x) of the target's pixels
        ty, tx = s.track[changed[:, 0], 0], s.track[changed[:, 0], 1]
        assert np.all(np.abs(changed[:, 1] - ty) < h / 2 + 0.5)
        assert np.all(np.abs(changed[:, 2] - tx) < 1 + 0.5)
        contribution.append(-diff.sum())
    # Taller targets darken more: the series differs in the target, and only there.
    assert np.all(np.diff(contribution) > 0)


def test_size_series_forwards_and_checks():
    series = target_size_series(heights=[1, 4.5], background="uniform", size=3, polarity="light")
    assert [s.params["height"] for s in series] == [1.0, 4.5]
    assert all(s.params["size"] == 3.0 and s.params["polarity"] == "light" for s in series)
    with pytest.raises(ParameterError, match="height"):
        target_size_series(height=3)
    with pytest.raises(ParameterError, match="heights"):
        target_size_series(heights=[])
    with pytest.raises(ParameterError, match="height"):
        target_size_series(heights=[1, 100])
    with pytest.raises(ParameterError, match="colour"):
        target_size_series(colour="red")


# ----------------------------------------------------------------------------- looming boxes


def _vertical_extent(frames, sky):
    """Rows (first, last) per frame where anything differs from the flat sky."""
    rows = (np.abs(frames.astype(int) - int(sky)) > 20).any(axis=2)
    first = rows.argmax(axis=1)
    last = rows.shape[1] - 1 - rows[:, ::-1].argmax(axis=1)
    return first, last


def test_looming_box_size_follows_one_over_distance():
    T, v = 16, 0.07
    fits = {}
    for d in (3.0, 6.0):
        s = looming_boxes(T=T, H=160, W=280, depths=(d,), approach_speed=v, ground=False)
        sky = s.frames[0, 0, 0]
        first, last = _vertical_extent(s.frames, sky)
        height = last - first + 1.0
        z = d - v * np.arange(T)
        # Perspective: image height = K / distance (+ up to a pixel of edge anti-aliasing).
        k, c = np.polyfit(1.0 / z, height, 1)
        assert abs(c) < 2.0
        assert np.abs(k / z + c - height).max() < 1.5
        fits[d] = (k, height)
        # The box straddles the horizon symmetrically about the tracked centre.
        np.testing.assert_allclose((first + last) / 2.0, s.track[:, 0], atol=1.0)
    # The same box (rank 0 gets the same size) obeys one law at both depths ...
    assert abs(fits[3.0][0] / fits[6.0][0] - 1.0) < 0.05
    # ... so the nearer one grows faster, in pixels and relatively.
    h3, h6 = fits[3.0][1], fits[6.0][1]
    assert h3[-1] - h3[0] > 2 * (h6[-1] - h6[0])
    assert h3[-1] / h3[0] > h6[-1] / h6[0] > 1.0


def test_looming_default_scene_expands():
    s = looming_boxes()
    assert s.frames.shape == (30, 90, 160)
    # The nearest box starts left of the focus of expansion and moves outwards.
    x = s.track[:, 1]
    assert x[0] < (160 - 1) / 2 and np.all(np.diff(x) < 0)
    flat = looming_boxes(ground=False)
    sky = flat.frames[0, 0, 0]
    area = (np.abs(flat.frames.astype(int) - int(sky)) > 20).sum(axis=(1, 2))
    # Counted against the sky level, so texture that happens to average to it is missed: compare
    # over five frames rather than frame to frame.
    assert np.all(area[5:] > area[:-5]) and area[-1] > 1.5 * area[0]


def test_looming_box_ranks_by_depth():
    # Each box alone (all rank 0, so identical boxes): nearer ones cover more and grow more.
    areas = []
    for d in (3.0, 6.0, 12.0):
        f = looming_boxes(depths=(d,), ground=False).frames.astype(int)
        m = np.abs(f - int(f[0, 0, 0])) > 20
        areas.append(m.sum(axis=(1, 2)))
    growth = [a[-1] / a[0] for a in areas]
    assert areas[0][0] > areas[1][0] > areas[2][0]
    assert growth[0] > growth[1] > growth[2] > 1.0


def test_looming_static_camera_is_static():
    s = looming_boxes(T=3, approach_speed=0.0)
    assert np.array_equal(s.frames[0], s.frames[2])


def test_looming_checker_texture_and_ground():
    s = looming_boxes(T=2, texture="checker", seed=1)
    t = looming_boxes(T=2, texture="checker", seed=2)
    above = slice(0, 44)   # above the horizon (row 44.5): sky and the boxes' upper parts
    # The boxes' checkerboard does not depend on the seed; the ground does.
    assert np.array_equal(s.frames[:, above], t.frames[:, above])
    assert not np.array_equal(s.frames[:, -10:], t.frames[:, -10:])
    blocks = [looming_boxes(T=2, seed=k).frames[:, above] for k in (1, 2)]
    assert not np.array_equal(*blocks)
    no_ground = looming_boxes(T=2, ground=False).frames
    assert np.all(no_ground[:, -3:] == no_ground[0, 0, 0])


def test_module_exports():
    assert set(STIMULI) == {"moving_bar", "looming_boxes", "panning_texture", "small_target"}
    assert all(callable(getattr(stimuli, n)) for n in stimuli.__all__ if n not in ("STIMULI", "Stimulus"))


def test_looming_ground_is_a_plane_at_eye_height():
    # White-box on purpose: the camera's focal length and eye height are the module's constants.
    # A floor point seen at (r, c) in frame 0 must appear at the perspective-predicted (r', c') in
    # frame 1 after the camera advanced by v; the image of frame 1 sampled there matches frame 0.
    from scipy.ndimage import map_coordinates

    H, W, v = 181, 241, 0.1
    s = looming_boxes(T=2, H=H, W=W, depths=(50.0,), approach_speed=v)
    f = (W / 2) / np.tan(np.radians(stimuli._HFOV_DEG) / 2)
    cy, cx = (H - 1) / 2, (W - 1) / 2
    r, c = np.mgrid[int(cy) + 25:H, 0:W].astype(np.float64)
    z = f * stimuli._EYE / (r - cy)                       # depth of the floor seen at row r
    rp, cp = cy + f * stimuli._EYE / (z - v), cx + (c - cx) * z / (z - v)
    inside = (rp <= H - 1) & (cp >= 0) & (cp <= W - 1)
    before = s.frames[0][r.astype(int), c.astype(int)][inside].astype(np.float64)
    after = map_coordinates(s.frames[1].astype(np.float64), [rp[inside], cp[inside]], order=1)
    static = s.frames[1][r.astype(int), c.astype(int)][inside].astype(np.float64)
    assert inside.sum() > 2000
    assert np.corrcoef(before, after)[0, 1] > 0.97
    assert np.corrcoef(before, static)[0, 1] < 0.8    # it did move


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_default_target_is_what_the_default_estmd_detects(seed):
    # The default target speed is tuned for the default ESTMD (its lateral inhibition cancels a
    # 2 px target at 2 px/frame): the study default must be a detectable target.
    import golden
    from studies.metrics import hit_rate

    s = small_target(seed=seed)
    assert hit_rate(golden.estmd(s.frames).output, s.track) >= 0.9
