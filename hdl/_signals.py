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
    """A register loaded with ``value`` on beats (``en`` high), holding between them.

    Data words (more than one bit) have no reset: a pipeline never uses a word it has not loaded
    since the (re)start, and a reset in front of the enable costs a LUT per bit on FPGAs whose
    flip-flops gate their synchronous reset with the enable. One-bit flags (valid, overflow)
    keep theirs.
    """
    value = Value.cast(value)
    sig = Signal(value.shape(), name=name, reset_less=len(value) > 1)
    with m.If(en):
        m.d.sync += sig.eq(value)
    return sig
