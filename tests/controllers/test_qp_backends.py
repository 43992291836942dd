"""The QP backends solve the same horizon QP: condensing, agreement, statuses."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.discrete import double_integrator
from controllers.errors import ParameterError
from controllers.flatness import h_psi
from controllers.limits import InputLimits
from controllers.pwampc import h_psi_jacobian
from controllers.qp import HorizonQP, SolveStatus, condense, make_backend
from tests.controllers.controller_fixtures import cone_cap_polytope

LIMITS = InputLimits()
SET = cone_cap_polytope(LIMITS)


def fb_problem(Np: int = 10, ts: float = 0.1) -> HorizonQP:
    A, B = double_integrator(ts)
    return HorizonQP(
        A=A,
        B=B,
        r=np.zeros(6),
        Q=np.diag([35, 35, 50, 5, 5, 5.0]),
        R=np.eye(3),
        horizon=Np,
        G=SET.A,
        h=SET.b,
    )


def pwa_problem(Np: int = 10, ts: float = 0.1) -> HorizonQP:
    A, B = double_integrator(ts)
    u_j = np.array([10.5, 0.05, -0.08])
    J = h_psi_jacobian(u_j)
    return HorizonQP(
        A=A,
        B=B @ J,
        r=B @ (h_psi(u_j) - J @ u_j),
        Q=np.diag([35, 35, 50, 5, 5, 5.0]),
        R=np.diag([5, 75, 75.0]),
        horizon=Np,
        lower=np.array([0.0, -LIMITS.roll_max_rad, -LIMITS.pitch_max_rad]),
        upper=np.array([LIMITS.thrust_max, LIMITS.roll_max_rad, LIMITS.pitch_max_rad]),
    )


def random_case(rng, problem, scale):
    Np = problem.horizon
    xi0 = rng.normal(size=6) * scale
    xi_ref = rng.normal(size=(Np, 6)) * 0.2
    w_ref = rng.normal(size=(Np, 3)) * 0.1
    if problem.lower is not None:
        w_ref = w_ref * 0.01 + np.array([9.81, 0.0, 0.0])
    return xi0, xi_ref, w_ref


def test_condensed_prediction_matches_rollout() -> None:
    problem = pwa_problem(Np=7)
    cond = condense(problem)
    rng = np.random.default_rng(1)
    xi0, W = rng.normal(size=6), rng.normal(size=(7, 3))
    xi, states = xi0, []
    for w in W:
        xi = problem.A @ xi + problem.B @ w + problem.r
        states.append(xi)
    predicted = cond.Phi @ xi0 + cond.Gamma @ W.ravel() + cond.c
    np.testing.assert_allclose(predicted, np.concatenate(states), atol=1e-12)


@pytest.mark.parametrize("make_problem", [fb_problem, pwa_problem], ids=["polytope", "box"])
def test_backends_agree_on_first_input(make_problem) -> None:
    """DAQP and OSQP agree on w0 to 1e-4, with the constraints active and inactive."""
    problem = make_problem()
    daqp_b, osqp_b = make_backend("daqp", problem), make_backend("osqp", problem)
    rng = np.random.default_rng(7)
    active_seen = inactive_seen = 0
    for k in range(40):
        case = random_case(rng, problem, scale=2.0 if k % 2 else 0.05)
        a, b = daqp_b.solve(*case), osqp_b.solve(*case)
        assert a.status is SolveStatus.SOLVED and b.status is SolveStatus.SOLVED
        assert np.max(np.abs(a.x[0] - b.x[0])) < 1e-4, (k, a.x[0], b.x[0])
        if problem.G is not None:
            slack = np.min(problem.h - a.x @ problem.G.T)
        else:
            slack = np.min(np.minimum(a.x - problem.lower, problem.upper - a.x))
        active_seen += slack < 1e-7
        inactive_seen += slack > 1e-3
    assert active_seen >= 5 and inactive_seen >= 5, (active_seen, inactive_seen)


def test_backends_agree_with_cvxpy() -> None:
    cp = pytest.importorskip("cvxpy", reason="cvxpy gives an independent third opinion")
    problem = fb_problem(Np=8)
    rng = np.random.default_rng(3)
    xi0, xi_ref, w_ref = random_case(rng, problem, scale=4.0)
    W = cp.Variable((8, 3))
    xi, cost, cons = xi0, 0, []
    for i in range(8):
        xi = problem.A @ xi + problem.B @ W[i]
        cost += cp.quad_form(xi - xi_ref[i], problem.Q) + cp.quad_form(W[i] - w_ref[i], problem.R)
        cons.append(problem.G @ W[i] <= problem.h)
    cp.Problem(cp.Minimize(cost), cons).solve(solver=cp.CLARABEL)
    for name in ("daqp", "osqp"):
        result = make_backend(name, problem).solve(xi0, xi_ref, w_ref)
        np.testing.assert_allclose(result.x[0], W.value[0], atol=1e-4)


def test_daqp_hot_start_reuses_the_working_set() -> None:
    problem = fb_problem()
    backend = make_backend("daqp", problem)
    case = random_case(np.random.default_rng(0), problem, scale=5.0)
    first = backend.solve(*case)
    again = backend.solve(*case)
    assert first.iterations > 1
    assert again.iterations <= 1
    np.testing.assert_allclose(again.x, first.x, atol=1e-9)
    backend.reset()
    assert backend.solve(*case).iterations == first.iterations


@pytest.mark.parametrize("name", ["daqp", "osqp"])
def test_infeasible_problem_reports_a_status_and_does_not_raise(name) -> None:
    A, B = double_integrator(0.1)
    problem = HorizonQP(
        A=A,
        B=B,
        r=np.zeros(6),
        Q=np.eye(6),
        R=np.eye(3),
        horizon=3,
        G=np.array([[1.0, 0, 0], [-1.0, 0, 0]]),
        h=np.array([-1.0, -1.0]),
    )
    result = make_backend(name, problem).solve(np.zeros(6), np.zeros((3, 6)), np.zeros((3, 3)))
    assert result.status is not SolveStatus.SOLVED
    assert not result.found


def test_unknown_backend_is_named() -> None:
    with pytest.raises(ParameterError, match="'gurobi'"):
        make_backend("gurobi", fb_problem())


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("Q", -np.eye(6), "semi-definite"),
        ("R", np.zeros((3, 3)), "positive definite"),
        ("horizon", 0, "horizon"),
        ("A", np.eye(5), "shape"),
    ],
)
def test_bad_problem_data_is_named(field, value, match) -> None:
    A, B = double_integrator(0.1)
    data = dict(A=A, B=B, r=np.zeros(6), Q=np.eye(6), R=np.eye(3), horizon=3)
    data[field] = value
    with pytest.raises(ParameterError, match=match):
        HorizonQP(**data)
