"""hdl.pooling: d and c (vector, sum, product) against round_shift, isqrt and Format.convert."""

import math
import random

import numpy as np
import pytest

from fixedpoint import PixelEMDConfig
from fixedpoint.formats import ROUNDINGS, fit, round_shift
from golden import PixelEMDParams
from hdl.pooling import STEPS_PER_STAGE, Pooling

from .hdl_helpers import run_beats


def root(n, shift, fmt):
    """``fit_F(isqrt(rs(n, shift, F.rounding)))`` with Python integers."""
    v = int(round_shift(np.int64(n), shift, ROUNDINGS.index(fmt.rounding)))
    word, over = fit(np.int64(math.isqrt(max(v, 0))), *fmt.code())
    return int(word), int(over)


def reference(cfg, dh, dv, ch, cv):
    f = cfg.formats
    d = root(dh * dh + dv * dv, 2 * f["direction"].scale - 2 * f["d"].scale, f["d"])
    pool = cfg.params.c_pool
    if pool == "vector":
        c = root(ch * ch + cv * cv, 2 * f["correlation"].scale - 2 * f["c"].scale, f["c"])
    else:
        v, s = (ch + cv, f["correlation"].scale) if pool == "sum" else (ch * cv, 2 * f["correlation"].scale)
        w, n = f["c"].convert([v], s)
        c = (int(w[0]), int(n > 0))
    return d + c


def configs():
    yield "vector", PixelEMDConfig.default()
    yield "sum", PixelEMDConfig(PixelEMDParams(c_pool="sum"))
    yield "product", PixelEMDConfig(PixelEMDParams(c_pool="product"))
    # d finer than direction (a left shift before the root), rounding variants, wrap
    cfg = PixelEMDConfig.default().replace_format("direction", frac_bits=6)
    cfg = cfg.replace_format("d", frac_bits=9, rounding="half_up").replace_format("c", frac_bits=7, rounding="half_even")
    yield "vector-mixed", cfg
    cfg = PixelEMDConfig(PixelEMDParams(c_pool="product")).replace_format("correlation", frac_bits=10)
    yield "product-narrow", cfg.replace_format("c", frac_bits=5, rounding="half_even", overflow="wrap")


@pytest.mark.parametrize("name, cfg", list(configs()), ids=[n for n, _ in configs()])
def test_pooling_matches_reference(name, cfg):
    f = cfg.formats
    dut = Pooling(cfg)
    lag = dut.lag
    rng = random.Random(name)
    D, C = f["direction"], f["correlation"]
    samples = [(D.lo, D.lo, C.hi, C.hi), (D.hi, D.lo, C.hi, 0), (0, 0, 0, 0), (1, -1, 1, 1)]
    for _ in range(300):
        samples.append(tuple(rng.choice([lo, hi, rng.randint(lo, hi), rng.randint(lo, hi) // 64])
                             for lo, hi in ((D.lo, D.hi), (D.lo, D.hi), (C.lo, C.hi), (C.lo, C.hi))))
    beats = [[(dut.dh, a), (dut.dv, b), (dut.ch, c), (dut.cv, d)] for a, b, c, d in samples]
    beats += [[(dut.dh, 0), (dut.dv, 0), (dut.ch, 0), (dut.cv, 0)]] * lag
    read = {"d": dut.d, "d_over": dut.overflow.d, "c": dut.c, "c_over": dut.overflow.c}
    out = run_beats(dut, beats, read, stall=0.3, seed=3,
                    garbage=[(dut.dh, lambda r: r.randint(D.lo, D.hi)), (dut.ch, lambda r: r.randint(C.lo, C.hi))])
    got = [(o["d"], o["d_over"], o["c"], o["c_over"]) for o in out[lag:]]
    assert got == [reference(cfg, *s) for s in samples]


def test_lag_includes_the_square_root_stages():
    cfg = PixelEMDConfig.default()
    f = cfg.formats
    # largest sums of squares: 2 * (2**17)**2 for s1.16 directions, 2 * (2**25 - 1)**2 for u1.24
    d_bits = (2 * (-f["direction"].lo) ** 2).bit_length()
    c_bits = (2 * f["correlation"].hi ** 2).bit_length()
    assert Pooling.root_widths(PixelEMDConfig(PixelEMDParams(c_pool="sum"))) == (d_bits, c_bits)
    width = max(d_bits, c_bits)                      # vector pooling: both roots equally deep
    assert Pooling.root_widths(cfg) == (width, width)
    steps = (width + 1) // 2
    assert Pooling.lag_for(cfg) == 5 + math.ceil(steps / STEPS_PER_STAGE) - 1
    assert Pooling.lag_for(cfg, None) == 5
