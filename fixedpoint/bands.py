"""Row bands with halos: how the integer kernels split a frame over cores (issue #18).

Each band owns a run of rows and computes, over every frame of a chunk, its rows plus the halo
rows that its spatial stages read, recomputing the halo rows' per-pixel state words itself. So
the threads never wait for each other inside a clip (no barrier per frame), and since every
pixel's words are a function of the input alone, a halo row is bit for bit its owner's row:
any number of bands gives the one-band words. Overflows are counted on owned rows only.
"""

import numpy as np

__all__ = ["row_bands"]


def row_bands(h, n, reaches):
    """The bands of ``h`` rows in ``n`` parts, with their halos.

    Parameters
    ----------
    h : int
        Rows of the frame.
    n : int
        Bands wanted; more than ``h`` gives ``h`` bands of one row.
    reaches : sequence of (int, int)
        Rows up and down that each stage level reads beyond the level after it, innermost
        first: for the ESTMD the lateral inhibition's reach, then the blur's.

    Returns
    -------
    ndarray of int64, shape (bands, 2 + 2 len(reaches))
        Per band ``y0, y1`` (owned rows ``y0 .. y1 - 1``), then for each level the rows it
        computes, ``a, b`` (each the previous level widened by its reach, clipped to the frame).
    """
    n = max(1, min(int(n), h))
    out = np.empty((n, 2 + 2 * len(reaches)), np.int64)
    for b in range(n):
        lo, hi = b * h // n, (b + 1) * h // n
        out[b, 0], out[b, 1] = lo, hi
        for i, (up, down) in enumerate(reaches):
            lo, hi = max(lo - up, 0), min(hi + down, h)
            out[b, 2 + 2 * i], out[b, 3 + 2 * i] = lo, hi
    return out
