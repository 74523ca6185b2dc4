"""Spatial windows over a raster stream, zero outside the frame.

:class:`Window` presents a ``rows x cols`` neighbourhood of a raster stream, two beats (the
line buffer's :data:`~hdl.line_buffer.LAG`) after its newest word entered: ``taps[i][j]`` (``i`` rows from the top, ``j`` columns from the left) is the
word that entered ``(rows - 1 - i) * width + (cols - 1 - j)`` beats before the newest one.

Zero padding (SPEC) is relative to the window's *anchor* tap ``(ai, aj)`` (by default the
centre): the anchor stands for the output position ``(ya, xa)``, and tap ``(i, j)`` reads 0
unless ``(ya + i - ai, xa + j - aj)`` lies inside the frame. So a consumer sees exactly the
zero-padded neighbourhood of the anchor position, at the left/right borders too (where the raw
words of the shift registers belong to the neighbouring line), with no reliance on blanking.
With ``pad=False`` the taps are the raw words and ``inside`` says which of them the padding would
keep: for a consumer that applies the padding itself further on (a product's operands, which
must be plain registers to go into a multiplier block's input register: a zero select in front
of a register becomes its synchronous clear).

It is a :class:`~hdl.line_buffer.LineBuffer` of ``rows - 1`` lines and, per row, a shift
register as long as that row's leftmost requested tap. Shifted-neighbour taps (a cross, a single
delayed centre) are a ``taps`` subset: registers of taps nobody asked for are not built, and
unrequested taps read 0.

The input position (``y``, ``x`` of the input word) comes from the stage's
:class:`~hdl.framing.RasterCounter`; it may run outside the frame (before a frame, during
flush beats), which the zero padding handles. The anchor position is the input position moved
back by :meth:`Window.lag` of the anchor, so it is also an output (``y``, ``x``, ``valid``).
"""

from amaranth.hdl import C, Cat, Module, Mux, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from ._signals import register
from .line_buffer import LAG, LineBuffer

__all__ = ["Window", "cross_taps", "tap_lag"]


def tap_lag(width, rows, cols, i, j):
    """Beats from a word's input until it shows at tap ``(i, j)`` of a ``rows x cols`` window."""
    return LAG + (rows - 1 - i) * width + (cols - 1 - j)


def cross_taps(radius, shift=None):
    """Taps of a ``(2 radius + 1)`` square window: the centre and its four neighbours at ``shift``.

    Returns ``{"centre", "left", "right", "up", "down"}`` -> ``(i, j)``.
    """
    r = radius
    s = radius if shift is None else shift
    return {"centre": (r, r), "left": (r, r - s), "right": (r, r + s), "up": (r - s, r), "down": (r + s, r)}


