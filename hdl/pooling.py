"""Stage ``pooling``: ``d`` from ``dh, dv`` and ``c`` from ``ch, cv`` (``config.params.c_pool``).

::

    d = fit_d(isqrt(rs(dh^2 + dv^2, 2 direction.scale - 2 d.scale, d.rounding)))
    c = vector:  fit_c(isqrt(rs(ch^2 + cv^2, 2 correlation.scale - 2 c.scale, c.rounding)))
        sum:     q_c(ch + cv, correlation.scale)
        product: q_c(ch * cv, 2 correlation.scale)

The sums of squares (and the sum/product ``c``) take :data:`SUM_BEATS` = 3 beats, one
arithmetic step each for Fmax: the limb products of at most 18 x 18 bits (multiplier output
registers), the sums of the products of equal weight, their shifted total. Beat 4 rounds
(``rs``, or ``q_c`` for a sum/product ``c``); the :class:`~hdl.isqrt.Isqrt` units follow and
their roots are registered before ``fit`` (a sum/product ``c`` is delayed alongside), so the
outputs come :attr:`Pooling.lag` = ``5 + q`` beats after the inputs (``q`` the square-root
stages).
"""

from amaranth.hdl import Module, Shape
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from ._signals import register, wire
from .isqrt import Isqrt
from .requantize import fit, requantize, round_shift, shape_of

__all__ = ["Pooling", "OVERFLOW", "STEPS_PER_STAGE", "SUM_BEATS", "sum_of_products"]

OVERFLOW = data.StructLayout({"d": 1, "c": 1})
"""Overflow bits of the stage."""

STEPS_PER_STAGE = 1
"""Square-root steps between beat registers (timing/latency trade-off)."""

SUM_BEATS = 3
"""Beats of :func:`sum_of_products`."""

LIMB = 17
"""Bits of an unsigned multiplier limb (an 18 x 18 signed multiplier takes 17-bit unsigned)."""


def _limbs(v):
    """``v`` as ``[(limb, weight)]`` of at most 18-bit signed / 17-bit unsigned words."""
    shape = v.shape()
    w = shape.width
    if w <= (LIMB + 1 if shape.signed else LIMB):
        return [(v, 0)]
    limbs = []
    for lo in range(0, w, LIMB):
        piece = v[lo:min(w, lo + LIMB)]
        if shape.signed and lo + LIMB >= w:
            piece = piece.as_signed()    # the top limb carries the sign
        limbs.append((piece, lo))
    return limbs


def sum_of_products(m, en, pairs, name):
    """``sum a * b`` over ``pairs``, pipelined over :data:`SUM_BEATS` beats (exact integers).

    Beat 1 registers the limb products (each fits one 18 x 18 multiplier, into whose output
    register :mod:`fpga.register_packing` moves it; a square's two cross products are one
    product doubled), beat 2 the sums of
    the products of equal weight, beat 3 the shifted total.
    """
    groups = {}
    for k, (a, b) in enumerate(pairs):
        la, lb = _limbs(a), _limbs(b)
        square = a is b
        for i, (x, wx) in enumerate(la):
            for j, (y, wy) in enumerate(lb):
                if square and j < i:
                    continue
                double = square and j > i
                p = register(m, en, x * y, f"{name}_p{k}_{i}{j}")
                groups.setdefault(wx + wy + int(double), []).append(p)
    sums = []
    for weight, terms in sorted(groups.items()):
        total = terms[0]
        for t in terms[1:]:
            total = total + t
        sums.append((register(m, en, total, f"{name}_w{weight}"), weight))
    total = sums[0][0].shift_left(sums[0][1])
    for s, weight in sums[1:]:
        total = total + s.shift_left(weight)
    return register(m, en, total, f"{name}_sum")


