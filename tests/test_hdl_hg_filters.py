"""hdl.hg_filters: FIR tap sums and the recursive lowpass cascade against the docs formulas."""

import random

import numpy as np
import pytest
from amaranth.lib import data

from fixedpoint import PixelEMDConfig
from fixedpoint.formats import ROUNDINGS, fit, round_shift
from golden import PixelEMDParams
from hdl.hg_filters import HGFilters, history_bits

from .hdl_helpers import simulate


def narrow_fir():
    cfg = PixelEMDConfig(PixelEMDParams(h_len=3, g_len=4, g_delay=2))
    cfg = cfg.replace_format("taps", frac_bits=6, rounding="half_even")
    return cfg.replace_format("hx", frac_bits=4, rounding="floor").replace_format("gx", frac_bits=5, rounding="half_even")


def narrow_recursive():
    cfg = PixelEMDConfig(PixelEMDParams(filters="recursive", tau_l=30.0))
    cfg = cfg.replace_format("lp_state", frac_bits=9, rounding="half_even").replace_format("alpha", frac_bits=7)
    return cfg.replace_format("hx", frac_bits=6, rounding="floor").replace_format("gx", frac_bits=7, rounding="half_up")


CONFIGS = {
    "fir": lambda: PixelEMDConfig.default(),
    "fir-narrow": narrow_fir,
    "recursive": lambda: PixelEMDConfig(PixelEMDParams(filters="recursive")),
    "recursive-narrow": narrow_recursive,
}


def reference(cfg, masks, firsts):
    """``(hx, gx)`` per frame and pixel, straight from docs/integer-model.md."""
    f = cfg.formats
    T, n = masks.shape
    hx, gx = np.zeros((T, n), np.int64), np.zeros((T, n), np.int64)
    if cfg.params.filters == "fir":
        H, G = cfg.taps
        start = 0
        for t in range(T):
            if firsts[t]:
                start = t
            b = [masks[t - k] if t - k >= start else np.zeros(n, np.int64) for k in range(max(len(H), len(G)))]
            hx[t] = f["hx"].convert(sum(H[k] * b[k] for k in range(len(H))), f["taps"].scale)[0]
            gx[t] = f["gx"].convert(sum(G[k] * b[k] for k in range(len(G))), f["taps"].scale)[0]
        return hx, gx
    Z, A = f["lp_state"], f["alpha"]
    code = ROUNDINGS.index(Z.rounding)

    def lp(z, x, a, first):
        v = x if first else z + int(round_shift(np.int64(a * (x - z)), A.scale, code))
        return int(fit(np.int64(v), *Z.code())[0])

    a_l, a_h, a_lp = cfg.alphas
    z = np.zeros((3, n), np.int64)
    for t in range(T):
        for p in range(n):
            z[0, p] = lp(z[0, p], int(masks[t, p]) << Z.scale, a_l, firsts[t])
            z[1, p] = lp(z[1, p], z[0, p], a_h, firsts[t])
            z[2, p] = lp(z[2, p], z[1, p], a_lp, firsts[t])
        hx[t] = f["hx"].convert(z[1], Z.scale)[0]
        gx[t] = f["gx"].convert(z[2], Z.scale)[0]
    return hx, gx


@pytest.mark.parametrize("name", list(CONFIGS))
def test_filters_match_reference_with_restart(name):
    cfg = CONFIGS[name]()
    T, n = 16, 5
    rng = np.random.default_rng(len(name))
    masks = (rng.random((T, n)) < 0.5).astype(np.int64)
    firsts = [t in (0, 9) for t in range(T)]   # a restart at frame 9
    dut = HGFilters(cfg)
    lag = dut.lag
    store = [data.Const(dut.state_shape, 0)] * n
    got_hx, got_gx = np.zeros((T, n), np.int64), np.zeros((T, n), np.int64)
    prng = random.Random(1)
    beats = [(t, p) for t in range(T) for p in range(n)] + [None] * lag

    async def testbench(ctx):
        for k, beat in enumerate(beats):
            while prng.random() < 0.3:
                ctx.set(dut.en, 0)
                ctx.set(dut.mask, prng.randrange(2))
                await ctx.tick()
            if beat is not None:
                t, p = beat
                ctx.set(dut.mask, int(masks[t, p]))
                ctx.set(dut.first, firsts[t])
                ctx.set(dut.state, store[p])
            ctx.set(dut.en, 1)
            if k >= lag:
                t, p = beats[k - lag]
                got_hx[t, p] = ctx.get(dut.hx)
                got_gx[t, p] = ctx.get(dut.gx)
                store[p] = ctx.get(dut.state_next)
            await ctx.tick()

    simulate(dut, testbench)
    want_hx, want_gx = reference(cfg, masks, firsts)
    np.testing.assert_array_equal(got_hx, want_hx)
    np.testing.assert_array_equal(got_gx, want_gx)
    assert want_hx.any() and want_gx.any()


def test_state_layout():
    fir, rec = PixelEMDConfig.default(), PixelEMDConfig(PixelEMDParams(filters="recursive"))
    # The thesis lengths: h_len 5, g_delay + g_len = 1 + 10 taps, so 10 earlier masks are kept.
    assert (fir.params.h_len, fir.params.g_delay + fir.params.g_len) == (5, 11)
    assert history_bits(fir.params) == 10 and HGFilters.state_layout(fir).size == 10
    assert HGFilters.state_layout(narrow_fir()).size == max(3, 2 + 4) - 1
    assert HGFilters.state_layout(rec).size == 3 * rec.formats["lp_state"].width


@pytest.mark.parametrize("name", list(CONFIGS))
def test_lag_is_measured_from_mask_to_outputs(name):
    # One set mask on a frame-0 beat, zeros after it: hx and gx are zero until the beat that
    # carries its result, which is lag_for(config) beats later (counted in the simulator).
    cfg = CONFIGS[name]()
    dut = HGFilters(cfg)
    seen = []

    async def testbench(ctx):
        ctx.set(dut.en, 1)
        ctx.set(dut.first, 1)
        ctx.set(dut.mask, 1)
        for _ in range(6):
            seen.append((ctx.get(dut.hx), ctx.get(dut.gx)))
            await ctx.tick()
            ctx.set(dut.mask, 0)

    simulate(dut, testbench)
    hx_at = [k for k, (hx, _) in enumerate(seen) if hx]
    assert hx_at == [HGFilters.lag_for(cfg)] and dut.lag == HGFilters.lag_for(cfg)
    assert all(gx == 0 for k, (_, gx) in enumerate(seen) if k != dut.lag)