class Window(wiring.Component):
    """A ``rows x cols`` window of a raster stream, zero-padded around its anchor.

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
    anchor : (int, int), optional
        The tap standing for the output position; default the centre ``(rows // 2, cols // 2)``.
    y_shape : shape-like
        Shape of the ``y`` position input and output (signed).
    pad : bool
        Whether ``taps`` are zero outside the frame (default) or the raw words (see ``inside``).

    Members
    -------
    en : In(1)
        Beat enable.
    i : In(shape)
        Input word (at any position; words outside the frame are never shown).
    y, x : In
        Raster position of the input word.
    taps : Out(ArrayLayout(ArrayLayout(shape, cols), rows))
        The window, two beats after the newest word entered; 0 outside the frame (with ``pad``)
        and for taps not built.
    inside : Out(ArrayLayout(ArrayLayout(1, cols), rows))
        Per tap, whether its position lies inside the frame (0 for taps not built).
    anchor_y, anchor_x, anchor_valid : Out
        Position of the anchor tap, and whether it is a pixel of the frame.
    """

    def __init__(self, shape, width, height, rows, cols, *, taps=None, anchor=None, y_shape=signed(16), pad=True):
        if rows < 1 or cols < 1:
            raise ValueError(f"window size must be >= 1x1, got {rows}x{cols}")
        if width < 2:
            raise ValueError(f"a window needs width >= 2, got {width}")
        all_taps = [(i, j) for i in range(rows) for j in range(cols)]
        self.tap_set = frozenset(all_taps if taps is None else (tuple(t) for t in taps))
        self.anchor = (rows // 2, cols // 2) if anchor is None else tuple(anchor)
        bad = [t for t in self.tap_set | {self.anchor} if t not in all_taps]
        if bad:
            raise ValueError(f"taps {sorted(bad)} are outside a {rows}x{cols} window")
        self.shape, self.width, self.height, self.rows, self.cols = shape, width, height, rows, cols
        self.pad = pad
        super().__init__({
            "en": In(1),
            "i": In(shape),
            "y": In(y_shape),
            "x": In(range(width)),
            "taps": Out(data.ArrayLayout(data.ArrayLayout(shape, cols), rows)),
            "inside": Out(data.ArrayLayout(data.ArrayLayout(1, cols), rows)),
            "anchor_y": Out(y_shape),
            "anchor_x": Out(range(width)),
            "anchor_valid": Out(1),
        })

    def lag(self, i=None, j=None):
        """Beats from a word's input to the beat where it shows at tap ``(i, j)`` (default: anchor)."""
        if i is None:
            i, j = self.anchor
        return tap_lag(self.width, self.rows, self.cols, i, j)

    @staticmethod
    def bits(shape, width, rows):
        """Line-buffer memory bits of a window with ``rows`` rows."""
        return LineBuffer.bits(shape, width, rows - 1)

    @property
    def memory_bits(self):
        return self.bits(self.shape, self.width, self.rows)

    def elaborate(self, platform):
        m = Module()
        W, H = self.width, self.height
        m.submodules.lines = lines = LineBuffer(self.shape, W, self.rows - 1)
        m.d.comb += [lines.en.eq(self.en), lines.addr.eq(self.x), lines.i.eq(self.i)]

        # Anchor position of the newest word = its position - (up * W + left), as row and column,
        # and every tap's inside-the-frame flag: computed from the input position and registered
        # twice, with the line buffer's read and its register (no position arithmetic between the
        # registers and taps).
        ai, aj = self.anchor
        back_rows, back_cols = divmod(-((self.rows - 1 - ai) * W + (self.cols - 1 - aj)), W)
        carry = self.x >= W - back_cols      # x + back_cols wraps to the next row
        xa_next = Signal.like(self.x, name="xa_next")
        ya_next = Signal.like(self.y, name="ya_next")
        m.d.comb += [
            xa_next.eq(Mux(carry, self.x + back_cols - W, self.x + back_cols)),
            ya_next.eq(self.y + back_rows + carry),
        ]

        xa = Signal.like(self.x, name="xa")
        ya = Signal.like(self.y, name="ya")
        with m.If(self.en):
            m.d.sync += [xa.eq(xa_next), ya.eq(ya_next), self.anchor_x.eq(xa), self.anchor_y.eq(ya)]
        m.d.comb += self.anchor_valid.eq((self.anchor_y >= 0) & (self.anchor_y < H))

        # The flags compare the input position itself with constants, in parallel (no adder in
        # front of the comparators): a column is outside for a few listed x, and a row test is
        # chosen by the column carry. Beat 1 registers the compares, beat 2 their combination.
        def col_ok(dx):
            outside = [x for x in range(W) if not (-dx <= (x + back_cols) % W < W - dx)]
            return ~Cat(*(self.x == x for x in outside)).any() if outside else C(1, 1)

        def rows_within(dy, k):
            lo, hi = -dy - back_rows - k, H - dy - back_rows - k
            return (self.y >= lo) & (self.y < hi)

        carry_q = register(m, self.en, carry, "carry_q")
        cols = sorted({j for _, j in self.tap_set})
        col_q = {j: register(m, self.en, col_ok(j - aj), f"col{j}_ok") for j in cols}   # shared by the rows
        for i in range(self.rows):
            row_taps = sorted(j for (ti, j) in self.tap_set if ti == i)
            if not row_taps:
                continue
            up = self.rows - 1 - i
            dy = i - ai
            within = [register(m, self.en, rows_within(dy, k), f"row{i}_within{k}") for k in (0, 1)]
            row_ok = Signal(name=f"row_ok{i}")
            m.d.comb += row_ok.eq(Mux(carry_q, within[1], within[0]))
            # raw[k]: the word k beats older than the newest one of this row.
            raw = [lines.o[up]]
            for k in range(1, self.cols - row_taps[0]):
                reg = Signal(self.shape, name=f"r{i}_c{k}")
                with m.If(self.en):
                    m.d.sync += reg.eq(raw[-1])
                raw.append(reg)
            for j in row_taps:
                ok = register(m, self.en, row_ok & col_q[j], f"ok{i}_{j}")
                word = raw[self.cols - 1 - j]
                m.d.comb += [self.inside[i][j].eq(ok), self.taps[i][j].eq(Mux(ok, word, 0) if self.pad else word)]
        return m
