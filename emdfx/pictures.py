"""Pictures of a run: panels that show where the target is and which way things move, and an
animation of the outputs.

- :func:`estmd_figure` / :func:`estmd_panel`: intensity, with the true target's track (when
  known) and the output peak marked | the output on a log scale (the :data:`DECADES` decades below
  the frame's maximum, colour bar in the output's units, zeros black) with a zoomed inset around
  the peak. The peak is marked by an open ring around it and the target by an open square, so
  neither hides the response. Small clips are drawn larger: a panel is at least
  :data:`PANEL_WIDTH` pixels wide whatever the clip's size.
- :func:`pixel_emd_figure` / :func:`pixel_emd_panel`: intensity | the direction ``(dh, dv)`` as
  optic-flow colours (:func:`flow_colours`, the Middlebury colour wheel of Baker et al. 2011: hue =
  direction, saturation = magnitude, white = no motion) with the wheel drawn as its legend |
  ``c`` and ``d`` (jet, clip-wide scale, as the thesis figures).
- :func:`pixel_emd_movie` / :func:`estmd_movie`: the same images side by side, one video frame per
  clip frame, rendered with numpy (no figure per frame, so a long clip stays fast); the ESTMD's
  output is on the same per-frame log scale as the panels, so every frame shows where the
  response is. Under the tiles a caption strip (:data:`CAPTION_ROWS` high, drawn once per movie)
  names each tile and shows its colour key: the colour map with its ends, the flow wheel, and
  the peak and target marks.
- :func:`animation`: writes RGB frames as MP4 (H.264, via the ffmpeg of ``imageio-ffmpeg``), or
  as a GIF when ffmpeg fails; odd sizes are padded to even ones, as yuv420p needs, and frames of
  extreme shapes decimated to at most 4096 pixels a side.

The figure functions return the matplotlib :class:`~matplotlib.figure.Figure` and a dict of its
parts (axes, colour bars, inset, legend), which the tests inspect. matplotlib is used through its
object API with the Agg canvas: no display, no global ``pyplot`` state. Every file is written
atomically. Coordinates are ``(row, col)`` = ``(y, x)`` in input pixels; a track is a float
array ``(T, 2)`` with NaN where the position is unknown.
"""

import functools
import os
import subprocess
import sys
import tempfile
import threading

import numba
import numpy as np

from emdfx_base.atomic import atomic_path
from emdfx_base.errors import ParameterError

__all__ = [
    "select_frames", "parse_panel_frames", "jet", "log_scale", "log_colours", "robust_max", "ROBUST_PERCENTILE", "flow_box", "local_mean", "flow_wheel", "flow_colours", "flow_scale",
    "estmd_figure", "estmd_panel", "estmd_run_panel", "run_panel", "pixel_emd_figure", "pixel_emd_panel", "save_figure",
    "pixel_emd_movie", "estmd_movie", "estmd_movie_chunks", "animation", "write_mp4", "PANEL_DPI", "PANEL_WIDTH", "DECADES",
    "PEAK_COLOUR", "TRUTH_COLOUR", "OUTPUT_CMAP", "OUTPUT_UNITS", "MAX_SIDE", "CAPTION_ROWS",
]

PANEL_DPI = 100
#: Width of every panel PNG in pixels (small clips are drawn larger to fill it).
PANEL_WIDTH = 1280
#: The ESTMD output is shown over this many decades below the frame's own maximum.
DECADES = 3
#: The ESTMD output's colour map (on the log scale; values more than DECADES below the maximum,
#: and zeros, are black).
OUTPUT_CMAP = "inferno"
#: The ESTMD output's units (docs/models.md section 8).
OUTPUT_UNITS = "(change of P)$^2$"

PEAK_COLOUR = (0, 229, 255)     # cyan open ring: where the output peaks
TRUTH_COLOUR = (255, 0, 255)    # magenta open square and track: where the target really is


def select_frames(n_frames, panels=4, panel_frames=None):
    """Frame indices for the panel PNGs.

    ``panel_frames`` (explicit indices, e.g. from ``--panel-frames 3,10,20``) wins; else
    ``panels`` frames at the centres of equal segments of the clip, ``floor((i + 0.5) T / N)``,
    which skips the motion-less first frame and keeps away from both ends.

    Raises
    ------
    ParameterError
        For an index outside the clip or a non-positive ``panels``.
    """
    if panel_frames is not None:
        idx = [int(i) for i in panel_frames]
        bad = [i for i in idx if not 0 <= i < n_frames]
        if bad:
            raise ParameterError(f"--panel-frames {bad}: outside the clip's frames 0..{n_frames - 1}")
        return sorted(set(idx))
    if panels < 0:
        raise ParameterError(f"--panels must be >= 0, got {panels}")
    n = min(int(panels), n_frames)
    return sorted({int((i + 0.5) * n_frames / n) for i in range(n)}) if n else []


def parse_panel_frames(text):
    """``"3,10,20"`` -> ``[3, 10, 20]``; raises ParameterError on anything else."""
    if text is None:
        return None
    try:
        idx = [int(p) for p in str(text).split(",") if p.strip()]
    except ValueError:
        raise ParameterError(f"--panel-frames {text!r}: expected comma-separated frame numbers, e.g. 3,10,20") from None
    if not idx:
        raise ParameterError(f"--panel-frames {text!r}: no frame numbers given")
    return idx


#: Held around every use of matplotlib: ``emdfx run --jobs N`` draws the panels in a thread
#: beside the animation, whose caption strips are matplotlib figures too, and matplotlib's
#: caches (fonts, text layout, colormaps) are not made for two threads at once.
MATPLOTLIB_LOCK = threading.RLock()


@functools.lru_cache(maxsize=None)
def _lut(name):
    """The colormap's 256 colours as uint8 RGB (once per name: the movies map every frame)."""
    import matplotlib

    with MATPLOTLIB_LOCK:
        lut = (matplotlib.colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3] * 255.0 + 0.5).astype(np.uint8)
    lut.setflags(write=False)
    return lut


