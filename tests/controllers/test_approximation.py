"""Algorithm 1 (eq:opt_new_drone, eq:N0, eq:convH) and the boxes P_v, B_v (Tables I-II)."""

import functools

import numpy as np
import pytest
from scipy.optimize import minimize

from controllers.approximation import (
    PAPER_GENERATORS,
    _ZonotopeProblem,
    approximate_v_tilde,
    distance_outside_v_tilde,
    fit_zonotope,
    interior_points,
)
from controllers.boxes import bv_box, bv_half_widths, pv_box, pv_half_width
from controllers.constraint_sets import DEFAULT_ENDS, DEFAULT_MARGIN
from controllers.errors import ParameterError
from controllers.limits import InputLimits
from controllers.zonotope import Zonotope

LIMITS = InputLimits()


@functools.cache
def paper_sv(n0, ends=DEFAULT_ENDS, margin=DEFAULT_MARGIN):
    return approximate_v_tilde(LIMITS, PAPER_GENERATORS, n0, ends, margin)


@pytest.mark.parametrize(("n0", "paper"), [(2, 122.57), (25, 125.27)])
def test_sv_volume_matches_table_two(n0, paper):
    volume = paper_sv(n0).polytope.volume
    # N0 = 2 comes out 1.2 % above the paper (123.99): see README, "The ends of eq:N0".
    assert volume == pytest.approx(paper, rel=0.015)


@pytest.mark.parametrize("n0", [2, 25])
def test_every_zonotope_is_verified_inside_v_tilde_and_contains_its_point(n0):
    approx = paper_sv(n0)
    for fit in approx.fits:
        assert np.max(distance_outside_v_tilde(fit.points, LIMITS)) <= 1e-9
        assert fit.zonotope.contains(fit.v_int)
        assert fit.volume == pytest.approx(fit.zonotope.to_polytope().volume, rel=1e-7)
    assert np.max(distance_outside_v_tilde(approx.polytope.vertices, LIMITS)) <= 1e-9


def test_the_optimum_is_found_from_any_start():
    rng = np.random.default_rng(7)
    for height in (-5.0, 0.0, 5.0):
        v_int = np.array([0.0, 0.0, height])
        ours = fit_zonotope(PAPER_GENERATORS, v_int, LIMITS).volume
        problem = _ZonotopeProblem(PAPER_GENERATORS, v_int, LIMITS, None)
        cons = [
            {"type": "ineq", "fun": problem._inequalities, "jac": problem._inequality_jacobian},
            {"type": "eq", "fun": problem._equalities, "jac": problem._equality_jacobian},
        ]
        for _ in range(4):
            x0 = np.concatenate(
                [rng.uniform(0.01, 2, 5), v_int + rng.normal(0, 0.5, 3), np.zeros(5)]
            )
            r = minimize(
                problem._neg_log_volume,
                x0,
                jac=True,
                method="SLSQP",
                bounds=[(1e-12, None)] * 5 + [(None, None)] * 8,
                constraints=cons,
                options={"maxiter": 500, "ftol": 1e-12},
            )
            delta, c = problem.unpack(r.x)
            z = Zonotope(PAPER_GENERATORS * delta, c)
            if np.max(distance_outside_v_tilde(z.vertex_candidates, LIMITS)) < 1e-7:
                assert z.volume <= ours * (1 + 1e-6)


def test_paper_generators_make_prisms_along_v1():
    # Every 3-subset of generators without g1 has determinant 0: they all lie in
    # the plane v1 = 0 but for g1, so any three of them without g1 are linearly dependent.
    G = PAPER_GENERATORS
    for subset in [(1, 2, 3), (1, 2, 4), (1, 3, 4), (2, 3, 4)]:
        assert abs(np.linalg.det(G[:, subset])) < 1e-12


def test_both_end_handlings_are_sound_and_the_margin_reaches_further():
    points = paper_sv(2, "points", DEFAULT_MARGIN)
    margin = paper_sv(2)
    for approx in (points, margin):
        assert np.max(distance_outside_v_tilde(approx.polytope.vertices, LIMITS)) <= 1e-9
    # The end points alone add no volume: N0 = 2 collapses to the middle zonotope's hull.
    assert points.polytope.volume < margin.polytope.volume
    assert points.fits[0].zonotope is None and points.fits[-1].zonotope is None
    assert np.allclose(points.fits[0].v_int, [0, 0, LIMITS.thrust_max - LIMITS.g])


def test_interior_points_of_eq_n0():
    pts = interior_points(LIMITS, 4, "points")
    assert np.allclose(pts[:, 2], [9.81, 4.905, 0.0, -4.905, -9.81])
    moved = interior_points(LIMITS, 4, "margin", 0.01)
    assert moved[0, 2] == pytest.approx(9.81 - 0.1962)
    assert moved[-1, 2] == pytest.approx(-9.81 + 0.1962)


def test_bad_inputs_are_errors_that_name_them():
    with pytest.raises(ParameterError, match="rank 2"):
        approximate_v_tilde(LIMITS, np.array([[1, 0, 1.0], [0, 1, 1.0], [0, 0, 0.0]]))
    with pytest.raises(ParameterError, match="v_int"):
        fit_zonotope(np.eye(3), np.array([0.0, 0.0, 12.0]), LIMITS)
    with pytest.raises(ParameterError, match="n0"):
        interior_points(LIMITS, 0)


def test_bv_matches_table_one_and_two():
    b = bv_half_widths(LIMITS)
    assert b == pytest.approx([0.815, 0.815, 3.270], abs=1e-3)
    assert b[2] == pytest.approx(
        LIMITS.g / 3, rel=1e-6
    )  # B_v's v3 half-width is g / 3 in closed form
    assert bv_box(LIMITS).volume == pytest.approx(17.39, rel=0.01)


def test_pv_matches_table_one_and_two():
    assert pv_half_width(LIMITS) == pytest.approx(1.0875, abs=1e-4)
    box = pv_box(LIMITS)
    assert box.volume == pytest.approx(10.29, rel=0.01)
    assert (box.n_vertices, box.n_inequalities) == (8, 6)
