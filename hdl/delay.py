"""Enable-gated delay lines: the alignment registers of the ESTMD arithmetic pipelines.

Every ESTMD arithmetic unit (``hdl/divider.py``, ``hdl/fdsr.py``, ...) is a fixed-latency
pipeline whose registers all share one clock enable ``en``, so the top level stalls the whole
datapath with one signal. Values that skip a few pipeline stages (a state word waiting for its
product, a valid bit, an overflow flag) travel through :func:`delay`, which builds the same kind
of enable-gated registers.
"""

from amaranth.hdl import Value

from ._signals import register

__all__ = ["delay"]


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
        Base name of the registers (``<name>_d1``, ``<name>_d2``, ...), for waveforms.

    Returns
    -------
    Value
        The delayed value.
    """
    if n < 0:
        raise ValueError(f"delay of {name!r} must be >= 0 cycles, got {n}")
    value = Value.cast(value)
    for k in range(1, n + 1):
        value = register(m, en, value, f"{name}_d{k}")
    return value
