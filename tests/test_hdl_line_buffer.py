# amaranth: UnusedElaboratable=no
"""hdl.line_buffer: line buffers and delay lines count beats, not cycles."""

import random

import pytest
from amaranth.lib import data

from hdl.line_buffer import Delay, LineBuffer

from .hdl_helpers import run_beats


@pytest.mark.parametrize("width, rows", [(2, 1), (5, 2), (7, 3), (4, 0)])
def test_line_buffer_gives_the_column_above(width, rows):
    lb = LineBuffer(6, width, rows)
    rng = random.Random(width * 10 + rows)
    n = width * (rows + 4)
    words = [rng.randrange(64) for _ in range(n)]
    beats = [[(lb.i, v), (lb.addr, k % width)] for k, v in enumerate(words)]
    read = {f"o{r}": lb.o[r] for r in range(rows + 1)}
    out = run_beats(lb, beats, read, stall=0.4, seed=width,
                    garbage=[(lb.i, lambda r: r.randrange(64)), (lb.addr, lambda r: r.randrange(width))])
    for k in range(1, n):
        newest = k - 1          # one beat of latency
        for r in range(rows + 1):
            src = newest - r * width
            if src >= 0:
                assert out[k][f"o{r}"] == words[src], (k, r)
    assert lb.memory_bits == rows * width * 6


def test_line_buffer_words_can_be_structs():
    layout = data.StructLayout({"a": 3, "b": 1})
    lb = LineBuffer(layout, 3, 1)
    words = [{"a": k % 8, "b": k % 2} for k in range(9)]
    beats = [[(lb.i, w), (lb.addr, k % 3)] for k, w in enumerate(words)]
    out = run_beats(lb, beats, {"up": lb.o[1]})
    for k in range(4, 9):
        up = out[k]["up"]
        assert (up.a, up.b) == (words[k - 4]["a"], words[k - 4]["b"])


@pytest.mark.parametrize("beats", [0, 1, 2, 3, 4, 9])
def test_delay_counts_beats(beats):
    d = Delay(5, beats)
    rng = random.Random(beats)
    words = [rng.randrange(32) for _ in range(40)]
    out = run_beats(d, [[(d.i, v)] for v in words], {"o": d.o}, stall=0.5, seed=beats,
                    garbage=[(d.i, lambda r: r.randrange(32))])
    for k in range(beats, len(words)):
        assert out[k]["o"] == words[k - beats], k
    assert d.memory_bits == (5 * (beats - 1) if beats >= 3 else 0)


def test_bad_sizes_are_refused():
    with pytest.raises(ValueError, match="width >= 2"):
        LineBuffer(4, 1, 2)
    with pytest.raises(ValueError, match=">= 0"):
        Delay(4, -1)
