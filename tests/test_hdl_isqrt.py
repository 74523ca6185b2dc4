# amaranth: UnusedElaboratable=no
"""hdl.isqrt: floor square root, exhaustive for small widths, against fixedpoint.formats.isqrt."""

import math
import random
import re

import numpy as np
import pytest
from amaranth.back import rtlil

from fixedpoint.formats import isqrt as model_isqrt
from hdl.isqrt import Isqrt

from .hdl_helpers import run_beats


def roots(width, values, steps_per_stage=None, stall=0.0):
    dut = Isqrt(width, steps_per_stage=steps_per_stage)
    lag = dut.lag
    out = run_beats(dut, [[(dut.n, v)] for v in values] + [[(dut.n, 0)]] * lag, {"root": dut.root},
                    stall=stall, seed=width, garbage=[(dut.n, lambda r: r.randrange(1 << width))])
    return [o["root"] for o in out[lag:]], dut


@pytest.mark.parametrize("width", [1, 2, 3, 7, 8, 12])
def test_exhaustive_small_widths(width):
    values = list(range(1 << width))
    got, dut = roots(width, values)
    assert dut.lag == 0 and dut.root.shape().width == (width + 1) // 2
    assert got == [math.isqrt(v) for v in values]


@pytest.mark.parametrize("steps_per_stage", [1, 2, 3])
def test_pipelined_exhaustive_with_stalls(steps_per_stage):
    values = list(range(1 << 10))
    got, dut = roots(10, values, steps_per_stage, stall=0.3)
    assert dut.lag == math.ceil(5 / steps_per_stage) - 1
    assert got == [math.isqrt(v) for v in values]


@pytest.mark.parametrize("width", [35, 62])
def test_wide_values_match_the_integer_model(width):
    rng = random.Random(width)
    values = [(1 << width) - 1, 1 << (width - 1), 0, 1]
    for _ in range(300):
        r = math.isqrt(rng.randrange(1 << width))
        values += [r * r, r * r - 1 if r else 0, rng.randrange(1 << width)]
    got, _ = roots(width, values, 4)
    assert got == [int(model_isqrt(np.int64(v))) for v in values] == [math.isqrt(v) for v in values]


def test_lag_formula():
    assert Isqrt.lag_for(35, 4) == 4 and Isqrt.lag_for(35) == 0 and Isqrt.lag_for(8, 4) == 0
    with pytest.raises(ValueError):
        Isqrt(0)


def test_step_words_are_as_wide_as_the_invariant_needs():
    # Before step s the root has s bits and the remainder s + 1: the registers after step s hold
    # an (s + 2)-bit remainder, an (s + 1)-bit root and the 2 (k - 1 - s) input bits left; the
    # subtraction of step s is s + 4 bits (not k + 3 at every step).
    text = rtlil.convert(Isqrt(12, steps_per_stage=1), emit_src=False)
    widths = {name: int(w) for w, name in re.findall(r"wire width (\d+) \\(q\d+_\w+|s\d+_diff)\b", text)}
    k = 6
    for s in range(k - 1):
        assert (widths[f"q{s}_rem"], widths[f"q{s}_root"], widths[f"s{s}_diff"]) == (s + 2, s + 1, s + 4)
        assert widths[f"q{s}_rest"] == 2 * (k - 1 - s)
