"""FB-MPC (eq:opti_prob_FB): tracking, the yaw frame, soundness, fallbacks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.errors import ParameterError
from controllers.fbmpc import FBMPC, rotation_z
from controllers.flatness import GRAVITY, h_psi, phi_psi
from controllers.interface import FallbackKind, VehicleState
from controllers.limits import InputLimits
from controllers.polytope import Polytope
from controllers.qp import QPResult, SolveStatus, make_backend
from tests.controllers.controller_fixtures import (
    B_V,
    HoverReference,
    SinusoidReference,
    yaw_frame_polytope,
)

LIMITS = InputLimits()
Q_REF1, R_REF1 = [35, 35, 50, 5, 5, 5], [1, 1, 1]
YAW_SET = yaw_frame_polytope(LIMITS)


def in_U(u, tol: float = 1e-9) -> bool:
    return bool(
        np.all(np.isfinite(u))
        and -tol <= u[0] <= LIMITS.thrust_max + tol
        and abs(u[1]) <= LIMITS.roll_max_rad + tol
        and abs(u[2]) <= LIMITS.pitch_max_rad + tol
    )


def fly(controller, xi0, steps: int, yaw: float = 0.0, d=(0.0, 0.0, 0.0), known=False):
    """Closed loop on the exact double integrator: v applied through h_psi(phi_psi(v)),
    plus a constant acceleration ``d`` that the controller is told of when ``known``."""
    xi, errors, results = np.array(xi0, float), [], []
    d = np.array(d, float)
    for k in range(steps):
        state = VehicleState(xi, yaw, d if known else None)
        result = controller.step(state, k * controller.sample_time_s)
        xi = controller.model.step(xi, h_psi(result.u, yaw) + d)
        errors.append(xi[:3] - controller.window.xi[k + 1, :3])
        results.append(result)
    return np.array(errors), results


@pytest.mark.parametrize("backend", ["daqp", "osqp"])
def test_tracks_a_smooth_reference_below_1_mm(backend) -> None:
    controller = FBMPC(SinusoidReference(), B_V, Q_REF1, R_REF1, 0.1, 20, backend=backend)
    errors, results = fly(controller, [0.3, -0.2, 1.4, 0, 0, 0], 150)
    rms = math.sqrt(np.mean(np.sum(errors[40:] ** 2, axis=1)))
    assert rms < 1e-3, rms
    assert all(in_U(r.u) for r in results)
    assert controller.stats.fallbacks == 0 and controller.stats.steps == 150
    # the start is 0.5 m off: the input set must have been active
    assert any(np.min(B_V.b - B_V.A @ r.v) < 1e-6 for r in results[:10])


@pytest.mark.parametrize("frame", ["world", "yaw"])
def test_a_known_disturbance_is_compensated_offset_free(frame) -> None:
    # The crazyflie profile's 3.3 % thrust shortfall is about -0.32 m/s^2 in z.
    d = (0.05, -0.05, -0.32)
    sets = {"world": B_V, "yaw": YAW_SET}

    def make() -> FBMPC:
        return FBMPC(SinusoidReference(), sets[frame], Q_REF1, R_REF1, 0.1, 20, frame=frame)

    blind, _ = fly(make(), [0.3, -0.2, 1.4, 0, 0, 0], 150, yaw=0.4, d=d)
    told, results = fly(make(), [0.3, -0.2, 1.4, 0, 0, 0], 150, yaw=0.4, d=d, known=True)

    def rms(e: np.ndarray) -> float:
        return math.sqrt(np.mean(np.sum(e[60:] ** 2, axis=1)))

    assert rms(blind) > 5e-3  # the paper's MPC has no integral action: it sags
    assert rms(told) < 1e-3
    assert all(in_U(r.u) for r in results)


def test_yaw_frame_tracks_at_a_constant_yaw() -> None:
    controller = FBMPC(SinusoidReference(), YAW_SET, Q_REF1, R_REF1, 0.1, 20, frame="yaw")
    errors, results = fly(controller, [0.3, -0.2, 1.4, 0, 0, 0], 150, yaw=0.7)
    assert math.sqrt(np.mean(np.sum(errors[40:] ** 2, axis=1))) < 1e-3
    assert all(in_U(r.u) for r in results) and controller.stats.fallbacks == 0


@settings(max_examples=15, deadline=None)
@given(st.floats(-math.pi, math.pi), st.lists(st.floats(-2, 2), min_size=6, max_size=6))
def test_yaw_frame_equals_world_frame_with_the_rotated_set(yaw, offset) -> None:
    """Solving in the yaw frame with S is solving in the world with Rz(psi) S."""
    ref = SinusoidReference()
    world_set = Polytope.from_vertices(YAW_SET.vertices @ rotation_z(yaw).T)
    yaw_ctrl = FBMPC(ref, YAW_SET, Q_REF1, R_REF1, 0.1, 10, frame="yaw")
    world_ctrl = FBMPC(ref, world_set, Q_REF1, R_REF1, 0.1, 10)
    state = VehicleState(ref.sample(0.0).xi + np.array(offset), yaw)
    a, b = yaw_ctrl.step(state, 0.0), world_ctrl.step(state, 0.0)
    np.testing.assert_allclose(a.v, b.v, atol=1e-6)
    np.testing.assert_allclose(a.u, b.u, atol=1e-6)


def _check_yaw_set_sound(polytope: Polytope, data) -> None:
    yaw = data.draw(st.floats(-math.pi, math.pi))
    weights = (
        np.array(
            data.draw(
                st.lists(
                    st.floats(0, 1), min_size=polytope.n_vertices, max_size=polytope.n_vertices
                )
            )
        )
        ** 4
    )
    if weights.sum() == 0:
        weights[0] = 1.0
    a = (weights / weights.sum()) @ polytope.vertices
    v = rotation_z(yaw) @ a
    assert in_U(phi_psi(v, yaw), tol=1e-9), (yaw, a)


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_yaw_frame_mapping_is_sound_on_the_exact_inequalities(data) -> None:
    """Random yaw, random point a of a set inside |a1| <= w tan(theta_max),
    |a2| <= w tan(phi_max), ||a + g e3|| <= T_max: phi_psi(Rz(psi) a, psi) is in U."""
    _check_yaw_set_sound(YAW_SET, data)


@pytest.fixture(scope="module")
def leads_yaw_set() -> Polytope:
    constraint_sets = pytest.importorskip(
        "controllers.constraint_sets", reason="the lead's constraint_sets.py has not landed"
    )
    return constraint_sets.build_constraint_set("yaw", LIMITS)


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_yaw_frame_mapping_is_sound_on_the_leads_yaw_set(leads_yaw_set, data) -> None:
    """The same property on the lead's ``"yaw"`` set (controllers.constraint_sets)."""
    _check_yaw_set_sound(leads_yaw_set, data)


