"""U, V and V-tilde (eq:orginal_input_constr, eq:constraint_in_v, eq:constraint_convex)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.errors import ParameterError
from controllers.flatness import h_psi, phi_psi
from controllers.input_sets import (
    in_u,
    in_v,
    in_v_tilde,
    in_v_tilde_as_printed,
    v_tilde_volume,
)
from controllers.limits import InputLimits

LIMITS = InputLimits()


def _uniform_in_bounding_box(n, rng, limits=LIMITS):
    r = limits.thrust_max * math.sin(limits.tilt_max_rad)
    lo = np.array([-r, -r, -limits.g])
    hi = np.array([r, r, limits.thrust_max - limits.g])
    return rng.uniform(lo, hi, size=(n, 3)), float(np.prod(hi - lo))


def test_table_one_defaults():
    assert LIMITS.thrust_max == pytest.approx(19.62)
    assert LIMITS.roll_max_rad == pytest.approx(0.1745, abs=1e-4)
    assert LIMITS.tilt_max_rad == LIMITS.pitch_max_rad


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"roll_max_rad": 0.0}, "roll_max_rad"),
        ({"pitch_max_rad": math.pi / 2}, "pitch_max_rad"),
        ({"thrust_max": 9.0}, "thrust_max"),
        ({"thrust_max": float("nan")}, "thrust_max"),
    ],
)
def test_bad_limits_name_the_parameter(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        InputLimits(**kwargs)


def test_v_is_not_convex_but_not_by_the_papers_pair():
    T, phi, theta = LIMITS.thrust_max, LIMITS.roll_max_rad, LIMITS.pitch_max_rad
    # The paper's v+- = h([T_max, +-phi_max, +-theta_max]) with both signs flipped together
    # are mirror images: their midpoint (0, 0, T cos(phi) cos(theta) - g) is in V.
    plus, minus = h_psi([T, phi, theta]), h_psi([T, -phi, -theta])
    assert in_v(plus, 0.0, LIMITS) and in_v(minus, 0.0, LIMITS)
    assert in_v((plus + minus) / 2, 0.0, LIMITS)
    # Flipping only the pitch does show it: the midpoint needs a roll above phi_max.
    minus = h_psi([T, phi, -theta])
    assert in_v(minus, 0.0, LIMITS)
    mid = (plus + minus) / 2
    assert not in_v(mid, 0.0, LIMITS)
    assert phi_psi(mid)[1] > phi


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), yaw=st.floats(-math.pi, math.pi))
def test_v_tilde_lies_in_v_for_every_yaw(seed, yaw):
    points, _ = _uniform_in_bounding_box(2000, np.random.default_rng(seed))
    inside = points[in_v_tilde(points, LIMITS)]
    assert len(inside) > 0
    assert np.all(in_u(phi_psi(inside, yaw), LIMITS))


def test_the_printed_cone_formula_is_wrong_and_the_corrected_one_is_right():
    # (v3^2 + g)^2 as printed admits v = (5, 0, 5): a pitch of 18.6 deg, outside U.
    v = np.array([5.0, 0.0, 5.0])
    assert in_v_tilde_as_printed(v, LIMITS)
    assert math.degrees(phi_psi(v)[2]) > 18.0
    assert not in_v(v, 0.0, LIMITS)
    assert not in_v_tilde(v, LIMITS)
    # As printed, the "set" is far larger than the sector and leaves V on a large share.
    points, box = _uniform_in_bounding_box(400_000, np.random.default_rng(0))
    printed = in_v_tilde_as_printed(points, LIMITS)
    assert np.mean(printed & ~in_v(points, 0.0, LIMITS)) * box > 100.0
    assert np.all(in_v(points[in_v_tilde(points, LIMITS)], 0.0, LIMITS))


def test_v_tilde_volume_closed_form_matches_monte_carlo():
    assert v_tilde_volume(LIMITS) == pytest.approx(240.31, abs=0.01)
    points, box = _uniform_in_bounding_box(1_000_000, np.random.default_rng(3))
    assert np.mean(in_v_tilde(points, LIMITS)) * box == pytest.approx(240.31, rel=5e-3)


def test_in_u_rejects_non_finite_and_out_of_range():
    u = np.array([[10.0, 0.0, 0.0], [np.nan, 0, 0], [-0.1, 0, 0], [10.0, 0.2, 0.0], [25.0, 0, 0]])
    assert in_u(u, LIMITS).tolist() == [True, False, False, False, False]
