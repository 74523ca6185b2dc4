"""hdl.temporal_derivative: dp = p - prev as a 9-bit signed word, 0 on frame 0."""

import random

from hdl.temporal_derivative import TemporalDerivative

from .hdl_helpers import run_beats


def test_derivative_all_corners_and_random_pairs():
    rng = random.Random(0)
    pairs = [(p, q) for p in (0, 1, 127, 128, 254, 255) for q in (0, 1, 127, 128, 254, 255)]
    pairs += [(rng.randrange(256), rng.randrange(256)) for _ in range(500)]
    dut = TemporalDerivative()
    beats = [[(dut.p, p), (dut.prev, q), (dut.first, first)] for p, q in pairs for first in (0, 1)]
    out = run_beats(dut, beats, {"dp": dut.dp})
    want = [0 if first else p - q for p, q in pairs for first in (0, 1)]
    assert [o["dp"] for o in out] == want
    assert dut.dp.shape().signed and dut.dp.shape().width == 9
