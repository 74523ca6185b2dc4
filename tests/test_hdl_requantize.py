# amaranth: UnusedElaboratable=no
"""hdl.requantize: the hardware rounding and overflow rules, exhaustively on small formats.

Every input word of a small signed and unsigned shape goes through one combinational module that
holds every (rounding, shift) variant of :func:`hdl.requantize.round_shift` and every target
format of :func:`hdl.requantize.fit` / :func:`~hdl.requantize.requantize` at once; each output is
compared with the software rules of ``fixedpoint.formats`` (the numba ``round_shift`` / ``fit``
and the vectorised :meth:`fixedpoint.Format.convert`), and ``round_shift`` also with an exact
rational reference written here.
"""

import itertools
from fractions import Fraction

import numpy as np
import pytest
from amaranth.hdl import Module, Signal, signed, unsigned
from amaranth.sim import Simulator

from fixedpoint import Format
from fixedpoint.formats import OVERFLOWS, ROUNDINGS, fit, round_shift
from hdl.requantize import fit as hw_fit
from hdl.requantize import requantize as hw_requantize
from hdl.requantize import requantize_rounded
from hdl.requantize import round_shift as hw_round_shift
from hdl.requantize import shape_of

SHIFTS = (-2, -1, 0, 1, 2, 3, 5)


def exact_round(v, shift, rounding):
    """``v * 2**-shift`` rounded, from the definition (ties as the rule says)."""
    x = Fraction(v) / Fraction(2) ** shift
    fl = x.numerator // x.denominator
    rem = x - fl
    if rounding == "floor" or rem < Fraction(1, 2):
        return fl
    if rem > Fraction(1, 2) or rounding == "half_up":
        return fl + 1
    return fl + (fl & 1)   # half_even: to the even neighbour


def formats():
    """Small target formats: signed and unsigned, both overflow rules, every rounding."""
    out = []
    for sign, ovf, rounding in itertools.product((False, True), OVERFLOWS, ROUNDINGS):
        out.append(Format(sign, 2, 1, rounding=rounding, overflow=ovf))
        out.append(Format(sign, 1, 2, rounding=rounding, overflow=ovf, gain=1))
    return out


def evaluate(shape, outputs):
    """Value of every expression in ``outputs`` (name -> Amaranth value of the input ``x``) for
    every input word of ``shape``: ``{name: [value per word]}`` plus ``"x"``, the words."""
    x, exprs = Signal(shape, name="x"), {}
    m = Module()
    for name, build in outputs.items():
        value = build(x)
        sig = Signal(value.shape(), name=name)
        m.d.comb += sig.eq(value)
        exprs[name] = sig
    lo, hi = (-(1 << (shape.width - 1)), (1 << (shape.width - 1)) - 1) if shape.signed else (0, (1 << shape.width) - 1)
    got = {name: [] for name in exprs}
    got["x"] = list(range(lo, hi + 1))

    async def testbench(ctx):
        for v in got["x"]:
            ctx.set(x, v)
            for name, sig in exprs.items():
                got[name].append(ctx.get(sig))

    sim = Simulator(m)
    sim.add_testbench(testbench)
    sim.run()
    return got


@pytest.mark.parametrize("shape", [signed(7), unsigned(6)], ids=["signed7", "unsigned6"])
def test_round_shift_every_word_rounding_and_shift(shape):
    cases = list(itertools.product(ROUNDINGS, SHIFTS))
    got = evaluate(shape, {f"{r}_{s + 2}": (lambda x, r=r, s=s: hw_round_shift(x, s, r)) for r, s in cases})
    for r, s in cases:
        code = ROUNDINGS.index(r)
        want = [int(round_shift(np.int64(v), s, code)) for v in got["x"]]
        assert want == [exact_round(v, s, r) for v in got["x"]], (r, s)
        assert got[f"{r}_{s + 2}"] == want, (r, s)


