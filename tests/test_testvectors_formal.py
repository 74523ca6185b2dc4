"""testvectors.formal: the stream properties hold for both pipelines' AXI tops, and the check
fails on designs broken on purpose (each flaw caught by the property it breaks)."""

import pytest
from amaranth.hdl import Module, Signal
from amaranth.lib import wiring

import pipelines
from hdl import PixelEMD
from hdl.axis_top import AXISTop
from testvectors import formal

W, H = 3, 2


def config_of(name):
    """Default configs; the pixelEMD with neighbourhood 8, whose output frame t comes in frame
    cycle t (26 holds it back one frame cycle, twice the depth to the first output)."""
    config = pipelines.get(name).config_class.default()
    return config.replace_params(neighborhood=8) if name == pipelines.PIXEL_EMD.name else config


@pytest.mark.slow   # 20-60 s of proof each
@pytest.mark.parametrize("name", [pipelines.PIXEL_EMD.name, pipelines.ESTMD.name])
def test_properties_hold_through_the_first_output_frame(name):
    config = config_of(name)
    top = formal.formal_top(name, config, W, H)
    core, prefix = formal.pipeline_core(top)
    assert prefix == "top.core"
    depth = core.period + 8     # the first frame cycle and the whole first output frame (no stalls)
    r = formal.prove(name, config, W, H, depth, top=top)
    assert r.passed, r
    assert (r.failed, r.comb_paths, r.depth, r.frame_cycles) == ([], [], depth, core.period)


class Mutant(wiring.Component):
    """A pipeline core with one flaw at its output (the tests' broken designs)."""

    def __init__(self, core, flaw):
        self.core, self.flaw = core, flaw
        super().__init__(dict(core.signature.members.items()))

    def elaborate(self, platform):
        m = Module()
        m.submodules.core = core = self.core
        wiring.connect(m, wiring.flipped(self.i), core.i)
        o, c = self.o, core.o
        m.d.comb += [o.valid.eq(c.valid), o.payload.eq(c.payload), c.ready.eq(o.ready),
                     self.status.eq(core.status), self.overflow.eq(core.overflow)]
        ticks = Signal(8)
        m.d.sync += ticks.eq(ticks + 1)
        if self.flaw == "tlast":            # tlast never sent
            m.d.comb += o.payload.eol.eq(0)
        elif self.flaw == "tdata":          # the word changes while the sink stalls it
            m.d.comb += o.payload.data.eq(c.payload.data.as_value() ^ ticks)
        elif self.flaw == "comb":           # tvalid waits for tready: a combinational path
            m.d.comb += o.valid.eq(c.valid & o.ready)
        elif self.flaw == "sticky":         # status bits blink
            m.d.comb += self.status.eq(core.status.as_value() & ticks[0].replicate(5))
        return m


def mutant_top(flaw):
    # Combinational square roots: a 37-cycle frame cycle at 3x2, so the first output comes early.
    core = PixelEMD(config_of(pipelines.PIXEL_EMD.name), W, H, steps_per_stage=None)
    return AXISTop(Mutant(core, flaw)), core.period


@pytest.mark.parametrize("flaw, caught", [("tlast", ["framing"]), ("tdata", ["handshake"]),
                                          ("sticky", ["sticky"]), ("comb", ["registered"])])
def test_a_broken_design_fails_the_property_it_breaks(flaw, caught):
    top, period = mutant_top(flaw)
    depth = {"tlast": period + 8, "tdata": period + 8, "sticky": 12, "comb": 6}[flaw]
    r = formal.prove(pipelines.PIXEL_EMD.name, None, W, H, depth, top=top)
    assert not r.passed
    assert r.failed == caught
    if flaw == "comb":      # the stream itself stays correct: only the structural check fails
        assert r.comb_paths == ["m_axis_tvalid"] and r.step is None
    else:
        assert r.comb_paths == [] and r.step is not None and r.step < depth


def test_depth_is_checked():
    with pytest.raises(ValueError, match="depth"):
        formal.prove(pipelines.PIXEL_EMD.name, None, W, H, 1)
