"""``AXISTop``: a stream design wrapped with AXI4-Stream port names, for the Verilog export.

The designs (:class:`hdl.PixelEMD`, :class:`hdl.ESTMD`) have an input stream ``i`` and an output
stream ``o`` whose payloads are ``{data, sof, eol}`` (:mod:`hdl.stream`). This wrapper only
renames them; it adds no logic and no latency::

    aclk, aresetn           clock; active-low reset, sampled on the clock edge (synchronous)
    s_axis_tdata            i.payload.data (8-bit pixel), zero-padded to a multiple of 8 bits
    s_axis_tuser            i.payload.sof  (start of frame, AXI4-Stream video)
    s_axis_tlast            i.payload.eol  (end of line)
    s_axis_tvalid/tready    i.valid / i.ready
    m_axis_tdata            o.payload.data (the result struct, first field in the low bits),
                            zero-padded to a multiple of 8 bits
    m_axis_tuser/tlast      o.payload.sof / o.payload.eol
    m_axis_tvalid/tready    o.valid / o.ready
    status                  the design's sticky framing-error bits
    overflow                the design's sticky overflow bits (when it has them)
    <store>_read_addr, <store>_read_en, <store>_read_data, <store>_write_addr,
    <store>_write_data, <store>_write_en
                            only for a design built with ``external_stores=True``: each frame-store
                            port (:class:`hdl.frame_store.FrameStorePort`, its timing contract
                            there) with the members' names after the store's

Every member is a plain signal, so ``amaranth.back.verilog.convert(AXISTop(dut), name=...)``
gives Verilog ports with exactly these names. The clock and reset are ports of the wrapper (not
Amaranth's implicit ``clk``/``rst``): the ``sync`` domain of the design is defined here and
driven from ``aclk`` and ``~aresetn``.
"""

from amaranth.hdl import ClockDomain, ClockSignal, Module, ResetSignal, Shape, Value
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .frame_store import FrameStorePort

__all__ = ["AXISTop", "axis_width"]


def axis_width(bits):
    """``bits`` rounded up to a whole number of bytes (AXI4-Stream ``tdata`` widths)."""
    return max(8, -(-bits // 8) * 8)


class AXISTop(wiring.Component):
    """AXI4-Stream-named wrapper of a design with ``i``/``o`` frame streams (module docstring).

    Parameters
    ----------
    core : wiring.Component
        The design; members ``i`` (In stream), ``o`` (Out stream), ``status`` and optionally
        ``overflow``, clocked by the ``sync`` domain.
    """

    def __init__(self, core):
        self.core = core
        self.in_bits = Shape.cast(core.i.payload.data.shape()).width
        self.out_bits = Shape.cast(core.o.payload.data.shape()).width
        self.tdata_in, self.tdata_out = axis_width(self.in_bits), axis_width(self.out_bits)
        self.has_overflow = hasattr(core, "overflow")
        members = {
            "aclk": In(1), "aresetn": In(1),
            "s_axis_tdata": In(self.tdata_in), "s_axis_tuser": In(1), "s_axis_tlast": In(1),
            "s_axis_tvalid": In(1), "s_axis_tready": Out(1),
            "m_axis_tdata": Out(self.tdata_out), "m_axis_tuser": Out(1), "m_axis_tlast": Out(1),
            "m_axis_tvalid": Out(1), "m_axis_tready": In(1),
            "status": Out(Shape.cast(core.status.shape()).width),
        }
        if self.has_overflow:
            members["overflow"] = Out(Shape.cast(core.overflow.shape()).width)
        # External frame stores: the port members flattened to plain signals, same directions.
        self.stores = {name: member.signature for name, member in core.signature.members.items()
                       if not member.is_port and isinstance(member.signature, FrameStorePort)}
        for name, sig in self.stores.items():
            for field, m in sig.members.items():
                members[f"{name}_{field}"] = (Out if m.flow == Out else In)(Shape.cast(m.shape).width)
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()
        m.domains.sync = ClockDomain("sync")
        m.d.comb += [ClockSignal("sync").eq(self.aclk), ResetSignal("sync").eq(~self.aresetn)]
        m.submodules.core = core = self.core
        m.d.comb += [
            core.i.payload.data.eq(self.s_axis_tdata[:self.in_bits]),
            core.i.payload.sof.eq(self.s_axis_tuser),
            core.i.payload.eol.eq(self.s_axis_tlast),
            core.i.valid.eq(self.s_axis_tvalid),
            self.s_axis_tready.eq(core.i.ready),
            self.m_axis_tdata.eq(core.o.payload.data.as_value()),  # zero-extended to tdata_out
            self.m_axis_tuser.eq(core.o.payload.sof),
            self.m_axis_tlast.eq(core.o.payload.eol),
            self.m_axis_tvalid.eq(core.o.valid),
            core.o.ready.eq(self.m_axis_tready),
            self.status.eq(core.status.as_value()),
        ]
        if self.has_overflow:
            m.d.comb += self.overflow.eq(core.overflow.as_value())
        for name, sig in self.stores.items():
            port = getattr(core, name)
            for field, member in sig.members.items():
                inner, outer = getattr(port, field), getattr(self, f"{name}_{field}")
                if member.flow == Out:
                    m.d.comb += outer.eq(Value.cast(inner))
                else:
                    m.d.comb += inner.eq(outer)
        return m
