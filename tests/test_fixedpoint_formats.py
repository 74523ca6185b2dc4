"""Tests of fixedpoint/formats.py: the shared integer rules (rounding, overflow, square root) and
the Format class, against hand-computed cases and independent Python references."""

import math
from fractions import Fraction

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fixedpoint.formats import (
    FLOOR, HALF_EVEN, HALF_UP, OVERFLOWS, ROUNDINGS, Format, bits_for, fit, isqrt, requantize,
    round_shift, round_up, words_dtype,
)
from emdfx_base.errors import ParameterError

CODE = {"floor": FLOOR, "half_up": HALF_UP, "half_even": HALF_EVEN}


@numba.njit(cache=True)
def _convert_scalar(words, shift, rounding, lo, hi, width, signed, wrap):
    """The scalar kernel rule applied element by element (what every numba kernel does)."""
    out = np.empty_like(words)
    count = 0
    for i in range(words.size):
        out[i], o = requantize(words[i], shift, rounding, lo, hi, width, signed, wrap)
        count += o
    return out, count


@numba.njit(cache=True)
def _isqrt_all(n):
    out = np.empty_like(n)
    for i in range(n.size):
        out[i] = isqrt(n[i])
    return out


# ---------------------------------------------------------------------------------------------
# round_shift


# (v, shift): exact value, then floor / half_up / half_even
ROUND_CASES = [
    (5, 1, 2, 3, 2),      # 2.5: a tie, even result 2
    (-5, 1, -3, -2, -2),  # -2.5: floor goes down, half_up toward +inf, half_even to -2
    (7, 1, 3, 4, 4),      # 3.5: tie, even result 4
    (-7, 1, -4, -3, -4),  # -3.5
    (6, 2, 1, 2, 2),      # 1.5
    (-6, 2, -2, -1, -2),  # -1.5
    (10, 2, 2, 3, 2),     # 2.5
    (2, 2, 0, 1, 0),      # 0.5
    (-2, 2, -1, 0, 0),    # -0.5
    (7, 2, 1, 2, 2),      # 1.75: above the tie, all but floor round up
    (-7, 2, -2, -2, -2),  # -1.75
    (5, 2, 1, 1, 1),      # 1.25: below the tie
    (-5, 2, -2, -1, -1),  # -1.25
    (3, 2, 0, 1, 1),      # 0.75
    (-3, 2, -1, -1, -1),  # -0.75
    (1, 2, 0, 0, 0),      # 0.25
    (-1, 2, -1, 0, 0),    # -0.25
    (24, 4, 1, 2, 2),     # 1.5
    (40, 4, 2, 3, 2),     # 2.5
    (2 ** 40 + 2 ** 19, 20, 2 ** 20, 2 ** 20 + 1, 2 ** 20),  # a tie on a large word
    (0, 5, 0, 0, 0),
]


@pytest.mark.parametrize("v, shift, floor, half_up, half_even", ROUND_CASES)
def test_round_shift_hand_cases(v, shift, floor, half_up, half_even):
    assert round_shift(np.int64(v), shift, FLOOR) == floor
    assert round_shift(np.int64(v), shift, HALF_UP) == half_up
    assert round_shift(np.int64(v), shift, HALF_EVEN) == half_even


@pytest.mark.parametrize("rounding", [FLOOR, HALF_UP, HALF_EVEN])
def test_round_shift_zero_and_negative_shifts_are_exact(rounding):
    assert round_shift(np.int64(5), 0, rounding) == 5
    assert round_shift(np.int64(-5), 0, rounding) == -5
    assert round_shift(np.int64(5), -3, rounding) == 40
    assert round_shift(np.int64(-5), -3, rounding) == -40


def _round_reference(v, shift, rounding):
    """Exact rational rounding, written from the definitions."""
    x = Fraction(v, 2 ** shift) if shift > 0 else Fraction(v * 2 ** -shift)
    fl = math.floor(x)
    rem = x - fl
    if rounding == "floor" or rem < Fraction(1, 2):
        return fl
    if rem > Fraction(1, 2) or rounding == "half_up":
        return fl + 1
    return fl + (fl % 2)


@settings(max_examples=300, deadline=None)
@given(v=st.integers(-2 ** 50, 2 ** 50), shift=st.integers(-8, 30), rounding=st.sampled_from(ROUNDINGS))
def test_round_shift_against_exact_rationals(v, shift, rounding):
    assert round_shift(np.int64(v), shift, CODE[rounding]) == _round_reference(v, shift, rounding)


# ---------------------------------------------------------------------------------------------
# fit


