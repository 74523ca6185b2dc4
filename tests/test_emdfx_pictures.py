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


def test_pixel_emd_panel_size_and_colours(tmp_path):
    frame = np.tile(np.arange(64, dtype=np.uint8) * 4, (48, 1))
    c = np.zeros((48, 64))
    hot = c.copy()
    hot[20:28, 30:34] = 0.7          # one hot spot: dark red in jet at the scale's maximum
    d = np.linspace(0, 1, 64)[None, :].repeat(48, 0)
    imgs = []
    for name, cc in (("cold", c), ("hot", hot)):
        path = pictures.pixel_emd_panel(tmp_path / f"{name}.png", frame, cc, d, t=3, c_max=0.7, d_max=1.0, title="t")
        imgs.append(iio.imread(path))
    cold, img = imgs
    assert img.shape[:2] == (280, 3 * 320)   # 3 tiles of 3.2 x 2.8 inches at 100 dpi
    tile_c, tile_d = img[:, 320:640], img[:, 640:]
    assert near(tile_c, JET_LOW).sum() > 10000   # the zero background of c
    # The hot spot (8 x 4 px of the image, drawn larger) adds dark red beyond the colour bar's.
    assert near(tile_c, JET_HIGH).sum() - near(cold[:, 320:640], JET_HIGH).sum() > 32
    assert near(tile_d, np.array([0, 255, 255]), 40).sum() > 200  # the d ramp passes through cyan
    grey = img[:, :320, :3].astype(int)
    greyish = (grey[..., 0] == grey[..., 1]) & (grey[..., 1] == grey[..., 2])
    assert greyish.mean() > 0.9                 # the intensity tile is drawn in grey


def test_estmd_panel_size_and_markers(tmp_path):
    frame = np.full((32, 40), 128, np.uint8)
    out = np.zeros((16, 20))
    out[8, 10] = 1e-13
    plain = iio.imread(pictures.estmd_panel(tmp_path / "plain.png", frame, np.zeros_like(out), t=5, scale=2))
    img = iio.imread(pictures.estmd_panel(tmp_path / "e.png", frame, out, t=5, peak=(16.5, 20.5),
                                          truth=(17.0, 21.0), scale=2))
    assert img.shape[:2] == plain.shape[:2] == (280, 2 * 320)
    magenta = np.array([255, 0, 255])
    assert near(plain, magenta, 30).sum() == 0
    assert near(img, magenta, 30).sum() > 20    # the true-target rings (and their legend entry)
    # The single response shows as dark red inside the output tile, beyond the colour bar's.
    assert near(img[:, 320:], JET_HIGH).sum() > near(plain[:, 320:], JET_HIGH).sum()


def test_pixel_emd_movie_frames_are_the_jet_maps():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, size=(3, 20, 30), dtype=np.uint8)
    c = rng.random((3, 20, 30))
    d = rng.random((3, 20, 30)) * 2
    movie = list(pictures.pixel_emd_movie(frames, c, d))
    k = -(-160 // 20)  # zoom to >= 160 rows
    gap = 4
    assert len(movie) == 3
    assert movie[0].shape == (20 * k, 3 * 30 * k + 2 * gap, 3)
    for t, img in enumerate(movie):
        left = img[::k, : 30 * k : k]
        np.testing.assert_array_equal(left, np.repeat(frames[t][..., None], 3, axis=2))
        mid = img[::k, 30 * k + gap: 60 * k + gap: k].astype(int)
        ref = (matplotlib.colormaps["jet"](c[t] / c.max())[..., :3] * 255).round().astype(int)
        assert np.abs(mid - ref).max() <= 5


def test_estmd_movie_marks_peak_and_truth():
    frames = np.full((2, 40, 40), 100, np.uint8)
    out = np.zeros((2, 40, 40))
    out[1, 20, 12] = 1.0
    peaks = np.array([[np.nan, np.nan], [20.0, 12.0]])
    truth = np.array([[10.0, 10.0], [21.0, 14.0]])
    movie = list(pictures.estmd_movie(frames, out, peaks=peaks, truth=truth))
    k = 4
    img = movie[1]
    cy, cx = (20 + 0.5) * k - 0.5, (12 + 0.5) * k - 0.5
    assert img[int(round(cy)), int(round(cx))].tolist() == list(pictures.PEAK_COLOUR)
    assert (img[:, : 40 * k] == pictures.TRUTH_COLOUR).all(axis=-1).sum() > 10
    assert not (movie[0] == pictures.PEAK_COLOUR).all(axis=-1).any()  # no peak drawn where there is none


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
