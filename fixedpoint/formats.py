"""Fixed-point formats and the exact integer rules that the integer model and the hardware share.

A :class:`Format` says how one stage stores its samples: an integer word of
``signed + int_bits + frac_bits`` bits that represents ``word * unit / 2**(frac_bits + gain)`` in
golden units. ``gain`` is the power-of-two stage gain of SPEC section 3 (a stage whose values are
tiny stores them multiplied by ``2**gain``); ``unit`` is a non-power-of-two input scale (the ESTMD
retina works in grey levels, ``unit = 1/255``). Both are free in hardware: they only move the
binary point.

Re-quantisation from ``s`` to ``t`` fractional bits (``s > t``) is a right shift by ``s - t`` with
the format's rounding, then the format's overflow rule:

``floor``      (AP_TRN)       ``v >> n``
``half_up``    (AP_RND)       ``(v + 2**(n-1)) >> n``          ties toward +inf
``half_even``  (AP_RND_CONV)  ties to the even result

``saturate`` clips to the word's range, ``wrap`` keeps the low ``width`` bits (two's complement
when signed). Both are counted: overflow is never silent.

The scalar functions :func:`round_shift` and :func:`fit` are numba-compiled and are the definition
used by every integer kernel; :meth:`Format.convert` is the same rule vectorised over numpy arrays.
"""

from dataclasses import dataclass
from fractions import Fraction
import math

import numba
import numpy as np

from emdfx_base.errors import ParameterError

__all__ = [
    "Format", "ROUNDINGS", "OVERFLOWS", "FLOOR", "HALF_UP", "HALF_EVEN",
    "round_shift", "round_up", "fit", "requantize", "isqrt", "bits_for", "fit_code", "q_code", "lp_step",
    "words_dtype",
]

ROUNDINGS = ("floor", "half_up", "half_even")
OVERFLOWS = ("wrap", "saturate")
FLOOR, HALF_UP, HALF_EVEN = 0, 1, 2


