"""Row bands and their halos (fixedpoint/bands.py)."""

import numpy as np
import pytest

from fixedpoint.bands import row_bands


def test_hand_computed_bands_and_halos():
    # 10 rows in 3 bands; the inner level reaches 2 up and 1 down, the outer one more each way.
    got = row_bands(10, 3, [(2, 1), (1, 1)])
    assert got.tolist() == [[0, 3, 0, 4, 0, 5],
                            [3, 6, 1, 7, 0, 8],
                            [6, 10, 4, 10, 3, 10]]


@pytest.mark.parametrize("h,n", [(1, 1), (7, 1), (7, 2), (7, 7), (7, 30), (270, 2), (270, 16)])
def test_every_row_is_owned_once_and_halos_are_clipped(h, n):
    reaches = [(3, 2), (1, 1)]
    got = row_bands(h, n, reaches)
    assert len(got) == min(n, h)
    owned = np.concatenate([np.arange(y0, y1) for y0, y1 in got[:, :2]])
    assert owned.tolist() == list(range(h))  # in order, each row once, no empty band
    for y0, y1, a, b, c, d in got:
        assert (a, b) == (max(y0 - 3, 0), min(y1 + 2, h))
        assert (c, d) == (max(a - 1, 0), min(b + 1, h))
