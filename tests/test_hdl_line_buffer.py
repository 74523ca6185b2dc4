# amaranth: UnusedElaboratable=no
"""hdl.line_buffer: line buffers and delay lines count beats, not cycles."""

import random
import re

import pytest
from amaranth.back import rtlil
from amaranth.lib import data

from hdl.line_buffer import LAG, MEMORY_WORD_BITS, Delay, LineBuffer, memory_widths

from .hdl_helpers import run_beats


# width 2: registers; width >= 3: memories, whose write-back comes two beats after the read;
# 12-bit words: one line per memory (at most 18 bits a word), 7-bit: two lines per memory,
# 20- and 25-bit: the column's bits in 18-bit slices, words across two memories.
@pytest.mark.parametrize("width, rows, bits", [(2, 1, 6), (2, 2, 6), (3, 1, 6), (3, 2, 6), (5, 2, 6), (7, 3, 6),
                                               (4, 0, 6), (5, 3, 12), (6, 3, 7), (5, 3, 20), (4, 4, 20),
                                               (3, 1, 25)])
def test_line_buffer_gives_the_column_above(width, rows, bits):
    lb = LineBuffer(bits, width, rows)
    rng = random.Random(width * 10 + rows)
    n = width * (rows + 4)
    words = [rng.randrange(1 << bits) for _ in range(n)]
    beats = [[(lb.i, v), (lb.addr, k % width)] for k, v in enumerate(words)]
    read = {f"o{r}": lb.o[r] for r in range(rows + 1)}
    out = run_beats(lb, beats, read, stall=0.4, seed=width,
                    garbage=[(lb.i, lambda r: r.randrange(1 << bits)), (lb.addr, lambda r: r.randrange(width))])
    assert LAG == 2
    for k in range(LAG, n):
        newest = k - LAG        # the read and its register
        for r in range(rows + 1):
            src = newest - r * width
            if src >= 0:
                assert out[k][f"o{r}"] == words[src], (k, r)
    assert lb.memory_bits == rows * width * bits


@pytest.mark.parametrize("rows, bits, widths", [
    (3, 7, [14, 7]),                    # two whole 7-bit lines, then one
    (3, 12, [12, 12, 12]),              # one line each
    (4, 20, [18, 18, 18, 18, 8]),       # the ESTMD's lateral inhibition: 4 lines of 20 bits
    (1, 36, [18, 18]),
])
def test_line_buffer_memories_are_at_most_18_bits(rows, bits, widths):
    # In the RTLIL: no memory word wider than 18 bits (the ECP5 x36 mode has no packable output
    # register), and together the memories hold the column of `rows` words.
    assert MEMORY_WORD_BITS == 18 and memory_widths(40) == [18, 18, 4]
    text = rtlil.convert(LineBuffer(bits, 8, rows), emit_src=False)
    found = re.findall(r"memory width (\d+) size (\d+) ", text)
    assert [int(w) for w, _ in found] == widths and {d for _, d in found} == {"8"}
    assert sum(widths) == rows * bits


def test_line_buffer_words_can_be_structs():
    layout = data.StructLayout({"a": 3, "b": 1})
    lb = LineBuffer(layout, 3, 1)
    words = [{"a": k % 8, "b": k % 2} for k in range(9)]
    beats = [[(lb.i, w), (lb.addr, k % 3)] for k, w in enumerate(words)]
    out = run_beats(lb, beats, {"up": lb.o[1]})
    for k in range(5, 9):
        up = out[k]["up"]
        assert (up.a, up.b) == (words[k - 5]["a"], words[k - 5]["b"])


@pytest.mark.parametrize("beats", [0, 1, 2, 3, 4, 5, 9])
def test_delay_counts_beats(beats):
    d = Delay(5, beats)
    rng = random.Random(beats)
    words = [rng.randrange(32) for _ in range(40)]
    out = run_beats(d, [[(d.i, v)] for v in words], {"o": d.o}, stall=0.5, seed=beats,
                    garbage=[(d.i, lambda r: r.randrange(32))])
    for k in range(beats, len(words)):
        assert out[k]["o"] == words[k - beats], k
    assert d.memory_bits == (5 * (beats - 2) if beats >= 4 else 0)   # registers up to 3


def test_bad_sizes_are_refused():
    with pytest.raises(ValueError, match="width >= 2"):
        LineBuffer(4, 1, 2)
    with pytest.raises(ValueError, match=">= 0"):
        Delay(4, -1)
