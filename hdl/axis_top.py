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

A design with several output streams (:class:`hdl.PixelEMDAndESTMD`: members ``o_<key>``,
``status_<key>``, ``overflow_<key>``) gets one master port per stream, ``m_axis_<key>_tdata`` ...
``m_axis_<key>_tready``, and ``status_<key>`` / ``overflow_<key>`` (:attr:`AXISTop.outputs`); the
one input stream is ``s_axis_*`` as above.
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

import dataclasses

from amaranth.hdl import ClockDomain, ClockSignal, Module, ResetSignal, Shape, Value
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .frame_store import FrameStorePort

__all__ = ["AXISTop", "OutputStream", "axis_width", "output_streams"]


def axis_width(bits):
    """``bits`` rounded up to a whole number of bytes (AXI4-Stream ``tdata`` widths)."""
    return max(8, -(-bits // 8) * 8)


@dataclasses.dataclass(frozen=True)
class OutputStream:
    """One output stream of a design and its AXI names.

    ``key`` is ``""`` for a design's only stream ``o`` (ports ``m_axis_*``, ``status``,
    ``overflow``) and ``<key>`` for ``o_<key>`` (``m_axis_<key>_*``, ``status_<key>``,
    ``overflow_<key>``); ``overflow`` is None when the design has no such member.
    """

    key: str
    stream: str
    prefix: str
    status: str
    overflow: object

    @property
    def suffix(self):
        """``""`` or ``"_<key>"``: what the stream's file and signal names end with."""
        return f"_{self.key}" if self.key else ""


def output_streams(core):
    """The :class:`OutputStream` of every output stream member of ``core`` (``o`` or ``o_<key>``), in order."""
    members = core.signature.members
    out = []
    for name in members:
        if name == "o" or name.startswith("o_"):
            key = name[2:]
            sfx = f"_{key}" if key else ""
            out.append(OutputStream(key, name, f"m_axis{sfx}", f"status{sfx}",
                                    f"overflow{sfx}" if f"overflow{sfx}" in members else None))
    return out


class AXISTop(wiring.Component):
    """AXI4-Stream-named wrapper of a design with ``i``/``o`` frame streams (module docstring).

    Parameters
    ----------
    core : wiring.Component
        The design; members ``i`` (In stream), ``o`` (Out stream), ``status`` and optionally
        ``overflow`` (or several ``o_<key>``, ``status_<key>``, ``overflow_<key>``), clocked by
        the ``sync`` domain.

    Attributes
    ----------
    outputs : list of OutputStream
        The output streams (:func:`output_streams`).
    tdata_outs : dict
        ``m_axis`` prefix -> its ``tdata`` width.
    """

    def __init__(self, core):
        self.core = core
        self.in_bits = Shape.cast(core.i.payload.data.shape()).width
        self.tdata_in = axis_width(self.in_bits)
        self.outputs = output_streams(core)
        self.tdata_outs = {}
        members = {
            "aclk": In(1), "aresetn": In(1),
            "s_axis_tdata": In(self.tdata_in), "s_axis_tuser": In(1), "s_axis_tlast": In(1),
            "s_axis_tvalid": In(1), "s_axis_tready": Out(1),
        }
        for o in self.outputs:
            bits = Shape.cast(getattr(core, o.stream).payload.data.shape()).width
            self.tdata_outs[o.prefix] = tdata = axis_width(bits)
            members.update({f"{o.prefix}_tdata": Out(tdata), f"{o.prefix}_tuser": Out(1),
                            f"{o.prefix}_tlast": Out(1), f"{o.prefix}_tvalid": Out(1), f"{o.prefix}_tready": In(1),
                            o.status: Out(Shape.cast(getattr(core, o.status).shape()).width)})
            if o.overflow:
                members[o.overflow] = Out(Shape.cast(getattr(core, o.overflow).shape()).width)
        single = self.outputs[0] if len(self.outputs) == 1 else None
        #: The only stream's tdata width and whether it has overflow bits (single-stream designs).
        self.tdata_out = self.tdata_outs[single.prefix] if single else None
        self.has_overflow = bool(single and single.overflow)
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
        ]
        for o in self.outputs:
            stream, port = getattr(core, o.stream), lambda s: getattr(self, f"{o.prefix}_{s}")
            m.d.comb += [
                port("tdata").eq(stream.payload.data.as_value()),  # zero-extended to the tdata width
                port("tuser").eq(stream.payload.sof),
                port("tlast").eq(stream.payload.eol),
                port("tvalid").eq(stream.valid),
                stream.ready.eq(port("tready")),
                getattr(self, o.status).eq(getattr(core, o.status).as_value()),
            ]
            if o.overflow:
                m.d.comb += getattr(self, o.overflow).eq(getattr(core, o.overflow).as_value())
        for name, sig in self.stores.items():
            port = getattr(core, name)
            for field, member in sig.members.items():
                inner, outer = getattr(port, field), getattr(self, f"{name}_{field}")
                if member.flow == Out:
                    m.d.comb += outer.eq(Value.cast(inner))
                else:
                    m.d.comb += inner.eq(outer)
        return m
