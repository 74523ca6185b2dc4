"""Pictures of a run: jet-colormap panels like the thesis figures, and an animation of the outputs.

- :func:`pixel_emd_panel`: intensity (grey) | ``c`` (jet) | ``d`` (jet), each with a colour bar.
- :func:`estmd_panel`: intensity with the output peak marked | ``output`` (jet) with the peak (and
  the true target position, when known) marked.
- :func:`pixel_emd_movie` / :func:`estmd_movie`: the same tiles side by side, one video frame per
  clip frame, rendered with numpy (no figure per frame, so a long clip stays fast).
- :func:`animation`: writes RGB frames as MP4 (H.264, via the ffmpeg of ``imageio-ffmpeg``), or
  as a GIF when ffmpeg fails; odd sizes are padded to even ones, as yuv420p needs, and frames of
  extreme shapes decimated to at most 4096 pixels a side.

Colour scales run from 0 to the maximum given by the caller: ``emdfx run`` uses the clip's
maximum for the pixelEMD (panels of different frames compare directly) and each frame's own
maximum for the ESTMD panels (its output is sparse and its peak varies by orders of magnitude
between frames); the movies use the clip's maximum throughout. matplotlib is used through its object API with the Agg canvas: no
display, no global ``pyplot`` state. Every file is written atomically.
"""

import os
import subprocess
import sys
import tempfile

import numpy as np

from emdfx_base.atomic import atomic_path
from emdfx_base.errors import ParameterError

__all__ = [
    "Tile", "select_frames", "jet", "panel_png", "pixel_emd_panel", "estmd_panel",
    "pixel_emd_movie", "estmd_movie", "animation", "PANEL_DPI", "TILE_INCHES",
]

#: Panel geometry: each tile is ``TILE_INCHES`` at ``PANEL_DPI``, so a panel of ``n`` tiles is
#: exactly ``(n * 320) x 280`` pixels (width x height).
PANEL_DPI = 100
TILE_INCHES = (3.2, 2.8)

PEAK_COLOUR = (255, 255, 255)   # white cross: where the output peaks
TRUTH_COLOUR = (255, 0, 255)    # magenta ring: where the target really is


class Tile:
    """One image of a panel.

    Parameters
    ----------
    image : ndarray (h, w)
    title : str
    cmap : str
        ``"gray"`` for intensity, ``"jet"`` for model outputs.
    vmin, vmax : float
    scale : float
        Input pixels per image pixel (the ESTMD's ``subsample``): the tile is drawn in input
        pixel coordinates so markers and intensity line up.
    markers : list of (y, x, kind)
        ``kind`` is ``"peak"`` or ``"truth"``; coordinates in input pixels.
    colorbar : bool
    """

    def __init__(self, image, title, cmap="jet", vmin=0.0, vmax=None, scale=1.0, markers=(), colorbar=True):
        self.image = np.asarray(image, dtype=np.float64)
        self.title = title
        self.cmap = cmap
        self.vmin = float(vmin)
        self.vmax = float(self.image.max() if vmax is None else vmax)
        if not self.vmax > self.vmin:
            self.vmax = self.vmin + 1.0  # an all-zero output still gets a valid colour bar
        self.scale = float(scale)
        self.markers = list(markers)
        self.colorbar = colorbar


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


def _lut(name):
    import matplotlib

    return (matplotlib.colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3] * 255.0 + 0.5).astype(np.uint8)


def jet(values, vmin=0.0, vmax=1.0, cmap="jet"):
    """Map values to uint8 RGB with matplotlib's 256-entry colormap (clipped to [vmin, vmax])."""
    span = (vmax - vmin) or 1.0
    idx = np.clip((np.asarray(values, dtype=np.float64) - vmin) / span, 0.0, 1.0)
    return _lut(cmap)[np.rint(idx * 255.0).astype(np.intp)]


# --- panels ------------------------------------------------------------------------------------