def test_yaw_frame_refuses_weights_that_differ_in_x_and_y() -> None:
    with pytest.raises(ParameterError, match="invariant under rotations"):
        FBMPC(SinusoidReference(), YAW_SET, [35, 30, 50, 5, 5, 5], R_REF1, 0.1, 10, frame="yaw")
    with pytest.raises(ParameterError, match="R ="):
        FBMPC(SinusoidReference(), YAW_SET, Q_REF1, [1, 2, 1], 0.1, 10, frame="yaw")
    FBMPC(SinusoidReference(), B_V, [35, 30, 50, 5, 5, 5], R_REF1, 0.1, 10)  # world: fine


def test_off_grid_time_samples_the_reference() -> None:
    controller = FBMPC(SinusoidReference(), B_V, Q_REF1, R_REF1, 0.1, 10)
    xi_on, v_on = controller.window.window(0.3)
    xi_off, v_off = controller.window.window(0.3 + 1e-3)
    assert controller.window.index(0.3) == 3 and controller.window.index(0.301) is None
    np.testing.assert_allclose(xi_off, xi_on, atol=5e-3)
    np.testing.assert_allclose(v_off, v_on, atol=5e-3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"frame": "body"}, "frame"),
        ({"input_set": Polytope.box([1, 1, 1], [2, 2, 2])}, "v = 0"),
        ({"Q": [1, 2]}, "Q has shape"),
        ({"ts": -1}, "ts"),
    ],
)
def test_bad_parameters_are_named(kwargs, match) -> None:
    args = dict(reference=HoverReference(), input_set=B_V, Q=Q_REF1, R=R_REF1, ts=0.1, horizon=5)
    args.update(kwargs)
    with pytest.raises(ParameterError, match=match):
        FBMPC(**args)


