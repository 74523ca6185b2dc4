"""Tests of emdfx.pictures: panel geometry and colours, movie frames, MP4 and GIF output."""

import imageio.v3 as iio
import imageio_ffmpeg
import matplotlib
import numpy as np
import pytest

from emdfx import pictures
from emdfx.io import read_clip
from emdfx_base.errors import ParameterError

JET_LOW = np.array([0, 0, 128])    # matplotlib's jet at 0: (0, 0, 0.5)
JET_HIGH = np.array([128, 0, 0])   # and at 1: (0.5, 0, 0)


def near(img, colour, tol=6):
    return np.all(np.abs(img[..., :3].astype(int) - colour) <= tol, axis=-1)


def test_select_frames():
    assert pictures.select_frames(40, 4) == [5, 15, 25, 35]   # centres of 4 equal segments
    assert pictures.select_frames(3, 10) == [0, 1, 2]         # never more than the clip has
    assert pictures.select_frames(10, 0) == []
    assert pictures.select_frames(10, panel_frames=[7, 2, 7]) == [2, 7]
    with pytest.raises(ParameterError, match="outside the clip"):
        pictures.select_frames(10, panel_frames=[3, 10])
    assert pictures.parse_panel_frames("3,10,20") == [3, 10, 20]
    with pytest.raises(ParameterError, match="--panel-frames"):
        pictures.parse_panel_frames("3,x")


def test_jet_endpoints_and_middle():
    rgb = pictures.jet(np.array([0.0, 0.5, 1.0, -3.0, 7.0]), 0.0, 1.0)
    assert rgb[0].tolist() == JET_LOW.tolist()
    assert rgb[2].tolist() == JET_HIGH.tolist()
    assert rgb[1][1] > 240  # green at the middle of jet
    assert rgb[3].tolist() == JET_LOW.tolist() and rgb[4].tolist() == JET_HIGH.tolist()  # clipped
    # Against matplotlib's own colormap call, one LUT bin apart at most.
    x = np.linspace(0, 1, 101)
    ref = (matplotlib.colormaps["jet"](x)[:, :3] * 255).round().astype(int)
    assert np.abs(pictures.jet(x).astype(int) - ref).max() <= 5


def _rgba(fig):
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)


def _pixels_of(fig, ax, img):
    """Pixel box ``(rows, cols)`` slices of ``ax`` in the rendered image ``img`` (row 0 at the top)."""
    b = ax.get_window_extent()
    h = img.shape[0]
    return slice(int(h - b.y1) + 1, int(h - b.y0) - 1), slice(int(b.x0) + 1, int(b.x1) - 1)


def _to_data(fig, ax, img, rows, cols):
    """Rendered pixel ``(row, col)`` -> data ``(y, x)`` of ``ax``."""
    h = img.shape[0]
    x, y = ax.transData.inverted().transform(np.stack([cols + 0.5, h - rows - 0.5], axis=1)).T
    return y, x


def _hue(rgb):
    import colorsys
    r, g, b = (np.asarray(rgb, float) / 255.0)
    return colorsys.rgb_to_hsv(r, g, b)[0] * 360.0


@pytest.fixture(scope="module")
def target_run():
    from golden import ESTMDParams, estmd
    from testvectors import stimuli

    stim = stimuli.small_target(T=40, H=64, W=128, size=2, polarity="dark", background="clutter",
                                target_velocity=(0.3, 1.2), background_velocity=(0.0, -1.0))
    out = estmd(stim.frames, ESTMDParams(fps=stim.fps)).output
    return stim, out


