# amaranth: UnusedElaboratable=no
"""hdl.frame_store: the documented port timing (read-before-write, data held between reads)."""

import random

import pytest
from amaranth.lib import data, wiring
from amaranth.sim import Simulator

from hdl.frame_store import FrameStore, FrameStorePort


def test_port_timing_matches_the_documented_model():
    depth = 10
    store = FrameStore(6, depth)
    rng = random.Random(5)
    log = []

    async def testbench(ctx):
        p = store.port
        for _ in range(400):
            op = (rng.random() < 0.6, rng.randrange(depth), rng.random() < 0.5, rng.randrange(depth), rng.randrange(64))
            read_en, read_addr, write_en, write_addr, write_data = op
            ctx.set(p.read_en, read_en)
            ctx.set(p.read_addr, read_addr)
            ctx.set(p.write_en, write_en)
            ctx.set(p.write_addr, write_addr)
            ctx.set(p.write_data, write_data)
            log.append((op, ctx.get(p.read_data)))
            await ctx.tick()

    sim = Simulator(store)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()

    words = [0] * depth
    shown = 0
    same_edge = 0
    for (read_en, read_addr, write_en, write_addr, write_data), read_data in log:
        assert read_data == shown
        if read_en:
            shown = words[read_addr]           # sampled before this edge's write
            same_edge += write_en and write_addr == read_addr
        if write_en:
            words[write_addr] = write_data
    assert same_edge > 5   # read-before-write was exercised


def test_port_signature_and_connect():
    layout = data.StructLayout({"prev": 8, "bits": 3})
    sig = FrameStorePort(layout, 12)
    assert sig == FrameStorePort(layout, 12) and sig != FrameStorePort(layout, 13)
    assert {name for name, member in sig.members.items() if member.flow == wiring.Out} == {
        "read_addr", "read_en", "write_addr", "write_data", "write_en"}
    assert sig.members["read_data"].flow == wiring.In
    store = FrameStore(layout, 12)
    assert store.signature.members["port"].signature == sig.flip()
    with pytest.raises(ValueError, match="depth >= 2"):
        FrameStore(4, 1)