@pytest.mark.parametrize("shape", [signed(7), unsigned(6)], ids=["signed7", "unsigned6"])
def test_fit_and_requantize_every_word_and_format(shape):
    fmts = formats()
    builds = {}
    for k, f in enumerate(fmts):
        builds[f"fit{k}"] = lambda x, f=f: hw_fit(x, f)[0]
        builds[f"fit{k}_over"] = lambda x, f=f: hw_fit(x, f)[1]
        for s in (-1, 0, 2):   # source scales around the format's: left shift, none, rounding
            builds[f"rq{k}_{s + 1}"] = lambda x, f=f, s=s: hw_requantize(x, f.scale + s, f)[0]
            builds[f"rq{k}_{s + 1}_over"] = lambda x, f=f, s=s: hw_requantize(x, f.scale + s, f)[1]
    got = evaluate(shape, builds)
    words = np.array(got["x"], dtype=np.int64)
    for k, f in enumerate(fmts):
        assert shape_of(f).width == f.width and shape_of(f).signed == f.signed
        want = [tuple(int(u) for u in fit(np.int64(v), *f.code())) for v in got["x"]]
        assert list(zip(got[f"fit{k}"], got[f"fit{k}_over"])) == want, f.describe()
        assert any(o for _, o in want) and not all(o for _, o in want)   # both paths exercised
        for s in (-1, 0, 2):
            out, count = f.convert(words, f.scale + s)
            assert got[f"rq{k}_{s + 1}"] == out.tolist(), (f.describe(), s)
            assert sum(got[f"rq{k}_{s + 1}_over"]) == count, (f.describe(), s)


def test_requantize_rounded_registers_the_rounding():
    # The same rule as requantize, the result one beat (en high) after its input.
    fmt = Format(True, 1, 2, rounding="half_even", overflow="wrap")
    x, en = Signal(signed(7)), Signal()
    m = Module()
    word, over = requantize_rounded(m, en, x, fmt.scale + 2, fmt, "q")
    w, o = Signal.like(word), Signal()
    m.d.comb += [w.eq(word), o.eq(over)]
    values = list(range(-64, 64))
    got = []

    async def testbench(ctx):
        ctx.set(en, 1)
        for v in values:
            ctx.set(x, v)
            await ctx.tick()
            got.append((ctx.get(w), ctx.get(o)))
        ctx.set(en, 0)
        ctx.set(x, 0)
        await ctx.tick()
        assert (ctx.get(w), ctx.get(o)) == got[-1]   # holds without a beat

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    out, _ = fmt.convert(np.array(values, dtype=np.int64), fmt.scale + 2)
    assert [g for g, _ in got] == out.tolist()
    assert [bool(b) for _, b in got] == [fmt.convert(np.array([v]), fmt.scale + 2)[1] == 1 for v in values]


def test_unknown_rounding_is_refused():
    with pytest.raises(ValueError, match="unknown rounding"):
        hw_round_shift(Signal(8), 2, "nearest")


# Words that cannot cross a bound, and words narrower than the format.

def fit_table(shape, fmt):
    """``{v: (word, over)}`` of the hardware for every value of ``shape``."""
    m = Module()
    value = Signal(shape)
    word, over = hw_fit(value, fmt)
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
        want, want_over = fit(v, fmt.lo, fmt.hi, fmt.width, fmt.signed, fmt.wrap)
        assert (word, over) == (int(want), bool(want_over)), (v, fmt)


def test_no_comparator_for_a_bound_the_word_cannot_cross():
    from amaranth.back import verilog
    m = Module()
    value, w, o = Signal(unsigned(4)), Signal(unsigned(8)), Signal()
    word, over = hw_fit(value, Format(False, 8, 0))      # 0..15 always fits 0..255
    m.d.comb += [w.eq(word), o.eq(over)]
    text = verilog.convert(m, ports=[value, w, o], emit_src=False, strip_internal_attrs=True)
    assert "<" not in text and ">" not in text.replace("<=", "")
