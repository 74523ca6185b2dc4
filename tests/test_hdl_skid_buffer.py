"""hdl.skid_buffer: order kept under any stall pattern, one transfer per clock, registered handshake."""

import random

import pytest
from amaranth.sim import Simulator

from hdl.skid_buffer import SkidBuffer

from .hdl_helpers import stream_get, stream_put


def run(values, *, stall_in, stall_out, seed):
    dut = SkidBuffer(12)
    rng_in, rng_out = random.Random(seed), random.Random(seed + 1)
    got = []

    async def producer(ctx):
        for v in values:
            await stream_put(ctx, dut.i, v, stall=stall_in, rng=rng_in)

    async def consumer(ctx):
        for _ in values:
            got.append(await stream_get(ctx, dut.o, stall=stall_out, rng=rng_out))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(producer)
    sim.add_testbench(consumer)
    sim.run_until(1e-8 * (20 * len(values) + 50))
    return got


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("stall_in,stall_out", [(0.0, 0.5), (0.5, 0.0), (0.4, 0.4), (0.0, 0.9)])
def test_every_value_passes_once_in_order(seed, stall_in, stall_out):
    values = [random.Random(seed).randrange(4096) for _ in range(60)]
    assert run(values, stall_in=stall_in, stall_out=stall_out, seed=seed) == values


def handshake(ctx, dut):
    return ctx.get(dut.i.ready), ctx.get(dut.o.valid), ctx.get(dut.o.payload)


def simulate(dut, testbench):
    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()


def test_sustains_one_transfer_per_clock_and_handshake_is_registered():
    dut = SkidBuffer(8)
    trace = []

    async def testbench(ctx):
        ctx.set(dut.o.ready, 1)
        for k in range(12):
            ctx.set(dut.i.valid, 1)
            ctx.set(dut.i.payload, k)
            # o.valid / i.ready must not react to this cycle's inputs: sample before and after
            # changing the sink's ready combinationally.
            before = handshake(ctx, dut)
            ctx.set(dut.o.ready, 0)
            assert handshake(ctx, dut) == before
            ctx.set(dut.o.ready, 1)
            trace.append(before)
            await ctx.tick()

    simulate(dut, testbench)
    # Always ready; from cycle 1 on one value per cycle, one cycle behind the input.
    assert all(r == 1 for r, _, _ in trace)
    assert [(v, p) for _, v, p in trace[1:]] == [(1, k) for k in range(11)]


def test_stalled_output_fills_the_skid_entry_then_drops_ready():
    dut = SkidBuffer(8)
    seen = []

    async def testbench(ctx):
        ctx.set(dut.o.ready, 0)
        ctx.set(dut.i.valid, 1)
        for k in range(4):
            ctx.set(dut.i.payload, 10 + k)
            seen.append(handshake(ctx, dut))
            await ctx.tick()

    simulate(dut, testbench)
    # 10 goes to the output entry, 11 to the skid entry; then ready is low and 12 waits.
    assert seen == [(1, 0, 0), (1, 1, 10), (0, 1, 10), (0, 1, 10)]


@pytest.mark.parametrize("seed", range(3))
def test_next_values_are_the_next_cycle_handshake(seed):
    # valid_next/payload_next/ready_next feed a register one clock ahead (the beat enable):
    # under random traffic they must equal what o.valid, o.payload and i.ready show next cycle.
    dut = SkidBuffer(8)
    rng = random.Random(seed)
    mismatches, checked = [], 0

    async def testbench(ctx):
        nonlocal checked
        predicted = None
        for cycle in range(400):
            ctx.set(dut.i.valid, rng.random() < 0.6)
            ctx.set(dut.i.payload, rng.randrange(256))
            ctx.set(dut.o.ready, rng.random() < 0.5)
            now = (ctx.get(dut.o.valid), ctx.get(dut.o.payload), ctx.get(dut.i.ready))
            if predicted is not None:
                checked += 1
                if predicted != now:
                    mismatches.append((cycle, predicted, now))
            predicted = (ctx.get(dut.valid_next), ctx.get(dut.payload_next), ctx.get(dut.ready_next))
            await ctx.tick()

    simulate(dut, testbench)
    assert checked == 399 and mismatches == []