def test_estmd_figure_has_its_parts(target_run):
    from matplotlib.colors import LogNorm

    stim, out = target_run
    t = 30
    y, x = np.unravel_index(np.argmax(out[t]), out[t].shape)
    fig, parts = pictures.estmd_figure(stim.frames[t], out[t], t=t, peak=(y, x), truth=stim.track[t],
                                       track=stim.track[:t + 1], title="x")
    assert fig.get_size_inches()[0] * fig.dpi == pictures.PANEL_WIDTH >= 960
    assert parts["intensity"].get_title() == f"intensity (frame {t})"
    assert "log scale" in parts["output"].get_title()
    assert isinstance(parts["norm"], LogNorm)
    assert parts["norm"].vmax == pytest.approx(out[t].max())
    assert parts["norm"].vmin == pytest.approx(out[t].max() * 10.0 ** -pictures.DECADES)
    cb = parts["colorbar"]
    assert "change of P" in cb.ax.get_ylabel()
    fig.canvas.draw()
    assert cb.ax.yaxis.get_offset_text().get_text() == ""   # no detached "1e-14"
    assert parts["inset"] is not None and parts["inset"] in parts["output"].child_axes
    assert parts["intensity_inset"] in parts["intensity"].child_axes
    x0, x1 = sorted(parts["inset"].get_xlim())
    assert x0 < x < x1                                      # the inset is centred on the peak
    labels = [t.get_text() for t in parts["legend"].get_texts()]
    assert labels == ["target track", "true target", "output peak"]


def test_estmd_panel_brightest_region_lies_at_the_target(target_run, tmp_path):
    """The top colour of the output's scale appears, outside the zoom inset, only at the target."""
    stim, out = target_run
    top = (np.array(matplotlib.colormaps[pictures.OUTPUT_CMAP](1.0)[:3]) * 255).round().astype(int)
    for t in (20, 30, 39):
        y, x = np.unravel_index(np.argmax(out[t]), out[t].shape)
        fig, parts = pictures.estmd_figure(stim.frames[t], out[t], t=t, peak=(y, x), truth=stim.track[t])
        img = _rgba(fig)
        rows, cols = _pixels_of(fig, parts["output"], img)
        tile = img[rows, cols]
        hot = near(tile, top, 12)
        ir, ic = _pixels_of(fig, parts["inset"], img)
        hot[max(ir.start - rows.start - 3, 0):ir.stop - rows.start + 3, max(ic.start - cols.start - 3, 0):ic.stop - cols.start + 3] = False
        rr, cc = np.nonzero(hot)
        assert rr.size > 4
        yy, xx = _to_data(fig, parts["output"], img, rr + rows.start, cc + cols.start)
        dist = np.hypot(yy - stim.track[t, 0], xx - stim.track[t, 1])
        assert np.median(dist) <= 3.0, (t, np.median(dist))
    path = pictures.estmd_panel(tmp_path / "p.png", stim.frames[30], out[30], t=30, peak=(1, 1))
    png = iio.imread(path)
    assert png.shape[1] == pictures.PANEL_WIDTH


def test_estmd_figure_without_response():
    fig, parts = pictures.estmd_figure(np.zeros((20, 30), np.uint8), np.zeros((20, 30)), peak=None)
    assert parts["inset"] is None and parts["norm"] is None
    assert any("no response" in t.get_text() for t in parts["output"].texts)


def test_estmd_figure_subsampled_output_covers_the_frame():
    out = np.zeros((10, 15))
    out[4, 7] = 2e-9
    fig, parts = pictures.estmd_figure(np.zeros((30, 45), np.uint8), out, peak=(13.0, 22.0), scale=3)
    (im,) = parts["output"].get_images()
    assert im.get_extent() == [-0.5, 44.5, 29.5, -0.5]


def test_flow_colours_follow_the_middlebury_wheel():
    """Full-magnitude colours by hand from the wheel of colorcode.cpp (55 colours)."""
    wheel = pictures.flow_wheel()
    assert wheel.shape == (55, 3)
    assert (wheel[0] * 255).tolist() == [255, 0, 0] and (wheel[15] * 255).tolist() == [255, 255, 0]
    assert pictures.flow_colours(1.0, 0.0, 1.0).tolist() == [255, 0, 0]       # rightward: red (wheel[0])
    assert pictures.flow_colours(1.0, -1e-9, 1.0).tolist() == [255, 0, 43]    # a hair upward: wheel[54]
    assert pictures.flow_colours(0.0, 1.0, 1.0).tolist() == [255, 229, 0]     # downward: yellow-orange
    assert pictures.flow_colours(-1.0, 0.0, 1.0).tolist() == [0, 209, 255]    # leftward: cyan-blue (wheel[27])
    assert pictures.flow_colours(0.0, 0.0, 1.0).tolist() == [255, 255, 255]   # no motion: white
    half = pictures.flow_colours(0.5, 0.0, 1.0).astype(int)
    assert half.tolist() == [255, 127, 127]                                   # half magnitude: paler
    assert pictures.flow_colours(3.0, 0.0, 1.0).tolist() == [191, 0, 0]       # beyond the scale: 0.75 x


