# amaranth: UnusedElaboratable=no
"""hdl.delay: enable-gated delay lines hold still when en is low and delay by n enabled cycles."""

import random

import pytest
from amaranth.hdl import Module, Signal, signed
from amaranth.sim import Simulator

from hdl.delay import delay


# 6-bit words: n <= 10 is one packed shift register (<= 64 bits), 11 and more are registers.
@pytest.mark.parametrize("n", [0, 1, 3, 10, 11])
def test_delay_counts_enabled_cycles_only(n):
    m = Module()
    en = Signal()
    m.d.sync += Signal(name="clock_user").eq(1)  # a sync domain even when nothing is registered
    x = Signal(signed(6))
    y = delay(m, en, x, n, name="x")
    assert y.shape() == signed(6)
    rng = random.Random(n)
    seen = []

    async def testbench(ctx):
        history = []  # x at every enabled cycle
        for _ in range(200):
            e = rng.random() < 0.6
            v = rng.randrange(-32, 32)
            ctx.set(en, e)
            ctx.set(x, v)
            if e:
                history.append(v)
                seen.append((ctx.get(y), history[-1 - n] if len(history) > n else 0))
            await ctx.tick()

    sim = Simulator(m)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()
    assert len(seen) > 80
    assert [a for a, _ in seen] == [b for _, b in seen]


def test_negative_delay_is_refused():
    with pytest.raises(ValueError, match="x"):
        delay(Module(), Signal(), Signal(), -1, name="x")


def test_packed_flag_line_keeps_its_reset():
    # One-bit lines are flags (valid bits): like `register`, they keep the domain reset; words do not.
    m = Module()
    flag = delay(m, Signal(), Signal(), 4, name="flag")
    word = delay(m, Signal(), Signal(8), 4, name="word")
    assert (flag.value.name, len(flag.value), flag.value.reset_less) == ("flag_line", 4, False)
    assert (word.value.name, len(word.value), word.value.reset_less) == ("word_line", 32, True)
