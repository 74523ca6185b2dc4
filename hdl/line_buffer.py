"""Line buffers and delay lines on :class:`amaranth.lib.memory.Memory`, gated by the beat enable.

Both are beat machines (see :mod:`hdl.framing`): they move only on beats (``en`` high), so a
delay of ``n`` is ``n`` beats, not ``n`` clock cycles.

:class:`LineBuffer` keeps the previous ``rows`` lines of a raster stream and presents, one beat
after a word enters, the *column* above it: the word itself and the words 1, 2, ..., ``rows``
lines earlier at the same column. One memory of ``width`` rows holds all lines side by side
(``rows * width`` words), with one synchronous read port and one write port: the column read at
beat ``m`` is written back, shifted down by one line, at beat ``m + 1``. This needs
``width >= 2`` (the write-back never meets the read of the same address).

:class:`Delay` delays a word by a fixed number of beats: registers for one or two beats, else a
circular memory of ``beats - 1`` words.
"""

from amaranth.hdl import Module, Shape, Signal
from amaranth.lib import data, memory, wiring
from amaranth.lib.wiring import In, Out

__all__ = ["LineBuffer", "Delay"]


class LineBuffer(wiring.Component):
    """The previous ``rows`` lines of a raster stream at the current column.

    Parameters
    ----------
    shape : shape-like
        Word shape.
    width : int
        Line length in words (>= 2).
    rows : int
        Lines kept (>= 0; 0 is a one-beat register).

    Members
    -------
    en : In(1)
        Beat enable.
    addr : In(range(width))
        Column of the input word.
    i : In(shape)
        Input word.
    o : Out(ArrayLayout(shape, rows + 1))
        One beat after a word ``v`` entered at column ``x``: ``o[0] = v`` and ``o[k]`` is the word
        that entered at column ``x`` ``k`` lines (``k * width`` beats) earlier. Held between beats.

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
        newest = Signal(self.shape)
        m.d.comb += self.o[0].eq(newest)
        with m.If(self.en):
            m.d.sync += newest.eq(self.i)
        if self.rows == 0:
            return m

        m.submodules.lines = lines = memory.Memory(
            shape=data.ArrayLayout(self.shape, self.rows), depth=self.width, init=[])
        rd = lines.read_port()
        wr = lines.write_port()
        back_addr = Signal(range(self.width))
        with m.If(self.en):
            m.d.sync += back_addr.eq(self.addr)
        m.d.comb += [
            rd.addr.eq(self.addr),
            rd.en.eq(self.en),
            # Write the column back one line down, to the address it was read from.
            wr.addr.eq(back_addr),
            wr.en.eq(self.en),
            wr.data[0].eq(newest),
        ]
        for k in range(self.rows):
            m.d.comb += self.o[k + 1].eq(rd.data[k])
            if k + 1 < self.rows:
                m.d.comb += wr.data[k + 1].eq(rd.data[k])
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
        return (beats - 1) * Shape.cast(shape).width if beats >= 3 else 0

    @property
    def memory_bits(self):
        return self.bits(self.shape, self.beats)

    def elaborate(self, platform):
        m = Module()
        if self.beats == 0:
            m.d.comb += self.o.eq(self.i)
        elif self.beats < 3:
            prev = self.i
            for k in range(self.beats):
                reg = Signal(self.shape, name=f"d{k + 1}")
                with m.If(self.en):
                    m.d.sync += reg.eq(prev)
                prev = reg
            m.d.comb += self.o.eq(prev)
        else:
            # A circular memory of depth d: the read at beat m returns the word written d beats
            # earlier, visible at beat m + 1, so the delay is d + 1.
            depth = self.beats - 1
            m.submodules.ring = ring = memory.Memory(shape=self.shape, depth=depth, init=[])
            rd = ring.read_port()
            wr = ring.write_port()
            ptr = Signal(range(depth))
            with m.If(self.en):
                m.d.sync += ptr.eq(ptr + 1)
                with m.If(ptr == depth - 1):
                    m.d.sync += ptr.eq(0)
            m.d.comb += [
                rd.addr.eq(ptr), rd.en.eq(self.en),
                wr.addr.eq(ptr), wr.en.eq(self.en), wr.data.eq(self.i),
                self.o.eq(rd.data),
            ]
        return m