def jet(values, vmin=0.0, vmax=1.0, cmap="jet"):
    """Map values to uint8 RGB with matplotlib's 256-entry colormap (clipped to [vmin, vmax])."""
    span = (vmax - vmin) or 1.0
    values = np.asarray(values, dtype=np.float64)
    lut = _lut(cmap)
    if not span > 0:
        return lut[np.rint(np.clip((values - vmin) / span, 0.0, 1.0) * 255.0).astype(np.intp)]
    # Values at or below vmin are the map's first colour; only the others are looked up (the
    # pixelEMD's c and d are above zero at 2 % of a real clip's pixels).
    out = np.empty(values.shape + (3,), np.uint8)
    out[...] = lut[0]
    at = np.flatnonzero(~(values <= vmin).reshape(-1))
    idx = np.clip((values.reshape(-1)[at] - vmin) / span, 0.0, 1.0)
    out.reshape(-1, 3)[at] = lut[np.rint(idx * 255.0).astype(np.intp)]
    return out


def log_scale(values, vmax=None, decades=DECADES):
    """``values`` on the log scale of the panels: ``log10(v / vmax)`` mapped from ``-decades .. 0``
    to ``0 .. 1``; ``vmax`` defaults to the maximum. Returns ``(scaled, below)``, ``below`` true
    where a value is zero or more than ``decades`` below ``vmax`` (drawn black)."""
    v = np.asarray(values, dtype=np.float64)
    top = float(v.max()) if vmax is None and v.size else float(vmax or 0.0)
    if not top > 0:
        return np.zeros(v.shape), np.ones(v.shape, bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (np.log10(np.maximum(v, 0.0) / top) + decades) / decades
    below = ~(s > 0)
    return np.clip(np.nan_to_num(s, nan=0.0, neginf=0.0), 0.0, 1.0), below


def log_colours(values, lut, decades=DECADES):
    """``lut[rint(255 s)]`` of ``s, below = log_scale(values, decades=decades)``, black where
    ``below``: the movie's ESTMD tile, ``(..., 3)`` uint8.

    Computed at the positive values only (the rest are black whatever the scale): an ESTMD output
    is mostly zeros (98.7 % of the real 480x270 clip's), and on the whole frame the colour
    look-up and the blackening of the zeros were 5 of the movie's 6.3 ms a frame. Each value's
    scale is :func:`log_scale`'s against the whole frame's maximum, so the same colours
    (``tests/test_emdfx_pictures.py`` checks them against :func:`log_scale` on the whole frame).
    """
    v = np.asarray(values, dtype=np.float64)
    rgb = np.zeros(v.shape + (3,), np.uint8)
    top = float(v.max()) if v.size else 0.0
    if not top > 0:
        return rgb
    at = np.flatnonzero(v.reshape(-1) > 0)
    s, below = log_scale(v.reshape(-1)[at], vmax=top, decades=decades)
    lit = at[~below]
    rgb.reshape(-1, 3)[lit] = lut[np.rint(s[~below] * 255.0).astype(np.intp)]
    return rgb


# --- the optic-flow colour wheel ---------------------------------------------------------------

def flow_wheel():
    """The 55 colours of the Middlebury optic-flow colour wheel (Baker et al. 2011, the
    ``colorcode.cpp`` of the Middlebury flow benchmark), float RGB in [0, 1], (55, 3).

    Red, yellow, green, cyan, blue, magenta in segments of 15, 6, 4, 11, 13 and 6 colours.
    """
    # (length, channel held at 255, channel ramped, ramped up or down), as colorcode.cpp.
    segments = ((15, 0, 1, True), (6, 1, 0, False), (4, 1, 2, True), (11, 2, 1, False), (13, 2, 0, True),
                (6, 0, 2, False))
    rows = []
    for n, hold, ramp, up in segments:
        for i in range(n):
            c = [0.0, 0.0, 0.0]
            c[hold] = 255.0
            c[ramp] = np.floor(255.0 * i / n) if up else 255.0 - np.floor(255.0 * i / n)
            rows.append(c)
    return np.array(rows) / 255.0


#: Panels without a given scale show ``c`` and ``d`` up to this percentile of the frame's nonzero values.
ROBUST_PERCENTILE = 99.5


def robust_max(img, percentile=ROBUST_PERCENTILE):
    """The ``percentile`` of the nonzero values of ``img`` (its maximum when few; 1 when all zero)."""
    nz = np.asarray(img, np.float64)
    nz = nz[nz > 0]
    if not nz.size:
        return 1.0
    return float(np.percentile(nz, percentile)) if nz.size >= 100 else float(nz.max())


def flow_scale(u, v, percentile=75.0):
    """A robust full-colour magnitude: the ``percentile`` of the nonzero ``|(u, v)|`` (1 if none)."""
    mag = np.hypot(np.asarray(u, np.float64), np.asarray(v, np.float64))
    nz = mag[mag > 0]
    return float(np.percentile(nz, percentile)) if nz.size else 1.0


def flow_colours(u, v, max_mag=None):
    """Optic-flow colours of image motion ``(u, v)`` (``u > 0`` rightward, ``v > 0`` downward).

    The Middlebury coding: hue from the direction (rightward red, downward yellow-orange, leftward
    cyan, upward blue-violet), saturation from the magnitude relative to ``max_mag`` (white at
    zero, full colour at ``max_mag``), and 0.75 of the full colour beyond it. ``max_mag``
    defaults to :func:`flow_scale`. Returns uint8 RGB of shape ``u.shape + (3,)``.
    """
    u, v = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(v, np.float64))
    if max_mag is None:
        max_mag = flow_scale(u, v)
    max_mag = float(max_mag) if max_mag and max_mag > 0 else 1.0
    # Only the moving pixels are coloured (a real clip's flow tile moves at 5-10 % of them: the
    # whole frame took 23 of the pixelEMD movie's 40 ms a frame); at the others the rule below
    # gives white whatever the signs of the zeros (radius 0: 1 - 0 x (1 - colour) = 1).
    out = np.full(u.shape + (3,), 255, np.uint8)
    moving = np.flatnonzero(((u != 0) | (v != 0)).reshape(-1))
    u, v = u.reshape(-1)[moving] / max_mag, v.reshape(-1)[moving] / max_mag
    wheel = flow_wheel()
    n = wheel.shape[0]
    rad = np.hypot(u, v)
    a = np.arctan2(-v, -u) / np.pi
    fk = (a + 1.0) / 2.0 * (n - 1)
    k0 = np.floor(fk).astype(np.intp)
    k1 = np.where(k0 + 1 == n, 0, k0 + 1)
    f = (fk - k0)[..., None]
    col = (1.0 - f) * wheel[k0] + f * wheel[k1]
    inside = (rad <= 1.0)[..., None]
    col = np.where(inside, 1.0 - np.minimum(rad, 1.0)[..., None] * (1.0 - col), col * 0.75)
    out.reshape(-1, 3)[moving] = np.floor(255.0 * col).astype(np.uint8)
    return out


