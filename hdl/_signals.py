"""Small elaboration helpers shared by the hardware modules (private)."""

from amaranth.hdl import Signal, Value

__all__ = ["wire", "register"]


def wire(m, value, name):
    """A combinational signal holding ``value``.

    Naming intermediate results keeps expression trees shallow: the rounding and overflow rules
    use their operand several times, and nested inline expressions would repeat whole subtrees
    (in the simulator and in the generated Verilog).
    """
    value = Value.cast(value)
    sig = Signal(value.shape(), name=name)
    m.d.comb += sig.eq(value)
    return sig


def register(m, en, value, name):
    """A register loaded with ``value`` on beats (``en`` high), holding between them."""
    value = Value.cast(value)
    sig = Signal(value.shape(), name=name)
    with m.If(en):
        m.d.sync += sig.eq(value)
    return sig
