"""Re-quantisation in hardware: the exact twin of ``fixedpoint.formats.round_shift`` and ``fit``.

These are plain functions that build combinational logic from a :class:`~fixedpoint.formats.Format`
(elaboration-time Python, no state), so every stage rounds and overflows exactly like the integer
model. Each returns the result and a one-bit "overflowed" value for the stage's status/counters;
:func:`requantize_rounded` puts a beat register between the rounding and the overflow rule.
"""

from amaranth.hdl import Cat, Const, Mux, Value, signed, unsigned

from fixedpoint.formats import Format

from ._signals import register

__all__ = ["round_shift", "fit", "requantize", "requantize_rounded", "shape_of"]


def shape_of(fmt: Format):
    """Amaranth shape of a format's word."""
    return signed(fmt.width) if fmt.signed else unsigned(fmt.width)


def round_shift(value, shift, rounding):
    """``value * 2**-shift`` rounded by ``rounding`` ("floor", "half_up", "half_even").

    ``shift <= 0`` is an exact left shift. The result is one bit wider than the shifted value so
    that rounding up can never wrap.
    """
    value = Value.cast(value)
    if shift <= 0:
        return value.shift_left(-shift)  # constant shift: exact width (a `<<` by an int widens by 2**bits - 1)
    q = value >> shift  # arithmetic for signed values: floor
    if rounding == "floor":
        return q
    half = value[shift - 1]
    if rounding == "half_up":
        up = half
    elif rounding == "half_even":
        below = value[:shift - 1].any() if shift > 1 else Const(0)
        up = half & (below | q[0])
    else:
        raise ValueError(f"unknown rounding {rounding!r}")
    return q + up  # Amaranth widens the sum by one bit, so rounding up never wraps


def fit(value, fmt: Format):
    """Apply ``fmt``'s overflow rule. Returns ``(word, overflowed)``; ``word`` has ``shape_of(fmt)``."""
    value = Value.cast(value)
    lo, hi = fmt.lo, fmt.hi
    shape = value.shape()
    vmin, vmax = (-(1 << (shape.width - 1)), (1 << (shape.width - 1)) - 1) if shape.signed else (0, (1 << shape.width) - 1)
    # A bound the value cannot cross needs no comparator (an always-false `x < 0` of an unsigned
    # word is also what Verilator's lint flags).
    below = value < lo if vmin < lo else Const(0)
    above = value > hi if vmax > hi else Const(0)
    over = below | above
    if not fmt.wrap:
        if vmax > hi:
            value = Mux(above, hi, value)
        if vmin < lo:
            value = Mux(below, lo, value)
    # Wrap keeps the low bits; a saturated value fits them exactly. The value is extended first
    # when it is narrower than the word (no saturation Mux widened it).
    short = fmt.width - len(value)
    if short > 0:
        value = Cat(value, value[-1].replicate(short) if value.shape().signed else Const(0, short))
    word = value[:fmt.width]
    return (word.as_signed() if fmt.signed else word.as_unsigned()), over


def requantize(value, from_scale, fmt: Format):
    """Re-quantise a word of scale ``from_scale`` into ``fmt``: round, then overflow rule."""
    return fit(round_shift(value, from_scale - fmt.scale, fmt.rounding), fmt)


def requantize_rounded(m, en, value, from_scale, fmt: Format, name, *, keep=None):
    """:func:`requantize` with a beat register between the rounding and the overflow rule.

    For a ``value`` that comes straight from a multiplier: the rounding adder and the range
    compare are two carry chains, too much for one clock after the block's output. Returns
    ``(word, overflowed)`` of the word registered on the previous beat (``en``).

    ``keep``: a one-bit value beside ``value``; where it is 0 the registered word is 0 (so the
    result is 0, not overflowed, under every rounding and overflow rule). It moves a zero select
    from a product's operands (zero padding) behind the multiplier.
    """
    rounded = round_shift(value, from_scale - fmt.scale, fmt.rounding)
    if keep is not None:
        rounded = Mux(keep, rounded, 0)
    rounded = register(m, en, rounded, f"{name}_rounded")
    return fit(rounded, fmt)