def flow_box(shape):
    """Side of the box over which the flow tile averages ``(u, v)``: about a thirtieth of the
    frame's smaller side, odd, at least 3. The pixelEMD's direction is sparse and alternates in
    sign across an edge; the local mean shows the direction a region moves in."""
    n = max(3, int(round(min(shape) / 30.0)))
    return n + (n % 2 == 0)


def local_mean(a, box):
    """Mean of ``a`` over a ``box x box`` window (zero padding), the flow tile's smoothing."""
    a = np.asarray(a, np.float64)
    if box <= 1:
        return a
    # A direct box correlation (not uniform_filter's running sums, whose rounding leaves ~1e-17
    # where the window holds only zeros): exactly zero where there is no motion.
    if a.ndim == 2:
        out = np.empty(a.shape)
        _box_mean(a, int(box), out)
        return out
    from scipy import ndimage

    return ndimage.correlate(a, np.full((box, box), 1.0 / (box * box)), mode="constant")


@numba.njit(cache=True, nogil=True)
def _box_mean(a, box, out):
    """``ndimage.correlate(a, full((box, box), 1 / box^2), mode="constant")`` of a frame, to the
    last bit and sign of zero: each output is the same sum from 0.0 in the same order (the taps
    row by row, a zero added for each outside the frame), with the pixels of a row side by side so
    that they vectorise. 1.4 against 10 ms for a 480x270 frame and a 9x9 box (the pixelEMD
    animation's flow tile, twice a frame, was most of its drawing)."""
    H, W = a.shape
    r = box // 2
    w = 1.0 / (box * box)
    pad = np.zeros((H + 2 * r, W + 2 * r))
    pad[r:r + H, r:r + W] = a
    acc = np.empty(W)
    for y in range(H):
        acc[:] = 0.0
        for i in range(box):
            row = pad[y + i]
            for j in range(box):
                for x in range(W):
                    acc[x] += row[x + j] * w
        out[y] = acc


def _wheel_image(size=101):
    """The colour wheel legend: ``flow_colours`` over a disk of radius 1 (white outside)."""
    r = np.linspace(-1.0, 1.0, size)
    x, y = np.meshgrid(r, r)   # image coordinates: x rightward, y downward
    img = flow_colours(x, y, 1.0)
    img[np.hypot(x, y) > 1.0] = 255
    return img


# --- panels ------------------------------------------------------------------------------------

