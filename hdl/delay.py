"""Enable-gated delay lines: the alignment registers of the ESTMD arithmetic pipelines.

Every ESTMD arithmetic unit (``hdl/divider.py``, ``hdl/fdsr.py``, ...) is a fixed-latency
pipeline whose registers all share one clock enable ``en``, so the top level stalls the whole
datapath with one signal. Values that skip a few pipeline stages (a state word waiting for its
product, a valid bit, an overflow flag) travel through :func:`delay`, which builds the same kind
of enable-gated registers.
"""

from amaranth.hdl import Cat, Signal, Value

from ._signals import register

__all__ = ["delay", "PACKED_BITS"]

PACKED_BITS = 64
"""Delay lines of at most this many bits in all are one shift-register signal (see :func:`delay`)."""


def delay(m, en, value, n, *, name):
    """``value`` delayed by ``n`` enabled cycles.

    Builds ``n`` registers in ``m``'s ``sync`` domain, each loaded only when ``en`` is high
    (a chain an FPGA tool maps to an SRL or a few flip-flops per bit).

    Parameters
    ----------
    m : amaranth.hdl.Module
        Module that receives the registers.
    en : Value
        Clock enable shared by the whole pipeline.
    value : Value
        The value to delay (its shape is kept).
    n : int
        Number of registers, ``>= 0``; ``0`` returns ``value`` itself.
    name : str
        Base name of the registers, for waveforms: ``<name>_d1``, ``<name>_d2``, ..., or one
        ``<name>_line`` of ``n`` words (oldest in the top bits) for a line of at most
        :data:`PACKED_BITS` bits.

    Returns
    -------
    Value
        The delayed value.
    """
    if n < 0:
        raise ValueError(f"delay of {name!r} must be >= 0 cycles, got {n}")
    value = Value.cast(value)
    width = len(value)
    if n < 2 or width * n > PACKED_BITS:
        for k in range(1, n + 1):
            value = register(m, en, value, f"{name}_d{k}")
        return value
    # One shift-register signal: the same flip-flops, but one assignment instead of n, which
    # makes the Verilator co-simulation ~9 % faster (the stages lose their `_dN` names).
    line = Signal(width * n, name=f"{name}_line", reset_less=width > 1)   # as `register`
    with m.If(en):
        m.d.sync += line.eq(Cat(value, line[:width * (n - 1)]))
    out = line[width * (n - 1):]
    return out.as_signed() if value.shape().signed else out
