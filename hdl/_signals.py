"""Small elaboration helpers shared by the hardware modules (private)."""

from amaranth.hdl import Shape, Signal, Value
from amaranth.lib import data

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


def register(m, en, value, name, *, reset=None):
    """A register loaded with ``value`` on beats (``en`` high), holding between them (of the
    same shape: a :class:`~amaranth.lib.data.View` gives a register of its layout).

    Data words (more than one bit) have no reset: a pipeline never uses a word it has not loaded
    since the (re)start, and a reset in front of the enable costs a LUT per bit on FPGAs whose
    flip-flops gate their synchronous reset with the enable. One-bit flags (valid, overflow)
    keep theirs. ``reset=False`` drops it for any width: a register right behind a memory read
    (a one-bit word too) must be packable into the block RAM's output register, which has none.
    """
    # A layout view (a struct or array word) stays one: its fields are read off the register.
    shape = value.shape() if isinstance(value, data.View) else Value.cast(value).shape()
    flag = Shape.cast(shape).width <= 1 if reset is None else reset
    sig = Signal(shape, name=name, reset_less=not flag)
    with m.If(en):
        m.d.sync += sig.eq(value)
    return sig
