# amaranth: UnusedElaboratable=no
"""hdl.adder_tree: exact sums of mixed-sign terms, latency = adder_tree_depth enabled cycles."""

import random

import pytest
from amaranth.hdl import Module, Signal, signed, unsigned
from amaranth.sim import Simulator

from hdl.adder_tree import adder_tree, adder_tree_depth


def test_depth():
    assert [adder_tree_depth(n) for n in (1, 2, 4, 5, 16, 17)] == [0, 1, 1, 2, 2, 3]
    assert adder_tree_depth(9, fan_in=3) == 2
    with pytest.raises(ValueError):
        adder_tree_depth(0)


@pytest.mark.parametrize("n, fan_in", [(1, 4), (3, 2), (9, 4), (16, 4), (17, 3)])
def test_sums_with_stalls(n, fan_in):
    m = Module()
    en = Signal()
    m.d.sync += Signal(name="clock_user").eq(1)  # a sync domain even when nothing is registered
    terms = [Signal(signed(7) if k % 3 == 0 else unsigned(9), name=f"t{k}") for k in range(n)]
    total, depth = adder_tree(m, en, terms, name="sum", fan_in=fan_in)
    assert depth == adder_tree_depth(n, fan_in)
    rng = random.Random(n)
    seen = []

    async def testbench(ctx):
        history = []
        for _ in range(150):
            e = rng.random() < 0.7
            vals = [rng.randrange(-64, 64) if k % 3 == 0 else rng.randrange(512) for k in range(n)]
            ctx.set(en, e)
            for t, v in zip(terms, vals):
                ctx.set(t, v)
            if e:
                history.append(sum(vals))
                if len(history) > depth:
                    seen.append((ctx.get(total), history[-1 - depth]))
            await ctx.tick()

    sim = Simulator(m)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()
    assert len(seen) > 60
    assert [a for a, _ in seen] == [b for _, b in seen]