@dataclass(frozen=True)
class Format:
    """One stage's fixed-point format.

    Parameters
    ----------
    signed : bool
        Two's complement when true (one sign bit on top of ``int_bits``).
    int_bits : int
        Integer bits, not counting the sign bit. May be negative for values known to be small.
    frac_bits : int
        Fractional bits.
    rounding : {"floor", "half_up", "half_even"}
        Rounding used when this stage drops fractional bits.
    overflow : {"wrap", "saturate"}
        What happens to values outside the word's range.
    gain : int
        Power-of-two stage gain: the word holds ``value * 2**gain``.
    unit : float
        Golden value of one integer unit at gain 0 (1.0 except for grey-level stages).
    """

    signed: bool
    int_bits: int
    frac_bits: int
    rounding: str = "half_up"
    overflow: str = "saturate"
    gain: int = 0
    unit: float = 1.0

    def __post_init__(self):
        for name in ("int_bits", "frac_bits", "gain"):
            if not isinstance(getattr(self, name), (int, np.integer)) or isinstance(getattr(self, name), bool):
                raise ParameterError(f"format {name} must be an integer, got {getattr(self, name)!r}")
        if self.frac_bits < 0:
            raise ParameterError(f"format frac_bits must be >= 0, got {self.frac_bits}")
        if self.width < 1:
            raise ParameterError(f"format {self.label()} has a word width of {self.width} bits; it needs at least 1")
        if self.width > 62:
            raise ParameterError(f"format {self.label()} is {self.width} bits wide; at most 62 are supported")
        if self.rounding not in ROUNDINGS:
            raise ParameterError(f"format rounding must be one of {ROUNDINGS}, got {self.rounding!r}")
        if self.overflow not in OVERFLOWS:
            raise ParameterError(f"format overflow must be one of {OVERFLOWS}, got {self.overflow!r}")
        if not (self.unit > 0 and math.isfinite(self.unit)):
            raise ParameterError(f"format unit must be positive and finite, got {self.unit!r}")

    # -- geometry -------------------------------------------------------------------------
    @property
    def width(self):
        """Word width in bits."""
        return int(self.signed) + self.int_bits + self.frac_bits

    @property
    def scale(self):
        """Binary exponent of one LSB: ``word = value * 2**scale / unit``."""
        return self.frac_bits + self.gain

    @property
    def lo(self):
        """Smallest word."""
        return -(1 << (self.width - 1)) if self.signed else 0

    @property
    def hi(self):
        """Largest word."""
        return (1 << (self.width - 1)) - 1 if self.signed else (1 << self.width) - 1

    @property
    def lsb(self):
        """Value of one LSB in golden units."""
        return self.unit * 2.0 ** -self.scale

    @property
    def round_code(self):
        return ROUNDINGS.index(self.rounding)

    @property
    def wrap(self):
        return self.overflow == "wrap"

    @property
    def dtype(self):
        """The numpy integer type the models store this format's words in: ``int32`` when every
        word ``lo .. hi`` fits it, else ``int64`` (at most 62 bits). Exact either way; half the
        memory traffic of int64 for the usual widths (narrower types would each need one more
        compiled kernel and gain little at the default formats, 14 to 25 bits)."""
        return np.dtype(np.int32) if (self.lo >= -(1 << 31) and self.hi < (1 << 31)) else np.dtype(np.int64)

    def code(self):
        """``(lo, hi, width, signed, wrap)``: what a numba kernel needs for :func:`fit`."""
        return (self.lo, self.hi, self.width, self.signed, self.wrap)

    def kernel_code(self):
        """``(lo, hi, width, signed, wrap, scale, rounding)`` as ints: a format inside a numba kernel.

        The tuple :func:`fit_code`, :func:`q_code` and :func:`lp_step` take.
        """
        return (int(self.lo), int(self.hi), int(self.width), int(self.signed), int(self.wrap),
                int(self.scale), int(self.round_code))

    def label(self):
        """Short text form, e.g. ``s1.16`` or ``u0.16*2^16``."""
        text = f"{'s' if self.signed else 'u'}{self.int_bits}.{self.frac_bits}"
        if self.gain:
            text += f"*2^{self.gain}"
        return text

    def describe(self):
        return f"{self.label()} {self.rounding} {self.overflow}"

    def value_range(self):
        """``(min, max)`` representable, in golden units."""
        return self.lo * self.lsb, self.hi * self.lsb

    def holds(self, lo, hi):
        """True when golden values in ``[lo, hi]`` fit without overflow."""
        vlo, vhi = self.value_range()
        return vlo <= lo + 1e-300 and hi <= vhi

    # -- conversions ----------------------------------------------------------------------
    def quantize_const(self, value, name="constant"):
        """Integer word of a constant, rounded exactly with this format's rounding.

        Constants never wrap or saturate: one that does not fit is a configuration error.
        """
        if not math.isfinite(value):
            raise ParameterError(f"{name}: constant {value!r} is not finite")
        exact = Fraction(value) / Fraction(self.unit) * Fraction(2) ** self.scale
        word = _round_fraction(exact, self.rounding)
        if not (self.lo <= word <= self.hi):
            raise ParameterError(
                f"{name}: constant {value!r} needs word {word}, outside format {self.label()} "
                f"[{self.lo}, {self.hi}]; widen its integer bits")
        return word

    def to_float(self, words):
        """Golden-unit float view of integer words."""
        return np.asarray(words, dtype=np.float64) * self.lsb

    def convert(self, words, from_scale):
        """Vectorised re-quantisation of ``words`` (LSB ``2**-from_scale``) into this format.

        Returns ``(out, overflow_count)``; ``out`` is int64.
        """
        v = np.asarray(words, dtype=np.int64)
        shift = from_scale - self.scale
        if shift > 0:
            q = v >> shift
            v = q + round_up(v - (q << shift), np.int64(1) << (shift - 1), q, self.rounding)
        elif shift < 0:
            v = v << (-shift)
        bad = (v < self.lo) | (v > self.hi)
        count = int(np.count_nonzero(bad))
        if count:
            if self.wrap:
                m = np.int64((1 << self.width) - 1)
                v = v & m
                if self.signed:
                    v = np.where(v > self.hi, v - (np.int64(1) << self.width), v)
            else:
                v = np.clip(v, self.lo, self.hi)
        return v.astype(np.int64), count

    # -- TOML -----------------------------------------------------------------------------
    def to_dict(self):
        d = {"signed": self.signed, "int_bits": self.int_bits, "frac_bits": self.frac_bits,
             "rounding": self.rounding, "overflow": self.overflow}
        if self.gain:
            d["gain"] = self.gain
        if self.unit != 1.0:
            d["unit"] = self.unit
        return d

    @classmethod
    def from_dict(cls, d, name="format"):
        if not isinstance(d, dict):
            raise ParameterError(f"{name}: a format must be a table of keys, got {d!r}")
        known = {"signed", "int_bits", "frac_bits", "rounding", "overflow", "gain", "unit"}
        extra = set(d) - known
        if extra:
            raise ParameterError(f"{name}: unknown format keys {sorted(extra)}; known: {sorted(known)}")
        missing = {"signed", "int_bits", "frac_bits"} - set(d)
        if missing:
            raise ParameterError(f"{name}: format needs {sorted(missing)}")
        try:
            return cls(**d)
        except ParameterError as exc:
            raise ParameterError(f"{name}: {exc}") from None
        except TypeError as exc:
            raise ParameterError(f"{name}: {exc}") from None


def round_up(rem, half, q, rounding):
    """Whether ``q + rem`` rounds up to ``q + 1``: the rounding rules on a floor ``q`` and its
    remainder ``0 <= rem < 2 * half`` (``half`` is half a step).

    The one statement of the rules in Python, for scalars or numpy arrays of exact integers,
    fractions or floats (:meth:`Format.quantize_const`, :meth:`Format.convert`, the ESTMD
    power table); the numba kernels' :func:`round_shift` is its compiled twin (tested against it).
    """
    if rounding == "floor":
        return np.zeros(np.shape(rem), dtype=bool) if np.ndim(rem) else False
    return (rem > half) | ((rem == half) & ((rounding == "half_up") | (q % 2 == 1)))