@pytest.mark.parametrize("v, wrapped, saturated", [
    (0, 0, 0), (15, 15, 15),
    (16, 0, 15), (37, 5, 15),     # 37 = 0b100101 keeps 0b0101
    (-1, 15, 0), (-20, 12, 0),    # -20 & 0b1111 = 12
])
def test_fit_unsigned_4_bits(v, wrapped, saturated):
    fmt = Format(False, 4, 0)
    assert (fmt.lo, fmt.hi, fmt.width) == (0, 15, 4)
    assert fit(np.int64(v), *fmt.code()[:3], False, True) == (wrapped, not 0 <= v <= 15)
    assert fit(np.int64(v), *fmt.code()[:3], False, False) == (saturated, not 0 <= v <= 15)


@pytest.mark.parametrize("v, wrapped, saturated", [
    (7, 7, 7), (-8, -8, -8), (0, 0, 0),
    (8, -8, 7),                   # 0b1000 reads as -8
    (-9, 7, -8),                  # ...10111 keeps 0b0111
    (23, 7, 7),                   # 0b10111 keeps 0b0111
    (-17, -1, -8),                # -17 & 0b1111 = 15 = 0b1111, i.e. -1
    (100, 4, 7),                  # 100 = 0b1100100 keeps 0b0100
])
def test_fit_signed_4_bits(v, wrapped, saturated):
    fmt = Format(True, 3, 0)
    assert (fmt.lo, fmt.hi, fmt.width) == (-8, 7, 4)
    lo, hi, width, signed, _ = fmt.code()
    assert fit(np.int64(v), lo, hi, width, signed, True) == (wrapped, not -8 <= v <= 7)
    assert fit(np.int64(v), lo, hi, width, signed, False) == (saturated, not -8 <= v <= 7)


def test_requantize_is_round_shift_then_fit():
    # 0.75 (3 at scale 2) into u0.1 (words 0, 1): half_up gives 2, which saturates to 1 or wraps to 0.
    assert requantize(np.int64(3), 1, HALF_UP, 0, 1, 1, False, False) == (1, True)
    assert requantize(np.int64(3), 1, HALF_UP, 0, 1, 1, False, True) == (0, True)
    assert requantize(np.int64(3), 1, FLOOR, 0, 1, 1, False, True) == (1, False)


# ---------------------------------------------------------------------------------------------
# Format.convert equals the scalar rules


@st.composite
def formats(draw):
    signed = draw(st.booleans())
    int_bits = draw(st.integers(-3, 12))
    frac_bits = draw(st.integers(max(0, 1 - int(signed) - int_bits), 24))
    return Format(signed, int_bits, frac_bits, draw(st.sampled_from(ROUNDINGS)),
                  draw(st.sampled_from(OVERFLOWS)), draw(st.integers(-4, 8)))


@settings(max_examples=200, deadline=None)
@given(fmt=formats(), from_scale=st.integers(-4, 40), seed=st.integers(0, 2 ** 32 - 1))
def test_convert_equals_scalar_functions(fmt, from_scale, seed):
    rng = np.random.default_rng(seed)
    # Words of several magnitudes, plus exact ties of the shift, so every path is taken.
    words = np.concatenate([rng.integers(-2 ** 40, 2 ** 40, 40), rng.integers(-5000, 5000, 40),
                            np.array([0, 1, -1])]).astype(np.int64)
    shift = from_scale - fmt.scale
    if shift > 0:
        ties = (rng.integers(-1000, 1000, 20) << shift) + (1 << (shift - 1))
        words = np.concatenate([words, ties.astype(np.int64)])
    else:
        words = words >> 24  # left shifts must stay inside 62 bits
    got, count = fmt.convert(words, from_scale)
    lo, hi, width, signed, wrap = fmt.code()
    want, want_count = _convert_scalar(words, shift, fmt.round_code, lo, hi, width, signed, wrap)
    assert got.dtype == np.int64
    assert np.array_equal(got, want)
    assert count == want_count


def test_convert_hand_case():
    # scale 4 -> u1.2 half_even saturate (words 0..7): 8/16 = 2 LSB exactly; 5/16 = 1.25 LSB -> 1;
    # 6/16 = 1.5 LSB -> 2 (even); 10/16 = 2.5 LSB -> 2 (even); 32/16 = 8 LSB saturates to 7
    fmt = Format(False, 1, 2, "half_even", "saturate")
    out, n = fmt.convert([8, 5, 6, 10, 32], 4)
    assert out.tolist() == [2, 1, 2, 2, 7] and n == 1


# ---------------------------------------------------------------------------------------------
# quantize_const


@pytest.mark.parametrize("value, floor, half_up, half_even", [
    (0.375, 1, 2, 2),     # 1.5 LSB of u2.2
    (0.625, 2, 3, 2),     # 2.5 LSB
    (0.3, 1, 1, 1),       # 1.2 LSB
    (0.7, 2, 3, 3),       # 2.8 LSB
    (-0.375, -2, -1, -2),  # -1.5 LSB (signed format)
    (-0.625, -3, -2, -2),  # -2.5 LSB
])
def test_quantize_const_ties(value, floor, half_up, half_even):
    for rounding, word in (("floor", floor), ("half_up", half_up), ("half_even", half_even)):
        assert Format(True, 2, 2, rounding).quantize_const(value) == word