def panel_png(path, tiles, title=None):
    """Render ``tiles`` side by side (each with a colour bar) into a PNG at ``path``.

    The PNG is ``len(tiles) * 320`` x ``280`` pixels (:data:`TILE_INCHES` at :data:`PANEL_DPI`).
    Returns ``path``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    # Constrained layout keeps titles, colour bars and their offset text inside the fixed size.
    fig = Figure(figsize=(TILE_INCHES[0] * len(tiles), TILE_INCHES[1]), dpi=PANEL_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(tiles), squeeze=False)[0]
    for ax, tile in zip(axes, tiles):
        h, w = tile.image.shape
        extent = (-0.5, w * tile.scale - 0.5, h * tile.scale - 0.5, -0.5)
        im = ax.imshow(tile.image, cmap=tile.cmap, vmin=tile.vmin, vmax=tile.vmax,
                       interpolation="nearest", extent=extent)
        for y, x, kind in tile.markers:
            if kind == "peak":
                ax.plot([x], [y], marker="+", markersize=12, markeredgewidth=2, color="white",
                        linestyle="none", label="output peak")
            else:
                ax.plot([x], [y], marker="o", markersize=12, markeredgewidth=1.5, markerfacecolor="none",
                        color="magenta", linestyle="none", label="true target")
        if tile.markers:
            ax.legend(loc="lower right", fontsize=6, framealpha=0.6)
        ax.set_title(tile.title, fontsize=9)
        ax.tick_params(labelsize=7)
        if tile.colorbar:
            cb = fig.colorbar(im, ax=ax, shrink=0.9)
            cb.ax.tick_params(labelsize=6)
    if title:
        fig.suptitle(title, fontsize=9)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=PANEL_DPI, format="png")
    return path


def pixel_emd_panel(path, frame, c, d, *, t=None, c_max=None, d_max=None, title=None):
    """Panel ``intensity | c | d`` for one frame (``c_max``/``d_max``: the clip-wide scales)."""
    where = "" if t is None else f" (frame {t})"
    tiles = [
        Tile(frame, f"intensity{where}", cmap="gray", vmin=0, vmax=255),
        Tile(c, "c (product, pooled)", vmax=c_max),
        Tile(d, "d (direction, pooled)", vmax=d_max),
    ]
    return panel_png(path, tiles, title=title)


def estmd_panel(path, frame, output, *, t=None, peak=None, truth=None, scale=1, out_max=None, title=None):
    """Panel ``intensity | output`` for one frame, with the output peak and the true target marked.

    ``peak`` and ``truth`` are ``(y, x)`` in input pixels (``None`` to leave out); ``scale`` is the
    receptor subsampling ``k`` (output pixel ``(i, j)`` covers input pixels ``k i .. k i + k - 1``).
    """
    marks = []
    if peak is not None:
        marks.append((peak[0], peak[1], "peak"))
    if truth is not None:
        marks.append((truth[0], truth[1], "truth"))
    where = "" if t is None else f" (frame {t})"
    tiles = [
        Tile(frame, f"intensity{where}", cmap="gray", vmin=0, vmax=255, markers=marks),
        Tile(output, "ESTMD output", vmax=out_max, scale=scale, markers=marks),
    ]
    return panel_png(path, tiles, title=title)


# --- movies ------------------------------------------------------------------------------------

_GAP = 4  # pixels of dark grey between tiles


def _upscale(n_rows):
    """Integer zoom so that small synthetic clips are not postage stamps (tiles >= 160 px high)."""
    return max(1, min(8, -(-160 // max(n_rows, 1))))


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


def _draw_cross(img, y, x, colour, r):
    h, w = img.shape[:2]
    y, x = int(round(y)), int(round(x))
    if not (0 <= y < h and 0 <= x < w):
        return
    img[y, max(x - r, 0):min(x + r + 1, w)] = colour
    img[max(y - r, 0):min(y + r + 1, h), x] = colour


def _draw_ring(img, y, x, colour, r):
    h, w = img.shape[:2]
    for a in np.linspace(0.0, 2 * np.pi, 8 * r + 8, endpoint=False):
        yy, xx = int(round(y + r * np.sin(a))), int(round(x + r * np.cos(a)))
        if 0 <= yy < h and 0 <= xx < w:
            img[yy, xx] = colour


def pixel_emd_movie(frames, c, d, *, c_max=None, d_max=None):
    """Yield one RGB frame ``intensity | jet(c) | jet(d)`` per clip frame."""
    c_max = (float(c.max()) or 1.0) if c_max is None else c_max
    d_max = (float(d.max()) or 1.0) if d_max is None else d_max
    k = _upscale(frames.shape[1])
    for t in range(frames.shape[0]):
        yield _hstack([_zoom(_grey_rgb(frames[t]), k), _zoom(jet(c[t], 0, c_max), k),
                       _zoom(jet(d[t], 0, d_max), k)])


def estmd_movie(frames, output, *, peaks=None, truth=None, scale=1, out_max=None):
    """Yield one RGB frame ``intensity | jet(output)`` per clip frame, peak and target marked.

    ``peaks`` and ``truth`` are ``(T, 2)`` arrays of ``(y, x)`` in input pixels, or ``None``.
    """
    out_max = (float(output.max()) or 1.0) if out_max is None else out_max
    k = _upscale(frames.shape[1])
    for t in range(frames.shape[0]):
        left = _zoom(_grey_rgb(frames[t]), k)
        right = _zoom(_zoom(jet(output[t], 0, out_max), int(scale)), k)
        for img in (left, right):
            if truth is not None and np.all(np.isfinite(truth[t])):
                _draw_ring(img, (truth[t][0] + 0.5) * k - 0.5, (truth[t][1] + 0.5) * k - 0.5, TRUTH_COLOUR, 3 * k)
            if peaks is not None and np.all(np.isfinite(peaks[t])):
                _draw_cross(img, (peaks[t][0] + 0.5) * k - 0.5, (peaks[t][1] + 0.5) * k - 0.5, PEAK_COLOUR, 2 * k)
        yield _hstack([left, right])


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


def _write_mp4(path, frames, fps):
    import imageio_ffmpeg

    frames = iter(frames)
    first = _fit(next(frames))
    h, w = first.shape[:2]
    with tempfile.TemporaryFile() as log, atomic_path(path) as tmp:
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", "-y",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-",
               "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "18", "-movflags", "+faststart",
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
        _write_mp4(path, source(), fps)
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
