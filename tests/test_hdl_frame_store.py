# amaranth: UnusedElaboratable=no
"""hdl.frame_store: the documented port timing (read-before-write, data held between reads)."""

import random
import re

import numpy as np

import pytest
from amaranth.back import rtlil
from amaranth.hdl import Shape, Value, signed
from amaranth.lib import data, wiring
from amaranth.sim import Simulator

from hdl.frame_store import (STORE_READ_LATENCY, BankedFrameStore, FrameStore, FrameStorePort, bank_depth,
                              memory_widths)
from hdl.line_buffer import MEMORY_WORD_BITS

from .hdl_helpers import simulate


def test_memory_widths_hand_computed():
    assert MEMORY_WORD_BITS == 18
    assert memory_widths(0) == [] and memory_widths(1) == [1] and memory_widths(18) == [18]
    assert memory_widths(24) == [18, 6] and memory_widths(50) == [18, 18, 14] and memory_widths(36) == [18, 18]
    with pytest.raises(ValueError, match=">= 0 bits"):
        memory_widths(-1)


def test_on_chip_store_memories_are_at_most_18_bits():
    # In the RTLIL: one memory per slice of the word (the ESTMD's 50-bit store), low bits first.
    text = rtlil.convert(FrameStore(50, 192), emit_src=False)
    assert re.findall(r"memory width (\d+) size (\d+) \\(\S+)", text) == [
        ("18", "192", "words"), ("18", "192", "words1"), ("14", "192", "words2")]


@pytest.mark.parametrize("shape", [6, 40, data.StructLayout({"a": 25, "b": signed(13)})])
def test_port_timing_matches_the_documented_model(shape):
    # 40 bits: three memories (18 + 18 + 4 bits), the same port and timing as one.
    depth = 10
    bits = Shape.cast(shape).width
    store = FrameStore(shape, depth)
    rng = random.Random(5)
    log = []

    async def testbench(ctx):
        p = store.port
        for _ in range(400):
            op = (rng.random() < 0.6, rng.randrange(depth), rng.random() < 0.5, rng.randrange(depth), rng.randrange(1 << bits))
            read_en, read_addr, write_en, write_addr, write_data = op
            ctx.set(p.read_en, read_en)
            ctx.set(p.read_addr, read_addr)
            ctx.set(p.write_en, write_en)
            ctx.set(p.write_addr, write_addr)
            ctx.set(Value.cast(p.write_data), write_data)
            log.append((op, ctx.get(Value.cast(p.read_data))))
            await ctx.tick()

    simulate(store, testbench)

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


class _Wiring(wiring.Component):
    """A store through the shared top-level wiring: read at ``rd``, write ``data`` at ``wr``."""

    def __init__(self, depth, external):
        self.depth, self.external = depth, external
        members = {"step": wiring.In(1), "rd_valid": wiring.In(1), "rd_pos": wiring.In(range(depth)),
                   "wr_valid": wiring.In(1), "wr_pos": wiring.In(range(depth)), "data": wiring.In(6),
                   "q": wiring.Out(6)}
        if external:
            members["store"] = wiring.Out(FrameStorePort(6, depth))
        super().__init__(members)

    def elaborate(self, platform):
        from types import SimpleNamespace

        from amaranth.hdl import Module

        from hdl.frame_store import frame_store, read_at, write_at
        m = Module()
        port = frame_store(m, "store", 6, self.depth, self.store if self.external else None, step=self.step)
        read_at(m, port, self.step, SimpleNamespace(valid=self.rd_valid, pos=self.rd_pos))
        write_at(m, port, self.step, SimpleNamespace(valid=self.wr_valid, pos=self.wr_pos), self.data)
        m.d.comb += self.q.eq(port.read_data)
        if self.external:   # a clock domain to simulate in (no memory here)
            from amaranth.hdl import Signal
            tick = Signal()
            m.d.sync += tick.eq(~tick)
        return m