def _figure(cols, rows, frame_shape, extra_width=0.0, max_tile_height=7.0):
    """A Figure :data:`PANEL_WIDTH` pixels wide for ``rows x cols`` image tiles of ``frame_shape``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    h, w = frame_shape
    width = PANEL_WIDTH / PANEL_DPI
    tile_w = width / (cols + extra_width) * 0.86
    tile_h = min(max(tile_w * h / max(w, 1), 1.2), max_tile_height)
    fig = Figure(figsize=(width, rows * (tile_h + 0.55) + 0.35), dpi=PANEL_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _plain_ticks(colorbar):
    """Colour-bar tick labels as plain numbers, no detached offset or ``1e-14`` multiplier."""
    from matplotlib.ticker import FuncFormatter

    colorbar.formatter = FuncFormatter(lambda value, _: f"{value:.3g}")
    colorbar.update_ticks()


def _finite(p):
    return p is not None and np.all(np.isfinite(np.asarray(p, np.float64)))


def _marker_radius(shape):
    """Radius of the peak ring and half side of the target square (input pixels)."""
    return max(3.0, 0.035 * max(shape))


def _draw_marks(ax, peak, truth, track, radius, legend=True):
    """Peak ring, target square and track on ``ax``; returns the legend handles."""
    from matplotlib.patches import Circle, Rectangle

    handles = []
    if track is not None:
        tr = np.asarray(track, np.float64).reshape(-1, 2)
        if np.isfinite(tr).all(axis=1).any():
            (line,) = ax.plot(tr[:, 1], tr[:, 0], color=np.array(TRUTH_COLOUR) / 255, linewidth=1.0,
                              linestyle=":", alpha=0.9, label="target track")
            handles.append(line)
    if _finite(truth):
        y, x = truth
        sq = Rectangle((x - radius, y - radius), 2 * radius, 2 * radius, fill=False,
                       edgecolor=np.array(TRUTH_COLOUR) / 255, linewidth=1.5, label="true target")
        ax.add_patch(sq)
        handles.append(sq)
    if _finite(peak):
        y, x = peak
        ring = Circle((x, y), 1.6 * radius, fill=False, edgecolor=np.array(PEAK_COLOUR) / 255, linewidth=1.5,
                      label="output peak")
        ax.add_patch(ring)
        handles.append(ring)
    if legend and handles:
        ax.legend(handles=handles, loc="lower left", fontsize=7, framealpha=0.7)
    return handles


def _output_norm(output, decades):
    from matplotlib.colors import LogNorm

    top = float(np.max(output)) if output.size else 0.0
    if not top > 0:
        return None
    return LogNorm(vmin=top * 10.0 ** -decades, vmax=top, clip=False)


def _inset_corner(peak, shape):
    """Inset bounds (axes fraction) in the corner farthest from the peak."""
    h, w = shape
    y, x = peak
    left = x > w / 2
    top = y > h / 2
    size = 0.38
    return [0.02 if left else 1 - size - 0.02, 1 - size - 0.02 if top else 0.02, size, size]


def estmd_figure(frame, output, *, t=None, peak=None, truth=None, track=None, scale=1, title=None,
                 decades=DECADES, zoom=None):
    """The ESTMD panel of one frame as a Figure and its parts.

    Parameters
    ----------
    frame : ndarray (H, W) uint8
        The input frame.
    output : ndarray (H // scale, W // scale)
        The ESTMD output of that frame.
    t : int, optional
        Frame number (titles).
    peak, truth : (y, x) or None
        Output peak and true target position in input pixels (NaN or None: not drawn).
    track : ndarray (n, 2), optional
        The true target's positions so far (drawn as a dotted line; NaN rows skipped).
    scale : int
        Receptor subsampling ``k``: output pixel ``(i, j)`` covers input pixels ``k i .. k i + k - 1``.
    title : str, optional
    decades : float
        The log scale spans this many decades below the frame's maximum.
    zoom : int, optional
        Side of the inset's window in input pixels (default: an eighth of the frame's larger
        side, at least 24).

    Returns
    -------
    fig : matplotlib.figure.Figure
    parts : dict
        ``intensity``, ``output`` (axes), ``colorbar``, ``inset`` (the output's zoom around the
        peak; None when the frame has no response), ``intensity_inset`` (the same window of the
        intensity), ``legend`` (of the intensity axes, or None), ``norm``.
    """
    import matplotlib

    frame = np.asarray(frame)
    output = np.asarray(output, dtype=np.float64)
    H, W = frame.shape
    k = float(scale)
    r = _marker_radius((H, W))
    fig = _figure(2, 1, (H, W), extra_width=0.15)
    ax_in, ax_out = fig.subplots(1, 2)
    where = "" if t is None else f" (frame {t})"
    ax_in.imshow(frame, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    ax_in.set_title(f"intensity{where}", fontsize=10)
    _draw_marks(ax_in, peak, truth, track, r)
    legend = ax_in.get_legend()
    cmap = matplotlib.colormaps[OUTPUT_CMAP].with_extremes(under="black", bad="black")
    norm = _output_norm(output, decades)
    oh, ow = output.shape
    extent = (-0.5, ow * k - 0.5, oh * k - 0.5, -0.5)
    shown = np.where(output > 0, output, np.nan)
    if norm is None:
        im = ax_out.imshow(np.zeros_like(output), cmap=cmap, vmin=0, vmax=1, interpolation="nearest", extent=extent)
        ax_out.text(0.5, 0.5, "no response in this frame", color="white", ha="center", va="center",
                    transform=ax_out.transAxes, fontsize=10)
    else:
        im = ax_out.imshow(shown, cmap=cmap, norm=norm, interpolation="nearest", extent=extent)
    ax_out.set_xlim(-0.5, W - 0.5)
    ax_out.set_ylim(H - 0.5, -0.5)
    ax_out.set_title(f"ESTMD output, log scale ({decades:g} decades below the frame's maximum)", fontsize=10)
    _draw_marks(ax_out, peak, truth, None, r, legend=False)
    cb = fig.colorbar(im, ax=ax_out, shrink=0.9, extend="min" if norm is not None else "neither")
    cb.set_label(f"output, {OUTPUT_UNITS}", fontsize=9)
    cb.ax.tick_params(labelsize=8)
    inset = zoom_in = None
    if norm is not None and _finite(peak):
        side = zoom or max(24, int(max(H, W) / 8))
        y, x = peak
        inset = ax_out.inset_axes(_inset_corner(peak, (H, W)))
        inset.imshow(shown, cmap=cmap, norm=norm, interpolation="nearest", extent=extent)
        inset.set_xlim(x - side / 2, x + side / 2)
        inset.set_ylim(y + side / 2, y - side / 2)
        _draw_marks(inset, peak, truth, None, r / 3, legend=False)
        inset.set_xticks([])
        inset.set_yticks([])
        for spine in inset.spines.values():
            spine.set_edgecolor("white")
        inset.text(0.5, 0.02, f"zoom: {side} x {side} px", fontsize=7, color="white", ha="center", va="bottom",
                   transform=inset.transAxes)
        ax_out.indicate_inset_zoom(inset, edgecolor="white", alpha=0.8)
        zoom_in = ax_in.inset_axes(_inset_corner(peak, (H, W)))
        zoom_in.imshow(frame, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
        zoom_in.set_xlim(x - side / 2, x + side / 2)
        zoom_in.set_ylim(y + side / 2, y - side / 2)
        _draw_marks(zoom_in, peak, truth, None, r / 3, legend=False)
        zoom_in.set_xticks([])
        zoom_in.set_yticks([])
        ax_in.indicate_inset_zoom(zoom_in, edgecolor="yellow", alpha=0.8)
    for ax in (ax_in, ax_out):
        ax.tick_params(labelsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig, {"intensity": ax_in, "output": ax_out, "colorbar": cb, "inset": inset, "intensity_inset": zoom_in,
                 "legend": legend,
                 "norm": norm}


def save_figure(fig, path):
    """Write ``fig`` as a PNG at ``path`` atomically; returns ``path``."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=PANEL_DPI, format="png")
    return path


def estmd_panel(path, frame, output, *, t=None, peak=None, truth=None, track=None, scale=1, title=None,
                out_max=None):
    """Write :func:`estmd_figure` as a PNG at ``path``; returns ``path``.

    ``out_max`` is accepted for compatibility and ignored: the log scale is the frame's own.
    """
    with MATPLOTLIB_LOCK:
        fig, _ = estmd_figure(frame, output, t=t, peak=peak, truth=truth, track=track, scale=scale, title=title)
        return save_figure(fig, path)