def _round_fraction(x, rounding):
    """Round an exact rational with one of the three rounding rules."""
    fl = math.floor(x)
    return int(fl) + int(round_up(x - fl, Fraction(1, 2), fl, rounding))


def words_dtype(formats):
    """One numpy integer type holding the words of every format in ``formats``
    (:attr:`Format.dtype`: ``int32`` when they all fit it, else ``int64``)."""
    return np.result_type(np.int32, *(f.dtype for f in formats))


def bits_for(n):
    """Unsigned bits needed to hold integers 0..n."""
    return max(1, int(n).bit_length())


@numba.njit(cache=True, inline="always")
def round_shift(v, shift, rounding):
    """``v * 2**-shift`` rounded to an integer (``shift <= 0`` is an exact left shift)."""
    # Branch-free (the remainder is data: a branch on it is mispredicted half the time), and
    # free of branches on the format too, so that a kernel's loop of these vectorises. With
    # v = q 2**n + r (0 <= r < 2**n, n = right, half = 2**(n-1)): floor((v + half) / 2**n) is q
    # + (r >= half), ties up; floor((v + half - 1 + (q & 1)) / 2**n) is q + (r > half or r = half
    # and q odd), ties to even; floor adds nothing. Five operations a word, the format's part
    # (add, odd) loop-invariant (the rule of round_up, tested against exact rationals).
    left = max(-shift, 0)
    right = max(shift, 0)
    v = v << left
    half = (np.int64(1) << right) >> 1  # 0 when right = 0: then nothing rounds
    odd = np.int64((rounding == HALF_EVEN) & (right > 0))
    add = (half if rounding != FLOOR else np.int64(0)) - odd
    return (v + add + ((v >> right) & odd)) >> right


@numba.njit(cache=True, inline="always")
def fit(v, lo, hi, width, signed, wrap):
    """Apply a format's overflow rule. Returns ``(word, overflowed)``.

    Branch-free: the saturated and the wrapped word are both formed and one selected (``lo`` is
    ``-2**(width-1)`` when signed, else 0, so the wrap is ``((v - lo) mod 2**width) + lo``).
    """
    sat = min(max(v, lo), hi)
    wrapped = ((v - lo) & ((np.int64(1) << width) - 1)) + lo
    return (wrapped if wrap else sat), sat != v


@numba.njit(cache=True, inline="always")
def requantize(v, shift, rounding, lo, hi, width, signed, wrap):
    """:func:`round_shift` then :func:`fit`: the one re-quantisation step of every stage."""
    return fit(round_shift(v, shift, rounding), lo, hi, width, signed, wrap)


@numba.njit(cache=True, inline="always")
def isqrt(n):
    """Floor of the square root of a non-negative int64, exactly (the hardware's bit-serial root).

    The double-precision root, then corrected by one where it landed beside the floor: exact
    for every ``n < 2**63`` (the root is below ``2**31.5``, and a double's root of a rounded
    ``n`` is within one of it), and branch-free, so loops of it vectorise. Tested against the
    exact root (``tests/test_fixedpoint_formats.py``) on edges and random values.
    """
    if n <= 0:
        return np.int64(0)
    r = np.int64(np.sqrt(np.float64(n)))
    r -= np.int64(r * r > n)
    # 3037000499 = isqrt(2**63 - 1): one more would overflow the square
    r += np.int64((r < 3037000499) & ((r + 1) * (r + 1) <= n))
    return r


# --- the same rules on a format's kernel_code() tuple (what the integer kernels call) ----------

@numba.njit(cache=True, inline="always")
def fit_code(v, F):
    """``fit_F(v)`` for ``F = Format.kernel_code()``. Returns ``(word, overflowed)``."""
    return fit(v, F[0], F[1], F[2], F[3], F[4])


@numba.njit(cache=True, inline="always")
def q_code(v, from_scale, F):
    """``q_F(v, s)``: re-quantise a word of scale ``from_scale`` into ``F = Format.kernel_code()``."""
    return requantize(v, from_scale - F[5], F[6], F[0], F[1], F[2], F[3], F[4])


@numba.njit(cache=True, inline="always")
def lp_step(z, x, a, a_scale, Z):
    """The ``LP`` update of ``docs/integer-model.md``: ``fit_Z(z + rs(a (x - z), A, Z.rounding))``.

    ``x`` is already at the state's scale; ``Z = Format.kernel_code()``. Shared by every recursive
    stage of both integer models. Returns ``(z_new, overflowed)``.
    """
    return fit_code(z + round_shift(a * (x - z), a_scale, Z[6]), Z)
