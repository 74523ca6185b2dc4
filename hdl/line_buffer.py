"""Line buffers and delay lines on :class:`amaranth.lib.memory.Memory`, gated by the beat enable.

Both are beat machines (see :mod:`hdl.framing`): they move only on beats (``en`` high), so a
delay of ``n`` is ``n`` beats, not ``n`` clock cycles.

:class:`LineBuffer` keeps the previous ``rows`` lines of a raster stream and presents, two beats
after a word enters, the *column* above it: the word itself and the words 1, 2, ..., ``rows``
lines earlier at the same column. One memory of ``width`` rows holds all lines side by side
(``rows * width`` words; lines are split over several memories where a column would be wider
than :data:`MEMORY_WORD_BITS`: whole lines per memory where a word is not, else the column's bits
in slices of :data:`MEMORY_WORD_BITS`, :func:`memory_widths`), with one synchronous read port and
one write port each. The column read at
beat ``m`` goes into a register with no logic in front of it (on ECP5 the block RAM's own output
register, see :mod:`fpga.register_packing`: a block-RAM read leaves no time for logic
behind it), and is written back, shifted down by one line, at beat ``m + 2``. The write-back then
never meets the read of the same address when ``width >= 3``; narrower lines are registers.

:class:`Delay` delays a word by a fixed number of beats: registers for up to three beats, else a
circular memory of ``beats - 2`` words whose read is registered the same way.
"""

import itertools

from amaranth.hdl import Cat, Module, Shape, Signal
from amaranth.lib import data, memory, wiring
from amaranth.lib.wiring import In, Out

from ._signals import register
from .delay import delay

__all__ = ["LineBuffer", "Delay", "LAG", "MEMORY_WORD_BITS", "memory_widths"]

LAG = 2
"""Beats from a word's input to its column at :attr:`LineBuffer.o`: the read and its register."""

MEMORY_WORD_BITS = 18
"""Widest memory word of a line buffer or an on-chip frame store (the widest true-dual-port ECP5
block-RAM word, whose output register the register packing can use)."""


def memory_widths(width):
    """Word widths of the memories that hold ``width`` bits side by side, low bits first:
    :data:`MEMORY_WORD_BITS` each, the rest in the last (none for 0 bits: a pipeline whose
    configuration keeps nothing in a store).

    The on-chip frame stores (:class:`~hdl.frame_store.FrameStore`, one word) and the line
    buffers of words wider than :data:`MEMORY_WORD_BITS` (one column) are split so.
    """
    if width < 0:
        raise ValueError(f"memory words need >= 0 bits, got {width}")
    return [min(MEMORY_WORD_BITS, width - lo) for lo in range(0, width, MEMORY_WORD_BITS)]


