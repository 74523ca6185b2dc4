"""Pipelined product of a signal and an elaboration-time constant, in DSP blocks or in logic.

The ESTMD's lowpass updates and its FDSR multiply a state difference by a coefficient word that
the config fixes (``a_adapt``, ``a_delay``, ``a_lmc``, ``a_fast`` / ``a_slow``, ``a_lobula``,
``abar``). :func:`constant_product` builds ``x * c`` (or ``x * (c1 if select else c0)``) with
exactly :data:`PRODUCT_LATENCY` beat registers, in one of two :data:`MULTIPLIER_MODES`:

``"dsp"``
    ``x`` and the constant are cut into limbs of at most :data:`LIMB` bits (the top limb of a
    signed ``x`` signed, all others unsigned), so each partial product fits one 18 x 18 signed
    multiplier block (ECP5 ``MULT18X18D``, iCE40-UP ``SB_MAC16``, Xilinx ``DSP48``); the
    operands are registered for the blocks alone, the partial products are registered (the
    block's output register) and summed in a registered tree. Default ESTMD words (24-bit coefficient, 25-26-bit difference): 4 blocks per product.
``"logic"``
    The canonical signed-digit (CSD) recoding of the constant (:func:`csd`, at most
    ``ceil((bits + 1) / 2)`` nonzero digits, none adjacent) gives ``x * c`` as a sum of shifted
    copies ``+-(x << k)``, added in a registered tree of two-input adders and subtracters; no
    multiplier block. With a select, both constants' trees are built and the select picks the
    sum at the last register.

:func:`signal_product` is the ``"dsp"`` form for two signals (the lobula's ``g x D``).

Both are exact integer arithmetic: the word is ``x * c`` whatever the mode, so the mode changes
the cost (blocks against LUTs and carry chains) and never a result. The tree's fan-in is the
smallest that fits its terms into the fixed number of levels (2, one two-input adder per
beat, for any coefficient of up to 31 bits, whose CSD form has at most 16 terms; see
:func:`tree_fan_in`).
"""

from amaranth.hdl import Const, Mux, Signal, Value

from .delay import delay
from ._signals import register

__all__ = ["MULTIPLIER_MODES", "PRODUCT_LATENCY", "LIMB", "check_mode", "csd", "csd_terms", "dsp_blocks",
           "tree_fan_in", "product_shape", "constant_product", "signal_product"]

#: How a constant product is built: in multiplier blocks or as a shift-add network.
MULTIPLIER_MODES = ("dsp", "logic")

#: Beat registers from ``x`` to the product word, in either mode.
PRODUCT_LATENCY = 4

#: Width of an unsigned limb (17 + a sign bit = one 18 x 18 signed multiplier operand).
LIMB = 17


def check_mode(mode):
    """``mode`` itself if it is one of :data:`MULTIPLIER_MODES`, else ``ValueError``."""
    if mode not in MULTIPLIER_MODES:
        raise ValueError(f"multiplier mode must be one of {', '.join(MULTIPLIER_MODES)}, got {mode!r}")
    return mode


def csd(c):
    """Canonical signed-digit form of ``c >= 0``: ``[(shift, +1 or -1), ...]``, lowest first,
    with ``sum(s << k for k, s in csd(c)) == c`` and no two adjacent nonzero digits."""
    if c < 0:
        raise ValueError(f"csd: constant must be >= 0, got {c}")
    digits, k = [], 0
    while c:
        if c & 1:
            s = 2 - (c & 3)     # c = 1 mod 4 -> +1, c = 3 mod 4 -> -1
            digits.append((k, s))
            c -= s
        c >>= 1
        k += 1
    return digits


def csd_terms(c):
    """Number of shifted copies (adder inputs) of :func:`csd` ``(c)``."""
    return len(csd(c))


def _limbs(width, signed):
    """``[(lo, hi, signed)]`` bit ranges of the limbs of a ``width``-bit word."""
    out, lo = [], 0
    while True:
        rest = width - lo
        if rest <= LIMB + (1 if signed else 0):
            out.append((lo, width, signed))
            return out
        out.append((lo, lo + LIMB, False))
        lo += LIMB


def dsp_blocks(x_width, x_signed, constant_bits):
    """18 x 18 multiplier blocks of one ``"dsp"`` product (``constant_bits`` >= 1)."""
    return len(_limbs(x_width, x_signed)) * len(_limbs(max(constant_bits, 1), False))


def tree_fan_in(terms, levels):
    """Smallest adder fan-in (>= 2) that sums ``terms`` inputs in ``levels`` register levels."""
    fan_in = 2
    while fan_in ** levels < terms:
        fan_in += 1
    return fan_in


def product_shape(x, constants):
    """Shape of the product word: that of ``x * max(constants)`` (every product fits it)."""
    return (Value.cast(x) * Const(max(constants))).shape()


def _signed_sum(terms):
    """Sum of ``[(value, sign)]`` as ``(value, sign)``: subtract where the signs differ."""
    value, sign = terms[0]
    for v, s in terms[1:]:
        if s == sign:
            value = value + v
        elif sign > 0:
            value = value - v
        else:
            value, sign = v - value, 1
    return value, sign


