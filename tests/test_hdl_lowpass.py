# amaranth: UnusedElaboratable=no
"""hdl.lowpass: one LP update against the formula of docs/integer-model.md, every rounding and overflow."""

import random

import numpy as np
import pytest
from amaranth.hdl import Shape, signed

from fixedpoint import Format
from fixedpoint.formats import ROUNDINGS, fit, round_shift
from hdl.lowpass import LowPass
from hdl.requantize import shape_of

from .hdl_helpers import run_beats


def reference(x, z, a, first, x_scale, Z, A):
    """``x' = rs(x, s_x - Z.scale)``; first: ``fit_Z(x')``; else ``fit_Z(z + rs(a (x' - z), A))``."""
    code = ROUNDINGS.index(Z.rounding)
    x1 = int(round_shift(np.int64(x), x_scale - Z.scale, code))
    v = x1 if first else z + int(round_shift(np.int64(a * (x1 - z)), A.scale, code))
    word, over = fit(np.int64(v), *Z.code())
    return int(word), int(over)


CASES = [
    # input shape, input scale, state format: a mask into the pixelEMD state, left shift
    (1, 0, Format(False, 1, 20)),
    # a wider input rounded down into the state (shift > 0), each rounding
    (12, 14, Format(False, 0, 8, rounding="floor")),
    (12, 14, Format(False, 0, 8, rounding="half_up")),
    (12, 14, Format(False, 0, 8, rounding="half_even")),
    # signed state that wraps, signed input
    ((True, 10), 6, Format(True, 1, 6, rounding="half_even", overflow="wrap")),
    # saturating state narrower than the input range
    (10, 4, Format(False, 2, 4, rounding="half_up", overflow="saturate")),
]


@pytest.mark.parametrize("x_shape, x_scale, Z", CASES)
@pytest.mark.parametrize("constant", [True, False])
def test_update_matches_the_formula(x_shape, x_scale, Z, constant):
    shape = signed(x_shape[1]) if isinstance(x_shape, tuple) else Shape.cast(x_shape)
    A = Format(False, 0, 12)
    # A seed from the case's text: stable across runs (hash() of a str changes with PYTHONHASHSEED).
    rng = random.Random(f"{x_shape}/{x_scale}/{Z.describe()}/{constant}")
    coeff = rng.randrange(1, 1 << 12)
    dut = LowPass(shape, x_scale, Z, A, coefficient=coeff if constant else None)
    xlo, xhi = (-(1 << (shape.width - 1)), (1 << (shape.width - 1)) - 1) if shape.signed else (0, (1 << shape.width) - 1)
    samples = []
    for _ in range(400):
        a = coeff if constant else rng.choice([0, 1, A.hi, rng.randrange(A.hi + 1)])
        samples.append((rng.choice([xlo, xhi, rng.randint(xlo, xhi)]),
                        rng.choice([Z.lo, Z.hi, rng.randint(Z.lo, Z.hi)]), a, int(rng.random() < 0.2)))
    beats = []
    for x, z, a, first in samples:
        beat = [(dut.x, x), (dut.z, z), (dut.first, first)]
        if not constant:
            beat.append((dut.a, a))
        beats.append(beat)
    out = run_beats(dut, beats, {"z": dut.z_next, "over": dut.overflow})
    want = [reference(x, z, a, first, x_scale, Z, A) for x, z, a, first in samples]
    assert [(o["z"], o["over"]) for o in out] == want
    assert dut.z_next.shape() == shape_of(Z)
    if Z.overflow == "wrap" or Z.width < 8:
        assert any(w[1] for w in want)   # the overflow path is exercised


def test_coefficient_must_fit():
    with pytest.raises(ValueError, match="does not fit"):
        LowPass(1, 0, Format(False, 1, 8), Format(False, 0, 4), coefficient=16)