@pytest.mark.parametrize("preset", ["streaming", "thesis"])
@pytest.mark.parametrize("direction, hue", [("right", 356), ("down", 54), ("left", 192)])
def test_pixel_emd_panel_flow_colour_of_a_moving_bar(direction, hue, preset, tmp_path):
    """The flow tile of a bar moving right, down or left has the wheel's hue for that direction,
    under both presets (the thesis preset's MATLAB naming is undone)."""
    from golden import PixelEMDParams, pixel_emd
    from testvectors import stimuli

    stim = stimuli.moving_bar(T=24, H=48, W=64, direction=direction, speed=1.0, width=3)
    r = pixel_emd(stim.frames, getattr(PixelEMDParams, preset)())
    t = 14
    fig, parts = pictures.pixel_emd_figure(stim.frames[t], r.c[t], r.d[t], r.dh[t], r.dv[t], t=t, preset=preset)
    img = _rgba(fig)
    rows, cols = _pixels_of(fig, parts["flow"], img)
    tile = img[rows, cols]
    mx, mn = tile.max(axis=-1), tile.min(axis=-1)
    strong = (mx - mn) > 0.5 * 255                                   # well-saturated pixels
    hues = np.array([_hue(p) for p in tile[strong]])
    assert hues.size > 50
    off = (hues - hue + 180.0) % 360.0 - 180.0                      # circular difference
    assert abs(np.median(off)) <= 8.0, np.median(off)
    words = " ".join(t.get_text() for t in parts["words"].texts)
    assert {"right": "rightward", "down": "downward", "left": "leftward"}[direction] in words
    assert parts["wheel"].get_images()                                # the wheel legend is drawn
    assert [t.get_text() for t in parts["wheel"].texts] == ["right", "left", "down", "up"]
    for name in ("c", "d"):
        assert parts[f"{name}_colorbar"].ax.get_ylabel() == f"{name} (dimensionless)"
    path = pictures.pixel_emd_panel(tmp_path / "p.png", stim.frames[t], r.c[t], r.d[t], r.dh[t], r.dv[t], preset=preset)
    assert iio.imread(path).shape[1] == pictures.PANEL_WIDTH