class Pooling(wiring.Component):
    """Pooling of the pixelEMD, elaborated from a :class:`~fixedpoint.PixelEMDConfig`.

    Parameters
    ----------
    config : PixelEMDConfig
    steps_per_stage : int or None
        Square-root steps per beat (None: combinational square roots).

    Members
    -------
    en : In(1)
        Beat enable.
    dh, dv : In(direction)
    ch, cv : In(correlation)
    d : Out(d)
    c : Out(c)
        Outputs for the inputs of :attr:`lag` beats earlier.
    overflow : Out(OVERFLOW)
    """

    def __init__(self, config, *, steps_per_stage=STEPS_PER_STAGE):
        self.config = config
        f = config.formats
        self.c_pool = config.params.c_pool
        direction, correlation = shape_of(f["direction"]), shape_of(f["correlation"])
        self._d_shift = 2 * f["direction"].scale - 2 * f["d"].scale
        self._c_shift = 2 * f["correlation"].scale - 2 * f["c"].scale
        self._d_width, self._c_width = self.root_widths(config)
        self.steps_per_stage = steps_per_stage
        self.lag = self.lag_for(config, steps_per_stage)
        super().__init__({
            "en": In(1),
            "dh": In(direction), "dv": In(direction),
            "ch": In(correlation), "cv": In(correlation),
            "d": Out(shape_of(f["d"])),
            "c": Out(shape_of(f["c"])),
            "overflow": Out(OVERFLOW),
        })

    @classmethod
    def root_widths(cls, config):
        """Input bits of the ``d`` and ``c`` square roots (equal for vector pooling)."""
        f = config.formats
        d_width = cls._sum_squares_width(shape_of(f["direction"]), 2 * f["direction"].scale - 2 * f["d"].scale)
        c_width = cls._sum_squares_width(shape_of(f["correlation"]), 2 * f["correlation"].scale - 2 * f["c"].scale)
        if config.params.c_pool == "vector":
            # Keep c and d aligned: both roots get the width (and stages) of the wider one.
            d_width = c_width = max(d_width, c_width)
        return d_width, c_width

    @classmethod
    def lag_for(cls, config, steps_per_stage=STEPS_PER_STAGE):
        """Beats from ``dh, dv, ch, cv`` to ``c, d``."""
        # sums of squares, rounding, square-root stages, the registered root
        return SUM_BEATS + 1 + Isqrt.lag_for(cls.root_widths(config)[0], steps_per_stage) + 1

    @staticmethod
    def _sum_squares_width(shape, shift):
        """Bits of the largest ``rs(a^2 + b^2, shift)`` for words ``a, b`` of ``shape``."""
        shape = Shape.cast(shape)
        lo = -(1 << (shape.width - 1)) if shape.signed else 0
        hi = (1 << (shape.width - 1)) - 1 if shape.signed else (1 << shape.width) - 1
        top = 2 * max(-lo, hi) ** 2
        top = (top >> shift) + 1 if shift > 0 else top << -shift
        return max(1, top.bit_length())

    def _rounded_sum_squares(self, m, a, b, shift, fmt, width, name):
        total = sum_of_products(m, self.en, [(a, a), (b, b)], f"{name}_squares")
        rounded = wire(m, round_shift(total, shift, fmt.rounding), f"{name}_rounded")
        return register(m, self.en, rounded.as_unsigned()[:width], f"{name}_n")

    def elaborate(self, platform):
        m = Module()
        f = self.config.formats
        m.submodules.d_sqrt = d_sqrt = Isqrt(self._d_width, steps_per_stage=self.steps_per_stage)
        n_d = self._rounded_sum_squares(m, self.dh, self.dv, self._d_shift, f["d"], self._d_width, "d")
        m.d.comb += [d_sqrt.en.eq(self.en), d_sqrt.n.eq(n_d)]
        d, d_over = fit(register(m, self.en, d_sqrt.root, "d_root"), f["d"])
        m.d.comb += [self.d.eq(d), self.overflow.d.eq(d_over)]

        if self.c_pool == "vector":
            m.submodules.c_sqrt = c_sqrt = Isqrt(self._c_width, steps_per_stage=self.steps_per_stage)
            n_c = self._rounded_sum_squares(m, self.ch, self.cv, self._c_shift, f["c"], self._c_width, "c")
            m.d.comb += c_sqrt.en.eq(self.en)
            m.d.comb += c_sqrt.n.eq(n_c)
            c, c_over = fit(register(m, self.en, c_sqrt.root, "c_root"), f["c"])
        else:
            corr = f["correlation"].scale
            if self.c_pool == "sum":
                full = self.ch + self.cv
                for k in range(SUM_BEATS):
                    full = register(m, self.en, full, f"c_full_d{k}")
                word, over = requantize(full, corr, f["c"])
            else:
                full = sum_of_products(m, self.en, [(self.ch, self.cv)], "c_full")
                word, over = requantize(full, 2 * corr, f["c"])
            c = register(m, self.en, word, "c_q")
            c_over = register(m, self.en, over, "c_over_q")
            for k in range(self.lag - SUM_BEATS - 1):
                c = register(m, self.en, c, f"c_q{k}")
                c_over = register(m, self.en, c_over, f"c_over_q{k}")
        m.d.comb += [self.c.eq(c), self.overflow.c.eq(c_over)]
        return m
