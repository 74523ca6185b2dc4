"""Tests of fpga.register_replication: copies of a high-fanout flip-flop share its loads.

A small design with a registered enable (as the streaming designs' beat enable) driving the
clock enables of 24 data registers is synthesised with ``synth_ecp5`` (as :mod:`fpga.synth`
runs it), replicated at a small ``max_fanout``, and checked structurally (how many copies, at
most ``max_fanout`` loads each, every copy a twin of the original) and functionally: the
netlist simulator of ``tests/ecp5_cells.py`` runs the netlist before and after under the same
random stimulus, and the outputs agree on every cycle. The same for
:func:`~fpga.register_replication.split_shared_registers` on two twin units fed the same
inputs, whose flag flip-flop Yosys merges.
"""

import copy

import numpy as np
import pytest
from amaranth.back import verilog
from amaranth.hdl import Cat, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from fpga.register_replication import replicate_registers, split_shared_registers

from .ecp5_cells import NetlistSim
from .test_fpga_register_packing import cells, loads, synthesize

N, BITS = 24, 2
ACC = 6     # accumulator bits of the twin test



def _assert_same_every_cycle(netlist, after, seed):
    """The netlists before and after a pass give the same outputs on 200 random cycles (resets,
    enables and data), and ``q`` takes more than 10 values (the registers really load)."""
    rng = np.random.default_rng(seed)
    frames = [{"rst": int(t == 0 or rng.random() < 0.03), "a": int(rng.integers(2)), "b": int(rng.integers(2)),
               "d": int(rng.integers(1 << (N * BITS)))} for t in range(200)]
    before_sim, after_sim = NetlistSim(netlist), NetlistSim(after)
    outs = [(before_sim.step(x), after_sim.step(x)) for x in frames]
    assert all(b == a for b, a in outs)
    assert len({b["q"] for b, _ in outs}) > 10


def _enabled_registers(m, en, d, q):
    """``N`` registers of ``BITS`` bits loading slices of ``d`` when ``en``, out on ``q``: the
    wide fan-out of ``en`` that the pass replicates."""
    regs = []
    for k in range(N):
        r = Signal(BITS, name=f"r{k}")
        with m.If(en):
            m.d.sync += r.eq(d[k * BITS:(k + 1) * BITS])
        regs.append(r)
    m.d.comb += q.eq(Cat(*regs))

class Enabled(wiring.Component):
    """``en = a & b`` registered; ``N`` registers of ``BITS`` bits load their slice of ``d`` on it.

    With ``feedback``, the enable's next value depends on itself (as ``step`` does):
    ``en = a & ~en | b & en``."""

    def __init__(self, feedback=False):
        self.feedback = feedback
        super().__init__({"a": In(1), "b": In(1), "d": In(N * BITS), "q": Out(N * BITS)})

    def elaborate(self, platform):
        m = Module()
        en = Signal()
        m.d.sync += en.eq(self.a & ~en | self.b & en if self.feedback else self.a & self.b)
        _enabled_registers(m, en, self.d, self.q)
        return m


@pytest.fixture(scope="module")
def netlist():
    return synthesize(verilog.convert(Enabled(), name="top"))


def _enable_flop(netlist):
    """The flip-flop that drives the most clock-enable pins."""
    ff = cells(netlist, "TRELLIS_FF")
    use = loads(netlist)
    return max(ff, key=lambda n: sum(pin == "CE" for _, pin in use.get(ff[n]["connections"]["Q"][0], [])))


