# amaranth: UnusedElaboratable=no
"""hdl.lp_update: the lowpass state step against docs/integer-model.md and fixedpoint.estmd.lp_update."""

import random

import numpy as np
import pytest

from fixedpoint import ESTMDConfig, Format
from fixedpoint.estmd import format_code, lp_update
from fixedpoint.formats import round_shift
from hdl.const_product import MULTIPLIER_MODES
from hdl.lp_update import LPUpdate

from .hdl_pipeline_harness import run_pipeline


def reference(x, z, first, x_scale, Z, a, A):
    """``x' = rs(x)``; frame 0: ``fit_Z(x')``; else ``fit_Z(z + rs(a (x' - z), A))``."""
    xs = int(round_shift(np.int64(x), x_scale - Z.scale, Z.round_code))
    if first:
        word, n = Z.convert([xs], Z.scale)
    else:
        step = int(round_shift(np.int64(a * (xs - z)), A, Z.round_code))
        word, n = Z.convert([z + step], Z.scale)
        # the integer model's own scalar step agrees
        assert tuple(int(v) for v in lp_update(np.int64(z), np.int64(xs), np.int64(a), A, format_code(Z))) == (int(word[0]), n)
    return int(word[0]), n


def check(x_fmt, Z, a, alpha, n, seed, mode="dsp", **kw):
    A = alpha.scale
    dut = LPUpdate(x_fmt.width, x_fmt.scale, Z, alpha, coefficient=a, multiplier_mode=mode)
    # x_fmt unsigned in these tests; states over the whole word range
    rng = random.Random(seed)
    samples = [{"x": rng.randrange(x_fmt.hi + 1), "z_in": rng.randrange(Z.lo, Z.hi + 1),
                "first": int(rng.random() < 0.2)} for _ in range(n)]
    samples += [{"x": x_fmt.hi, "z_in": Z.lo, "first": 0}, {"x": 0, "z_in": Z.hi, "first": 0},
                {"x": x_fmt.hi, "z_in": Z.hi, "first": 1}, {"x": 0, "z_in": 0, "first": 1}]
    got, lat = run_pipeline(dut, samples, ["z_out", "overflow"], seed=seed, **kw)
    want = [reference(s["x"], s["z_in"], s["first"], x_fmt.scale, Z, a, A) for s in samples]
    assert [(g["z_out"], g["overflow"]) for g in got] == want
    assert set(lat) == {dut.latency}
    return got


@pytest.mark.parametrize("mode", MULTIPLIER_MODES)
def test_default_adaptation_and_lamina_steps(mode):
    c = ESTMDConfig.default()
    f, al, A = c.formats, c.alphas, c.formats["alpha"]
    # photoreceptor adaptation: I (retina) into L (adapt_state), a left shift of x
    check(f["retina"], f["adapt_state"], al["a_adapt"], A, 400, seed=20, mode=mode)
    # lamina delay: P (photoreceptor) into X (lamina_state)
    check(f["photoreceptor"], f["lamina_state"], al["a_delay"], A, 400, seed=21, mode=mode)
    # lobula: g (li) into D (lobula_state)
    check(f["li"], f["lobula_state"], al["a_lobula"], A, 400, seed=22, mode=mode)


@pytest.mark.parametrize("rounding, overflow", [("floor", "wrap"), ("half_even", "saturate"), ("half_up", "wrap")])
def test_narrow_state_rounds_and_overflows_by_its_rules(rounding, overflow):
    # a state narrower than its input: x' is rounded down by 3 bits, and a signed state wraps or
    # saturates when the input is above its range (counted on both paths: load and update)
    x_fmt = Format(False, 2, 6)
    Z = Format(True, 0, 3, rounding=rounding, overflow=overflow)
    a_fmt = Format(False, 0, 5)
    got = check(x_fmt, Z, 11, a_fmt, 1200, seed=23, p_stall=0.5, mode="logic")
    assert sum(g["overflow"] for g in got) > 50


def test_multiplier_widths():
    c = ESTMDConfig.default()
    f = c.formats
    dut = LPUpdate(f["retina"].width, f["retina"].scale, f["adapt_state"], f["alpha"],
                   coefficient=c.alphas["a_adapt"])
    # coefficient word x (x' - z): x' shifted to the state scale, one more bit for the sign
    assert dut.multiplier == (f["alpha"].width, f["adapt_state"].width + 1)


@pytest.mark.parametrize("coefficient", [-1, 32])
def test_coefficient_must_fit_its_format(coefficient):
    with pytest.raises(ValueError, match="fit format u0.5"):
        LPUpdate(8, 0, Format(False, 2, 6), Format(False, 0, 5), coefficient=coefficient)
