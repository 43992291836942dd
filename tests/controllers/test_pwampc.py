"""PWA-MPC (Appendix, eq:opti_prob_PWA): linearisation, tracking, fallbacks."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.discrete import double_integrator
from controllers.flatness import GRAVITY, h_psi
from controllers.interface import FallbackKind, VehicleState
from controllers.limits import InputLimits
from controllers.pwampc import PWAMPC, h_psi_jacobian, h_psi_one
from controllers.qp import QPResult, SolveStatus, make_backend
from tests.controllers.controller_fixtures import SinusoidReference

LIMITS = InputLimits()
Q, R = [35, 35, 50, 5, 5, 5], [5, 75, 75]
inputs = st.tuples(st.floats(0.0, 25.0), st.floats(-1.2, 1.2), st.floats(-1.2, 1.2))


def in_U(u, tol: float = 1e-9) -> bool:
    return bool(
        -tol <= u[0] <= LIMITS.thrust_max + tol
        and abs(u[1]) <= LIMITS.roll_max_rad + tol
        and abs(u[2]) <= LIMITS.pitch_max_rad + tol
    )


@settings(max_examples=100, deadline=None)
@given(inputs, st.floats(-math.pi, math.pi))
def test_jacobian_matches_finite_differences(u, yaw) -> None:
    u = np.array(u)
    step = 1e-6
    numeric = np.stack(
        [(h_psi(u + step * e, yaw) - h_psi(u - step * e, yaw)) / (2 * step) for e in np.eye(3)],
        axis=-1,
    )
    np.testing.assert_allclose(h_psi_jacobian(u, yaw), numeric, atol=1e-6)


@settings(max_examples=100, deadline=None)
@given(inputs, st.floats(-math.pi, math.pi))
def test_scalar_h_psi_equals_h_psi(u, yaw) -> None:
    np.testing.assert_allclose(h_psi_one(np.array(u), yaw, GRAVITY), h_psi(u, yaw), atol=1e-12)


def test_linearisation_is_exact_at_its_point_and_first_order_near_it() -> None:
    controller = PWAMPC(SinusoidReference(), Q, R, 0.1, 5, n_points=6)
    A, B = double_integrator(0.1)
    for j, backend in enumerate(controller.backends):
        xi_j, u_j = controller.points_xi[j], controller.points_u[j]
        p = backend.problem
        f_d = A @ xi_j + B @ h_psi(u_j)
        np.testing.assert_allclose(p.A @ xi_j + p.B @ u_j + p.r, f_d, atol=1e-12)
        errors = []
        for scale in (1.0, 0.5):  # the remainder is second order: halving du quarters it
            du = scale * np.array([1e-2, -1e-2, 2e-2])
            exact = A @ xi_j + B @ h_psi(u_j + du)
            errors.append(np.max(np.abs(p.A @ xi_j + p.B @ (u_j + du) + p.r - exact)))
        assert 3.5 < errors[0] / errors[1] < 4.5, errors


def test_nearest_point_is_the_closest_state() -> None:
    controller = PWAMPC(SinusoidReference(), Q, R, 0.1, 5, n_points=9)
    for j in (0, 4, 8):
        assert controller.nearest_point(controller.points_xi[j] + 1e-4) == j


def test_tracks_a_smooth_reference_on_the_exact_model() -> None:
    controller = PWAMPC(SinusoidReference(), Q, R, 0.1, 20)
    xi, errors = np.array([0.3, -0.2, 1.4, 0, 0, 0.0]), []
    for k in range(150):
        result = controller.step(VehicleState(xi), 0.1 * k)
        assert in_U(result.u) and not result.fallback
        np.testing.assert_allclose(result.v, h_psi(result.u), atol=1e-12)
        xi = controller.model.step(xi, h_psi(result.u))
        errors.append(xi[:3] - controller.window.xi[k + 1, :3])
    rms = math.sqrt(np.mean(np.sum(np.array(errors[40:]) ** 2, axis=1)))
    assert rms < 5e-3, rms


def test_u_stays_in_the_box_far_from_the_reference() -> None:
    controller = PWAMPC(SinusoidReference(), Q, R, 0.1, 20)
    rng = np.random.default_rng(2)
    saturated = 0
    for k in range(40):
        xi = rng.normal(size=6) * 4.0
        result = controller.step(VehicleState(xi, rng.uniform(-3, 3)), 0.1 * k)
        assert in_U(result.u) and not result.fallback
        saturated += abs(abs(result.u[2]) - LIMITS.pitch_max_rad) < 1e-6
    assert saturated > 5


def test_failing_solver_falls_back_to_the_plan_then_hover() -> None:
    class Failing:
        def __init__(self, problem) -> None:
            self.inner = make_backend("daqp", problem)
            self.name, self.problem, self.fail = "failing", problem, False

        def reset(self) -> None:
            self.inner.reset()

        def solve(self, *args) -> QPResult:
            result = self.inner.solve(*args)
            if self.fail:
                return QPResult(SolveStatus.FAILED, result.x, 0, 0.0, -2)
            return result

    backends = []
    controller = PWAMPC(
        SinusoidReference(),
        Q,
        R,
        0.1,
        3,
        n_points=4,
        backend=lambda p: backends.append(Failing(p)) or backends[-1],
    )
    state = VehicleState(np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    good = controller.step(state, 0.0)
    for b in backends:
        b.fail = True
    shifted = controller.step(state, 0.1)
    assert shifted.fallback_kind is FallbackKind.SHIFTED_PLAN
    assert shifted.status is SolveStatus.FAILED
    np.testing.assert_allclose(shifted.u, good.plan[1])
    controller.step(state, 0.2)
    hover = controller.step(state, 0.3)
    assert hover.fallback_kind is FallbackKind.HOVER
    np.testing.assert_array_equal(hover.u, [GRAVITY, 0.0, 0.0])
    np.testing.assert_allclose(hover.v, 0.0, atol=1e-12)
    assert controller.stats.fallbacks == 3 and controller.stats.hover == 1
