# amaranth: UnusedElaboratable=no
"""hdl.window: zero-padded windows against a numpy reference, with random stalls."""

import numpy as np
import pytest
from amaranth.hdl import signed

from hdl.line_buffer import LAG
from hdl.window import Window, cross_taps, tap_lag

from .hdl_helpers import raster_beats, run_beats


def reference_taps(frame, ya, xa, rows, cols, anchor, taps):
    """The zero-padded neighbourhood of ``(ya, xa)`` (only ``taps``; others 0) and its inside flags."""
    H, W = frame.shape
    ai, aj = anchor
    out = np.zeros((rows, cols), dtype=np.int64)
    inside = np.zeros((rows, cols), dtype=np.int64)
    for i, j in taps:
        y, x = ya + i - ai, xa + j - aj
        if 0 <= y < H and 0 <= x < W:
            out[i, j] = frame[y, x]
            inside[i, j] = 1
    return out, inside


@pytest.mark.parametrize("pad", [True, False], ids=["padded", "raw"])
@pytest.mark.parametrize("W, H, rows, cols, anchor, taps", [
    (5, 4, 3, 3, None, None),                       # hysteresis-style centre window
    (6, 5, 5, 5, None, "cross"),                    # neighbour-shift cross, shift 2
    (4, 3, 2, 4, (0, 3), None),                     # anchor in a corner, window wider than tall
    (3, 4, 3, 3, (0, 0), [(0, 0)]),                 # a pure delay of one line and one column
    (2, 3, 5, 5, None, "cross"),                    # window larger than the frame
])
def test_window_matches_zero_padded_neighbourhood(W, H, rows, cols, anchor, taps, pad):
    # pad=False: the taps are the raw words, and the inside flags say which the padding keeps;
    # so the raw taps times their flags must be the padded neighbourhood.
    if taps == "cross":
        taps = list(cross_taps(rows // 2).values())
    win = Window(4, W, H, rows, cols, taps=taps, anchor=anchor, y_shape=signed(8), pad=pad)
    anchor = win.anchor
    taps = sorted(win.tap_set)
    lag = win.lag()
    flush = lag + 1
    rng = np.random.default_rng(W * 100 + rows)
    cycles = 3
    frames = rng.integers(0, 16, (cycles, H, W))
    positions = raster_beats(W, H, flush, cycles)
    beats = [[(win.i, int(frames[c, y, x]) if p < W * H else int(rng.integers(16))), (win.y, y), (win.x, x)]
             for c, p, y, x in positions]
    read = {"valid": win.anchor_valid, "y": win.anchor_y, "x": win.anchor_x,
            **{f"t{i}{j}": win.taps[i][j] for i in range(rows) for j in range(cols)},
            **{f"in{i}{j}": win.inside[i][j] for i in range(rows) for j in range(cols)}}
    garbage = [(win.i, lambda r: r.randrange(16)), (win.y, lambda r: r.randrange(-3, 8)), (win.x, lambda r: r.randrange(W))]
    out = run_beats(win, beats, read, stall=0.3, seed=1, garbage=garbage)

    checked, raw_outside, outside_taps = 0, False, False
    for k in range(LAG, len(positions)):
        c, p, _, _ = positions[k - LAG]        # the newest word shown at beat k
        a = p - (lag - LAG)
        o = out[k]
        assert o["valid"] == (0 <= a < W * H), (k, a)
        if not o["valid"]:
            continue
        ya, xa = divmod(a, W)
        assert (o["y"], o["x"]) == (ya, xa)
        want, want_inside = reference_taps(frames[c], ya, xa, rows, cols, anchor, taps)
        got = np.array([[o[f"t{i}{j}"] for j in range(cols)] for i in range(rows)])
        inside = np.array([[o[f"in{i}{j}"] for j in range(cols)] for i in range(rows)])
        np.testing.assert_array_equal(inside, want_inside, err_msg=f"anchor ({ya}, {xa}) of frame {c}")
        np.testing.assert_array_equal(got * inside if not pad else got, want, err_msg=f"anchor ({ya}, {xa}) of frame {c}")
        outside_taps |= any(not want_inside[t] for t in taps)
        if not pad:
            raw_outside |= bool((got * (1 - inside)).any())
        checked += 1
    assert checked == cycles * W * H
    # Unpadded, some taps outside the frame show a nonzero raw word (the padding is really off).
    assert raw_outside == (outside_taps and not pad)


def test_tap_lag_and_cross_taps():
    assert tap_lag(10, 3, 3, 1, 1) == 2 + 10 + 1       # the line buffer's two beats, a line, a column
    assert tap_lag(10, 5, 5, 2, 2) == 2 + 20 + 2
    assert cross_taps(2) == {"centre": (2, 2), "left": (2, 0), "right": (2, 4), "up": (0, 2), "down": (4, 2)}
    assert Window.bits(6, 480, 3) == 2 * 480 * 6


def test_window_refuses_bad_taps():
    with pytest.raises(ValueError, match="outside"):
        Window(4, 5, 4, 3, 3, taps=[(3, 0)])
    with pytest.raises(ValueError, match="width >= 2"):
        Window(4, 1, 4, 3, 3)
