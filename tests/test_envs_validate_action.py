"""``validate_action``'s plain-float path for float arrays of the space's shape gives what
its definition (float64, then clipped to [-1, 1]) gives, bit for bit, at every scale."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from spil.envs.core.actions import validate_action

SPACE = spaces.Box(-1.0, 1.0, shape=(7,), dtype=np.float32)


def _definition(action) -> np.ndarray:
    return np.minimum(np.maximum(np.asarray(action, dtype=np.float64), -1.0), 1.0)


@settings(max_examples=100, deadline=None)
@given(
    a=st.sampled_from([np.float16, np.float32, np.float64]).flatmap(
        lambda dt: hnp.arrays(dt, 7, elements=st.floats(width=np.dtype(dt).itemsize * 8))
    )
)
def test_float_actions_equal_the_definition(a):
    if not np.isfinite(a).all():
        with pytest.raises(ValueError, match="NaN or inf"):
            validate_action(a, SPACE)
        return
    got = validate_action(a, SPACE)
    want = _definition(a)
    assert got.dtype == np.float64 and got.shape == (7,)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.signbit(got), np.signbit(want))  # -0.0 stays -0.0


def test_finite_entries_whose_sum_overflows_are_accepted():
    a = np.array([1e308, 1e308, -0.5, 0.0, -0.0, 2.0, -3.0])
    np.testing.assert_array_equal(validate_action(a, SPACE), [1, 1, -0.5, 0, 0, 1, -1])


@pytest.mark.parametrize(
    "bad, error",
    [
        (np.zeros((7, 1), np.float32), ValueError),
        (np.zeros(6, np.float32), ValueError),
        (np.array([np.nan] + [0.0] * 6), ValueError),
        (np.array(["a"] * 7), TypeError),
    ],
)
def test_bad_actions_raise(bad, error):
    with pytest.raises(error, match="action"):
        validate_action(bad, SPACE)
