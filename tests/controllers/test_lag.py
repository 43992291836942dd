"""The lag-aware model (controllers.lag) and the lag-aware FB-MPC (FBMPC(lag_s=...))."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from controllers.errors import ParameterError
from controllers.fbmpc import FBMPC
from controllers.flatness import h_psi
from controllers.interface import VehicleState
from controllers.lag import (
    drag_disturbance_response,
    identify_mean_delay,
    identify_time_constant,
    lag_drag_model,
    lagged_double_integrator,
    mean_lagged,
    propagate_lag,
)
from controllers.limits import InputLimits
from tests.controllers.controller_fixtures import B_V, SinusoidReference, yaw_frame_polytope

LIMITS = InputLimits()
Q, R = [35, 35, 50, 5, 5, 5], [1, 1, 1]
TAUS = (0.177, 0.177, 0.073)


def _continuous(tau: float, k: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    A = np.array([[0.0, 1.0, 0.0], [0.0, -k, 1.0], [0.0, 0.0, -1.0 / tau]])
    return A, np.array([0.0, 0.0, 1.0 / tau])


@pytest.mark.parametrize("tau", [0.01, 0.05, 0.177, 0.5])
@pytest.mark.parametrize("ts", [0.02, 0.1, 0.25])
def test_closed_form_is_the_matrix_exponential(tau, ts) -> None:
    A, B = lagged_double_integrator(ts, tau)
    Ac, Bc = _continuous(tau)
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3] = Ac, Bc
    E = expm(M * ts)
    rows = [0, 3, 6]
    np.testing.assert_allclose(A[np.ix_(rows, rows)], E[:3, :3], atol=1e-12)
    np.testing.assert_allclose(B[rows, 0], E[:3, 3], atol=1e-12)
    A0, B0 = lag_drag_model(ts, tau, 0.0)
    np.testing.assert_array_equal(A0, A)
    np.testing.assert_array_equal(B0, B)


def test_zero_lag_is_the_paper_s_model_and_bad_lags_are_refused() -> None:
    A, B = lagged_double_integrator(0.1, 0.0)
    np.testing.assert_allclose(B[:3], 0.005 * np.eye(3))
    np.testing.assert_allclose(B[3:6], 0.1 * np.eye(3))
    assert not A[:6, 6:].any()
    for bad in (-0.1, math.nan, 5.0, (0.1, 0.2)):
        with pytest.raises(ParameterError, match="lag_s"):
            lagged_double_integrator(0.1, bad)


def test_drag_model_and_its_disturbance_response_match_a_fine_simulation() -> None:
    ts, k, tau = 0.1, 0.24, 0.177
    A, B = lag_drag_model(ts, tau, k)
    rng = np.random.default_rng(1)
    x = rng.normal(size=9)
    u, d = rng.normal(size=3), rng.normal(size=3)
    fine = x.reshape(3, 3).T.copy()  # rows: axes; columns p, v, a
    h = ts / 2000
    for _ in range(2000):  # RK4 of p' = v, v' = a - k v + d, a' = (u - a) / tau

        def f(s):
            return np.stack([s[:, 1], s[:, 2] - k * s[:, 1] + d, (u - s[:, 2]) / tau], 1)

        k1 = f(fine)
        k2 = f(fine + 0.5 * h * k1)
        k3 = f(fine + 0.5 * h * k2)
        k4 = f(fine + h * k3)
        fine = fine + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    predicted = A @ x + B @ u
    response = drag_disturbance_response(ts, 1, k)[0]
    predicted[:3] += response[0] * d
    predicted[3:6] += response[1] * d
    np.testing.assert_allclose(predicted, fine.T.reshape(9), atol=1e-9)


def test_the_filter_and_its_mean_are_the_model_s() -> None:
    taus = np.array(TAUS)
    a, v = np.array([0.3, -0.2, 0.1]), np.array([1.0, 0.5, -0.4])
    A, B = lagged_double_integrator(0.1, taus)
    x = np.concatenate([np.zeros(6), a])
    after = A @ x + B @ v
    np.testing.assert_allclose(propagate_lag(a, v, 0.1, taus), after[6:], atol=1e-12)
    np.testing.assert_allclose(mean_lagged(a, v, 0.1, taus), after[3:6] / 0.1, atol=1e-12)


def test_the_step_test_identifies_lag_plus_dead_time() -> None:
    t = np.arange(0.0, 2.0, 0.002)
    dead, tau = 0.032, 0.145
    response = np.where(t > dead, 1.0 - np.exp(-(t - dead) / tau), 0.0)
    assert identify_time_constant(t, response) == pytest.approx(dead + tau, abs=0.003)
    assert identify_time_constant(t, response, 0.9) == pytest.approx(
        dead + tau * math.log(10.0), abs=0.003
    )
    with pytest.raises(ParameterError, match="does not change"):
        identify_time_constant(t, np.zeros_like(t))
    assert identify_mean_delay(t, response) == pytest.approx(dead + tau, abs=0.003)
    # a second-order loop (rotorpy's attitude is one): the mean delay weighs its tail,
    # the 63 % time does not; for wn = 10 rad/s, zeta = 0.8 the mean delay is 2 zeta / wn
    wn, zeta = 10.0, 0.8
    wd = wn * math.sqrt(1 - zeta**2)
    phase = math.acos(zeta)
    second = 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phase) / math.sqrt(1 - zeta**2)
    assert identify_mean_delay(t, second) == pytest.approx(2 * zeta / wn, abs=0.003)


def test_the_model_predicts_the_plant_s_open_loop_response() -> None:
    """The crazyflie plant (attitude lag 0.145 s after 0.032 s dead time, thrust lag,
    drag 0.24 1/s, thrust 0.977 of the model's) from hover, pitch and roll stepped to
    5 deg and 3 deg at once, thrust held for hover (commanded over the plant's thrust
    gain, which the station's estimator would learn as ``d``): the lag-aware model with the step
    test's 0.177 s and the plant's drag predicts the velocity over the next 1.5 s
    within 1.5 cm/s and the position within 1.5 cm (measured: 0.97 cm/s, 0.99 cm; the
    first-order lag stands in for the dead time), while the paper's model (the
    acceleration applied at once) is off by 32 cm/s and 28 cm."""
    from links.frames import attitude_target_from_flu, world_ned_to_flu
    from sitl.dynamics import PROFILES, AttitudeTarget, make_plant

    profile = PROFILES["crazyflie"]
    plant = make_plant(profile, position_ned=(0.0, 0.0, -20.0))  # far from the floor
    g, gain = LIMITS.g, profile.thrust_gain
    hover = attitude_target_from_flu(g / gain, 0.0, 0.0, 0.0, thrust_max=LIMITS.thrust_max)
    hover_target = AttitudeTarget(tuple(hover.q_ned_frd), hover.thrust_norm)
    for _ in range(int(2.0 / 0.1)):  # spin up and settle
        plant.step(hover_target, 0.1)
    roll, pitch = math.radians(3.0), math.radians(5.0)
    T = g / (math.cos(roll) * math.cos(pitch))
    cmd = attitude_target_from_flu(T / gain, roll, pitch, 0.0, thrust_max=LIMITS.thrust_max)
    target = AttitudeTarget(tuple(cmd.q_ned_frd), cmd.thrust_norm)
    v_cmd = h_psi(np.array([T, roll, pitch]), 0.0, g)
    d = np.zeros(3)
    start = plant.state
    x0 = np.concatenate(
        [world_ned_to_flu(start.position_ned), world_ned_to_flu(start.velocity_ned), -d]
    )
    ts = 0.05
    A, B = lag_drag_model(ts, TAUS, profile.drag_per_s)
    response = drag_disturbance_response(ts, 1, profile.drag_per_s)[0]
    A0, B0 = lagged_double_integrator(ts, 0.0)
    x, x_paper = x0.copy(), x0.copy()
    worst_v, worst_p, paper_v, paper_p = 0.0, 0.0, 0.0, 0.0
    for _ in range(int(1.5 / ts)):
        state = plant.step(target, ts)
        p, v = world_ned_to_flu(state.position_ned), world_ned_to_flu(state.velocity_ned)
        x = A @ x + B @ v_cmd
        x[:3] += response[0] * d
        x[3:6] += response[1] * d
        x_paper = A0 @ x_paper + B0 @ (v_cmd + d)
        worst_v = max(worst_v, float(np.max(np.abs(x[3:6] - v))))
        worst_p = max(worst_p, float(np.max(np.abs(x[:3] - p))))
        paper_v = max(paper_v, float(np.max(np.abs(x_paper[3:6] - v))))
        paper_p = max(paper_p, float(np.max(np.abs(x_paper[:3] - p))))
    assert worst_v < 0.015 and worst_p < 0.015, (worst_v, worst_p)
    assert paper_v > 20 * worst_v and paper_p > 20 * worst_p, (paper_v, paper_p)


def _fly_lagged_plant(controller, taus, steps):
    """Closed loop on sigma'' = a, a' = (v - a) / tau (exact), from the reference's start."""
    ts = controller.sample_time_s
    A, B = lagged_double_integrator(ts, taus)
    x = np.concatenate([controller.window.xi[0], np.zeros(3)])
    errors, results = [], []
    for k in range(steps):
        result = controller.step(VehicleState(x[:6], 0.0), k * ts)
        x = A @ x + B @ h_psi(result.u, 0.0)
        errors.append(x[:3] - controller.window.xi[k + 1, :3])
        results.append(result)
    return np.array(errors), results


def test_lag_aware_mpc_tracks_a_lagged_plant_that_the_paper_s_mpc_cannot() -> None:
    ref = SinusoidReference(amplitude=(0.8, 0.8, 0.3), omega=(1.4, 1.4, 1.0))
    S = yaw_frame_polytope(LIMITS)
    lagged = FBMPC(ref, S, Q, R, 0.1, 20, frame="yaw", lag_s=TAUS)
    plain = FBMPC(ref, S, Q, R, 0.1, 20, frame="yaw")
    e_lag, results = _fly_lagged_plant(lagged, TAUS, 150)
    e_plain, _ = _fly_lagged_plant(plain, TAUS, 150)
    rms = [math.sqrt(np.mean(np.sum(e[30:] ** 2, axis=1))) for e in (e_lag, e_plain)]
    assert rms[0] < 1e-3 < 10e-3 < rms[1], rms
    assert lagged.problem.nx == 9 and plain.problem.nx == 6
    assert all(r.predicted_acceleration is not None for r in results)


@pytest.mark.parametrize("frame", ["world", "yaw"])
def test_zero_lag_reduces_to_today_s_mpc(frame) -> None:
    ref = SinusoidReference()
    S = B_V if frame == "world" else yaw_frame_polytope(LIMITS)
    today = FBMPC(ref, S, Q, R, 0.1, 20, frame=frame)
    zero = FBMPC(ref, S, Q, R, 0.1, 20, frame=frame, lag_s=0.0)
    tiny = FBMPC(ref, S, Q, R, 0.1, 20, frame=frame, lag_s=1e-5)
    assert not zero.lagged and zero.problem.nx == 6 and tiny.problem.nx == 9
    rng = np.random.default_rng(3)
    for k in range(40):
        state = VehicleState(
            np.concatenate([[0.5, 0.0, 1.0] + rng.normal(0, 0.2, 3), rng.normal(0, 0.5, 3)]),
            rng.uniform(-3, 3),
            rng.normal(0, 0.3, 3),
        )
        a, b, c = (m.step(state, 0.1 * k) for m in (today, zero, tiny))
        np.testing.assert_array_equal(a.u, b.u)
        assert b.predicted_acceleration is None
        np.testing.assert_allclose(c.u, a.u, atol=1e-3)  # measured 1.2e-4 at tau = 1e-5 s
