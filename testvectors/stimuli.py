"""Named, seeded, deterministic synthetic clips for the tests, the demo and the hardware checks.

Every generator returns a :class:`Stimulus`: a uint8 ``(T, H, W)`` clip (SPEC section 1), its frame
rate, a one-line description, the true target centre per frame where there is one, and the
arguments that made it. Randomness comes only from ``np.random.default_rng(seed)`` inside each
call, so the same arguments give the same bytes on every machine and run.

Conventions shared by all generators (the SPEC is silent on them):

- Pixel ``i`` covers the interval ``[i - 0.5, i + 0.5]``, so a centre given in ``track`` is in the
  same coordinates as an intensity-weighted centroid over array indices; the frame spans
  ``[-0.5, W - 0.5]`` by ``[-0.5, H - 0.5]``.
- Sub-pixel geometry is anti-aliased by exact area coverage (bars, targets), by supersampling
  (the perspective scene) or by band-limited Fourier shifts (textures); nothing is drawn with
  nearest-pixel rounding.
- Intensities are computed as floats in [0, 1], then clipped and rounded once:
  ``p = rint(clip(x, 0, 1) * 255)``. The generators are designed so that the clip is a no-op
  except for the sub-LSB overshoot of band-limited interpolation.
- Every argument is validated; a bad one raises :class:`emdfx_base.errors.ParameterError` naming it.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.fft

from emdfx_base.errors import ParameterError

__all__ = [
    "Stimulus",
    "moving_bar",
    "looming_boxes",
    "panning_texture",
    "small_target",
    "target_size_series",
    "STIMULI",
    "make",
    "describe",
]


@dataclass(frozen=True)
class Stimulus:
    """A synthetic clip and what is known about it.

    Attributes
    ----------
    name : str
        The generator's name (a key of :data:`STIMULI`).
    frames : ndarray of uint8, shape (T, H, W)
        The clip.
    fps : float
        Frame rate the clip is meant to be played (and filtered) at.
    description : str
        One line saying what the clip shows, with its main parameters.
    track : ndarray of float, shape (T, 2), or None
        True centre ``(y, x)`` of the stimulus's object per frame, NaN where it is absent.
    params : dict
        The arguments that made it, defaults included, so ``make(name, **params)`` remakes it.
    """

    name: str
    frames: np.ndarray
    fps: float
    description: str
    track: np.ndarray | None = None
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        f = self.frames
        if not isinstance(f, np.ndarray) or f.dtype != np.uint8 or f.ndim != 3:
            raise ParameterError("frames: a Stimulus holds a uint8 (T, H, W) array")
        if self.track is not None and self.track.shape != (f.shape[0], 2):
            raise ParameterError(f"track: expected shape ({f.shape[0]}, 2), got {self.track.shape}")


# --------------------------------------------------------------------------------------------
# Argument validation: one helper per kind, each naming the argument in its message.


def _int(name, value, lo=1):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name}: expected an integer, got {value!r}")
    if value < lo:
        raise ParameterError(f"{name}: must be >= {lo}, got {value}")
    return int(value)


def _real(name, value, lo=None, hi=None, *, lo_open=False):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{name}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"{name}: must be finite, got {value}")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        raise ParameterError(f"{name}: must be {'>' if lo_open else '>='} {lo:g}, got {value:g}")
    if hi is not None and value > hi:
        raise ParameterError(f"{name}: must be <= {hi:g}, got {value:g}")
    return value


def _pair(name, value):
    try:
        vy, vx = value
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a pair (y, x), got {value!r}") from None
    return (_real(f"{name}[0]", vy), _real(f"{name}[1]", vx))


def _choice(name, value, options):
    if value not in options:
        raise ParameterError(f"{name}: must be one of {', '.join(map(repr, options))}; got {value!r}")
    return value


def _common(T, H, W, fps, seed):
    return _int("T", T, 2), _int("H", H), _int("W", W), _real("fps", fps, 0.0, lo_open=True), _int("seed", seed, 0)


def _to_u8(x):
    """Clip then round: the one quantisation step of every generator."""
    return np.rint(np.clip(x, 0.0, 1.0) * 255.0).astype(np.uint8)


def _coverage(n, lo, hi):
    """Area of each pixel ``[i - 0.5, i + 0.5]`` (i = 0..n-1) covered by the intervals ``[lo, hi]``.

    ``lo`` and ``hi`` are arrays of shape (T,); returns (T, n) in [0, 1]. Exact area weighting is
    what makes sub-pixel motion smooth: the total coverage is constant while the interval is
    inside the frame, and for an integer length the coverage centroid is exactly ``(lo + hi) / 2``
    (otherwise it deviates by at most 1 / (8 length) px, the bias of box-filter sampling).
    """
    i = np.arange(n, dtype=np.float64)
    lo = np.asarray(lo, dtype=np.float64)[:, None]
    hi = np.asarray(hi, dtype=np.float64)[:, None]
    return np.clip(np.minimum(i + 0.5, hi) - np.maximum(i - 0.5, lo), 0.0, 1.0)


# --------------------------------------------------------------------------------------------
# Moving bar


def moving_bar(T=16, H=32, W=32, *, speed=1.0, width=3, direction="right", contrast=0.8,
               background=0.2, fps=30.0, seed=0) -> Stimulus:
    """A full-height (or full-width) bar translating at constant speed over a flat background.

    The simplest motion stimulus: the pixelEMD's direction outputs must take the sign of
    ``direction`` (SPEC section 1) and the ESTMD must answer it weakly (a bar is not a small
    target). Used by tests/test_testvectors_stimuli.py (centroid advances by ``speed``); meant as the
    pipelines' basic direction-selectivity input.

    Parameters
    ----------
    T, H, W : int
        Frames (>= 2), rows, columns.
    speed : float
        Pixels per frame, >= 0. Sub-pixel speeds are drawn with exact area-weighted coverage.
    width : float
        Bar width in pixels along the direction of motion, 0 < width <= frame extent.
    direction : {"right", "left", "down", "up"}
        "right"/"left" move a vertical (full-height) bar along x; "down"/"up" move a horizontal
        (full-width) bar along y.
    contrast : float
        Bar grey level minus background grey level (negative for a dark bar); the bar level
        ``background + contrast`` must lie in [0, 1].
    background : float
        Background grey level in [0, 1].
    fps : float
        Frame rate.
    seed : int
        Accepted for a uniform interface; the bar has nothing random.

    Returns
    -------
    Stimulus
        ``track`` is the bar centre ``(y, x)``; the coordinate across the bar is the frame centre.
        The path is centred in the frame, so the bar stays fully inside whenever
        ``width + speed * (T - 1) <= extent``; otherwise it runs off the far edge.
    """
    T, H, W, fps, seed = _common(T, H, W, fps, seed)
    speed = _real("speed", speed, 0.0)
    direction = _choice("direction", direction, ("right", "left", "down", "up"))
    extent = W if direction in ("right", "left") else H
    width = _real("width", width, 0.0, extent, lo_open=True)
    background = _real("background", background, 0.0, 1.0)
    contrast = _real("contrast", contrast, -1.0, 1.0)
    if not 0.0 <= background + contrast <= 1.0:
        raise ParameterError(f"contrast: bar level background + contrast = {background + contrast:g} is outside [0, 1]")

    sign = 1.0 if direction in ("right", "down") else -1.0
    t = np.arange(T, dtype=np.float64)
    # Centre the path in the frame so that both ends are as far from the borders as possible.
    centre = (extent - 1) / 2.0 + sign * speed * (t - (T - 1) / 2.0)
    cov = _coverage(extent, centre - width / 2.0, centre + width / 2.0)  # (T, extent)
    x = background + contrast * cov
    if direction in ("right", "left"):
        frames = np.broadcast_to(x[:, None, :], (T, H, W))
        track = np.stack([np.full(T, (H - 1) / 2.0), centre], axis=1)
    else:
        frames = np.broadcast_to(x[:, :, None], (T, H, W))
        track = np.stack([centre, np.full(T, (W - 1) / 2.0)], axis=1)
    params = dict(T=T, H=H, W=W, speed=speed, width=width, direction=direction, contrast=contrast,
                  background=background, fps=fps, seed=seed)
    desc = (f"bar {width:g} px wide moving {direction} at {speed:g} px/frame, "
            f"level {background + contrast:g} on {background:g}")
    return Stimulus("moving_bar", _to_u8(frames), fps, desc, track, params)


# --------------------------------------------------------------------------------------------
# 1/f texture


def _one_over_f(shape, beta, rng):
    """Half spectrum (rfft2) of a periodic Gaussian texture with power ``~ 1 / f**beta``.

    White Gaussian noise is shaped by ``f**(-beta/2)`` in amplitude. The DC term is removed (zero
    mean) and the Nyquist rows/columns are zeroed so that sub-pixel Fourier shifts of the real
    texture stay exact. The texture is scaled so that its largest absolute sample is 1.
    """
    py, px = shape
    spec = scipy.fft.rfft2(rng.standard_normal(shape))
    fy = np.fft.fftfreq(py)[:, None]
    fx = np.fft.rfftfreq(px)[None, :]
    f = np.hypot(fy, fx)
    f[0, 0] = 1.0
    spec *= f ** (-beta / 2.0)
    spec[0, 0] = 0.0
    if py % 2 == 0:
        spec[py // 2, :] = 0.0
    if px % 2 == 0:
        spec[:, px // 2] = 0.0
    peak = np.abs(scipy.fft.irfft2(spec, s=shape)).max()
    return spec / peak if peak > 0 else spec


def _panned(T, H, W, velocity, beta, rng):
    """Float (T, H, W) windows of one periodic 1/f texture, content moving by ``velocity`` per frame.

    Values lie in about [-1, 1] (the grid samples exactly, the shifted ones within a small
    interpolation overshoot). The texture is larger than the window plus the whole path, so no
    part of it comes round twice within a clip.
    """
    vy, vx = velocity
    shape = (scipy.fft.next_fast_len(H + math.ceil(abs(vy) * (T - 1)) + 8, real=True),
             scipy.fft.next_fast_len(W + math.ceil(abs(vx) * (T - 1)) + 8, real=True))
    spec = _one_over_f(shape, beta, rng)
    ky = np.fft.fftfreq(shape[0])[:, None]
    kx = np.fft.rfftfreq(shape[1])[None, :]
    out = np.empty((T, H, W))
    for t in range(T):
        # frame_t(y, x) = texture(y - vy t, x - vx t): a positive velocity moves content right/down.
        phase = np.exp(-2j * np.pi * (ky * (vy * t) + kx * (vx * t)))
        out[t] = scipy.fft.irfft2(spec * phase, s=shape)[:H, :W]
    return out


def panning_texture(T=16, H=48, W=64, *, velocity=(0.0, 1.0), beta=2.0, fps=30.0, seed=0) -> Stimulus:
    """A texture with natural-image statistics panning rigidly at constant velocity.

    Wide-field motion everywhere: the pixelEMD's pooled direction output points along
    ``velocity``; for the ESTMD it is clutter without a target. The texture is Gaussian with a
    power spectrum ``~ 1 / f**beta`` (natural scenes: ``beta`` about 2). It is generated once as a
    larger periodic texture and every frame is a window of it shifted by ``velocity * t`` with a
    band-limited (Fourier) shift, exact for sub-pixel velocities. Used by
    tests/test_testvectors_stimuli.py (spectral slope, shift per frame) and as the background of
    :func:`small_target`.

    Parameters
    ----------
    T, H, W : int
        Frames (>= 2), rows, columns.
    velocity : (float, float)
        ``(vy, vx)`` in pixels per frame; positive moves the content down / right.
    beta : float
        Spectral exponent of the power, 0 (white) to 6.
    fps : float
        Frame rate.
    seed : int
        Seed of the texture.

    Returns
    -------
    Stimulus
        Mean grey 0.5; the texture's largest excursion maps to 0 or 1. ``track`` is None.
    """
    T, H, W, fps, seed = _common(T, H, W, fps, seed)
    velocity = _pair("velocity", velocity)
    beta = _real("beta", beta, 0.0, 6.0)
    rng = np.random.default_rng(seed)
    x = 0.5 + 0.5 * _panned(T, H, W, velocity, beta, rng)
    params = dict(T=T, H=H, W=W, velocity=velocity, beta=beta, fps=fps, seed=seed)
    desc = f"1/f^{beta:g} texture panning at (vy, vx) = ({velocity[0]:g}, {velocity[1]:g}) px/frame"
    return Stimulus("panning_texture", _to_u8(x), fps, desc, None, params)


# --------------------------------------------------------------------------------------------
# Small target over clutter

_GREY = 0.5  # mean grey of the small-target backgrounds


def _fold(p, lo, hi):
    """Reflect positions ``p`` into ``[lo, hi]``: a target bouncing off the frame edges."""
    span = hi - lo
    if span <= 0.0:
        return np.full_like(p, lo)
    q = np.mod(p - lo, 2.0 * span)
    return lo + np.where(q <= span, q, 2.0 * span - q)


def small_target(T=40, H=64, W=96, *, size=2, height=None, polarity="dark", background="clutter",
                 target_velocity=(0.0, 1.5), background_velocity=(0.0, -1.0), contrast=0.45,
                 clutter_contrast=0.35, start=None, fps=30.0, seed=0, background_only=False) -> Stimulus:
    """A small dark (or light) target moving over a panning cluttered (or flat) background.

    The ESTMD's reason to exist: its output must peak on the target (SPEC section 3, section 6
    hit rate) although the background moves too. The target is an opaque ``height`` x ``size`` px
    rectangle of grey ``0.5 - contrast`` ("dark") or ``0.5 + contrast`` ("light"), drawn with exact
    area coverage at sub-pixel positions. It moves at ``target_velocity`` and bounces off the
    frame edges so that it is always fully inside. The background is a 1/f^2 texture of mean 0.5
    and peak excursion ``clutter_contrast`` panning at ``background_velocity`` ("clutter"), or flat
    grey 0.5 ("uniform"). Used by tests/test_testvectors_stimuli.py (track against the rendered
    blob) and by :func:`target_size_series`; meant for the ESTMD detection tests and studies.

    Parameters
    ----------
    T, H, W : int
        Frames (>= 2), rows, columns.
    size : float
        Target width (and height unless ``height`` is given) in pixels, 0 < size <= W.
    height : float or None
        Target height in pixels, 0 < height <= H.
    polarity : {"dark", "light"}
    background : {"clutter", "uniform"}
    target_velocity, background_velocity : (float, float)
        ``(vy, vx)`` in pixels per frame (the background one is ignored for "uniform"). The
        default 1.5 px/frame is where the default ESTMD detects the 2 px target best (golden
        hit rate 0.97-1.0 over seeds 0-2; 2 px/frame gives 0.5-0.63 because the lateral
        inhibition cancels a target that covers each pixel for a single frame, 1 px/frame
        0.67-0.8).
    contrast : float
        Target grey's distance from the mean grey 0.5, in [0, 0.5].
    clutter_contrast : float
        Largest excursion of the clutter from 0.5, in [0, 0.5]. With the defaults (0.45 / 0.35)
        the target is darker than every background pixel.
    start : (float, float) or None
        Target centre ``(y, x)`` in frame 0; None centres the path in the frame.
    fps : float
        Frame rate.
    seed : int
        Seed of the clutter (the target has nothing random).
    background_only : bool
        Render the same clip without the target (``track`` is then all NaN): the reference
        against which the target's own contribution is measured.

    Returns
    -------
    Stimulus
        ``track`` is the true target centre ``(y, x)`` per frame.
    """
    T, H, W, fps, seed = _common(T, H, W, fps, seed)
    size = _real("size", size, 0.0, W, lo_open=True)
    height = size if height is None else _real("height", height, 0.0, H, lo_open=True)
    if height > H:
        raise ParameterError(f"size: target height {height:g} exceeds the frame height {H}; give height=")
    polarity = _choice("polarity", polarity, ("dark", "light"))
    background = _choice("background", background, ("clutter", "uniform"))
    target_velocity = _pair("target_velocity", target_velocity)
    background_velocity = _pair("background_velocity", background_velocity)
    contrast = _real("contrast", contrast, 0.0, 0.5)
    clutter_contrast = _real("clutter_contrast", clutter_contrast, 0.0, 0.5)
    if not isinstance(background_only, (bool, np.bool_)):
        raise ParameterError(f"background_only: expected True or False, got {background_only!r}")
    # Centre limits that keep the whole target inside the frame [-0.5, extent - 0.5].
    lo = np.array([height / 2.0 - 0.5, size / 2.0 - 0.5])
    hi = np.array([H - 0.5 - height / 2.0, W - 0.5 - size / 2.0])
    v = np.array(target_velocity)
    if start is None:
        p0 = np.array([(H - 1) / 2.0, (W - 1) / 2.0]) - v * (T - 1) / 2.0
    else:
        p0 = np.array(_pair("start", start))
        for k, axis in enumerate("yx"):
            if not lo[k] <= p0[k] <= hi[k]:
                raise ParameterError(f"start: {axis} = {p0[k]:g} puts the target outside the frame; "
                                     f"it must lie in [{lo[k]:g}, {hi[k]:g}]")
    t = np.arange(T, dtype=np.float64)[:, None]
    track = np.stack([_fold(p0[k] + v[k] * t[:, 0], lo[k], hi[k]) for k in range(2)], axis=1)

    if background == "clutter":
        rng = np.random.default_rng(seed)
        bg = _GREY + clutter_contrast * _panned(T, H, W, background_velocity, 2.0, rng)
    else:
        bg = np.full((T, H, W), _GREY)
    if background_only:
        x = bg
        track = np.full((T, 2), np.nan)
    else:
        level = _GREY - contrast if polarity == "dark" else _GREY + contrast
        cy = _coverage(H, track[:, 0] - height / 2.0, track[:, 0] + height / 2.0)
        cx = _coverage(W, track[:, 1] - size / 2.0, track[:, 1] + size / 2.0)
        cov = cy[:, :, None] * cx[:, None, :]
        x = bg + cov * (level - bg)  # opaque target: occludes the background it covers
    params = dict(T=T, H=H, W=W, size=size, height=height, polarity=polarity, background=background,
                  target_velocity=target_velocity, background_velocity=background_velocity,
                  contrast=contrast, clutter_contrast=clutter_contrast,
                  start=None if start is None else tuple(p0.tolist()), fps=fps, seed=seed,
                  background_only=bool(background_only))
    what = "no target" if background_only else f"{polarity} {height:g}x{size:g} px target"
    desc = (f"{what} at (vy, vx) = ({target_velocity[0]:g}, {target_velocity[1]:g}) px/frame over "
            + (f"1/f clutter at ({background_velocity[0]:g}, {background_velocity[1]:g})"
               if background == "clutter" else "uniform grey"))
    return Stimulus("small_target", _to_u8(x), fps, desc, track, params)


def target_size_series(heights=range(1, 21), **kwargs) -> list[Stimulus]:
    """One :func:`small_target` per target height, identical in everything else.

    Same seed (same clutter), same motion, same contrast and width (``size``, default 2 px);
    only the target's height changes. The ESTMD's size selectivity (SPEC section 3: strong for
    1-3 px, weak above about 10 px) is read off the peak response across the series. Used by
    tests/test_testvectors_stimuli.py; meant for the ESTMD size-tuning test and study.

    Parameters
    ----------
    heights : iterable of float
        Target heights in pixels (default 1..20).
    **kwargs
        Any :func:`small_target` argument except ``height``.
    """
    if "height" in kwargs:
        raise ParameterError("height: set by target_size_series itself; pass heights=")
    try:
        heights = list(heights)
    except TypeError:
        raise ParameterError(f"heights: expected an iterable of numbers, got {heights!r}") from None
    if not heights:
        raise ParameterError("heights: empty")
    _bind("small_target", small_target, dict(kwargs, height=1))
    return [small_target(height=h, **kwargs) for h in heights]


# --------------------------------------------------------------------------------------------
# Looming boxes (the thesis's seq12 track scene)

_HFOV_DEG = 60.0            # horizontal field of view; f = (W / 2) / tan(HFOV / 2) pixels
_EYE = 0.3                  # camera height above the ground (world units; y points down)
_BOX_W = (0.4, 0.4, 0.25, 0.4)   # per box, by depth rank (cycled): the third is the tall skinny one
_BOX_H = (0.6, 0.5, 0.9, 0.7)    # all taller than _EYE, so box tops are never visible
_BOX_D = 0.4                # box extent along the track
_CELL = 0.08                # texture cell on the box faces
_GROUND_CELL = 0.2
_GROUND_MEAN = 0.45         # the floor's cells are uniform in [0.3, 0.6]
_SKY = 0.75
_SS = 4                     # supersampling per axis (anti-aliasing of edges and texture)
_MIN_RANGE = 0.5            # closest a box front may come to the camera


def _sample_axis(n, centre, f):
    """Normalised ray coordinates (u - centre) / f of the supersamples of n pixels."""
    u = (np.arange(n * _SS) + 0.5) / _SS - 0.5
    return (u - centre) / f


def _span(r, lo, hi):
    """Slice of the sorted sample coordinates ``r`` inside ``[lo, hi]``."""
    return slice(int(np.searchsorted(r, lo, "left")), int(np.searchsorted(r, hi, "right")))


def _box_layout(depths, W, f):
    """World geometry of the boxes: fixed by rank in depth, not by the seed.

    As in the thesis's Figure 16, the nearest box stands left, the next right, the farther ones
    nearer the middle (alternating sides). Positions are chosen in the image at frame 0 (a
    fraction of the half width that shrinks with rank) and converted to world x at that depth.
    """
    boxes = []
    for k, d in enumerate(sorted(depths)):
        side = -1.0 if k % 2 == 0 else 1.0
        u0 = side * 0.45 / (1.0 + 0.5 * k) * (W / 2.0)
        xc = u0 * d / f
        w, h = _BOX_W[k % 4], _BOX_H[k % 4]
        boxes.append(dict(depth=d, x0=xc - w / 2, x1=xc + w / 2, top=_EYE - h, bottom=_EYE))
    return boxes


def looming_boxes(T=30, H=90, W=160, *, depths=(3.0, 6.0, 12.0), approach_speed=0.04, ground=True,
                  texture="blocks", fps=30.0, seed=0) -> Stimulus:
    """Textured boxes loomed by a camera moving forward along a track (thesis seq12 scene).

    The thesis's "ideal scene" (chapter IV.A, Figures 16-22): a camera translating forward on a
    track towards small boxes covered in high-contrast patterns at several distances. Here a
    pinhole camera (60 degree horizontal field, eye height 0.3) moves along +z at
    ``approach_speed`` world units per frame; the boxes stand on the ground with their front
    faces at ``depths`` (distance from the camera at frame 0), the nearest left, the next right,
    farther ones towards the middle. Perspective projection makes them expand away from the
    focus of expansion at the image centre, nearer boxes faster (image size ~ 1 / distance), so
    the pixelEMD's pooled ``c`` and ``d`` rank them by depth, with the FOE's blind spot at the
    centre. Front faces and the inner side faces are drawn, textured with random black/white
    blocks (or a checkerboard) of cell 0.08; the ground is an optional random-grey block floor
    whose contrast fades where its cells shrink below about 2 px (a mip-map in spirit, so the
    horizon does not alias); the sky is flat grey 0.75. Rendering is a z-buffer ray cast with
    4 x 4 supersamples per pixel. Used by tests/test_testvectors_stimuli.py (growth with
    distance, floor geometry); meant for the pixelEMD depth-ranking tests and demo.

    Parameters
    ----------
    T, H, W : int
        Frames (>= 2), rows, columns.
    depths : sequence of float
        Distances of the box fronts from the camera at frame 0 (world units; boxes are 0.25 to
        0.4 wide). Each must stay at least 0.5 ahead of the camera at the last frame.
    approach_speed : float
        Camera speed along the track, world units per frame (>= 0).
    ground : bool
        Draw the textured ground (else the sky colour continues below the horizon).
    texture : {"blocks", "checker"}
        Box face pattern: random black/white cells (seeded) or a checkerboard.
    fps : float
        Frame rate.
    seed : int
        Seed of the box and ground patterns (the geometry does not depend on it).

    Returns
    -------
    Stimulus
        ``track`` is the image position ``(y, x)`` of the nearest box's front-face centre, NaN
        when it is outside the frame.
    """
    T, H, W, fps, seed = _common(T, H, W, fps, seed)
    approach_speed = _real("approach_speed", approach_speed, 0.0)
    depths = _check_depths(depths, approach_speed, T)
    if not isinstance(ground, (bool, np.bool_)):
        raise ParameterError(f"ground: expected True or False, got {ground!r}")
    texture = _choice("texture", texture, ("blocks", "checker"))

    rng = np.random.default_rng(seed)
    f = (W / 2.0) / math.tan(math.radians(_HFOV_DEG) / 2.0)
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
    a = _sample_axis(W, cx, f)   # x / z of each sample column's ray
    b = _sample_axis(H, cy, f)   # y / z of each sample row's ray
    boxes = _box_layout(depths, W, f)
    _box_textures(boxes, texture, rng)
    ground_table = rng.uniform(0.3, 0.6, (64, 64))

    out = np.empty((T, H, W))
    horizon = np.searchsorted(b, 0.0, "right")  # first sample row below the horizon
    for t in range(T):
        zc = approach_speed * t
        val = np.full((H * _SS, W * _SS), _SKY)
        dist = np.full((H * _SS, W * _SS), np.inf)
        if ground:
            _draw_ground(val, dist, a, b[horizon:], horizon, zc, f, ground_table)
        for box in boxes:
            zf = box["depth"] - zc                          # front face, camera-relative
            _draw_front(val, dist, a, b, box, zf)
            _draw_side(val, dist, a, b, box, zf)
        out[t] = val.reshape(H, _SS, W, _SS).mean(axis=(1, 3))

    track = _box_track(boxes[0], approach_speed, T, H, W, f)
    params = dict(T=T, H=H, W=W, depths=depths, approach_speed=approach_speed, ground=bool(ground),
                  texture=texture, fps=fps, seed=seed)
    desc = (f"{len(depths)} {texture} boxes at depths {', '.join(f'{d:g}' for d in sorted(depths))}, "
            f"camera approaching at {approach_speed:g}/frame")
    return Stimulus("looming_boxes", _to_u8(out), fps, desc, track, params)


def _check_depths(depths, approach_speed, T):
    """The box depths as floats; the camera must stay _MIN_RANGE short of the nearest box."""
    try:
        depths = tuple(depths)
    except TypeError:
        raise ParameterError(f"depths: expected a sequence of numbers, got {depths!r}") from None
    if not depths:
        raise ParameterError("depths: at least one box is needed")
    depths = tuple(_real(f"depths[{i}]", d, 0.0, lo_open=True) for i, d in enumerate(depths))
    closest = min(depths) - approach_speed * (T - 1)
    if closest < _MIN_RANGE:
        raise ParameterError(f"approach_speed: the camera comes within {closest:g} of the nearest box "
                             f"(depth {min(depths):g}) by frame {T - 1}; keep it >= {_MIN_RANGE:g} "
                             "(lower approach_speed or T, or move the boxes further)")
    return depths


def _box_textures(boxes, texture, rng):
    """Face patterns of every box as cell tables (``box["front"]``, ``box["side"]``)."""
    for box in boxes:
        # One spare cell so edge samples never index past the end.
        nw = math.ceil((box["x1"] - box["x0"]) / _CELL) + 1
        nh = math.ceil((box["bottom"] - box["top"]) / _CELL) + 1
        nd = math.ceil(_BOX_D / _CELL) + 1
        if texture == "blocks":
            box["front"] = rng.integers(0, 2, (nh, nw)).astype(np.float64)
            box["side"] = rng.integers(0, 2, (nh, nd)).astype(np.float64)
        else:
            box["front"] = (np.add.outer(np.arange(nh), np.arange(nw)) % 2).astype(np.float64)
            box["side"] = (np.add.outer(np.arange(nh), np.arange(nd)) % 2).astype(np.float64)


def _draw_ground(val, dist, a, bg, horizon, zc, f, table):
    """The block floor into the sample rows from ``horizon`` down (``bg``: their y / z)."""
    bg = bg[:, None]
    z = _EYE / bg                                  # ray parameter = depth on the floor
    gx, gz = a[None, :] * z, z + zc
    iy = np.floor(gz / _GROUND_CELL).astype(np.int64) % 64
    ix = np.floor(gx / _GROUND_CELL).astype(np.int64) % 64
    # Cell size in pixels along the image rows: f * eye * cell / z^2 (the smaller axis).
    fade = np.clip((f * _EYE * _GROUND_CELL / z**2 - 1.0) / 2.0, 0.0, 1.0)
    val[horizon:] = _GROUND_MEAN + fade * (table[iy, ix] - _GROUND_MEAN)
    dist[horizon:] = z


def _draw_front(val, dist, a, b, box, zf):
    """The front face z = zf (x = a zf, y = b zf) where it is nearer than what is drawn."""
    rows = _span(b, box["top"] / zf, box["bottom"] / zf)
    cols = _span(a, box["x0"] / zf, box["x1"] / zf)
    if rows.stop > rows.start and cols.stop > cols.start:
        iy = np.floor((b[rows] * zf - box["top"]) / _CELL).astype(np.int64)
        ix = np.floor((a[cols] * zf - box["x0"]) / _CELL).astype(np.int64)
        tex = box["front"][np.clip(iy, 0, None)[:, None], np.clip(ix, 0, None)[None, :]]
        win = dist[rows, cols] > zf
        val[rows, cols] = np.where(win, tex, val[rows, cols])
        dist[rows, cols] = np.where(win, zf, dist[rows, cols])


def _draw_side(val, dist, a, b, box, zf):
    """The inner side face x = xe (the one facing the track), z in [zf, zf + D]."""
    if box["x1"] < 0.0:
        xe = box["x1"]
    elif box["x0"] > 0.0:
        xe = box["x0"]
    else:
        return
    za, zb = zf, zf + _BOX_D
    cols = _span(a, min(xe / za, xe / zb), max(xe / za, xe / zb))
    rows = _span(b, box["top"] / za, box["bottom"] / za)
    if rows.stop <= rows.start or cols.stop <= cols.start:
        return
    z = xe / a[cols][None, :]                       # depth where each column's ray meets x = xe
    y = b[rows][:, None] * z
    inside = (z >= za) & (z <= zb) & (y >= box["top"]) & (y <= box["bottom"])
    iy = np.clip(np.floor((y - box["top"]) / _CELL).astype(np.int64), 0, box["side"].shape[0] - 1)
    iz = np.clip(np.floor((z - za) / _CELL).astype(np.int64), 0, box["side"].shape[1] - 1)
    win = inside & (dist[rows, cols] > z)
    val[rows, cols] = np.where(win, box["side"][iy, iz], val[rows, cols])
    dist[rows, cols] = np.where(win, z, dist[rows, cols])


def _box_track(near, approach_speed, T, H, W, f):
    """Image position ``(y, x)`` per frame of the front-face centre of box ``near``, NaN outside."""
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
    zt = near["depth"] - approach_speed * np.arange(T)
    track = np.stack([cy + f * ((near["top"] + near["bottom"]) / 2.0) / zt,
                      cx + f * ((near["x0"] + near["x1"]) / 2.0) / zt], axis=1)
    outside = (track[:, 0] < -0.5) | (track[:, 0] > H - 0.5) | (track[:, 1] < -0.5) | (track[:, 1] > W - 0.5)
    track[outside] = np.nan
    return track


# --------------------------------------------------------------------------------------------
# Registry

STIMULI: dict[str, Callable[..., Stimulus]] = {
    "moving_bar": moving_bar,
    "looming_boxes": looming_boxes,
    "panning_texture": panning_texture,
    "small_target": small_target,
}


def _bind(name, fn, kwargs):
    """Refuse keyword arguments that ``fn`` does not take, as a ParameterError."""
    try:
        inspect.signature(fn).bind(**kwargs)
    except TypeError as exc:
        valid = ", ".join(inspect.signature(fn).parameters)
        raise ParameterError(f"{name}: {exc}; valid arguments: {valid}") from None


def make(name, **kwargs) -> Stimulus:
    """Generate the stimulus ``name`` (a key of :data:`STIMULI`) with keyword arguments.

    Raises
    ------
    ParameterError
        For an unknown name (the message lists the valid ones), an argument the generator does
        not take, or an invalid argument value.
    """
    if name not in STIMULI:
        raise ParameterError(f"stimulus: unknown name {name!r}; valid names: {', '.join(STIMULI)}")
    fn = STIMULI[name]
    _bind(name, fn, kwargs)
    return fn(**kwargs)


def describe() -> str:
    """A plain-text table of the stimulus names and one-line descriptions (for CLI help)."""
    width = max(map(len, STIMULI))
    lines = []
    for name, fn in STIMULI.items():
        summary = inspect.getdoc(fn).splitlines()[0].rstrip(".")
        lines.append(f"{name:<{width}}  {summary}")
    return "\n".join(lines)