class LineBuffer(wiring.Component):
    """The previous ``rows`` lines of a raster stream at the current column.

    Parameters
    ----------
    shape : shape-like
        Word shape.
    width : int
        Line length in words (>= 2; below 3 the lines are registers).
    rows : int
        Lines kept (>= 0; 0 is a two-beat delay of the input).

    Members
    -------
    en : In(1)
        Beat enable.
    addr : In(range(width))
        Column of the input word.
    i : In(shape)
        Input word.
    o : Out(ArrayLayout(shape, rows + 1))
        Two beats (:data:`LAG`) after a word ``v`` entered at column ``x``: ``o[0] = v`` and
        ``o[k]`` is the word that entered at column ``x`` ``k`` lines (``k * width`` beats)
        earlier. Held between beats.

    Notes
    -----
    Memory: ``rows * width * shape.width`` bits. Contents are not reset; a consumer must ignore
    lines before the first line of a frame (the window does, from its positions).
    """

    def __init__(self, shape, width, rows):
        if width < 2:
            raise ValueError(f"a line buffer needs width >= 2, got {width}")
        if rows < 0:
            raise ValueError(f"rows must be >= 0, got {rows}")
        self.shape, self.width, self.rows = shape, width, rows
        super().__init__({
            "en": In(1),
            "addr": In(range(width)),
            "i": In(shape),
            "o": Out(data.ArrayLayout(shape, rows + 1)),
        })

    @staticmethod
    def bits(shape, width, rows):
        """Memory bits of a line buffer of ``rows`` lines of ``width`` words of ``shape``."""
        return rows * width * Shape.cast(shape).width

    @property
    def memory_bits(self):
        return self.bits(self.shape, self.width, self.rows)

    def elaborate(self, platform):
        m = Module()
        W, en = self.width, self.en
        newest = register(m, en, self.i, "newest", reset=False)
        newest2 = register(m, en, newest, "newest2", reset=False)    # with the registered read
        m.d.comb += self.o[0].eq(newest2)
        if self.rows == 0:
            return m
        if W < 3:
            # A line of two words: a shift register, word t of it t beats older than o[0].
            chain = [newest2]
            for t in range(1, self.rows * W + 1):
                chain.append(register(m, en, chain[-1], f"line_d{t}"))
            for k in range(1, self.rows + 1):
                m.d.comb += self.o[k].eq(chain[k * W])
            return m

        # The lines in memories of at most 18 bits per word: a wider block-RAM word is the ECP5
        # pseudo-dual-port x36 mode, whose output register the register packing leaves alone
        # (5.6 ns clock to output: the ESTMD's 480x270 critical path on the ECP5-85k, its
        # lateral inhibition's 20-bit lines). Narrow words: whole lines per memory; words wider
        # than that: the column's bits in slices of 18 (memory_widths), a word across two.
        bits = Shape.cast(self.shape).width
        if bits <= MEMORY_WORD_BITS:
            per = MEMORY_WORD_BITS // bits
            slices = [(first * bits, min(self.rows, first + per) * bits) for first in range(0, self.rows, per)]
        else:
            ends = list(itertools.accumulate(memory_widths(self.rows * bits)))
            slices = list(zip([0, *ends[:-1]], ends))
        addr1 = register(m, en, self.addr, "back_addr1")
        addr2 = register(m, en, addr1, "back_addr2")
        read, writes = [], []
        for g, (lo, hi) in enumerate(slices):
            lines = memory.Memory(shape=hi - lo, depth=W, init=[], attrs={"no_rw_check": 1})   # see the module docstring
            m.submodules[f"lines{g}" if g else "lines"] = lines
            rd = lines.read_port()
            wr = lines.write_port()
            m.d.comb += [rd.addr.eq(self.addr), rd.en.eq(en), wr.addr.eq(addr2), wr.en.eq(en)]
            read.append(rd.data)
            writes.append((wr, lo, hi))
        # One assignment (a wide word in co-simulation), no reset (the block RAM's output register).
        column = register(m, en, data.View(data.ArrayLayout(self.shape, self.rows), Cat(*read)), "column",
                          reset=False)
        # Written back one line down: the new word on top, the column read two beats ago below.
        back = Cat(newest2, *(column[k] for k in range(self.rows - 1)))
        for wr, lo, hi in writes:
            m.d.comb += wr.data.eq(back[lo:hi])
        for k in range(self.rows):
            m.d.comb += self.o[k + 1].eq(column[k])
        return m


class Delay(wiring.Component):
    """A word delayed by ``beats`` beats.

    Parameters
    ----------
    shape : shape-like
        Word shape.
    beats : int
        Delay (>= 0; 0 is a wire).

    Members
    -------
    en : In(1)
        Beat enable.
    i : In(shape)
        Input word.
    o : Out(shape)
        The word that entered ``beats`` beats ago. Held between beats.
    """

    def __init__(self, shape, beats):
        if beats < 0:
            raise ValueError(f"a delay must be >= 0 beats, got {beats}")
        self.shape, self.beats = shape, beats
        super().__init__({"en": In(1), "i": In(shape), "o": Out(shape)})

    @staticmethod
    def bits(shape, beats):
        """Memory bits of a delay of ``beats`` (0 when it uses registers)."""
        return (beats - 2) * Shape.cast(shape).width if beats >= 4 else 0

    @property
    def memory_bits(self):
        return self.bits(self.shape, self.beats)

    def elaborate(self, platform):
        m = Module()
        if self.beats == 0:
            m.d.comb += self.o.eq(self.i)
        elif self.beats < 4:
            m.d.comb += self.o.eq(delay(m, self.en, self.i, self.beats, name="d"))
        else:
            # A circular memory of depth d: the read at beat m returns the word written d beats
            # earlier, registered at beat m + 1 and visible at beat m + 2, so the delay is d + 2.
            depth = self.beats - 2
            m.submodules.ring = ring = memory.Memory(shape=self.shape, depth=depth, init=[])
            rd = ring.read_port()
            wr = ring.write_port()
            ptr = Signal(range(depth))
            with m.If(self.en):
                m.d.sync += ptr.eq(ptr + 1)
                with m.If(ptr == depth - 1):
                    m.d.sync += ptr.eq(0)
            out = register(m, self.en, rd.data, "out", reset=False)   # the block RAM's output register
            m.d.comb += [
                rd.addr.eq(ptr), rd.en.eq(self.en),
                wr.addr.eq(ptr), wr.en.eq(self.en), wr.data.eq(self.i),
                self.o.eq(out),
            ]
        return m
