"""Pipelined adder tree: the window sums of the retina blur and the lateral inhibition.

Integer sums are exact whatever their order, so a tree gives the same word as the integer
model's loop; the registers after each level keep one adder level (``fan_in`` operands) between
flip-flops. All registers share the pipeline's clock enable ``en``.
"""

from amaranth.hdl import Signal, Value

__all__ = ["adder_tree", "adder_tree_depth"]


def adder_tree_depth(n, fan_in=4):
    """Register levels of :func:`adder_tree` for ``n`` terms (0 for a single term)."""
    if n < 1:
        raise ValueError("an adder tree needs at least one term")
    depth = 0
    while n > 1:
        n = -(-n // fan_in)
        depth += 1
    return depth


def adder_tree(m, en, terms, *, name, fan_in=4):
    """Sum of ``terms``, with a register after every level of ``fan_in``-input adders.

    Parameters
    ----------
    m : amaranth.hdl.Module
        Module that receives the adders and registers.
    en : Value
        Clock enable of every register.
    terms : sequence of Value
        Operands (any mix of signed and unsigned); each level is widened so no sum can wrap.
    name : str
        Base name of the registers.
    fan_in : int
        Operands per adder (4: two adder levels between registers, an easy fit at FPGA clocks).

    Returns
    -------
    total : Value
        The sum, valid :func:`adder_tree_depth` ``(len(terms), fan_in)`` enabled cycles after the
        terms (a single term is returned as is, with no register).
    depth : int
        That latency.
    """
    if fan_in < 2:
        raise ValueError(f"fan_in must be >= 2, got {fan_in}")
    terms = [Value.cast(t) for t in terms]
    if not terms:
        raise ValueError("an adder tree needs at least one term")
    depth = 0
    while len(terms) > 1:
        level = []
        for k in range(0, len(terms), fan_in):
            group = terms[k:k + fan_in]
            total = group[0]
            for t in group[1:]:
                total = total + t
            reg = Signal(total.shape(), name=f"{name}_l{depth}_{k // fan_in}", reset_less=True)
            with m.If(en):
                m.d.sync += reg.eq(total)
            level.append(reg)
        terms = level
        depth += 1
    return terms[0], depth
