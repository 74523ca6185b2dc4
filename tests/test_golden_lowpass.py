"""Tests of the first-order lowpass recursion (golden/lowpass.py, SPEC section 1).

``lowpass`` runs the recursion in a numba kernel; here it is checked against the recursion
written sample by sample in Python, which does the same three IEEE operations per sample, so
the two agree to the last bit.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emdfx_base.errors import ParameterError
from golden.lowpass import alpha, lowpass


def ref_lowpass(x, a, zi=None):
    """``y[n] = y[n-1] + a (x[n] - y[n-1])`` along axis 0, one sample at a time."""
    x = np.asarray(x, dtype=np.float64)
    y = np.empty_like(x)
    for idx in np.ndindex(x.shape[1:]):
        prev = None if zi is None else float(np.broadcast_to(zi, x.shape[1:])[idx])
        for n in range(x.shape[0]):
            v = float(x[(n,) + idx])
            prev = v if prev is None else prev + a * (v - prev)
            y[(n,) + idx] = prev
    return y


def test_alpha():
    assert alpha(40.0, 30.0) == 1.0 - math.exp(-(1000.0 / 30.0) / 40.0)
    for tau, fps in [(0.0, 30.0), (-1.0, 30.0), (float("nan"), 30.0), (40.0, 0.0), (40.0, float("inf"))]:
        with pytest.raises(ParameterError):
            alpha(tau, fps)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 16), T=st.integers(1, 9), with_zi=st.booleans(),
       a=st.floats(1e-6, 1.0))
def test_lowpass_equals_the_sample_loop_to_the_last_bit(seed, T, with_zi, a):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((T, 3, 4))
    zi = rng.standard_normal((3, 4)) if with_zi else None
    np.testing.assert_array_equal(lowpass(x, a, zi=zi), ref_lowpass(x, a, zi))


def test_lowpass_by_hand():
    np.testing.assert_array_equal(lowpass([1.0, 0.0, 0.0], 0.5), [1.0, 0.5, 0.25])
    np.testing.assert_array_equal(lowpass([1.0, 0.0], 0.5, zi=3.0), [2.0, 1.0])


@pytest.mark.parametrize("axis", [0, 1, 2, -1])
def test_lowpass_along_any_axis(axis):
    rng = np.random.default_rng(1)
    x = rng.standard_normal((4, 5, 6))
    moved = np.moveaxis(x, axis, 0)
    zi = rng.standard_normal(moved.shape[1:])
    got = lowpass(x, 0.3, axis=axis, zi=zi)
    assert got.shape == x.shape
    np.testing.assert_array_equal(np.moveaxis(got, axis, 0), ref_lowpass(moved, 0.3, zi))


def test_lowpass_chunks_equal_whole_and_input_untouched():
    rng = np.random.default_rng(2)
    x = rng.standard_normal((10, 7))
    keep = x.copy()
    whole = lowpass(x, 0.2)
    first = lowpass(x[:4], 0.2)
    rest = lowpass(x[4:], 0.2, zi=first[-1])
    np.testing.assert_array_equal(np.concatenate([first, rest]), whole)
    np.testing.assert_array_equal(x, keep)
    # a scalar state broadcasts over the frame; a non-contiguous input is accepted
    np.testing.assert_array_equal(lowpass(x[:, ::2], 0.2, zi=0.5), ref_lowpass(x[:, ::2], 0.2, 0.5))


def test_lowpass_empty():
    assert lowpass(np.zeros((0, 3)), 0.5).shape == (0, 3)