def test_pixel_emd_movie_frames():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, size=(3, 20, 30), dtype=np.uint8)
    c = rng.random((3, 20, 30))
    d = rng.random((3, 20, 30)) * 2
    dh = np.full((3, 20, 30), 0.1)   # uniform rightward motion
    dv = np.zeros((3, 20, 30))
    k = -(-pictures.MOVIE_ROWS // 20)
    gap = 4
    movie = list(pictures.pixel_emd_movie(frames, c, d, dh, dv))
    assert len(movie) == 3
    rows = pictures.CAPTION_ROWS
    assert movie[0].shape == (20 * k + rows, 4 * 30 * k + 3 * gap, 3)
    for t, img in enumerate(movie):
        left = img[:20 * k:k, : 30 * k : k]
        np.testing.assert_array_equal(left, np.repeat(frames[t][..., None], 3, axis=2))
        flow = img[:20 * k:k, 30 * k + gap: 60 * k + gap: k]
        assert (flow[8:12, 10:20] == [255, 0, 0]).all()      # rightward red away from the zero-padded border
        mid = img[:20 * k:k, 60 * k + 2 * gap: 90 * k + 2 * gap: k].astype(int)
        ref = (matplotlib.colormaps["jet"](c[t] / c.max())[..., :3] * 255).round().astype(int)
        assert np.abs(mid - ref).max() <= 5
    assert list(pictures.pixel_emd_movie(frames, c, d))[0].shape == (20 * k + rows, 3 * 30 * k + 2 * gap, 3)
    # The caption strip under the tiles: the same on every frame, with jet's ends under c and d
    # and the flow wheel's pure red (rightward) under the direction tile.
    strip = movie[0][20 * k:]
    assert all((img[20 * k:] == strip).all() for img in movie)
    jet = pictures.jet(np.array([0.0, 1.0]))
    for tile in (2, 3):
        part = strip[:, tile * (30 * k + gap): tile * (30 * k + gap) + 30 * k].reshape(-1, 3).astype(int)
        for colour in jet:
            assert (np.abs(part - colour).max(axis=1) <= 12).any()
    flow = strip[:, 30 * k + gap: 60 * k + gap].reshape(-1, 3).astype(int)
    assert (np.abs(flow - [255, 0, 0]).max(axis=1) <= 30).any()


def test_estmd_movie_each_frame_on_its_own_log_scale():
    frames = np.full((2, 40, 40), 100, np.uint8)
    out = np.zeros((2, 40, 40))
    out[0, 10, 30] = 1e-14            # maxima six orders of magnitude apart: both frames show theirs
    out[1, 20, 12] = 1e-8
    out[1, 5, 5] = 1e-13              # more than DECADES below frame 1's maximum: black
    peaks = np.array([[10.0, 30.0], [20.0, 12.0]])
    truth = np.array([[np.nan, np.nan], [21.0, 14.0]])
    movie = list(pictures.estmd_movie(frames, out, peaks=peaks, truth=truth))
    k = -(-pictures.MOVIE_ROWS // 40)
    top = pictures._lut(pictures.OUTPUT_CMAP)[255]
    for t, (y, x) in enumerate([(10, 30), (20, 12)]):
        right = movie[t][:, 40 * k + 4:]
        assert right[y * k + k // 2, x * k + k // 2].tolist() == top.tolist()   # the peak pixel is not covered
        assert (right == pictures.PEAK_COLOUR).all(axis=-1).sum() > 10          # its ring is drawn around it
    assert movie[1][:, 40 * k + 4:][5 * k + 1, 5 * k + 1].tolist() == [0, 0, 0]
    assert (movie[1] == pictures.TRUTH_COLOUR).all(axis=-1).sum() > 10
    assert not (movie[0][:40 * k] == pictures.TRUTH_COLOUR).all(axis=-1).any()   # unknown truth is not drawn
    # The caption strip: the output's colour map from its low end to its top under the output
    # tile, and keys for the two marks (with the marks' colours) under the input tile.
    assert movie[0].shape == (40 * k + pictures.CAPTION_ROWS, 2 * 40 * k + 4, 3)
    strip = movie[0][40 * k:]
    lut = pictures._lut(pictures.OUTPUT_CMAP).astype(int)
    out_key = strip[:, 40 * k + 4:].reshape(-1, 3).astype(int)
    for colour in (lut[0], lut[128], lut[255]):
        assert (np.abs(out_key - colour).max(axis=1) <= 12).any()
    in_key = strip[:, :40 * k].reshape(-1, 3).astype(int)
    for colour in (pictures.PEAK_COLOUR, pictures.TRUTH_COLOUR):
        assert (np.abs(in_key - colour).max(axis=1) <= 40).any()
    bare = next(pictures.estmd_movie(frames, out))[40 * k:, :40 * k].reshape(-1, 3).astype(int)
    assert not (np.abs(bare - pictures.TRUTH_COLOUR).max(axis=1) <= 40).any()   # no marks, no keys


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_log_colours_are_the_log_scales_colours_to_the_bit(dtype):
    # The movie's ESTMD tile, computed at the positive values only, against the whole-frame rule:
    # lut[rint(255 s)] of log_scale, black where below (sparse outputs over 20 decades, values
    # at the 3-decade edge, all-zero and negative frames, a lone NaN).
    rng = np.random.default_rng(3)
    lut = pictures._lut(pictures.OUTPUT_CMAP)
    frames = []
    for t in range(24):
        v = np.where(rng.random((30, 41)) < 0.05, 10.0 ** rng.uniform(-20, -8, (30, 41)), 0.0)
        if t % 6 == 1:
            v[3, 4], v[5, 6], v[7, 8] = 1e-9, 1e-12, np.nextafter(1e-12, 1.0)   # at the black edge
        frames.append(v)
    frames += [np.zeros((30, 41)), -np.ones((30, 41)), np.where(frames[0] > 0, np.nan, 0.0)]
    for v in frames:
        v = v.astype(dtype)
        s, below = pictures.log_scale(v)
        want = lut[np.rint(s * 255.0).astype(np.intp)]
        want[below] = 0
        got = pictures.log_colours(v, lut)
        assert got.dtype == np.uint8 and got.shape == want.shape
        np.testing.assert_array_equal(got, want)


def _whole_frame_flow_colours(u, v, max_mag):
    """flow_colours's rule on every pixel (the code before it coloured the moving ones only)."""
    u, v = np.asarray(u, np.float64) / max_mag, np.asarray(v, np.float64) / max_mag
    wheel = pictures.flow_wheel()
    n = wheel.shape[0]
    rad = np.hypot(u, v)
    fk = (np.arctan2(-v, -u) / np.pi + 1.0) / 2.0 * (n - 1)
    k0 = np.floor(fk).astype(np.intp)
    k1 = np.where(k0 + 1 == n, 0, k0 + 1)
    f = (fk - k0)[..., None]
    col = (1.0 - f) * wheel[k0] + f * wheel[k1]
    col = np.where((rad <= 1.0)[..., None], 1.0 - np.minimum(rad, 1.0)[..., None] * (1.0 - col), col * 0.75)
    return np.floor(255.0 * col).astype(np.uint8)


def test_sparse_flow_colours_and_jet_are_the_whole_frame_rule_to_the_bit():
    # The pixelEMD movie's flow, c and d tiles, coloured at the moving / nonzero pixels only,
    # against the rule on every pixel: sparse motion of both signs, signed zeros, motion beyond
    # the scale, all-zero frames.
    rng = np.random.default_rng(5)
    for t in range(12):
        shape = (27, 38)
        u = np.where(rng.random(shape) < 0.1, rng.normal(0, 2, shape), 0.0)
        v = np.where(rng.random(shape) < 0.1, rng.normal(0, 2, shape), 0.0)
        if t % 3 == 1:
            u[::2] = -0.0
            v[:, ::3] *= -1.0
        if t == 5:
            u[:], v[:] = 0.0, -0.0
        m = 1.5 if t % 2 else pictures.flow_scale(u, v)
        np.testing.assert_array_equal(pictures.flow_colours(u, v, m if t % 2 else None),
                                      _whole_frame_flow_colours(u, v, m))
        c = np.where(rng.random(shape) < 0.03, rng.uniform(-0.5, 3.0, shape), 0.0)
        for lo, hi in ((0.0, 2.0), (0.0, 0.0), (-1.0, 1.0), (1.0, 0.5)):
            span = (hi - lo) or 1.0
            want = pictures._lut("jet")[np.rint(np.clip((c - lo) / span, 0.0, 1.0) * 255.0).astype(np.intp)]
            np.testing.assert_array_equal(pictures.jet(c, lo, hi), want)


def test_log_scale():
    s, below = pictures.log_scale(np.array([1e-9, 1e-10, 1e-12, 1e-13, 0.0]))
    np.testing.assert_allclose(s, [1.0, 2 / 3, 0.0, 0.0, 0.0], atol=1e-12)
    assert below.tolist() == [False, False, True, True, True]
    s, below = pictures.log_scale(np.zeros(3))
    assert below.all()


def test_animation_mp4_even_size(tmp_path):
    frames = [np.full((31, 45, 3), v, np.uint8) for v in (0, 80, 160, 240)]
    path = pictures.animation(str(tmp_path / "a.mp4"), frames, 12)
    assert path.endswith(".mp4")
    clip, fps = read_clip(path)
    assert clip.shape == (4, 32, 46)            # padded to even sizes
    assert fps == pytest.approx(12)
    assert np.abs(clip.mean(axis=(1, 2)) - [0, 80, 160, 240]).max() < 4


def test_animation_falls_back_to_gif(tmp_path, monkeypatch):
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", lambda: str(tmp_path / "no-ffmpeg"))
    frames = [np.full((10, 12, 3), v, np.uint8) for v in (0, 255)]
    path = pictures.animation(str(tmp_path / "a.mp4"), lambda: iter(frames), 10)
    assert path.endswith(".gif")
    assert not (tmp_path / "a.mp4").exists()
    gif = iio.imread(path, index=None)
    assert gif.shape[0] == 2 and gif.shape[1:3] == (10, 12)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif"]  # no temporary left behind


def test_animation_of_an_extreme_shape_is_decimated_to_fit(tmp_path):
    """A one-row clip of 100000 pixels: ffmpeg and GIF both refused such frames (issue 12)."""
    frames = [np.full((8, 300000, 3), v, np.uint8) for v in (0, 200)]
    path = pictures.animation(str(tmp_path / "a.mp4"), frames, 10)
    assert path.endswith(".mp4")
    clip, _ = read_clip(path)
    assert clip.shape[0] == 2 and max(clip.shape[1:]) <= pictures.MAX_SIDE
    assert clip.shape[1:] == (2, 4056)     # every 74th pixel: 1 x 4055, padded to even sizes
    assert np.abs(clip.mean(axis=(1, 2)) - [0, 200]).max() < 4


def test_animation_that_cannot_be_written_warns_and_returns_none(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", lambda: str(tmp_path / "no-ffmpeg"))
    monkeypatch.setattr(pictures, "_write_gif", lambda *a: (_ for _ in ()).throw(OverflowError("too big")))
    frames = [np.zeros((4, 4, 3), np.uint8)] * 2
    assert pictures.animation(str(tmp_path / "a.mp4"), frames, 10) is None
    err = capsys.readouterr().err
    assert "warning: no animation written" in err and "too big" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_local_mean_is_ndimage_correlate_to_the_last_bit():
    """The flow tile's box mean (a numba kernel) against scipy's direct correlation, bit for bit,
    signed zeros included (the flow's hue is arctan2 of it): sparse signed fields with -0.0, tiny
    values, boxes even, odd, and wider than the frame."""
    from scipy import ndimage

    rng = np.random.default_rng(3)
    for shape in ((27, 48), (31, 17), (5, 3), (1, 9)):
        a = rng.standard_normal(shape) * (rng.random(shape) < 0.3)
        a[rng.random(shape) < 0.2] = -0.0
        tiny = np.where(rng.random(shape) < 0.5, 1e-300, -0.0) * rng.random(shape)
        for field in (a, tiny):
            for box in (3, 4, 9, 11):
                want = ndimage.correlate(field, np.full((box, box), 1.0 / (box * box)), mode="constant")
                got = pictures.local_mean(field, box)
                np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64), err_msg=f"{shape} {box}")


def test_flow_box_and_local_mean():
    assert pictures.flow_box((48, 64)) == 3 and pictures.flow_box((270, 480)) == 9 and pictures.flow_box((300, 300)) == 11
    a = np.zeros((20, 20))
    a[10, 10] = 9.0
    m = pictures.local_mean(a, 3)
    assert m[9:12, 9:12].tolist() == [[1.0] * 3] * 3
    assert (m[:8] == 0).all() and (m[13:] == 0).all()    # exactly zero where the window holds only zeros


def test_pixel_emd_direction_words_come_from_the_raw_motion():
    """The words use the frame's mean dh, dv, not the box mean (which loses motion at the border)."""
    dv = np.zeros((48, 64))
    dv[0, :] = -1.0                  # upward along the top edge: sum -64, of which the box mean keeps ~2/3
    dv[20:30, 20:30] = 0.5           # downward inside: sum +50
    z = np.zeros_like(dv)
    fig, parts = pictures.pixel_emd_figure(np.zeros((48, 64), np.uint8), z, z, z, dv, box=3)
    assert np.sum(parts["uv"][1]) > 0                        # the box mean would say downward
    words = " ".join(t.get_text() for t in parts["words"].texts)
    assert "mean motion:\nupward" in words
