# amaranth: UnusedElaboratable=no
"""hdl.lateral_inhibition: the (scaled) kernel over an f stream against an independent integer
reference (golden's kernel as integers) and fixedpoint.estmd, for li_scale 1, 2, 3."""

import random
from types import SimpleNamespace

import numpy as np
import pytest
from amaranth.sim import Simulator

import golden
from fixedpoint import ESTMDConfig, Format, estmd
from golden.estmd import LI_KERNEL
from hdl.lateral_inhibition import LateralInhibition
from testvectors.stimuli import small_target


def reference(c, f, s):
    """``q_li(max(sum K f[y+i-a, x+j-a], 0), fdsr.scale)``, ``K = kron(LI_KERNEL, ones((s, s)))``,
    ``a = (5 s - 1) // 2``, zero padding: a plain loop over the kernel's cells."""
    K = np.kron(np.asarray(LI_KERNEL, dtype=np.int64), np.ones((s, s), np.int64))
    a = (5 * s - 1) // 2
    h, w = f.shape
    pad = np.zeros((h + 5 * s, w + 5 * s), np.int64)
    pad[a:a + h, a:a + w] = f
    acc = np.zeros((h, w), np.int64)
    for i in range(5 * s):
        for j in range(5 * s):
            if K[i, j]:
                acc += K[i, j] * pad[i:i + h, j:j + w]
    g, n = c.formats["li"].convert(np.maximum(acc, 0).ravel(), c.formats["fdsr"].scale)
    return np.asarray(g, np.int64).reshape(h, w), n


def stream(c, frames, *, seed, p_stall=0.3):
    """Run ``frames`` (``(T, h, w)`` f words) through one unit as a raster stream (positions
    running past the frame for ``lag`` flush beats, random beat stalls); returns the ``g``
    frames and the overflow flags of the valid outputs."""
    T, h, w = frames.shape
    dut = LateralInhibition(c, w, h)
    period = h * w + dut.lag + w
    rng = random.Random(seed)
    beats = []
    for t in range(T):
        for p in range(period):
            y, x = divmod(p, w)
            word = int(frames[t, y, x]) if y < h else rng.randrange(1 << 8)   # flush beats: garbage
            beats.append((y, x, word))
    got = {"g": [], "over": [], "pos": []}

    async def bench(ctx):
        k = 0
        while k < len(beats):
            en = rng.random() >= p_stall
            y, x, word = beats[k]
            ctx.set(dut.en, en)
            ctx.set(dut.i, word)
            ctx.set(dut.y, y)
            ctx.set(dut.x, x)
            await ctx.tick()
            if en:
                k += 1
                # (before the first word reaches the output, valid_out may show the reset state
                # of the window's position registers; the top level qualifies by its own counters)
                # After the tick of beat k - 1 a chain of `lag` registers shows the input of beat
                # k - lag (a single register shows its own beat's input).
                if ctx.get(dut.valid_out) and k >= dut.lag:
                    got["g"].append(ctx.get(dut.g))
                    got["over"].append(ctx.get(dut.overflow.li))
                    got["pos"].append(k - dut.lag)   # the beat whose input this g is

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    # every frame position exactly once, in order, at the documented lag
    expect_pos = [t * period + p for t in range(T) for p in range(h * w)]
    assert got["pos"] == expect_pos
    return np.array(got["g"], np.int64).reshape(T, h, w), np.array(got["over"]).reshape(T, h, w)


def config(s, **formats):
    return ESTMDConfig(golden.ESTMDParams(li_scale=s), formats or None)


@pytest.mark.parametrize("s, shape, seed", [(1, (6, 7), 1), (2, (11, 10), 2), (2, (10, 13), 3), (3, (15, 16), 4)])
def test_random_frames_bit_exact(s, shape, seed):
    c = config(s)
    hi = c.formats["fdsr"].hi
    rng = np.random.default_rng(seed)
    frames = rng.integers(0, hi + 1, (2,) + shape)
    frames[1] = np.where(rng.random(shape) < 0.8, 0, frames[1])   # sparse, so that g > 0 somewhere
    frames[1, 0, 0] = frames[1, -1, -1] = hi                       # corners: zero padding
    g, over = stream(c, frames, seed=seed)
    for t in range(2):
        want, n = reference(c, frames[t], s)
        np.testing.assert_array_equal(g[t], want)
        assert int(over[t].sum()) == n == 0
    assert g[1].max() > 0 and (g == 0).any()


@pytest.mark.parametrize("seed", range(20, 24))
def test_random_seeds_s2(seed):
    # random frame sizes (odd and even, wider and taller than the 10x10 kernel), densities, stalls
    rng = np.random.default_rng(seed)
    h, w = (int(v) for v in rng.integers(10, 15, 2))
    c = config(2)
    hi = c.formats["fdsr"].hi
    frames = rng.integers(0, hi + 1, (1, h, w))
    frames[rng.random(frames.shape) < rng.uniform(0.5, 0.95)] = 0
    g, over = stream(c, frames, seed=seed, p_stall=float(rng.uniform(0.0, 0.5)))
    want, n = reference(c, frames[0], 2)
    np.testing.assert_array_equal(g[0], want)
    assert not over.any() and n == 0


def test_narrow_result_rounds_and_overflows():
    # li narrower than 2 s**2 max(f) (refused by the config classes): the rule and the flag anyway
    c = SimpleNamespace(formats={"fdsr": Format(False, 0, 8, gain=16),
                                 "li": Format(False, 0, 7, rounding="half_even", overflow="saturate", gain=16)},
                        params=golden.ESTMDParams(li_scale=2))
    rng = np.random.default_rng(5)
    frames = np.where(rng.random((1, 10, 11)) < 0.9, rng.integers(0, 8, (1, 10, 11)), 255)   # bright spots
    g, over = stream(c, frames, seed=6)
    want, n = reference(c, frames[0], 2)
    np.testing.assert_array_equal(g[0], want)
    assert int(over.sum()) == n > 0


@pytest.mark.parametrize("s", [1, 2])
def test_matches_the_integer_model_on_a_clip(s):
    c = config(s)
    res = estmd(small_target(T=4, H=10, W=11, size=2 * s, seed=7).frames, c)
    for f_name, g_name in (("f_on", "li_on"), ("f_off", "li_off")):
        g, over = stream(c, getattr(res, f_name), seed=8, p_stall=0.0)
        np.testing.assert_array_equal(g, getattr(res, g_name))
        assert getattr(res, g_name).max() > 0 and not over.any()
    assert res.overflow["li"] == 0


def test_lag_and_line_buffers():
    for s, w in ((1, 7), (2, 10), (3, 16)):
        u = LateralInhibition(config(s), w, 20)
        a = (5 * s - 1) // 2
        # column window 2 + (5s-1-a) w, its taps' register (1), vertical trees, vertical sums (1),
        # row window 2 + (5s-1-a), ring tree, acc, rounding, fit
        depth = {1: 0, 2: 1, 3: 1}[s]
        ring = {1: 3, 2: 4, 3: 5}[s]              # adder trees of 7, 14, 21 terms (2-input adders)
        assert u.lag == 2 + (5 * s - 1 - a) * w + 1 + depth + 1 + 2 + (5 * s - 1 - a) + ring + 3
        assert u.line_buffer_bits == (5 * s - 1) * w * config(s).formats["fdsr"].width
    assert LateralInhibition(config(1), 7, 5).lag == 2 * 7 + 14
