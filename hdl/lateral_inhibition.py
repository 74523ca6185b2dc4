"""The arithmetic of the 5x5 lateral inhibition of one FDSR channel.

``docs/integer-model.md``, stage "lateral_inhibition"::

    g = q_li(max(sum K[i,j] f[y+i-2, x+j-2], 0), fdsr.scale)

with ``K = golden.estmd.LI_KERNEL``: centre 2, inner ring 0, outer ring -1, so
``g = q_li(max(2 f_centre - sum(outer ring), 0))``. This unit takes the 25 window cells as inputs;
the 5x5 window itself (line buffers, zero padding outside the frame) is the shared window
module's job. The ON and OFF channels are two instances.
"""

from amaranth.hdl import Module, Mux
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from golden.estmd import LI_CENTRE, LI_RING, LI_RING_CELLS

from .adder_tree import adder_tree, adder_tree_depth
from .delay import delay
from .requantize import requantize, shape_of
from .stream import stage_members

__all__ = ["LateralInhibition", "CENTRE_WEIGHT", "RING_WEIGHT", "RING_CELLS"]

# The hardware takes the kernel apart as golden defines it (as the integer model does).
CENTRE_WEIGHT, RING_WEIGHT, RING_CELLS = LI_CENTRE, LI_RING, LI_RING_CELLS


class LateralInhibition(wiring.Component):
    """Lateral inhibition of one window per enabled clock.

    Latency: 3 enabled cycles (two levels of the 16-input ring adder tree, then the weighted
    difference, ``max(., 0)`` and ``q_li``). Widths (default ESTMD config): window cells 20 bits
    (``fdsr`` u0.20, gain 16), ring sum 24 bits, ``g`` 21 bits (``li`` u1.20, gain 16). No
    multiplier (the weights 2 and -1 are a shift and a negation).

    Parameters
    ----------
    config : fixedpoint.ESTMDConfig
        Formats ``fdsr`` (window cells) and ``li`` (result).

    Members
    -------
    en : In(1)
        Clock enable of every register.
    valid : In(1)
        ``window`` holds a sample.
    window : In(fdsr).array(5, 5)
        ``window[i][j] = f[y + i - 2, x + j - 2]`` (0 outside the frame).
    valid_out : Out(1)
        ``g`` and the flag hold a sample.
    g : Out(li)
        ``q_li(max(2 f[y, x] - sum(outer ring), 0))``.
    overflow.li : Out(1)
        The re-quantisation of ``g`` saturated or wrapped.
    """

    latency = adder_tree_depth(len(RING_CELLS)) + 1

    def __init__(self, config):
        self._fdsr = config.formats["fdsr"]
        self._li = config.formats["li"]
        super().__init__(stage_members(
            {"window": In(shape_of(self._fdsr)).array(5, 5)}, {"g": shape_of(self._li)}, overflow=("li",)))

    def elaborate(self, platform):
        m = Module()
        en = self.en
        ring, depth = adder_tree(m, en, [self.window[i][j] for i, j in RING_CELLS], name="ring")
        centre = delay(m, en, self.window[2][2], depth, name="centre")
        valid = delay(m, en, self.valid, depth, name="valid")

        acc = centre * CENTRE_WEIGHT + ring * RING_WEIGHT
        g, over = requantize(Mux(acc < 0, 0, acc), self._fdsr.scale, self._li)
        with m.If(en):
            m.d.sync += [
                self.g.eq(g),
                self.overflow.li.eq(over & valid),
                self.valid_out.eq(valid),
            ]
        return m
