"""hdl.hysteresis: the streaming mask per neighbourhood against golden.hysteresis on integers."""

import random

import numpy as np
import pytest
from amaranth.sim import Simulator

from golden.pixel_emd import hysteresis
from hdl.hysteresis import Hysteresis, history_layout

T_LOW, T_HIGH = 12, 63


def dp_clip(T, H, W, seed):
    """Derivatives concentrated at and around the thresholds."""
    rng = np.random.default_rng(seed)
    near = np.array([0, T_LOW, T_LOW + 1, T_HIGH, T_HIGH + 1, 200])
    odds = [0.45, 0.15, 0.2, 0.1, 0.05, 0.05]             # strong voxels sparse enough to matter
    values = np.where(rng.random((T, H, W)) < 0.9, rng.choice(near, (T, H, W), p=odds),
                      rng.integers(0, 256, (T, H, W)))
    return (values * rng.choice([-1, 1], (T, H, W))).astype(np.int64)


def run_hysteresis(neighborhood, dp, stall, seed):
    """Masks the unit produces, frame by frame, with the frame store emulated in Python."""
    T, H, W = dp.shape
    dut = Hysteresis(neighborhood, (T_LOW, T_HIGH), W, H)
    lag, flush = dut.lag, dut.lag + 1
    extra = 1 if neighborhood == 26 else 0              # frame t is decided during frame t + 1
    frames = np.concatenate([dp, np.zeros((extra, H, W), np.int64)])
    zero = history_layout(neighborhood).const({})
    store = [zero] * (W * H)
    masks = np.full((T + extra, H, W), -1)
    rng = random.Random(seed)

    async def testbench(ctx):
        for t in range(T + extra):
            for pos in range(W * H + flush):
                while rng.random() < stall:
                    ctx.set(dut.en, 0)
                    ctx.set(dut.dp, rng.randrange(-255, 256))
                    await ctx.tick()
                y, x = divmod(pos, W)
                inside = pos < W * H
                ctx.set(dut.y, y)
                ctx.set(dut.x, x)
                ctx.set(dut.dp, int(frames[t, y, x]) if inside else 0)
                ctx.set(dut.first, t == 0)
                ctx.set(dut.past, store[pos] if inside else zero)
                ctx.set(dut.en, 1)
                if inside:
                    store[pos] = ctx.get(dut.past_next)
                centre = pos - lag
                if 0 <= centre < W * H:
                    masks[t, centre // W, centre % W] = ctx.get(dut.mask)
                await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()
    return masks[extra:]


@pytest.mark.parametrize("neighborhood", [8, 18, 26])
def test_mask_matches_golden_hysteresis(neighborhood):
    dp = dp_clip(4, 5, 6, seed=neighborhood)
    got = run_hysteresis(neighborhood, dp, stall=0.3, seed=1)
    want = hysteresis(np.abs(dp), T_LOW, T_HIGH, neighborhood).astype(np.int64)
    np.testing.assert_array_equal(got, want)
    # the window must matter: some weak voxels are kept and some dropped
    weak_only = (np.abs(dp) > T_LOW) & ~(np.abs(dp) > T_HIGH)
    assert 0 < np.count_nonzero(want[weak_only]) < np.count_nonzero(weak_only)


def test_history_bits_per_neighbourhood():
    assert [history_layout(n).size for n in (8, 18, 26)] == [0, 1, 3]
    with pytest.raises(ValueError, match="neighborhood"):
        history_layout(6)