def test_copies_share_the_loads(netlist):
    name = _enable_flop(netlist)
    q = cells(netlist, "TRELLIS_FF")[name]["connections"]["Q"][0]
    fanout = len(loads(netlist)[q])
    assert fanout == N * BITS                  # one clock-enable pin per flip-flop
    after = copy.deepcopy(netlist)
    counts = replicate_registers(after, max_fanout=4)
    groups = -(-fanout // 4)
    assert counts["copies"] >= groups - 1 and counts["registers"] >= 1
    ff = cells(after, "TRELLIS_FF")
    twins = [n for n in ff if n == name or n.startswith(f"{name}$copy")]
    assert len(twins) == groups
    use = loads(after)
    original = cells(netlist, "TRELLIS_FF")[name]
    for n in twins:
        c = ff[n]
        assert c["parameters"] == original["parameters"]
        assert {p: b for p, b in c["connections"].items() if p != "Q"} == \
            {p: b for p, b in original["connections"].items() if p != "Q"}
        assert 1 <= len(use[c["connections"]["Q"][0]]) <= 4
    assert sum(len(use[ff[n]["connections"]["Q"][0]]) for n in twins) == fanout
    # Nothing else changed: the netlist has exactly the copies more.
    assert len(after["modules"]["top"]["cells"]) == len(netlist["modules"]["top"]["cells"]) + counts["copies"]


def test_same_outputs_every_cycle(netlist):
    after = copy.deepcopy(netlist)
    assert replicate_registers(after, max_fanout=3)["copies"] > 0
    rng = np.random.default_rng(5)
    frames = [{"rst": int(t == 0 or rng.random() < 0.03), "a": int(rng.integers(2)), "b": int(rng.integers(2)),
               "d": int(rng.integers(1 << (N * BITS)))} for t in range(200)]
    before_sim, after_sim = NetlistSim(netlist), NetlistSim(after)
    outs = [(before_sim.step(x), after_sim.step(x)) for x in frames]
    assert all(b == a for b, a in outs)
    assert len({b["q"] for b, _ in outs}) > 10              # the registers did load


def test_small_fanout_is_left_alone(netlist):
    after = copy.deepcopy(netlist)
    assert replicate_registers(after) == {"registers": 0, "copies": 0, "source_copies": 0}
    assert after == netlist
    with pytest.raises(ValueError, match="max_fanout"):
        replicate_registers(after, max_fanout=0)


def test_next_state_logic_gets_the_original():
    # The loads inside the enable's own next-state logic stay on the original flip-flop, alone;
    # the clock enables are dealt out among the copies as before, and the outputs are the same.
    netlist = synthesize(verilog.convert(Enabled(feedback=True), name="top"))
    name = _enable_flop(netlist)
    ff = cells(netlist, "TRELLIS_FF")[name]
    q = ff["connections"]["Q"][0]
    use = loads(netlist)
    feedback = {c for c, pin in use[q] if pin != "CE"}
    assert feedback and all(netlist["modules"]["top"]["cells"][c]["type"] != "TRELLIS_FF" for c in feedback)
    after = copy.deepcopy(netlist)
    counts = replicate_registers(after, max_fanout=4)
    assert counts["copies"] == -(-N * BITS // 4)          # the CE groups, all on copies
    use_after = loads(after)
    assert {c for c, _ in use_after[q]} == feedback
    _assert_same_every_cycle(netlist, after, seed=7)


class Sourced(wiring.Component):
    """An enable whose next value reads a state flip-flop ``s`` that also has other loads (as
    ``step`` reads the output register's slice): ``en = s & a | en & ~b``, ``s = s ^ a``, and a
    register ``t`` accumulating ``s`` (an output); ``N`` registers load ``d`` on ``en``."""

    def __init__(self):
        super().__init__({"a": In(1), "b": In(1), "d": In(N * BITS), "q": Out(N * BITS), "t": Out(1)})

    def elaborate(self, platform):
        m = Module()
        en, s = Signal(name="en"), Signal(name="s")
        m.d.sync += [en.eq(s & self.a | en & ~self.b), s.eq(s ^ self.a), self.t.eq(self.t ^ s)]
        _enabled_registers(m, en, self.d, self.q)
        return m


def test_next_state_sources_get_a_copy_for_the_cone():
    # `s` feeds the enable's next-state LUT and two others: after the pass a copy of `s` (same
    # D, clock, enable, reset) drives the enable's next-state logic alone and the original keeps
    # the rest; the outputs are the same on every cycle. Without `sources` there is no copy.
    netlist = synthesize(verilog.convert(Sourced(), name="top"))
    module = netlist["modules"]["top"]
    ff = cells(netlist, "TRELLIS_FF")
    name = _enable_flop(netlist)
    s_bit = module["netnames"]["s"]["bits"][0]
    s_name = next(n for n, c in ff.items() if c["connections"]["Q"] == [s_bit])
    use = loads(netlist)
    en_q = ff[name]["connections"]["Q"][0]
    cone = {c for c, pin in use[en_q] if pin != "CE"} & {c for c, _ in use[s_bit]}
    assert cone and len({c for c, _ in use[s_bit]}) > len(cone)     # `s` has loads outside the cone
    plain = copy.deepcopy(netlist)
    assert replicate_registers(plain, max_fanout=4, sources=False)["source_copies"] == 0
    after = copy.deepcopy(netlist)
    counts = replicate_registers(after, max_fanout=4, sources=True)
    assert counts["source_copies"] == 1
    assert len(after["modules"]["top"]["cells"]) == len(module["cells"]) + counts["copies"] + 1
    ff_after = cells(after, "TRELLIS_FF")
    twin = f"{s_name}$cone_{name}"
    assert {p: b for p, b in ff_after[twin]["connections"].items() if p != "Q"} == \
        {p: b for p, b in ff[s_name]["connections"].items() if p != "Q"}
    assert ff_after[twin]["parameters"] == ff[s_name]["parameters"]
    use_after = loads(after)
    assert {c for c, _ in use_after[ff_after[twin]["connections"]["Q"][0]]} == cone
    assert {c for c, _ in use_after[s_bit]} == {c for c, _ in use[s_bit]} - cone
    rng = np.random.default_rng(13)
    frames = [{"rst": int(t == 0 or rng.random() < 0.03), "a": int(rng.integers(2)), "b": int(rng.integers(2)),
               "d": int(rng.integers(1 << (N * BITS)))} for t in range(300)]
    before_sim, after_sim = NetlistSim(netlist), NetlistSim(after)
    outs = [(before_sim.step(x), after_sim.step(x)) for x in frames]
    assert all(b == a for b, a in outs)
    assert len({b["q"] for b, _ in outs}) > 10 and len({b["t"] for b, _ in outs}) == 2


class Twin(wiring.Component):
    """A registered flag ``ok = (x == 3)`` (the same in both twins) choosing what a register
    ``r`` takes, ``d`` or ``~d``, and an accumulator ``q`` of ``r``."""

    def __init__(self):
        super().__init__({"x": In(2), "d": In(BITS), "q": Out(ACC)})

    def elaborate(self, platform):
        m = Module()
        ok, r = Signal(name="ok"), Signal(BITS, name="r")
        m.d.sync += [ok.eq(self.x == 3), r.eq(Mux(ok, self.d, ~self.d)), self.q.eq(self.q + r)]
        return m


class Twins(wiring.Component):
    """Two :class:`Twin` on one ``x``, each with its own ``d``."""

    def __init__(self):
        super().__init__({"x": In(2), "d": In(2 * BITS), "q": Out(2 * ACC)})

    def elaborate(self, platform):
        m = Module()
        for k, side in enumerate(("on", "off")):
            m.submodules[side] = t = Twin()
            m.d.comb += [t.x.eq(self.x), t.d.eq(self.d[k * BITS:(k + 1) * BITS]),
                         self.q[k * ACC:(k + 1) * ACC].eq(t.q)]
        return m


def test_merged_twin_flag_is_split_per_instance():
    netlist = synthesize(verilog.convert(Twins(), name="top"))
    module = netlist["modules"]["top"]
    names = {n for n, net in module["netnames"].items() if n.endswith(".ok")}
    assert names == {"on.ok", "off.ok"}
    ok_bits = {b for n in names for b in module["netnames"][n]["bits"]}
    assert len(ok_bits) == 1                              # Yosys merged the two flags
    ok = ok_bits.pop()
    owner = next(n for n, c in cells(netlist, "TRELLIS_FF").items() if c["connections"]["Q"] == [ok])
    after = copy.deepcopy(netlist)
    assert split_shared_registers(after) == {"registers": 1, "copies": 1}
    ff = cells(after, "TRELLIS_FF")
    twins = [n for n in ff if n == owner or n.startswith(f"{owner}$split_")]
    assert len(twins) == 2
    use = loads(after)
    for n in twins:
        heads = {c.split(".", 1)[0] for c, _ in use[ff[n]["connections"]["Q"][0]]}
        assert len(heads) == 1                            # each copy loads one instance only
        assert {p: b for p, b in ff[n]["connections"].items() if p != "Q"} == \
            {p: b for p, b in ff[owner]["connections"].items() if p != "Q"}
    assert len(module["cells"]) + 1 == len(after["modules"]["top"]["cells"])
    rng = np.random.default_rng(11)
    frames = [{"rst": int(t == 0 or rng.random() < 0.03), "x": int(rng.integers(4)),
               "d": int(rng.integers(1 << (2 * BITS)))} for t in range(200)]
    before_sim, after_sim = NetlistSim(netlist), NetlistSim(after)
    outs = [(before_sim.step(x), after_sim.step(x)) for x in frames]
    assert all(b == a for b, a in outs)
    assert len({b["q"] for b, _ in outs}) > 4
    # A netlist without merged twins is left alone.
    plain = synthesize(verilog.convert(Enabled(), name="top"))
    again = copy.deepcopy(plain)
    assert split_shared_registers(again) == {"registers": 0, "copies": 0} and again == plain


class TwoControls(wiring.Component):
    """The enable of :class:`Enabled` (with feedback), the clock enable of ``N`` registers, and
    a second control register computed from it, ``rew = en & b | rew & ~a`` (as the frame
    controller's ``rewind`` from ``step``), the clock enable of ``rew_regs`` registers."""

    def __init__(self, rew_regs):
        self.rew_regs = rew_regs
        super().__init__({"a": In(1), "b": In(1), "d": In(N * BITS), "q": Out((N + rew_regs) * BITS)})

    def elaborate(self, platform):
        m = Module()
        en, rew = Signal(name="en"), Signal(name="rew")
        m.d.sync += [en.eq(self.a & ~en | self.b & en), rew.eq(en & self.b | rew & ~self.a)]
        regs = []
        for ctl, n in ((en, N), (rew, self.rew_regs)):
            for k in range(n):
                r = Signal(BITS, name=f"r_{ctl.name}{k}")
                with m.If(ctl):
                    m.d.sync += r.eq(self.d[k * BITS:(k + 1) * BITS])
                regs.append(r)
        m.d.comb += self.q.eq(Cat(*regs))
        return m


@pytest.mark.parametrize("rew_regs", [N, 1])
def test_next_state_logic_of_the_instance_gets_the_original(rew_regs):
    # `en`'s loads in `rew`'s next-state logic (a flip-flop of the same instance, replicated too
    # or not) stay on the original `en`, with those of its own; the outputs are the same.
    netlist = synthesize(verilog.convert(TwoControls(rew_regs), name="top"))
    ff = cells(netlist, "TRELLIS_FF")
    use = loads(netlist)
    ce_loads = {n: sum(pin == "CE" for _, pin in use.get(ff[n]["connections"]["Q"][0], [])) for n in ff}
    controls = sorted(ff, key=lambda n: -ce_loads[n])[:2]
    assert ce_loads[controls[0]] >= N and ce_loads[controls[1]] >= rew_regs * BITS
    qs = {n: ff[n]["connections"]["Q"][0] for n in controls}
    logic = {n: {c for c, pin in use[qs[n]] if pin != "CE"} for n in controls}
    en = max(controls, key=lambda n: len(logic[n]))    # `en` feeds both next-state functions
    assert logic[en]
    after = copy.deepcopy(netlist)
    counts = replicate_registers(after, max_fanout=4)
    assert counts["registers"] == (2 if rew_regs * BITS > 4 else 1)
    assert {c for c, _ in loads(after)[qs[en]]} == logic[en]
    _assert_same_every_cycle(netlist, after, seed=11)
