"""A plain frame-difference detector: the baseline a small-target detector must beat.

Per frame, the input is averaged in ``block x block`` blocks (the receptor spacing of the model it
is compared with, so both see the same grid), and the peak is the block where
``|B_t - B_{t-1}|`` is largest, reported at the block's centre in input pixels (the convention of
:mod:`emdfx_base.truth`). Frame 0 has no previous frame and no peak. No filter, no adaptation, no
inhibition: whatever changes most wins, so a moving target on a static background is found, and
flicker, noise and a panning background compete with it.
"""

import numpy as np

from emdfx_base.clip import check_clip, to_unit
from emdfx_base.errors import ParameterError
from emdfx_base.truth import peak_track
from golden.estmd import receptor_sampling

__all__ = ["FrameDifference", "frame_difference_peaks"]


class FrameDifference:
    """The baseline over a clip given in chunks (:meth:`process`); the last block frame is carried.

    Parameters
    ----------
    block : int
        Block side in pixels (>= 1).
    """

    def __init__(self, block=1):
        if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
            raise ParameterError(f"frame-difference block must be an integer >= 1, got {block!r}")
        self.block = int(block)
        self._last = None

    def process(self, frames):
        """Peaks ``(n, 2)`` of the next ``n`` frames (uint8 or floats in [0, 1], ``(n, H, W)``)."""
        frames = check_clip(frames, min_frames=1)
        b = receptor_sampling(to_unit(frames), self.block)
        prev = np.concatenate([b[:1] if self._last is None else self._last[None], b[:-1]])
        diff = np.abs(b - prev)
        if self._last is None:
            diff[0] = 0.0          # no previous frame: no peak
        self._last = b[-1].copy()
        return peak_track(diff, self.block)


def frame_difference_peaks(frames, block=1):
    """:class:`FrameDifference` peaks of a whole clip ``(T, H, W)``: ``(T, 2)``, NaN at frame 0."""
    return FrameDifference(block).process(frames)
