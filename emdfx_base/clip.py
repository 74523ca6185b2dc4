"""Validation of input clips: one place that says what a clip is (SPEC section 1)."""

import numpy as np

from .errors import InputError, ParameterError

__all__ = ["check_clip", "to_unit", "check_params"]


def check_clip(frames, *, allow_float=True, min_frames=2, name="frames"):
    """Return ``frames`` as a validated ``(T, H, W)`` array, or raise :class:`InputError`.

    Parameters
    ----------
    frames : array_like
        uint8 grey levels, or (when ``allow_float``) floats in [0, 1].
    allow_float : bool
        The golden models accept floats; the integer model and hardware take uint8 only.
    min_frames : int
        Motion needs at least two frames; one frame is refused rather than returning zeros.
    """
    if not isinstance(frames, np.ndarray):
        try:
            frames = np.asarray(frames)
        except Exception as exc:  # ragged lists and the like
            raise InputError(f"{name}: cannot be read as an array ({exc})") from None
    if frames.ndim != 3:
        raise InputError(f"{name}: expected a (T, H, W) clip with 3 dimensions, got shape {frames.shape}")
    if 0 in frames.shape:
        raise InputError(f"{name}: empty clip of shape {frames.shape}")
    if frames.shape[0] < min_frames:
        raise InputError(f"{name}: {frames.shape[0]} frame(s); at least {min_frames} are needed for motion")
    if frames.dtype == np.uint8:
        return frames
    if not allow_float:
        raise InputError(f"{name}: dtype {frames.dtype} refused; the integer model takes uint8 grey levels only")
    if not np.issubdtype(frames.dtype, np.floating):
        raise InputError(f"{name}: dtype {frames.dtype} refused; use uint8 grey levels or floats in [0, 1]")
    if not np.all(np.isfinite(frames)):
        raise InputError(f"{name}: contains NaN or infinite values")
    lo, hi = float(frames.min()), float(frames.max())
    if lo < 0.0 or hi > 1.0:
        raise InputError(f"{name}: float values must lie in [0, 1], got [{lo:g}, {hi:g}]")
    return frames


def to_unit(frames):
    """Float64 view ``x = p / 255`` of a validated clip (floats pass through as float64)."""
    if frames.dtype == np.uint8:
        return frames.astype(np.float64) / 255.0
    return frames.astype(np.float64)


def check_params(params, cls):
    """``params``, or ``cls()`` when it is None; a ParameterError for an object of another type."""
    if params is None:
        return cls()
    if not isinstance(params, cls):
        raise ParameterError(f"params must be {'an' if cls.__name__[0] in 'AEIOU' else 'a'} {cls.__name__}, "
                             f"got {type(params).__name__}")
    return params