class SwitchableBackend:
    """A real backend whose answers can be replaced by a failure of a chosen kind."""

    def __init__(self, problem) -> None:
        self._inner = make_backend("daqp", problem)
        self.name, self.problem = "switchable", problem
        self.mode = "ok"

    def reset(self) -> None:
        self._inner.reset()

    def solve(self, xi0, xi_ref, w_ref) -> QPResult:
        result = self._inner.solve(xi0, xi_ref, w_ref)
        if self.mode == "ok":
            return result
        if self.mode == "max_iter":
            return QPResult(SolveStatus.MAX_ITER, result.x, 10000, 1e-3, -4)
        if self.mode == "nan":
            return QPResult(SolveStatus.SOLVED, np.full_like(result.x, np.nan), 3, 1e-5, 1)
        # "outside": the solver claims an input far outside S_v
        return QPResult(SolveStatus.SOLVED, result.x + 50.0, 3, 1e-5, 1)


def switchable_controller():
    holder = {}

    def factory(problem):
        holder["backend"] = SwitchableBackend(problem)
        return holder["backend"]

    controller = FBMPC(SinusoidReference(), B_V, Q_REF1, R_REF1, 0.1, 5, backend=factory)
    return controller, holder["backend"]


def test_failure_on_the_first_step_hovers() -> None:
    controller, backend = switchable_controller()
    backend.mode = "max_iter"
    result = controller.step(VehicleState(np.zeros(6)), 0.0)
    assert result.fallback and result.fallback_kind is FallbackKind.HOVER
    assert result.status is SolveStatus.MAX_ITER and "max_iter" in result.reason
    np.testing.assert_array_equal(result.u, [GRAVITY, 0.0, 0.0])
    np.testing.assert_array_equal(result.v, np.zeros(3))
    assert controller.stats.hover == 1 and controller.stats.fallbacks == 1


@pytest.mark.parametrize(
    ("mode", "status"),
    [
        ("max_iter", SolveStatus.MAX_ITER),
        ("nan", SolveStatus.NON_FINITE),
        ("outside", SolveStatus.OUTSIDE_U),
    ],
)
def test_failures_use_the_shifted_plan_then_hover(mode, status) -> None:
    controller, backend = switchable_controller()
    state = VehicleState(np.array([0.4, 0.0, 1.3, 0.0, 0.0, 0.0]))
    good = controller.step(state, 0.0)
    assert not good.fallback
    backend.mode = mode
    for i in range(1, 5):  # Np = 5: entries 1..4 of the plan
        result = controller.step(state, i * 0.1)
        assert result.status is status and result.fallback
        assert result.fallback_kind is FallbackKind.SHIFTED_PLAN
        np.testing.assert_allclose(result.v, good.plan[i])
        np.testing.assert_allclose(result.u, phi_psi(good.plan[i], 0.0))
        assert in_U(result.u) and result.plan.shape == (5, 3)
    exhausted = controller.step(state, 0.5)
    assert exhausted.fallback_kind is FallbackKind.HOVER
    np.testing.assert_array_equal(exhausted.u, [GRAVITY, 0.0, 0.0])
    stats = controller.stats
    assert (stats.steps, stats.fallbacks, stats.shifted_plan, stats.hover) == (6, 5, 4, 1)
    backend.mode = "ok"
    assert not controller.step(state, 0.6).fallback
    controller.reset()
    assert controller.stats.steps == 0


