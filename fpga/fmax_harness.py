"""``FmaxHarness``: a design's ports through four package pins, for place and route on a real package.

nextpnr-nexus and nextpnr-himbaechel-gowin place only designs whose every top-level port has a
package pin (no out-of-context mode), and the pipelines have more port bits than the packages
have pins (a pixelEMD result word alone is 79 bits). This standard Fmax-measurement harness
wraps the design so that it needs four pins (:data:`PINS`)::

    clk    the design's clock (its ``sync`` domain)
    sin    serial input: shifted every cycle into a register chain; bit k of the chain drives
           input bit k of the design, the last bit its synchronous reset
    load   registered; when high, every output bit of the design is captured into a register
           chain, else that chain shifts by one
    sout   the chain's bit 0 (a register)

Every input and every output of the design thus sits behind a flip-flop, so nextpnr times the
design's own register-to-register paths (the harness's own paths are one LUT deep). What it
adds, and what the place-and-route counts include (:func:`fpga.synth.synthesize` reports it as
``harness``): ``n_in + 1`` flip-flops of the input chain (one per input bit, one for the
reset), ``n_out`` flip-flops of the output chain and one LUT per output bit (the load/shift
select), two flip-flops for ``sin`` and ``load``.
"""

from amaranth.hdl import Cat, ClockDomain, ClockSignal, Module, ResetSignal, Shape, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

__all__ = ["FmaxHarness", "PINS", "port_bits"]

#: The harness's ports, in the order the constraint files list them.
PINS = ("clk", "sin", "load", "sout")


def port_bits(design):
    """``(inputs, outputs)``: the design's flattened port values ``[(value, width)]`` by direction."""
    ins, outs = [], []
    for _, member, value in design.signature.flatten(design):
        width = Shape.cast(member.shape).width
        (ins if member.flow == In else outs).append((value, width))
    return ins, outs


class FmaxHarness(wiring.Component):
    """The design behind a shift-in / shift-out register harness (module docstring).

    Parameters
    ----------
    core : wiring.Component
        The design, clocked by the ``sync`` domain.

    Attributes
    ----------
    n_in, n_out : int
        Input and output bits of the design.
    added_ffs : int
        Flip-flops the harness adds (``n_in + 1 + n_out + 2``).
    """

    def __init__(self, core):
        self.core = core
        ins, outs = port_bits(core)
        self.n_in = sum(w for _, w in ins)
        self.n_out = sum(w for _, w in outs)
        self.added_ffs = self.n_in + 1 + self.n_out + 2
        super().__init__({"clk": In(1), "sin": In(1), "load": In(1), "sout": Out(1)})

    def elaborate(self, platform):
        m = Module()
        m.domains.sync = ClockDomain("sync")
        m.submodules.core = core = self.core
        ins, outs = port_bits(core)
        sin, load = Signal(reset_less=True), Signal(reset_less=True)
        chain_in = Signal(self.n_in + 1, reset_less=True)      # top bit: the design's reset
        chain_out = Signal(max(1, self.n_out), reset_less=True)
        m.d.comb += ClockSignal("sync").eq(self.clk)
        m.d.comb += ResetSignal("sync").eq(chain_in[-1])
        m.d.sync += [sin.eq(self.sin), load.eq(self.load), chain_in.eq(Cat(sin, chain_in[:-1]))]
        lsb = 0
        for value, width in ins:
            m.d.comb += value.eq(chain_in[lsb:lsb + width])
            lsb += width
        captured = Cat(*(value for value, _ in outs)) if outs else chain_out
        with m.If(load):
            m.d.sync += chain_out.eq(captured)
        with m.Else():
            m.d.sync += chain_out.eq(chain_out >> 1)
        m.d.comb += self.sout.eq(chain_out[0])
        return m
