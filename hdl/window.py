"""Spatial windows over a raster stream, zero outside the frame.

:class:`Window` presents a ``rows x cols`` neighbourhood of a raster stream, one beat after its
newest word entered: ``taps[i][j]`` (``i`` rows from the top, ``j`` columns from the left) is the
word ``rows - 1 - i`` lines above and ``cols - 1 - j`` columns left of the newest word. A tap
whose position lies outside the frame reads 0 (SPEC: zero padding), so a consumer sees exactly
the zero-padded neighbourhood of the window's centre at every position, borders included, with
no reliance on blanking.

It is a :class:`~hdl.line_buffer.LineBuffer` of ``rows - 1`` lines and, per row, a shift
register as long as that row's leftmost requested tap. Shifted-neighbour taps (a cross, a
single delayed centre) are a ``taps`` subset: registers of taps nobody asked for are not built,
and unrequested taps read 0.

Positions come from the stage's :class:`~hdl.framing.RasterCounter` (``y``, ``x`` of the input
word); they may run outside the frame (before a frame, during flush beats), which the zero
padding handles.
"""

from amaranth.hdl import Module, Mux, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from .line_buffer import LineBuffer

__all__ = ["Window", "cross_taps"]


def cross_taps(radius, shift=None):
    """Taps of a ``(2 radius + 1)`` square window: the centre and its four neighbours at ``shift``.

    Returns ``{"centre", "left", "right", "up", "down"}`` -> ``(i, j)``.
    """
    r = radius
    s = radius if shift is None else shift
    return {"centre": (r, r), "left": (r, r - s), "right": (r, r + s), "up": (r - s, r), "down": (r + s, r)}


class Window(wiring.Component):
    """A ``rows x cols`` zero-padded window of a raster stream.

    Parameters
    ----------
    shape : shape-like
        Word shape.
    width, height : int
        Frame size (``width >= 2``).
    rows, cols : int
        Window size.
    taps : iterable of (int, int), optional
        Taps to build (``(i, j)``, ``0 <= i < rows``, ``0 <= j < cols``); default all.
    y_shape : shape-like
        Shape of the ``y`` input (the stage counter's ``y``; signed).

    Members
    -------
    en : In(1)
        Beat enable.
    i : In(shape)
        Input word (at any position; words outside the frame are never shown).
    y, x : In
        Raster position of the input word.
    taps : Out(ArrayLayout(ArrayLayout(shape, cols), rows))
        The window, one beat after the newest word entered; 0 outside the frame and for taps not
        built.
    """

    def __init__(self, shape, width, height, rows, cols, *, taps=None, y_shape=signed(16)):
        if rows < 1 or cols < 1:
            raise ValueError(f"window size must be >= 1x1, got {rows}x{cols}")
        all_taps = [(i, j) for i in range(rows) for j in range(cols)]
        self.tap_set = frozenset(all_taps if taps is None else (tuple(t) for t in taps))
        bad = [t for t in self.tap_set if t not in all_taps]
        if bad:
            raise ValueError(f"taps {sorted(bad)} are outside a {rows}x{cols} window")
        self.shape, self.width, self.height, self.rows, self.cols = shape, width, height, rows, cols
        self._lines = LineBuffer(shape, width, rows - 1)
        super().__init__({
            "en": In(1),
            "i": In(shape),
            "y": In(y_shape),
            "x": In(range(width)),
            "taps": Out(data.ArrayLayout(data.ArrayLayout(shape, cols), rows)),
        })

    def lag(self, i, j):
        """Beats from a word's input to the beat where it shows at tap ``(i, j)``."""
        return 1 + (self.rows - 1 - i) * self.width + (self.cols - 1 - j)

    @property
    def memory_bits(self):
        return self._lines.memory_bits

    def elaborate(self, platform):
        m = Module()
        m.submodules.lines = lines = self._lines
        m.d.comb += [lines.en.eq(self.en), lines.addr.eq(self.x), lines.i.eq(self.i)]

        # Position of the newest word, aligned with the line buffer's output.
        y_new = Signal.like(self.y)
        x_new = Signal.like(self.x)
        with m.If(self.en):
            m.d.sync += [y_new.eq(self.y), x_new.eq(self.x)]

        for i in range(self.rows):
            row_taps = sorted(j for (ti, j) in self.tap_set if ti == i)
            if not row_taps:
                continue
            up = self.rows - 1 - i
            row_ok = (y_new >= up) & (y_new < self.height + up)
            # raw[k]: the word k columns left of the newest one in this row.
            raw = [lines.o[up]]
            for k in range(1, self.cols - row_taps[0]):
                reg = Signal(self.shape, name=f"r{i}_c{k}")
                with m.If(self.en):
                    m.d.sync += reg.eq(raw[-1])
                raw.append(reg)
            for j in row_taps:
                left = self.cols - 1 - j
                ok = row_ok & (x_new >= left)
                m.d.comb += self.taps[i][j].eq(Mux(ok, raw[left], 0))
        return m