@pytest.mark.parametrize("external", [False, True])
def test_shared_wiring_drives_addresses_and_enables_only_on_valid_beats(external):
    depth = 8
    dut = _Wiring(depth, external)
    rng = random.Random(3)
    log = []

    async def testbench(ctx):
        for _ in range(300):
            op = [rng.random() < 0.7, rng.random() < 0.7, rng.randrange(depth), rng.random() < 0.7,
                  rng.randrange(depth), rng.randrange(64)]
            for sig, v in zip((dut.step, dut.rd_valid, dut.rd_pos, dut.wr_valid, dut.wr_pos, dut.data), op):
                ctx.set(sig, v)
            ports = None
            if external:
                s = dut.store
                ports = tuple(ctx.get(x) for x in (s.read_addr, s.read_en, s.write_addr, s.write_en, s.write_data))
            log.append((op, ports, ctx.get(dut.q)))
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()

    if external:   # the address is 0 off a valid position; the enables need a beat too
        for (step, rv, rp, wv, wp, d), ports, q in log:
            assert ports == (rp if rv else 0, int(step and rv), wp if wv else 0, int(step and wv), d)
        return
    model = _BeatModel(depth)
    for (step, rv, rp, wv, wp, d), _, q in log:
        assert q == model.out
        model.edge(step, step and rv, rp, step and wv, wp, d)
    assert any(model.words)


class _BeatModel:
    """The pipeline's side of an on-chip store (:class:`BankedFrameStore`), clock by clock: the
    word read on a beat shows ``STORE_READ_LATENCY`` beats later; a write lands one clock after
    its edge (a read on that next edge still sees the old word)."""

    def __init__(self, depth):
        self.words, self.pending = [0] * depth, None
        self.mem = 0                               # the block's read data
        self.regs = [0] * (STORE_READ_LATENCY - 1)   # the bank register, the select register

    @property
    def out(self):
        return self.regs[-1]

    def edge(self, en, read_en, read_addr, write_en, write_addr, data):
        if en:
            self.regs = [self.mem] + self.regs[:-1]
        if read_en:
            self.mem = self.words[read_addr]
        if self.pending is not None:
            self.words[self.pending[0]] = self.pending[1]
        self.pending = (write_addr, data) if write_en else None


@pytest.mark.parametrize("shape, depth, bank_words, banked", [
    (6, 10, 4, True),                                              # three banks, the last of 2 words
    (40, 19, 8, True),                                             # three memories (18 + 18 + 4) of three banks
    (data.StructLayout({"a": 5, "b": signed(4)}), 12, None, True),   # one bank (bank_depth(9): 2048 words)
    (40, 19, None, False),                                         # unbanked: one 40-bit memory, the same beats
    (6, 10, None, False),
])
def test_banked_store_is_the_port_with_its_read_latency_in_beats(shape, depth, bank_words, banked):
    bits = Shape.cast(shape).width
    store = BankedFrameStore(shape, depth, bank_words=bank_words, banked=banked)
    rng = random.Random(7)
    log = []

    async def testbench(ctx):
        p = store.port
        for _ in range(600):
            en = rng.random() < 0.7
            op = (en, en and rng.random() < 0.8, rng.randrange(depth), en and rng.random() < 0.6,
                  rng.randrange(depth), rng.randrange(1 << bits))
            for sig, v in zip((store.en, p.read_en, p.read_addr, p.write_en, p.write_addr, Value.cast(p.write_data)), op):
                ctx.set(sig, v)
            log.append((op, ctx.get(Value.cast(p.read_data))))
            await ctx.tick()

    simulate(store, testbench)

    model = _BeatModel(depth)
    for op, read_data in log:
        assert read_data == model.out
        model.edge(*op)
    assert len({w for w in model.words}) > 3


