# amaranth: UnusedElaboratable=no
"""hdl.requantize.fit: every input value of small words against fixedpoint.formats.fit, including
words that cannot cross a bound (no comparator is built for it) and words narrower than the format."""

import pytest
from amaranth.hdl import Module, Signal, signed, unsigned
from amaranth.sim import Simulator

from fixedpoint.formats import Format, fit as model_fit
from hdl.requantize import fit, shape_of


def fit_table(shape, fmt):
    """``{v: (word, over)}`` of the hardware for every value of ``shape``."""
    m = Module()
    value = Signal(shape)
    word, over = fit(value, fmt)
    w, o = Signal(shape_of(fmt)), Signal()
    m.d.comb += [w.eq(word), o.eq(over)]
    lo, hi = (-(1 << (shape.width - 1)), 1 << (shape.width - 1)) if shape.signed else (0, 1 << shape.width)
    table = {}

    async def testbench(ctx):
        for v in range(lo, hi):
            ctx.set(value, v)
            table[v] = (ctx.get(w), ctx.get(o))

    sim = Simulator(m)
    sim.add_testbench(testbench)
    sim.run()
    return table


@pytest.mark.parametrize("shape", [unsigned(3), unsigned(6), signed(4), signed(7)])
@pytest.mark.parametrize("fmt", [
    Format(False, 4, 0), Format(True, 3, 0), Format(True, 5, 0), Format(False, 8, 0),
    Format(False, 4, 0, overflow="wrap"), Format(True, 2, 0, overflow="wrap"), Format(True, 6, 0, overflow="wrap"),
])
def test_fit_equals_the_integer_model(shape, fmt):
    for v, (word, over) in fit_table(shape, fmt).items():
        want, want_over = model_fit(v, fmt.lo, fmt.hi, fmt.width, fmt.signed, fmt.wrap)
        assert (word, over) == (int(want), bool(want_over)), (v, fmt)


def test_no_comparator_for_a_bound_the_word_cannot_cross():
    from amaranth.back import verilog
    m = Module()
    value, w, o = Signal(unsigned(4)), Signal(unsigned(8)), Signal()
    word, over = fit(value, Format(False, 8, 0))      # 0..15 always fits 0..255
    m.d.comb += [w.eq(word), o.eq(over)]
    text = verilog.convert(m, ports=[value, w, o], emit_src=False, strip_internal_attrs=True)
    assert "<" not in text and ">" not in text.replace("<=", "")
