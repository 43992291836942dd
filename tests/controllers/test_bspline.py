"""The references' own B-splines against scipy's, and the laws of a B-spline basis."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import BSpline as ScipyBSpline

from controllers.errors import ParameterError
from controllers.references.bspline import BSpline


def clamped_knots(rng: np.random.Generator, k: int, n_inner: int) -> np.ndarray:
    inner = np.sort(rng.uniform(0.0, 10.0, n_inner))
    return np.concatenate([np.zeros(k + 1), inner, np.full(k + 1, 10.0)])


@pytest.mark.parametrize("k", range(8))
def test_values_and_every_derivative_match_scipys(k):
    rng = np.random.default_rng(k)
    for n_inner in (0, 1, 5):
        t = clamped_knots(rng, k, n_inner)
        c = rng.normal(size=(t.size - k - 1, 3))
        # inside, outside, at every knot, at both ends
        x = np.concatenate([rng.uniform(-1.0, 11.0, 100), t, [0.0, 10.0]])
        ours, theirs = BSpline(t, c, k), ScipyBSpline(t, c, k, extrapolate=False)
        for nu in range(k + 1):
            expected = theirs.derivative(nu)(x) if nu else theirs(x)
            got = ours.derivative(nu)(x)
            one_at_a_time = np.array([ours.derivative(nu)(np.array([v]))[0] for v in x])
            assert np.array_equal(np.isnan(got), np.isnan(expected))
            inside = ~np.isnan(expected[:, 0])
            scale = 1.0 + np.abs(expected[inside])
            np.testing.assert_array_less(np.abs(got[inside] - expected[inside]) / scale, 1e-10)
            np.testing.assert_array_less(
                np.abs(one_at_a_time[inside] - expected[inside]) / scale, 1e-10
            )


def test_nan_off_the_base_interval_and_at_nan():
    t = np.array([0.0, 0.0, 1.0, 2.0, 2.0])
    spline = BSpline(t, [1.0, 2.0, 3.0], 1)
    values = spline(np.array([-1e-9, 0.0, 2.0, 2.0 + 1e-9, np.nan]))
    assert np.isnan(values[[0, 3, 4]]).all() and np.isfinite(values[[1, 2]]).all()
    for v in (-1e-9, 2.0 + 1e-9, math.nan):
        assert np.isnan(spline(v))


def test_the_basis_is_a_partition_of_unity_and_reproduces_a_polynomial():
    rng = np.random.default_rng(7)
    k = 7
    t = clamped_knots(rng, k, 6)
    m = t.size - k - 1
    x = np.linspace(0.0, 10.0, 57)
    basis = BSpline(t, np.eye(m), k)
    np.testing.assert_allclose(basis(x).sum(axis=1), 1.0, atol=1e-12)
    # a line's coefficients are the Greville abscissae: the spline is the line itself
    greville = np.array([t[i + 1 : i + k + 1].mean() for i in range(m)])
    line = BSpline(t, 2.0 * greville - 1.0, k)
    np.testing.assert_allclose(line(x), 2.0 * x - 1.0, atol=1e-10)
    np.testing.assert_allclose(line.derivative(1)(x), 2.0, atol=1e-9)


def test_the_shape_follows_x_and_the_coefficients():
    t = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    scalar = BSpline(t, [0.0, 1.0, 4.0], 2)
    vector = BSpline(t, np.ones((3, 2)), 2)
    assert scalar(0.5).shape == () and scalar(np.zeros((2, 3))).shape == (2, 3)
    assert vector(0.5).shape == (2,) and vector(np.zeros(4)).shape == (4, 2)


@pytest.mark.parametrize(
    "t,c,k,match",
    [
        ([0.0, 1.0, 0.5, 2.0], [1.0, 2.0], 1, "non-decreasing"),
        ([0.0, 0.0, 1.0, 1.0], [1.0, 2.0, 3.0], 1, "need 2 >= 2 coefficients"),
        ([0.0, 0.0, 1.0, 1.0], [1.0, 2.0], -1, "degree"),
        ([1.0, 1.0, 1.0, 1.0], [1.0, 2.0], 1, "empty"),
    ],
)
def test_a_bad_spline_is_refused_naming_the_value(t, c, k, match):
    with pytest.raises(ParameterError, match=match):
        BSpline(t, c, k)


def test_derivative_order_beyond_the_degree_is_refused():
    spline = BSpline([0.0, 0.0, 1.0, 1.0], [0.0, 1.0], 1)
    with pytest.raises(ParameterError, match="derivative order 2"):
        spline.derivative(2)