def _tree(m, en, terms, levels, fan_in, name):
    """``levels - 1`` registered levels of ``fan_in``-input signed sums, then the last sum
    unregistered: ``(value, sign)`` for the caller's last register."""
    level = 0
    while True:
        groups = [terms[k:k + fan_in] for k in range(0, len(terms), fan_in)]
        sums = [_signed_sum(g) for g in groups]
        if level == levels - 1:
            # Any terms left over past the last level are summed here too (never for the
            # fan-in tree_fan_in chooses).
            return _signed_sum(sums)
        nxt = []
        for k, (v, s) in enumerate(sums):
            reg = Signal(v.shape(), name=f"{name}_l{level}_{k}", reset_less=True)
            with m.If(en):
                m.d.sync += reg.eq(v)
            nxt.append((reg, s))
        terms = nxt
        level += 1


def _csd_sum(m, en, x, c, levels, name):
    terms = [(x.shift_left(k), s) for k, s in csd(c)]
    if not terms:
        return Const(0), 1
    return _tree(m, en, terms, levels, tree_fan_in(len(terms), levels), name)


def _dsp_sum(m, en, x, coefficient, c_bits, levels, name):
    """Operand registers, registered limb products and their tree (``levels`` >= 3: one level
    for the operands, one for the blocks, the rest the tree).

    The operand registers feed only the blocks, so the placer can put them next to the block
    column: the route into a ``MULT18X18D`` joins its 3.9 ns from operand to output register
    (nextpnr's ECP5 model, with the output register packed), and a register that also feeds
    other logic, or sits at the end of a sum, is often placed too far away for 150 MHz."""
    x = register(m, en, x, f"{name}_a", reset=False)
    if not isinstance(coefficient, Const):
        coefficient = register(m, en, coefficient, f"{name}_b", reset=False)
    levels -= 1
    x_limbs = _limbs(len(x), x.shape().signed)
    c_limbs = _limbs(c_bits, coefficient.shape().signed)
    terms = []
    for i, (xl, xh, xs) in enumerate(x_limbs):
        xv = x[xl:xh].as_signed() if xs else x[xl:xh]
        for j, (cl, ch, cs) in enumerate(c_limbs):
            cv = coefficient[cl:ch].as_signed() if cs else coefficient[cl:ch]
            p = xv * cv
            reg = Signal(p.shape(), name=f"{name}_p{i}{j}", reset_less=True)   # packable: no reset
            with m.If(en):
                m.d.sync += reg.eq(p)
            terms.append((reg.shift_left(xl + cl), 1))
    if levels == 1:
        return _signed_sum(terms)
    return _tree(m, en, terms, levels - 1, tree_fan_in(len(terms), levels - 1), name)


def constant_product(m, en, x, constants, select=None, *, mode, name):
    """The registered word ``x * constants[select]``, :data:`PRODUCT_LATENCY` beats after ``x``.

    Parameters
    ----------
    m : amaranth.hdl.Module
    en : Value
        Clock enable of every register.
    x : Value
        Signal operand (signed or unsigned), taken on the beat ``select`` is.
    constants : int or tuple of int
        One constant (``select`` None), or ``(c0, c1)``: ``c1`` where ``select`` is 1.
        Constants are >= 0.
    select : Value or None
        One bit choosing the constant of this sample.
    mode : {"dsp", "logic"}
        See the module docstring.
    name : str
        Base name of the registers.

    Returns
    -------
    Signal
        Of :func:`product_shape`; valid ``PRODUCT_LATENCY`` enabled cycles after ``x``.
    """
    check_mode(mode)
    constants = (constants,) if isinstance(constants, int) else tuple(int(c) for c in constants)
    if len(constants) not in (1, 2) or (len(constants) == 2) != (select is not None):
        raise ValueError("constant_product: one constant, or two constants and a select")
    if any(c < 0 for c in constants):
        raise ValueError(f"constant_product: constants must be >= 0, got {constants}")
    x = Value.cast(x)
    out = Signal(product_shape(x, constants), name=name, reset_less=True)
    L = PRODUCT_LATENCY
    if mode == "dsp":
        c_bits = max(max(c.bit_length() for c in constants), 1)
        coefficient = Const(constants[0], c_bits) if select is None else \
            Mux(select, Const(constants[1], c_bits), Const(constants[0], c_bits))
        value, _ = _dsp_sum(m, en, x, coefficient, c_bits, L, f"{name}_dsp")
    else:
        sums = [_csd_sum(m, en, x, c, L, f"{name}_c{k}")[0] for k, c in enumerate(constants)]
        value = sums[0] if select is None else Mux(delay(m, en, select, L - 1, name=f"{name}_sel"), sums[1], sums[0])
    with m.If(en):
        m.d.sync += out.eq(value)
    return out


def signal_product(m, en, a, b, *, name):
    """The registered word ``a * b`` of two signals in limb products (multiplier blocks),
    :data:`PRODUCT_LATENCY` beats after ``a`` and ``b``; shape that of ``a * b``."""
    a, b = Value.cast(a), Value.cast(b)
    out = Signal((a * b).shape(), name=name, reset_less=True)
    value, _ = _dsp_sum(m, en, a, b, len(b), PRODUCT_LATENCY, f"{name}_dsp")
    with m.If(en):
        m.d.sync += out.eq(value)
    return out
