"""Stage ``temporal_derivative``: ``dp = p[t] - p[t-1]``, and ``dp = 0`` on frame 0.

Combinational. ``prev`` is the pixel stored for this position in the previous frame (a frame
store field); on the first frame after a (re)start it is meaningless and ``first`` forces 0.
"""

from amaranth.hdl import Module, Mux, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

__all__ = ["TemporalDerivative"]


class TemporalDerivative(wiring.Component):
    """``dp = p - prev`` (9-bit signed), 0 when ``first``.

    Members
    -------
    p, prev : In(8)
        This frame's and the previous frame's pixel at the same position.
    first : In(1)
        Frame 0 after a (re)start.
    dp : Out(signed(9))
    """

    p: In(8)
    prev: In(8)
    first: In(1)
    dp: Out(signed(9))

    def elaborate(self, platform):
        m = Module()
        m.d.comb += self.dp.eq(Mux(self.first, 0, self.p - self.prev))
        return m