def test_banks_hand_computed():
    # One column of blocks per bank: the DP16KD aspect with the fewest blocks per word.
    assert [bank_depth(b) for b in (1, 2, 4, 9, 10, 11, 18)] == [16384, 16384, 16384, 2048, 16384, 16384, 2048]
    store = BankedFrameStore(11, 480 * 270)
    assert store.banks(11) == (16384, 8)            # 7 full banks and one of 14912 words
    text = rtlil.convert(BankedFrameStore(6, 10, bank_words=4), emit_src=False)
    assert sorted(re.findall(r"memory width (\d+) size (\d+) \\(\S+)", text)) == [
        ("6", "2", "words_2"), ("6", "4", "words_0"), ("6", "4", "words_1")]
    with pytest.raises(ValueError, match="power of two"):
        BankedFrameStore(6, 10, bank_words=3)


def test_unbanked_store_is_one_memory_of_the_whole_word():
    # The co-simulation's store (banked=False): the ESTMD's 50-bit store at 480x270 is one memory
    # of 129600 words, where the banked one has 64 + 64 + 8 banks.
    store = BankedFrameStore(50, 480 * 270, banked=False)
    assert store.memory_widths() == [50] and store.banks(50) == (480 * 270, 1)
    text = rtlil.convert(BankedFrameStore(50, 19, banked=False), emit_src=False)
    assert re.findall(r"memory width (\d+) size (\d+) \\(\S+)", text) == [("50", "19", "words_0")]
    assert len(BankedFrameStore(50, 480 * 270).memory_widths()) == 3
    with pytest.raises(ValueError, match="banked"):
        BankedFrameStore(6, 10, bank_words=4, banked=False)


@pytest.mark.parametrize("pipeline", ["pixel-emd", "estmd"])
def test_unbanked_and_banked_designs_give_the_same_outputs(pipeline, monkeypatch):
    # The whole design in the simulator (random gaps and back-pressure): banks of 16 words, so
    # every store of the 12x10 frame has 8 banks (the last of 8 words), against one memory per
    # store (dut_cosim.v's design); the same beats out, and those of the integer model.
    import fixedpoint
    from hdl import frame_store
    from hdl.simulate import run_estmd, run_pixel_emd
    from testvectors import stimuli

    monkeypatch.setattr(frame_store, "bank_depth", lambda bits: 16)
    frames = stimuli.make("small_target", T=4, H=10, W=12, seed=3).frames
    runs = {}
    for banked in (True, False):
        if pipeline == "estmd":
            config = fixedpoint.ESTMDConfig.default()
            runs[banked] = run_estmd(config, frames, stall=0.3, seed=5, debug=True, banked_stores=banked)
        else:
            config = fixedpoint.PixelEMDConfig.default()
            runs[banked] = run_pixel_emd(config, frames, stall=0.3, seed=5, banked_stores=banked)
    assert frame_store.BankedFrameStore(9, 120).banks(9) == (16, 8)   # the banks really are there
    banked, unbanked = runs[True], runs[False]
    assert banked.arrays.keys() == unbanked.arrays.keys() and banked.incomplete == unbanked.incomplete == 0
    for name in banked.arrays:
        assert np.array_equal(banked.arrays[name], unbanked.arrays[name]), name
    assert (banked.cycles, banked.status, banked.overflow) == (unbanked.cycles, unbanked.status, unbanked.overflow)
    assert sum(int(np.count_nonzero(a)) for a in unbanked.arrays.values()) > 50   # not trivially zero


def test_bank_select_is_a_registered_one_hot_word():
    # The 8-bank store's select: one register bit per bank (an AND-OR of independent registers
    # in front of the word register), not a 3-bit binary index into a multiplexer tree.
    text = rtlil.convert(BankedFrameStore(6, 30, bank_words=4), emit_src=False)
    assert re.findall(r"wire width (\d+) \\(bank0_(?:read|q))\b", text) == [("8", "bank0_read"), ("8", "bank0_q")]
