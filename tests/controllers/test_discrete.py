"""The discrete double integrator of eq:discrete."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.discrete import DiscreteModel, double_integrator, validate_sample_time
from controllers.errors import ParameterError

finite = st.floats(-10.0, 10.0, allow_nan=False)


def test_known_values_at_ts_0_1() -> None:
    A, B = double_integrator(0.1)
    assert A.shape == (6, 6) and B.shape == (6, 3)
    np.testing.assert_allclose(A[:3, 3:], 0.1 * np.eye(3))
    np.testing.assert_allclose(A[:3, :3], np.eye(3))
    np.testing.assert_allclose(A[3:, :3], 0.0)
    np.testing.assert_allclose(B[:3], 0.005 * np.eye(3))
    np.testing.assert_allclose(B[3:], 0.1 * np.eye(3))


@settings(max_examples=50, deadline=None)
@given(
    st.lists(finite, min_size=6, max_size=6),
    st.lists(finite, min_size=3, max_size=3),
    st.floats(0.01, 1.0),
)
def test_exact_for_constant_acceleration(xi, a, ts) -> None:
    """One step equals the closed form p + v ts + a ts^2 / 2, v + a ts."""
    xi, a = np.array(xi), np.array(a)
    nxt = DiscreteModel(ts).step(xi, a)
    np.testing.assert_allclose(nxt[:3], xi[:3] + xi[3:] * ts + 0.5 * a * ts**2, atol=1e-12)
    np.testing.assert_allclose(nxt[3:], xi[3:] + a * ts, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.01, 1.0))
def test_two_steps_are_one_step_of_twice_the_time(ts) -> None:
    A1, B1 = double_integrator(ts)
    A2, B2 = double_integrator(2 * ts)
    np.testing.assert_allclose(A1 @ A1, A2, atol=1e-12)
    np.testing.assert_allclose(A1 @ B1 + B1, B2, atol=1e-12)


@pytest.mark.parametrize("bad", [0.0, -0.1, math.nan, math.inf, 20.0, "fast", None])
def test_bad_sample_time_is_named(bad) -> None:
    with pytest.raises(ParameterError, match="ts"):
        validate_sample_time(bad)


def test_model_matrices_are_read_only() -> None:
    model = DiscreteModel(0.2)
    with pytest.raises(ValueError):
        model.A[0, 0] = 2.0
