# amaranth: UnusedElaboratable=no
"""hdl.const_product: constant products in multiplier blocks and as CSD shift-add networks."""

import random

import pytest
from amaranth.hdl import Module, Signal, signed, unsigned
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out
from hypothesis import given, settings, strategies as st

from fixedpoint import ESTMDConfig
from hdl.const_product import (LIMB, MULTIPLIER_MODES, PRODUCT_LATENCY, check_mode, constant_product, csd,
                               dsp_blocks, product_shape, tree_fan_in)
from hdl.delay import delay

from .hdl_pipeline_harness import run_pipeline


@given(st.integers(0, 2**40))
def test_csd_is_the_constant_with_no_adjacent_digits(c):
    digits = csd(c)
    assert sum(s << k for k, s in digits) == c
    shifts = [k for k, _ in digits]
    assert all(b - a >= 2 for a, b in zip(shifts, shifts[1:]))
    assert len(digits) <= (c.bit_length() + 2) // 2


def test_csd_of_hand_computed_words():
    assert csd(0) == []
    assert csd(7) == [(0, -1), (3, 1)]                 # 8 - 1
    assert csd(0b1011) == [(0, -1), (2, -1), (4, 1)]   # 16 - 4 - 1
    # a_delay of the default config is 2**24 - 251 = 2**24 - 2**8 + 2**2 + 1
    assert csd(ESTMDConfig.default().alphas["a_delay"]) == [(0, 1), (2, 1), (8, -1), (24, 1)]


def test_fan_in_fits_the_terms_into_the_levels():
    assert tree_fan_in(8, 3) == 2 and tree_fan_in(9, 3) == 3 and tree_fan_in(13, 3) == 3
    assert tree_fan_in(1, 3) == 2


def test_dsp_blocks_of_the_default_words():
    # 26-bit signed difference: a 17-bit and a 9-bit signed limb; 24-bit coefficient: 17 + 7
    assert dsp_blocks(26, True, 24) == 4
    assert dsp_blocks(18, True, 17) == 1 and dsp_blocks(18, False, 17) == 2
    assert LIMB == 17


def test_bad_mode_is_refused():
    assert check_mode("logic") == "logic"
    with pytest.raises(ValueError, match="one of dsp, logic"):
        check_mode("lut")


class _Product(wiring.Component):
    """``p = x * constants[sel]`` through :func:`constant_product`, with the harness ports."""

    def __init__(self, x_shape, constants, mode):
        self._constants, self._mode = constants, mode
        sel = len(constants) == 2
        members = {"en": In(1), "valid": In(1), "x": In(x_shape), "valid_out": Out(1),
                   "p": Out(product_shape(Signal(x_shape), constants))}
        if sel:
            members["sel"] = In(1)
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()
        sel = getattr(self, "sel", None)
        c = self._constants if sel is not None else self._constants[0]
        p = constant_product(m, self.en, self.x, c, sel, mode=self._mode, name="p")
        m.d.comb += [self.p.eq(p), self.valid_out.eq(delay(m, self.en, self.valid, PRODUCT_LATENCY, name="v"))]
        return m


@pytest.mark.parametrize("mode", MULTIPLIER_MODES)
@pytest.mark.parametrize("x_shape, constants", [
    (signed(26), (ESTMDConfig.default().alphas["a_lmc"],)),
    (unsigned(25), (ESTMDConfig.default().constants["abar"].word,)),
    (signed(26), (ESTMDConfig.default().alphas["a_slow"], ESTMDConfig.default().alphas["a_fast"])),
    (signed(40), ((1 << 35) - 1,)),     # 3 x 3 limbs; CSD 2 terms
    (unsigned(6), (0,)),
    (signed(9), (0b101010101010101010101, 1)),   # 11 CSD terms (fan-in 2 in 4 levels)
])
def test_products_are_exact_with_stalls(mode, x_shape, constants):
    rng = random.Random(len(constants) * 31 + x_shape.width)
    lo, hi = (-(1 << (x_shape.width - 1)), (1 << (x_shape.width - 1)) - 1) if x_shape.signed else (0, (1 << x_shape.width) - 1)
    xs = [lo, hi, 0, 1, -1 if x_shape.signed else 2] + [rng.randint(lo, hi) for _ in range(60)]
    samples = []
    for x in xs:
        s = {"x": x}
        if len(constants) == 2:
            s["sel"] = rng.randrange(2)
        samples.append(s)
    dut = _Product(x_shape, constants, mode)
    got, lat = run_pipeline(dut, samples, ["p"], seed=3)
    want = [s["x"] * constants[s.get("sel", 0)] for s in samples]
    assert [g["p"] for g in got] == want
    assert set(lat) == {PRODUCT_LATENCY}


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**24 - 1), st.integers(-(1 << 25), (1 << 25) - 1))
def test_csd_network_of_any_24_bit_coefficient(c, x):
    dut = _Product(signed(26), (c,), "logic")
    got, _ = run_pipeline(dut, [{"x": x}, {"x": -x - 1}], ["p"], seed=c & 7, p_stall=0.0, p_bubble=0.0)
    assert [g["p"] for g in got] == [x * c, (-x - 1) * c]