def test_quantize_const_is_exact_for_binary_fractions_and_uses_unit_and_gain():
    # 0.1 is not a binary fraction: its float64 is slightly above 0.1, so 0.1 * 2**20 rounds up.
    assert Format(False, 0, 20, "floor").quantize_const(0.1) == math.floor(Fraction(0.1) * 2 ** 20)
    assert Format(False, 0, 8, gain=4).quantize_const(2 ** -10) == 2 ** 2      # 2^-10 * 2^12
    assert Format(False, 8, 0, unit=0.5).quantize_const(0.75) == 2             # 1.5 units -> 2
    assert Format(False, 8, 0, "half_even", unit=0.5).quantize_const(0.75) == 2
    assert Format(False, 8, 0, "floor", unit=0.5).quantize_const(0.75) == 1


def test_quantize_const_refuses_what_does_not_fit():
    with pytest.raises(ParameterError, match="H\\[0\\].*word 16.*u0.4"):
        Format(False, 0, 4).quantize_const(1.0, "H[0]")
    with pytest.raises(ParameterError, match="outside"):
        Format(False, 0, 4).quantize_const(0.99)       # 15.84 rounds up to 16
    assert Format(False, 0, 4, "floor").quantize_const(0.99) == 15
    with pytest.raises(ParameterError, match="outside"):
        Format(False, 2, 2).quantize_const(-0.25)       # unsigned
    with pytest.raises(ParameterError, match="not finite"):
        Format(False, 2, 2).quantize_const(float("nan"))
    with pytest.raises(ParameterError, match="not finite"):
        Format(False, 2, 2).quantize_const(float("inf"))


# ---------------------------------------------------------------------------------------------
# isqrt


@settings(max_examples=300, deadline=None)
@given(n=st.integers(0, 2 ** 63 - 1))
def test_isqrt_against_math_isqrt(n):
    assert isqrt(np.int64(n)) == math.isqrt(n)


def test_isqrt_edges_and_many_values():
    edges = [0, 1, 2, 3, 4, 15, 16, 17, 2 ** 62 - 1, 2 ** 62, 2 ** 63 - 1]
    squares = [k * k + d for k in (1, 2, 3, 1000, 2 ** 31 - 1, 3037000499) for d in (-1, 0, 1)]
    rng = np.random.default_rng(0)
    values = np.array(edges + squares + rng.integers(0, 2 ** 63 - 1, 2000, dtype=np.int64).tolist()
                      + rng.integers(0, 2 ** 34, 2000).tolist(), dtype=np.int64)
    assert _isqrt_all(values).tolist() == [math.isqrt(int(v)) for v in values]
    assert isqrt(np.int64(-5)) == 0  # defined as 0 for n <= 0 (the kernels never pass one)


# ---------------------------------------------------------------------------------------------
# Format geometry, text, dict round trip, validation


def test_format_geometry():
    f = Format(True, 1, 16)
    assert (f.width, f.scale, f.lo, f.hi) == (18, 16, -2 ** 17, 2 ** 17 - 1)
    assert f.lsb == 2.0 ** -16 and f.value_range() == (-2.0, 2.0 - 2.0 ** -16)
    assert f.label() == "s1.16" and f.describe() == "s1.16 half_up saturate"
    assert f.holds(-1.0, 1.5) and not f.holds(-2.5, 0.0) and not f.holds(0.0, 2.0)
    g = Format(False, 0, 20, "floor", "wrap", gain=16)
    assert g.scale == 36 and g.label() == "u0.20*2^16" and g.wrap and g.round_code == FLOOR
    assert g.code() == (0, 2 ** 20 - 1, 20, False, True)
    assert Format(False, -3, 19).value_range() == (0.0, 0.125 - 2.0 ** -19)  # 16 bits below 1/8
    assert np.array_equal(f.to_float([2 ** 16, -2 ** 15]), [1.0, -0.5])
    assert bits_for(0) == 1 and bits_for(255) == 8 and bits_for(256) == 9


