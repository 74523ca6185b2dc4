"""Helpers of the chunked-run tests: drive a stepper over a clip cut at given frames."""

import numpy as np
from hypothesis import strategies as st


@st.composite
def cuts(draw, n_frames, max_cuts=6):
    """Sorted distinct chunk boundaries strictly inside ``0 .. n_frames`` (chunks of >= 1 frame)."""
    inner = draw(st.lists(st.integers(1, n_frames - 1), max_size=max_cuts, unique=True))
    return sorted(inner)


def run_chunks(stepper, frames, boundaries, names):
    """Feed ``frames`` cut at ``boundaries`` to ``stepper``, flush, and concatenate ``names``.

    Also checks the stepper's frame counts: after each chunk ``frames_out = frames_in - lag``,
    and the flush brings ``frames_out`` to the clip's length.
    """
    edges = [0] + list(boundaries) + [frames.shape[0]]
    parts = []
    for a, b in zip(edges[:-1], edges[1:]):
        parts.append(stepper.process(frames[a:b]))
        assert stepper.frames_in == b and stepper.frames_out == b - stepper.lag
    parts.append(stepper.flush())
    assert stepper.frames_out == frames.shape[0]
    return {name: np.concatenate([getattr(p, name) for p in parts]) for name in names}


def on_threads(fn, *counts):
    """``[fn() on n numba threads for n in counts]``, the thread count restored afterwards."""
    import numba

    before = numba.get_num_threads()
    try:
        out = []
        for n in counts:
            numba.set_num_threads(n)
            out.append(fn())
        return out
    finally:
        numba.set_num_threads(before)