def estmd_run_panel(path, frame, output, t, peaks, truth=None, *, scale=1, title=None):
    """Write the :func:`estmd_panel` of frame ``t`` of a run at ``path``; returns ``path``.

    Parameters
    ----------
    path : str
    frame, output : ndarray
        Clip frame ``t`` (``(H, W)`` uint8) and its output frame.
    t : int
        The frame's index in the run.
    peaks, truth : ndarray (T, 2) or None
        The run's output peaks and truth track so far (at least ``t + 1`` rows): a NaN peak is no
        peak, a non-finite truth row no target; the track drawn is the truth up to ``t``.
    scale, title
        As :func:`estmd_panel`.

    ``emdfx run`` and its drawing process (:mod:`emdfx.movie_worker`) both draw a panel with
    this, so the same PNG bytes wherever it is drawn.
    """
    pk = None if np.isnan(peaks[t, 0]) else np.asarray(peaks[t])
    tr = None if truth is None or not np.all(np.isfinite(truth[t])) else truth[t]
    # On the frame's own log scale: the output is sparse and its peak varies by orders of
    # magnitude between frames, so a clip-wide scale often shows nothing.
    return estmd_panel(path, frame, output, t=t, peak=pk, truth=tr, track=None if truth is None else truth[:t + 1],
                       scale=scale, title=title)


def run_panel(path, frame, outputs, t, *, peaks=None, truth=None, scale=1, title=None, preset="streaming"):
    """Write the panel of frame ``t`` of a run at ``path``: :func:`estmd_run_panel` when
    ``outputs`` holds the ESTMD's ``output``, else :func:`pixel_emd_panel` of its ``c, d, dh, dv``
    (on the frame's robust scale); returns ``path``.

    ``outputs`` maps each name to the output frame ``t``; ``peaks, truth, scale`` as
    :func:`estmd_run_panel` (the ESTMD's), ``preset`` the pixelEMD's. ``emdfx run`` and its
    drawing process (:mod:`emdfx.movie_worker`) draw every panel with this, so the same PNG bytes
    wherever it is drawn.
    """
    if "output" in outputs:
        return estmd_run_panel(path, frame, outputs["output"], t, peaks, truth, scale=scale, title=title)
    return pixel_emd_panel(path, frame, outputs["c"], outputs["d"], outputs["dh"], outputs["dv"], t=t, preset=preset,
                           title=title)


def _direction_words(u, v):
    """``"rightward and downward"`` from mean image motion (empty when there is none)."""
    words = []
    for value, pos, neg in ((u, "rightward", "leftward"), (v, "downward", "upward")):
        if value > 0:
            words.append(pos)
        elif value < 0:
            words.append(neg)
    return " and ".join(words) or "none"


