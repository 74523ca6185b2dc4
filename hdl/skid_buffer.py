"""``SkidBuffer``: a two-entry register slice that cuts every combinational path through a stream.

A stream handshake chains logic: ``ready`` of a source is a function of its sink's ``ready``,
and in the pipelines that function also drives the beat enable of thousands of registers. A skid
buffer breaks the chain: its ``i.ready`` and its whole ``o`` (``valid`` and payload) come
straight from registers, and it still moves one transfer per clock sustained. When ``o`` is
stalled, the transfer already accepted on ``i`` in that cycle lands in the second ("skid")
entry, and ``i.ready`` drops on the next edge.

Order and content are preserved exactly; the only cost is one cycle of latency and one spare
payload register.
"""

from amaranth.hdl import Module, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

__all__ = ["SkidBuffer"]


class SkidBuffer(wiring.Component):
    """Two-entry register slice on a stream of ``shape`` payloads.

    Parameters
    ----------
    shape : shape-like
        Payload shape.

    Members
    -------
    i : In(stream.Signature(shape))
        Input; ``i.ready`` is a register (high while the skid entry is empty).
    o : Out(stream.Signature(shape))
        Output; ``o.valid`` and ``o.payload`` are registers.
    """

    def __init__(self, shape):
        self.shape = shape
        super().__init__({"i": In(stream.Signature(shape)), "o": Out(stream.Signature(shape))})

    def elaborate(self, platform):
        m = Module()
        skid = Signal(self.shape, name="skid")
        skid_valid = Signal()
        i, o = self.i, self.o
        incoming = i.valid & i.ready
        m.d.comb += i.ready.eq(~skid_valid)
        with m.If(~o.valid | o.ready):
            # The output entry is free at this edge: refill it, from the skid entry first.
            with m.If(skid_valid):
                m.d.sync += [o.payload.eq(skid), o.valid.eq(1), skid_valid.eq(0)]
            with m.Else():
                m.d.sync += [o.payload.eq(i.payload), o.valid.eq(incoming)]
        with m.Elif(incoming):
            m.d.sync += [skid.eq(i.payload), skid_valid.eq(1)]
        return m
