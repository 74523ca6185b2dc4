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

from fpga.register_replication import FANOUT_TREE, replicate_registers, split_shared_registers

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


def assert_same_every_cycle(netlist, after, seed):
    """Both netlists simulated on 200 random cycles (random resets): the same outputs."""
    rng = np.random.default_rng(seed)
    frames = [{"rst": int(t == 0 or rng.random() < 0.03), "a": int(rng.integers(2)), "b": int(rng.integers(2)),
               "d": int(rng.integers(1 << (N * BITS)))} for t in range(200)]
    before_sim, after_sim = NetlistSim(netlist), NetlistSim(after)
    outs = [(before_sim.step(x), after_sim.step(x)) for x in frames]
    assert all(b == a for b, a in outs)
    assert len({b["q"] for b, _ in outs}) > 10              # the registers did load


def test_same_outputs_every_cycle(netlist):
    after = copy.deepcopy(netlist)
    assert replicate_registers(after, max_fanout=3)["copies"] > 0
    assert_same_every_cycle(netlist, after, seed=5)


def test_small_fanout_is_left_alone(netlist):
    after = copy.deepcopy(netlist)
    assert replicate_registers(after) == {"registers": 0, "copies": 0, "tree_registers": 0, "tree_copies": 0}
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


class Tree(wiring.Component):
    """The beat enable as the frame controller builds it (hdl.framing): the early enable
    ``early = a & ~early | b & early`` (its next value depends on itself), and ``en``, ``early``
    one clock later with no logic in front of it, the clock enable of ``N`` registers."""

    def __init__(self):
        super().__init__({"a": In(1), "b": In(1), "d": In(N * BITS), "q": Out(N * BITS)})

    def elaborate(self, platform):
        m = Module()
        early, en = Signal(name="early"), Signal(name="en")
        m.d.sync += [early.eq(self.a & ~early | self.b & early), en.eq(early)]
        _enabled_registers(m, en, self.d, self.q)
        return m