def pixel_emd_figure(frame, c, d, dh, dv, *, t=None, c_max=None, d_max=None, preset="streaming", title=None,
                     flow_max=None, box=None):
    """The pixelEMD panel of one frame as a Figure and its parts.

    Layout: intensity | direction ``(dh, dv)`` as optic-flow colours | the colour wheel (legend);
    ``c`` | ``d`` (jet, 0 .. ``c_max`` / ``d_max``, or when None the frame's :func:`robust_max`) |
    the frame's mean direction in words. ``preset`` says how ``dh, dv`` map to image motion
    (:func:`golden.pixel_emd.image_motion`); ``flow_max`` is the magnitude drawn in full colour
    (default :func:`flow_scale` of the frame); ``box`` the side of the local mean of the image motion
    (default :func:`flow_box`; 1 for none).

    Returns
    -------
    fig : matplotlib.figure.Figure
    parts : dict
        ``intensity``, ``flow``, ``wheel``, ``c``, ``d``, ``words`` (axes), ``c_colorbar``,
        ``d_colorbar``, ``flow_max``, ``box``, ``uv`` (the image motion drawn, after the local mean).
    """
    from golden.pixel_emd import image_motion

    frame = np.asarray(frame)
    H, W = frame.shape
    box = flow_box((H, W)) if box is None else int(box)
    raw = image_motion(np.asarray(dh, np.float64), np.asarray(dv, np.float64), preset)
    u, v = (local_mean(a, box) for a in raw)
    flow_max = flow_scale(u, v) if flow_max is None else float(flow_max)
    fig = _figure(2, 2, (H, W), extra_width=0.45)
    grid = fig.add_gridspec(2, 3, width_ratios=[1, 1, 0.42])
    axes = {"intensity": fig.add_subplot(grid[0, 0]), "flow": fig.add_subplot(grid[0, 1]),
            "wheel": fig.add_subplot(grid[0, 2]), "c": fig.add_subplot(grid[1, 0]),
            "d": fig.add_subplot(grid[1, 1]), "words": fig.add_subplot(grid[1, 2])}
    where = "" if t is None else f" (frame {t})"
    axes["intensity"].imshow(frame, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    axes["intensity"].set_title(f"intensity{where}", fontsize=10)
    axes["flow"].imshow(flow_colours(u, v, flow_max), interpolation="nearest")
    if not np.any(u) and not np.any(v):
        axes["flow"].text(0.5, 0.5, "no motion detected in this frame", ha="center", va="center",
                          transform=axes["flow"].transAxes, fontsize=10)
    axes["flow"].set_title("direction (dh, dv) as optic-flow colour"
                           + (f", mean over {box}x{box} px" if box > 1 else ""), fontsize=10)
    wheel = axes["wheel"]
    wheel.imshow(_wheel_image(), extent=(-1, 1, 1, -1), interpolation="bilinear")
    wheel.set_xticks([])
    wheel.set_yticks([])
    for s in wheel.spines.values():
        s.set_visible(False)
    for (x, y, text, ha, va) in ((1.08, 0, "right", "left", "center"), (-1.08, 0, "left", "right", "center"),
                                 (0, 1.1, "down", "center", "top"), (0, -1.1, "up", "center", "bottom")):
        wheel.text(x, y, text, ha=ha, va=va, fontsize=8)
    wheel.set_xlim(-1.7, 1.7)
    wheel.set_ylim(1.45, -1.45)
    wheel.set_title(f"colour wheel (Middlebury)\nfull colour at |v| = {flow_max:.3g}", fontsize=8)
    bars = {}
    for name, img, top, what in (("c", c, c_max, "c (correlation, pooled)"), ("d", d, d_max, "d (direction magnitude)")):
        img = np.asarray(img, np.float64)
        robust = top is None
        top = robust_max(img) if robust else float(top)
        top = top if top > 0 else 1.0
        im = axes[name].imshow(img, cmap="jet", vmin=0, vmax=top, interpolation="nearest")
        axes[name].set_title(what + (f" (scale: this frame's {ROBUST_PERCENTILE:g}th percentile)" if robust else ""),
                             fontsize=9 if robust else 10)
        bars[name] = fig.colorbar(im, ax=axes[name], shrink=0.9, extend="max" if robust and img.max() > top else "neither")
        bars[name].set_label(f"{name} (dimensionless)", fontsize=9)
        bars[name].ax.tick_params(labelsize=8)
        _plain_ticks(bars[name])
    mu, mv = float(np.mean(raw[0])), float(np.mean(raw[1]))   # before the local mean, which leaks at the border
    words = axes["words"]
    words.axis("off")
    naming = ("thesis preset (MATLAB naming):\ndh > 0 upward, dv > 0 leftward" if preset == "thesis"
              else "streaming preset:\ndh > 0 rightward, dv > 0 downward")
    words.text(0.0, 0.9, f"{naming}\n\nthis frame's mean motion:\n{_direction_words(mu, mv)}\n"
               f"(mean dh {float(np.mean(dh)):+.3g},\n mean dv {float(np.mean(dv)):+.3g})",
               va="top", ha="left", fontsize=8, transform=words.transAxes)
    for name in ("intensity", "flow", "c", "d"):
        axes[name].tick_params(labelsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig, dict(axes, c_colorbar=bars["c"], d_colorbar=bars["d"], flow_max=flow_max, box=box, uv=(u, v))


def pixel_emd_panel(path, frame, c, d, dh=None, dv=None, *, t=None, c_max=None, d_max=None, preset="streaming",
                    title=None, flow_max=None):
    """Write :func:`pixel_emd_figure` as a PNG at ``path``; returns ``path`` (``dh, dv`` default
    to zeros)."""
    dh = np.zeros(np.shape(c)) if dh is None else dh
    dv = np.zeros(np.shape(c)) if dv is None else dv
    with MATPLOTLIB_LOCK:
        fig, _ = pixel_emd_figure(frame, c, d, dh, dv, t=t, c_max=c_max, d_max=d_max, preset=preset, title=title,
                                  flow_max=flow_max)
        return save_figure(fig, path)


# --- movies ------------------------------------------------------------------------------------

_GAP = 4  # pixels of dark grey between tiles
#: Movie tiles are zoomed by an integer factor to at least this many rows.
MOVIE_ROWS = 240


def _upscale(n_rows):
    """Integer zoom so that small clips are not postage stamps (tiles >= :data:`MOVIE_ROWS` high)."""
    return max(1, min(16, -(-MOVIE_ROWS // max(n_rows, 1))))


def _zoom(img, k):
    return img if k == 1 else np.repeat(np.repeat(img, k, axis=0), k, axis=1)


def _hstack(tiles):
    h = max(t.shape[0] for t in tiles)
    gap = np.full((h, _GAP, 3), 40, np.uint8)
    parts = []
    for i, t in enumerate(tiles):
        if t.shape[0] < h:
            t = np.concatenate([t, np.full((h - t.shape[0],) + t.shape[1:], 40, np.uint8)])
        parts += ([gap] if i else []) + [t]
    return np.concatenate(parts, axis=1)


def _grey_rgb(frame):
    return np.repeat(np.asarray(frame, np.uint8)[..., None], 3, axis=2)


def _draw_square(img, y, x, colour, r):
    h, w = img.shape[:2]
    y0, y1, x0, x1 = (int(round(v)) for v in (y - r, y + r, x - r, x + r))
    for yy in (y0, y1):
        if 0 <= yy < h:
            img[yy, max(x0, 0):min(x1 + 1, w)] = colour
    for xx in (x0, x1):
        if 0 <= xx < w:
            img[max(y0, 0):min(y1 + 1, h), xx] = colour


@functools.lru_cache(maxsize=8)
def _ring_offsets(r):
    """The ring's ``(r sin a, r cos a)`` points, computed once per radius (a movie draws the same
    ring on every frame) by the scalar expressions the ring was first drawn with."""
    angles = np.linspace(0.0, 2 * np.pi, int(8 * r) + 8, endpoint=False)
    return np.array([r * np.sin(a) for a in angles]), np.array([r * np.cos(a) for a in angles])


def _draw_ring(img, y, x, colour, r):
    h, w = img.shape[:2]
    dy, dx = _ring_offsets(float(r))
    yy, xx = np.rint(y + dy).astype(np.intp), np.rint(x + dx).astype(np.intp)   # round(): half to even too
    inside = (0 <= yy) & (yy < h) & (0 <= xx) & (xx < w)
    img[yy[inside], xx[inside]] = colour


#: Pixel rows of the caption strip under every movie frame (what each tile shows, its colour key).
CAPTION_ROWS = 44


@functools.lru_cache(maxsize=16)
def _caption(width, text, *, cmap=None, ends=("", ""), marks=(), wheel=False):
    """An RGB caption strip ``(CAPTION_ROWS, width, 3)`` for one movie tile, rendered once per movie.

    ``text`` names the tile; below it, ``cmap`` draws the tile's colour map as a bar labelled with
    ``ends`` (low, high), ``marks`` draw ``(kind, colour, label)`` keys (kind ``"ring"`` or
    ``"square"``, as :func:`_draw_ring` / :func:`_draw_square` mark the frames), and ``wheel``
    the optic-flow colour wheel (hue = direction).
    """
    with MATPLOTLIB_LOCK:
        return _draw_caption(width, text, cmap, ends, marks, wheel)


def _draw_caption(width, text, cmap, ends, marks, wheel):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    dpi = 100
    bg = (40 / 255,) * 3   # the tiles' gap colour
    fig = Figure(figsize=(width / dpi, CAPTION_ROWS / dpi), dpi=dpi, facecolor=bg)
    canvas = FigureCanvasAgg(fig)
    fig.text(4 / width, 1 - 3 / CAPTION_ROWS, text, color="white", fontsize=8, va="top", ha="left")
    y0, h = 4 / CAPTION_ROWS, 15 / CAPTION_ROWS   # the key row, under the text
    x = 4 / width
    if wheel:
        ax = fig.add_axes((x, y0, h * CAPTION_ROWS / width, h))
        ax.imshow(_wheel_image(31), interpolation="nearest")
        ax.set_axis_off()
        x += h * CAPTION_ROWS / width + 4 / width
    if cmap is not None:
        bar_w = min(0.45, 160 / width)
        fig.text(x, y0 + h / 2, ends[0], color="white", fontsize=7, va="center", ha="left")
        x += (6 * len(ends[0]) + 4) / width
        ax = fig.add_axes((x, y0, bar_w, h))
        ax.imshow(np.linspace(0.0, 1.0, 256)[None, :], cmap=cmap, aspect="auto", interpolation="nearest")
        ax.set_axis_off()
        x += bar_w + 3 / width
        fig.text(x, y0 + h / 2, ends[1], color="white", fontsize=7, va="center", ha="left")
        x += (6 * len(ends[1]) + 10) / width
    for kind, colour, label in marks:
        ax = fig.add_axes((x, y0, h * CAPTION_ROWS / width, h))
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_axis_off()
        rgb = tuple(v / 255 for v in colour)
        shape = Circle((0, 0), 0.8, fill=False, ec=rgb, lw=1.2) if kind == "ring" else \
            Rectangle((-0.75, -0.75), 1.5, 1.5, fill=False, ec=rgb, lw=1.2)
        ax.add_patch(shape)
        x += (h * CAPTION_ROWS + 3) / width
        fig.text(x, y0 + h / 2, label, color="white", fontsize=7, va="center", ha="left")
        x += (6 * len(label) + 10) / width
    canvas.draw()
    # Cached (the movies ask for the same strips for every chunk: 10-20 ms of matplotlib each),
    # so read-only.
    strip = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    strip.setflags(write=False)
    return strip


def _with_captions(tiles, captions):
    """Frame ``tiles`` side by side with ``captions`` (one :func:`_caption` per tile) under them."""
    return np.concatenate([_hstack(tiles), _hstack(captions)], axis=0)


def pixel_emd_movie(frames, c, d, dh=None, dv=None, *, c_max=None, d_max=None, preset="streaming", flow_max=None):
    """Yield one RGB frame ``intensity | flow colours of (dh, dv) | jet(c) | jet(d)`` per clip frame
    (without ``dh, dv``: ``intensity | c | d``). The flow tile is the :func:`local_mean` over
    :func:`flow_box`; ``flow_max``: its full-colour magnitude (default per frame, :func:`flow_scale`)."""
    from golden.pixel_emd import image_motion

    c_max = (float(c.max()) or 1.0) if c_max is None else c_max
    d_max = (float(d.max()) or 1.0) if d_max is None else d_max
    k = _upscale(frames.shape[1])
    box = flow_box(frames.shape[1:])
    w = frames.shape[2] * k
    captions = [_caption(w, "input")]
    if dh is not None and dv is not None:
        captions.append(_caption(w, "direction (dh, dv): hue = direction, white = none", wheel=True))
    captions += [_caption(w, "c (correlation, pooled)", cmap="jet", ends=("0", f"{c_max:.3g}")),
                 _caption(w, "d (direction magnitude)", cmap="jet", ends=("0", f"{d_max:.3g}"))]
    for t in range(frames.shape[0]):
        tiles = [_zoom(_grey_rgb(frames[t]), k)]
        if dh is not None and dv is not None:
            u, v = (local_mean(a, box) for a in image_motion(dh[t], dv[t], preset))
            tiles.append(_zoom(flow_colours(u, v, flow_max), k))
        tiles += [_zoom(jet(c[t], 0, c_max), k), _zoom(jet(d[t], 0, d_max), k)]
        yield _with_captions(tiles, captions)


def estmd_movie(frames, output, *, peaks=None, truth=None, scale=1, out_max=None, decades=DECADES):
    """Yield one RGB frame ``intensity | output`` per clip frame, peak and target marked.

    The output is on each frame's own log scale (:func:`log_scale`, :data:`OUTPUT_CMAP`, black
    below it), so every frame shows where its response is; ``out_max`` is accepted for
    compatibility and ignored. ``peaks`` and ``truth`` are ``(T, 2)`` arrays of ``(y, x)`` in
    input pixels (NaN where unknown), or ``None``: the peak gets an open cyan ring, the target an
    open magenta square, both on both tiles.
    """
    lut = _lut(OUTPUT_CMAP)
    k = _upscale(frames.shape[1])
    r = _marker_radius(frames.shape[1:]) * k
    w = frames.shape[2] * k
    marks = ((("ring", PEAK_COLOUR, "output peak"),) if peaks is not None else ()) + \
        ((("square", TRUTH_COLOUR, "target"),) if truth is not None else ())
    captions = [_caption(w, "input", marks=marks),
                _caption(w, f"ESTMD output, each frame's own log scale (black: > {decades} decades below its max)",
                         cmap=OUTPUT_CMAP, ends=(f"max/1e{decades}", "max"))]
    for t in range(frames.shape[0]):
        left = _zoom(_grey_rgb(frames[t]), k)
        rgb = log_colours(output[t], lut, decades)
        right = _zoom(_zoom(rgb, int(scale)), k)
        if right.shape[:2] != left.shape[:2]:   # frames not a multiple of the subsampling
            pad = ((0, left.shape[0] - right.shape[0]), (0, left.shape[1] - right.shape[1]), (0, 0))
            right = np.pad(right, pad)
        for img in (left, right):
            if truth is not None and _finite(truth[t]):
                _draw_square(img, (truth[t][0] + 0.5) * k - 0.5, (truth[t][1] + 0.5) * k - 0.5, TRUTH_COLOUR, r)
            if peaks is not None and _finite(peaks[t]):
                _draw_ring(img, (peaks[t][0] + 0.5) * k - 0.5, (peaks[t][1] + 0.5) * k - 0.5, PEAK_COLOUR, 1.6 * r)
        yield _with_captions([left, right], captions)


def estmd_movie_chunks(chunks, scale=1):
    """Yield the :func:`estmd_movie` frames of a clip given chunk by chunk.

    Parameters
    ----------
    chunks : iterable of tuple
        ``(frames, output, peaks, truth)`` per chunk, in clip order: ``(n, H, W)`` uint8 frames,
        ``(n, h, w)`` outputs, and ``(n, 2)`` peak and truth rows or ``None``.
    scale : int
        The receptor subsampling (the output's pixel is ``scale`` input pixels a side).

    Each frame is drawn from its own chunk's inputs alone (the output on the frame's own log
    scale), so the chunking does not change the frames.
    """
    for frames, output, peaks, truth in chunks:
        yield from estmd_movie(frames, output, peaks=peaks, truth=truth, scale=scale)


#: Largest side of an animation frame in pixels (H.264 levels and players stop at 4096, GIF at
#: 65535): a frame of an extreme clip (one row of 100000 pixels) is decimated to fit rather than
#: failing the run.
MAX_SIDE = 4096


def _fit(img):
    """Decimate ``img`` (every n-th pixel) so both sides are at most :data:`MAX_SIDE`, then pad
    to even height and width (H.264 in yuv420p needs both even)."""
    n = -(-max(img.shape[:2]) // MAX_SIDE)
    if n > 1:
        img = img[::n, ::n]
    h, w = img.shape[:2]
    if h % 2 or w % 2:
        img = np.pad(img, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
    return np.ascontiguousarray(img, dtype=np.uint8)


#: libx264's speed preset. The encoder was most of a run's pictures: 326 frames of 964x314 (the
#: ESTMD animation of the 480x270 real clip) took 3.7 CPU s at its default ``medium``, 1.7 at
#: ``veryfast``, at the same ``-crf 18`` (1.14 and 1.05 MB; 41.6 dB PSNR against the medium
#: encoding's frames); the frames piped in are the same either way.
X264_PRESET = "veryfast"


def write_mp4(path, frames, fps):
    """Encode RGB frames as an H.264 MP4 at ``path`` with the ffmpeg of ``imageio-ffmpeg``.

    Every caller that writes an animation goes through this one encoder command (libx264,
    :data:`X264_PRESET`, ``-crf 18``, yuv420p), so the same frames give the same file's bytes
    whichever process pipes them in (``emdfx run``'s drawing process, :mod:`emdfx.movie_worker`,
    or the run itself).

    Parameters
    ----------
    path : str
        Target file, written atomically (:func:`emdfx_base.atomic.atomic_path`).
    frames : iterable of ndarray (h, w, 3) uint8
        The frames, consumed one at a time; each is fitted with :func:`_fit` (decimated to at
        most :data:`MAX_SIDE` a side, padded to even sides).
    fps : float
        Playback rate.

    Raises
    ------
    StopIteration
        ``frames`` is empty.
    ValueError
        A frame's shape differs from the first's.
    RuntimeError
        ffmpeg failed (the end of its log in the message).
    OSError
        ffmpeg could not be started or its pipe broke.
    """
    import imageio_ffmpeg

    frames = iter(frames)
    first = _fit(next(frames))
    h, w = first.shape[:2]
    with tempfile.TemporaryFile() as log, atomic_path(path) as tmp:
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", "-y",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-",
               "-c:v", "libx264", "-preset", X264_PRESET, "-pix_fmt", "yuv420p", "-crf", "18", "-movflags", "+faststart",
               "-f", "mp4", tmp]
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=log)
        try:
            proc.stdin.write(first.tobytes())
            for img in frames:
                img = _fit(img)
                if img.shape != first.shape:
                    raise ValueError(f"animation frame of shape {img.shape} after {first.shape}")
                proc.stdin.write(img.tobytes())
            proc.stdin.close()
            rc = proc.wait()
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        finally:
            if not proc.stdin.closed:
                proc.stdin.close()
        if rc != 0:
            log.seek(0)
            raise RuntimeError(f"ffmpeg failed ({log.read().decode('utf-8', 'replace').strip()[-300:]})")


def _write_gif(path, frames, fps):
    import imageio.v3 as iio

    frames = [_fit(img) for img in frames]
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)


def animation(path, frames, fps):
    """Write RGB frames as an MP4 at ``path``, or as a GIF beside it when ffmpeg fails.

    Parameters
    ----------
    path : str
        Target ``.mp4`` file.
    frames : sequence of ndarray (h, w, 3) uint8, or a callable returning an iterable of them
        A callable lets a long clip be rendered frame by frame (twice, if the GIF fallback runs).
    fps : float
        Playback rate (use the clip's own).

    Returns
    -------
    str or None
        The path actually written (``.mp4``, or ``.gif`` after a fallback); ``None`` when neither
        could be written (a one-line warning on stderr says why): the animation is an extra, it
        never fails a run whose results are computed.

    Frames larger than :data:`MAX_SIDE` are decimated to fit (:func:`_fit`).
    """
    source = frames if callable(frames) else (lambda: iter(frames))
    fps = float(fps) if fps and fps > 0 else 30.0
    try:
        write_mp4(path, source(), fps)
        return path
    except (OSError, RuntimeError, ValueError, StopIteration) as exc:
        gif = os.path.splitext(path)[0] + ".gif"
        try:
            _write_gif(gif, source(), fps)
        except Exception as gif_exc:
            print(f"warning: no animation written: MP4 failed ({_one_line(exc)}), GIF failed "
                  f"({_one_line(gif_exc)})", file=sys.stderr)
            return None
        return gif


def _one_line(exc):
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 160 else text[:157] + "..."