def test_dtype_holds_every_word_of_the_format():
    # Every width and sign: the type the models store the words in holds lo .. hi, and it is
    # int32 exactly when both ends fit 32 signed bits.
    for signed in (False, True):
        for width in range(1, 63):
            f = Format(signed, width - int(signed) - 8, 8)
            info = np.iinfo(f.dtype)
            assert info.min <= f.lo and f.hi <= info.max, f.label()
            fits = -2 ** 31 <= f.lo and f.hi <= 2 ** 31 - 1
            assert f.dtype == (np.int32 if fits else np.int64), f.label()
            words = np.array([f.lo, f.hi, f.lo + 1, f.hi - 1]).astype(f.dtype)
            assert words.tolist() == [f.lo, f.hi, f.lo + 1, f.hi - 1]  # stored exactly
    assert Format(False, 7, 24).dtype == np.int32 and Format(False, 8, 24).dtype == np.int64  # u31 / u32
    assert Format(True, 7, 24).dtype == np.int32 and Format(True, 8, 24).dtype == np.int64  # s32 / s33
    assert words_dtype([Format(False, 1, 16), Format(True, 1, 20)]) == np.int32
    assert words_dtype([Format(False, 1, 16), Format(False, 2, 32)]) == np.int64


def test_format_dict_round_trip():
    for f in (Format(True, 1, 16), Format(False, 8, 4, "floor", "wrap", gain=-2, unit=1 / 255)):
        assert Format.from_dict(f.to_dict()) == f
    assert "gain" not in Format(True, 1, 16).to_dict() and "unit" not in Format(True, 1, 16).to_dict()


@pytest.mark.parametrize("kwargs, match", [
    (dict(signed=False, int_bits=1, frac_bits=-1), "frac_bits must be >= 0"),
    (dict(signed=False, int_bits=0, frac_bits=0), "width of 0 bits"),
    (dict(signed=False, int_bits=-4, frac_bits=3), "width of -1 bits"),
    (dict(signed=True, int_bits=40, frac_bits=30), "at most 62"),
    (dict(signed=False, int_bits=1.5, frac_bits=3), "int_bits must be an integer"),
    (dict(signed=False, int_bits=True, frac_bits=3), "int_bits must be an integer"),
    (dict(signed=False, int_bits=1, frac_bits=3, gain=0.5), "gain must be an integer"),
    (dict(signed=False, int_bits=1, frac_bits=3, rounding="nearest"), "rounding must be one of"),
    (dict(signed=False, int_bits=1, frac_bits=3, overflow="clip"), "overflow must be one of"),
    (dict(signed=False, int_bits=1, frac_bits=3, unit=0.0), "unit must be positive"),
    (dict(signed=False, int_bits=1, frac_bits=3, unit=float("inf")), "unit must be positive"),
])
def test_format_validation(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Format(**kwargs)


def test_format_from_dict_errors_name_the_stage():
    with pytest.raises(ParameterError, match="stage 'y': unknown format keys \\['fracbits'\\]"):
        Format.from_dict({"signed": False, "int_bits": 1, "fracbits": 3}, name="stage 'y'")
    with pytest.raises(ParameterError, match="stage 'y': format needs \\['frac_bits'\\]"):
        Format.from_dict({"signed": False, "int_bits": 1}, name="stage 'y'")
    with pytest.raises(ParameterError, match="stage 'y': format frac_bits must be >= 0"):
        Format.from_dict({"signed": False, "int_bits": 1, "frac_bits": -2}, name="stage 'y'")
    with pytest.raises(ParameterError, match="stage 'y': a format must be a table"):
        Format.from_dict(16, name="stage 'y'")


@pytest.mark.parametrize("rounding", ROUNDINGS)
def test_round_up_is_the_rule_of_the_compiled_round_shift(rounding):
    # round_up (Python: constants, convert, the power table) and round_shift (numba kernels) are
    # two statements of one rule: they agree on every word and shift, and on fractions and floats.
    code = ROUNDINGS.index(rounding)
    for shift in range(1, 5):
        for v in range(-70, 70):
            q, r = v >> shift, v - ((v >> shift) << shift)
            want = int(round_shift(np.int64(v), shift, code))
            assert q + int(round_up(r, 1 << (shift - 1), q, rounding)) == want
            x = Fraction(v, 1 << shift)
            assert q + int(round_up(x - q, Fraction(1, 2), q, rounding)) == want
            assert q + int(round_up(float(x - q), 0.5, float(q), rounding)) == want


def test_isqrt_at_every_kind_of_square_boundary():
    # The root is taken in double precision and corrected: check k^2 - 1, k^2, k^2 + 1 and
    # (k + 1)^2 - 1 for many large k, where a double no longer holds n exactly.
    rng = np.random.default_rng(1)
    k = np.concatenate([rng.integers(1 << 26, 3037000499, 3000), np.arange(3037000499 - 300, 3037000500)])
    n = np.concatenate([k * k - 1, k * k, k * k + 1, (k + 1) * (k + 1) - 1]).astype(np.int64)
    n = n[n >= 0]  # (k + 1)^2 - 1 wraps for the largest k
    assert _isqrt_all(n).tolist() == [math.isqrt(int(v)) for v in n]