def test_two_level_tree_copies_are_plain_registers_of_the_early_enable():
    # The pass makes the second level of the tree: every copy of `en` is a register whose D is
    # the early enable's flip-flop (no logic between), the early enable is left alone (few
    # loads), and the outputs are the same on every cycle.
    netlist = synthesize(verilog.convert(Tree(), name="top"))
    module = netlist["modules"]["top"]
    ff = cells(netlist, "TRELLIS_FF")
    name = _enable_flop(netlist)
    early_bit = module["netnames"]["early"]["bits"][0]
    early = next(n for n, c in ff.items() if c["connections"]["Q"] == [early_bit])
    assert ff[name]["connections"]["DI"] == [early_bit]
    after = copy.deepcopy(netlist)
    counts = replicate_registers(after, max_fanout=4)
    assert counts == {"registers": 1, "copies": -(-N * BITS // 4) - 1, "tree_registers": 0, "tree_copies": 0}
    ff_after = cells(after, "TRELLIS_FF")
    copies = [n for n in ff_after if n.startswith(f"{name}$copy")]
    assert len(copies) == counts["copies"]
    assert all(ff_after[n]["connections"]["DI"] == [early_bit] for n in copies)
    assert ff_after[early] == ff[early]
    use_after = loads(after)
    assert all(len(use_after[ff_after[n]["connections"]["Q"][0]]) <= 4 for n in copies + [name])
    _assert_same_every_cycle(netlist, after, seed=17)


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


class Stage(wiring.Component):
    """A stage of ``N // 4`` registers of ``BITS`` bits loading slices of ``d`` when ``en`` (a
    plain clock enable), and an accumulator that adds ``d`` when ``en & x`` (``en`` into a LUT)."""

    def __init__(self):
        super().__init__({"en": In(1), "x": In(1), "d": In(N // 4 * BITS), "q": Out(N // 4 * BITS + ACC)})

    def elaborate(self, platform):
        m = Module()
        acc = Signal(ACC, name="acc")
        regs = []
        for k in range(N // 4):
            r = Signal(BITS, name=f"r{k}")
            with m.If(self.en):
                m.d.sync += r.eq(self.d[k * BITS:(k + 1) * BITS])
            regs.append(r)
        with m.If(self.en & self.x):
            m.d.sync += acc.eq(acc + self.d)
        m.d.comb += self.q.eq(Cat(*regs, acc))
        return m


class MarkedTree(wiring.Component):
    """``en``, the early enable one clock later, marked :data:`~hdl.framing.FANOUT_TREE` (as the
    frame controller's ``rewind`` and ``padded``), loaded by three :class:`Stage` instances."""

    def __init__(self):
        super().__init__({"a": In(1), "b": In(1), "d": In(N * BITS), "q": Out(3 * (N // 4 * BITS + ACC))})

    def elaborate(self, platform):
        m = Module()
        early = Signal(name="early")
        en = Signal(name="en", attrs={FANOUT_TREE: 1})
        m.d.sync += [early.eq(self.a & ~early | self.b & early), en.eq(early)]
        w = N // 4 * BITS + ACC
        for k, name in enumerate(("s0", "s1", "s2")):
            m.submodules[name] = s = Stage()
            m.d.comb += [s.en.eq(en), s.x.eq(self.d[-1 - k]), s.d.eq(self.d[k * N // 4 * BITS:(k + 1) * N // 4 * BITS]),
                         self.q[k * w:(k + 1) * w].eq(~s.q)]    # not the port: flip-flops keep the stage's names
        return m


def test_marked_tree_output_gets_a_copy_per_loading_instance():
    # Far below max_fanout, the marked flip-flop still gets a copy per stage that loads it (its
    # clock enables and the LUT of `en & x`, which counts for the stage of the register it
    # feeds); every copy drives one stage only, is a twin of the original (the same D, the
    # early enable), and the outputs are the same on every cycle.
    netlist = synthesize(verilog.convert(MarkedTree(), name="top"))
    module = netlist["modules"]["top"]
    ff = cells(netlist, "TRELLIS_FF")
    en_bit = module["netnames"]["en"]["bits"][0]
    name = next(n for n, c in ff.items() if c["connections"]["Q"] == [en_bit])
    use = loads(netlist)
    assert len(use[en_bit]) < 64
    assert {c.split(".", 1)[0] for c, _ in use[en_bit]} >= {"s0", "s1", "s2"}
    after = copy.deepcopy(netlist)
    counts = replicate_registers(after)                      # the default max_fanout
    assert counts == {"registers": 1, "copies": 2, "tree_registers": 1, "tree_copies": 2}
    ff_after = cells(after, "TRELLIS_FF")
    twins = [name] + [n for n in ff_after if n.startswith(f"{name}$copy")]
    assert len(twins) == 3
    use_after = loads(after)
    stages = []
    for n in twins:
        assert {p: b for p, b in ff_after[n]["connections"].items() if p != "Q"} == \
            {p: b for p, b in ff[name]["connections"].items() if p != "Q"}
        sinks = set()
        for c, _ in use_after[ff_after[n]["connections"]["Q"][0]]:
            if after["modules"]["top"]["cells"][c]["type"] == "TRELLIS_FF":
                sinks.add(c.split(".", 1)[0])
            else:      # a LUT: where the flip-flops it feeds are
                out = [b for p, bits in after["modules"]["top"]["cells"][c]["connections"].items()
                       if after["modules"]["top"]["cells"][c]["port_directions"][p] == "output" for b in bits]
                sinks |= {u.split(".", 1)[0] for b in out for u, _ in use_after.get(b, [])}
        stages.append(sinks)
    assert sorted(map(sorted, stages)) == [["s0"], ["s1"], ["s2"]]
    assert_same_every_cycle(netlist, after, seed=23)
    # Unmarked, the same netlist is left alone (3 x 6 clock enables and 3 LUTs: < max_fanout).
    plain = copy.deepcopy(netlist)
    for net in plain["modules"]["top"]["netnames"].values():
        net["attributes"].pop(FANOUT_TREE, None)
    assert replicate_registers(plain)["copies"] == 0