def test_u_is_in_U_far_from_the_reference() -> None:
    """Large errors saturate the input set; every u stays inside U with no fallback."""
    controller = FBMPC(SinusoidReference(), B_V, Q_REF1, R_REF1, 0.1, 20)
    rng = np.random.default_rng(5)
    for k in range(60):
        xi = rng.normal(size=6) * np.array([5, 5, 5, 3, 3, 3]) + np.array([0, 0, 1, 0, 0, 0])
        result = controller.step(VehicleState(xi, rng.uniform(-3, 3)), 0.1 * k)
        assert in_U(result.u) and not result.fallback
        assert B_V.contains(result.v, tol=1e-6)


PRECOMPUTE_CASES = {
    "world": {},
    "yaw-frame": {"frame": "yaw"},
    "lag-aware": {"lag_s": (0.177, 0.177, 0.073), "drag_per_s": 0.24},
    "lag-aware-weighted": {"lag_s": (0.15, 0.15, 0.07), "lag_weight": 0.5},
    "lag-aware-yaw-frame": {"frame": "yaw", "lag_s": (0.177, 0.177, 0.073), "drag_per_s": 0.24},
}


@pytest.mark.parametrize("case", list(PRECOMPUTE_CASES))
def test_precomputed_linear_term_gives_the_inputs_of_the_references(case) -> None:
    """The step from the precomputed parts of the QP's linear term gives the inputs of the
    step that builds it from the references (the paper's formulation), to 1e-9 m/s^2, on
    states around and off the reference, with and without a disturbance (offset-free), at
    any yaw, in every step of a sequence (hot starts and the lag filter evolve alike)."""
    options = PRECOMPUTE_CASES[case]
    input_set = YAW_SET if options.get("frame") == "yaw" else B_V
    ref = SinusoidReference()
    fast = FBMPC(ref, input_set, Q_REF1, R_REF1, 0.1, 20, **options)
    slow = FBMPC(ref, input_set, Q_REF1, R_REF1, 0.1, 20, precompute=False, **options)
    assert fast._linear is not None and slow._linear is None
    rng = np.random.default_rng(4)
    active = 0
    for k in range(120):
        t = 0.1 * k
        xi = fast.window.xi[k] + np.concatenate([rng.normal(0, 0.4, 3), rng.normal(0, 1.0, 3)])
        d = rng.normal(0.0, 0.5, 3) if k % 3 else np.zeros(3)
        state = VehicleState(xi, yaw_rad=float(rng.uniform(-math.pi, math.pi)), disturbance=d)
        a, b = fast.step(state, t), slow.step(state, t)
        assert a.status == b.status and a.fallback == b.fallback
        np.testing.assert_allclose(a.v, b.v, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(a.u, b.u, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(a.plan, b.plan, rtol=0.0, atol=1e-9)
        if a.predicted_acceleration is not None:
            np.testing.assert_allclose(
                a.predicted_acceleration, b.predicted_acceleration, rtol=0.0, atol=1e-9
            )
        active += int(input_set.margin(a.v) < 1e-7)
    assert active > 10  # the constraint shaped a share of the steps


def test_off_grid_times_solve_from_the_references() -> None:
    """A time off the grid has no precomputed sample: it is solved from the reference
    itself, and gives what the step without precomputation gives."""
    fast = FBMPC(SinusoidReference(), B_V, Q_REF1, R_REF1, 0.1, 20)
    slow = FBMPC(SinusoidReference(), B_V, Q_REF1, R_REF1, 0.1, 20, precompute=False)
    state = VehicleState(np.array([0.1, 0.2, 0.9, 0.0, 0.1, 0.0]), 0.3)
    for t in (0.05, 1.234, 25.0):  # off the grid, and past the reference's end
        np.testing.assert_allclose(fast.step(state, t).v, slow.step(state, t).v, atol=1e-9)


def test_osqp_backend_has_no_precomputed_term() -> None:
    """OSQP's QP is not condensed: its step always solves from the references."""
    assert FBMPC(SinusoidReference(), B_V, Q_REF1, R_REF1, 0.1, 10, backend="osqp")._linear is None


@pytest.mark.parametrize(("frame", "input_set"), [("world", B_V), ("yaw", YAW_SET)])
def test_grid_fast_path_gives_the_general_steps_results_exactly(frame, input_set) -> None:
    """The step on the grid (``_step_on_grid``), in either frame, returns what the general
    precomputed step (``_solve_precomputed`` then ``_result``) returns, bit for bit, and
    counts alike, on a sequence that activates the input set and carries a disturbance."""
    ref = SinusoidReference()
    fast = FBMPC(ref, input_set, Q_REF1, R_REF1, 0.1, 20, frame=frame)
    general = FBMPC(ref, input_set, Q_REF1, R_REF1, 0.1, 20, frame=frame)
    general._fast = False
    assert fast._fast
    rng = np.random.default_rng(11)
    active = 0
    for k in range(80):
        xi = fast.window.xi[k] + np.concatenate([rng.normal(0, 0.4, 3), rng.normal(0, 1.0, 3)])
        d = rng.normal(0.0, 0.5, 3) if k % 2 else None
        state = VehicleState(xi, yaw_rad=float(rng.uniform(-math.pi, math.pi)), disturbance=d)
        a, b = fast.step(state, 0.1 * k), general.step(state, 0.1 * k)
        for name in ("status", "iterations", "fallback", "fallback_kind", "reason", "clipped"):
            assert getattr(a, name) == getattr(b, name), name
        assert a.plan_space == b.plan_space == "v" and a.predicted_acceleration is None
        for name in ("v", "u", "plan"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        a_set = a.v if frame == "world" else a.v @ rotation_z(state.yaw_rad)  # a = Rz(-psi) v
        active += int(input_set.margin(a_set) < 1e-7)
    assert active > 10
    assert fast.stats == general.stats


@pytest.mark.parametrize(
    ("mode", "status"),
    [
        (-4, SolveStatus.MAX_ITER),
        ("nan", SolveStatus.NON_FINITE),
        ("outside", SolveStatus.OUTSIDE_U),
    ],
)
@pytest.mark.parametrize(("frame", "input_set"), [("world", B_V), ("yaw", YAW_SET)])
def test_grid_fast_path_hands_failures_to_the_fallback(mode, status, frame, input_set) -> None:
    """A failed, non-finite or outside-U solve on the fast path falls back as any step does:
    the previous plan shifted to ``t``, with the status, the reason and the counts."""
    controller = FBMPC(SinusoidReference(), input_set, Q_REF1, R_REF1, 0.1, 5, frame=frame)
    assert controller._fast
    state = VehicleState(np.array([0.4, 0.0, 1.3, 0.0, 0.0, 0.0]))
    good = controller.step(state, 0.0)
    assert not good.fallback
    solve = controller.backend.solve_linear_flat

    def corrupted(f):
        x, exitflag, iterations = solve(f)
        if mode == "nan":
            return np.full_like(x, np.nan), exitflag, iterations
        if mode == "outside":
            return x + 50.0, exitflag, iterations
        return x, mode, iterations

    controller.backend.solve_linear_flat = corrupted
    result = controller.step(state, 0.1)
    assert result.status is status and result.fallback
    assert result.fallback_kind is FallbackKind.SHIFTED_PLAN and result.reason
    np.testing.assert_allclose(result.v, good.plan[1])
    np.testing.assert_allclose(result.u, phi_psi(good.plan[1], 0.0))
    stats = controller.stats
    assert (stats.steps, stats.fallbacks, stats.shifted_plan) == (2, 1, 1)
    assert stats.non_finite == (mode == "nan") and stats.outside_u == (mode == "outside")
