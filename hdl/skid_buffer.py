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

from amaranth.hdl import Module, Mux, Signal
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
    valid_next, payload_next, ready_next : Out
        The values ``o.valid``, ``o.payload`` and ``i.ready`` take at the next clock edge (their
        registers' inputs), for a caller that registers a function of the handshake one clock
        ahead (the frame controller's ``step``).
    """

    def __init__(self, shape):
        self.shape = shape
        super().__init__({
            "i": In(stream.Signature(shape)),
            "o": Out(stream.Signature(shape)),
            "valid_next": Out(1),
            "payload_next": Out(shape),
            "ready_next": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        skid = Signal(self.shape, name="skid")
        skid_valid = Signal()
        i, o = self.i, self.o
        incoming = i.valid & i.ready
        load = ~o.valid | o.ready       # the output entry is free at this edge
        m.d.comb += [
            i.ready.eq(~skid_valid),
            # Refill the output entry, from the skid entry first; a transfer that finds the
            # output entry taken lands in the skid entry.
            self.valid_next.eq(Mux(load, skid_valid | incoming, o.valid)),
            self.payload_next.eq(Mux(load, Mux(skid_valid, skid, i.payload), o.payload)),
            self.ready_next.eq(load | ~(skid_valid | incoming)),
        ]
        m.d.sync += [o.valid.eq(self.valid_next), o.payload.eq(self.payload_next),
                     skid_valid.eq(~self.ready_next)]
        # The skid entry takes `i.payload` whenever it is empty and the output entry stays taken,
        # a transfer or not: it is read only once `skid_valid` says it holds one. So its enable
        # is a function of three registers here, never of `i.valid`, which in the frame
        # controller's token slice is the framing checker's whole decision (the ESTMD's ECP5
        # critical path at 16x12 seed 2: `broken` -> the checks -> the skid entry's enable).
        with m.If(~load & ~skid_valid):
            m.d.sync += skid.eq(i.payload)
        return m
