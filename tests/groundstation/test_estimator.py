"""The state estimator: convergence, disturbance, latency, rejection, covariance, closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.interface import VehicleState
from controllers.limits import InputLimits
from controllers.references import get_reference
from groundstation.estimation.estimator import (
    EstimatorConfig,
    StateEstimator,
    predicted_covariance,
    process_noise,
    transition,
)
from groundstation.evaluation.closed_loop import RunSpec, build_controller
from links.frames import (
    attitude_target_from_flu,
    euler_flu_from_quaternion_ned_frd,
    quaternion_from_euler,
    world_flu_to_ned,
    world_ned_to_flu,
)
from sitl.dynamics import PROFILES, AttitudeTarget, Plant

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def _fly_point_mass(est, duration_s, accel, d, noise_m=0.0, rate_hz=100.0, seed=0):
    """A point mass ``p'' = accel(t) + d`` from rest at the origin, integrated exactly per
    mocap period with ``accel`` held (zero-order hold, as the estimator assumes); the
    input is noted at each pose. Returns the true (t, p, v) of the last pose."""
    rng = np.random.default_rng(seed)
    h = 1.0 / rate_hz
    p, v = np.zeros(3), np.zeros(3)
    for k in range(int(round(duration_s * rate_hz)) + 1):
        t = k * h
        a = np.asarray(accel(t), dtype=float)
        est.update(t, p + rng.normal(0.0, noise_m, 3) if noise_m else p, LEVEL)
        est.note_input(t, a)
        p, v = p + h * v + 0.5 * h * h * (a + d), v + h * (a + d)
    return t, p, v


def test_converges_on_a_noise_free_constant_velocity_track() -> None:
    est = StateEstimator()
    velocity = np.array([0.5, -0.2, 0.1])
    start = np.array([0.1, 0.2, 1.0])
    for k in range(301):
        t = 0.01 * k
        est.update(t, start + velocity * t, LEVEL)
    e = est.estimate(3.0)
    assert e.initialised and e.pose_t_s == 3.0
    np.testing.assert_allclose(e.velocity, velocity, atol=1e-4)
    np.testing.assert_allclose(e.position, start + 3.0 * velocity, atol=1e-6)
    np.testing.assert_allclose(e.disturbance, 0.0, atol=1e-3)
    assert est.counters.accepted == 301 and e.position_std_m.shape == (3,)


def test_estimates_the_crazyflie_thrust_shortfall_within_a_few_seconds() -> None:
    """``d = -0.32 m/s^2`` in z (the ``crazyflie`` profile's 3.3 % short thrust at hover)
    under a varying known input and 0.3 mm pose noise."""
    est = StateEstimator()
    d = np.array([0.0, 0.0, -0.32])

    def accel(t: float) -> np.ndarray:
        return np.array([0.5 * math.sin(t), 0.3 * math.cos(2 * t), 0.2 * math.sin(3 * t)])

    _fly_point_mass(est, 3.0, accel, d, noise_m=0.0003)
    e = est.estimate(3.0)
    np.testing.assert_allclose(e.disturbance, d, atol=0.04)


def test_prediction_compensates_the_mocap_latency() -> None:
    """A target on a circle at 1 m/s, poses 4 ms old at each 200 Hz control instant:
    predicting to the control instant with the noted inputs beats using the last pose."""
    est = StateEstimator()
    omega, radius, latency = 2.0, 0.5, 0.004

    def truth(t: float) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(omega * t), math.sin(omega * t)
        return radius * np.array([c, s, 0.0]), -radius * omega**2 * np.array([c, s, 0.0])

    with_prediction, without = [], []
    for k in range(801):
        now = 0.005 * k
        pose_t = now - latency
        est.update(pose_t, truth(pose_t)[0], LEVEL)
        e = est.estimate(now)
        if now > 2.0:
            with_prediction.append(np.linalg.norm(e.position - truth(now)[0]))
            without.append(np.linalg.norm(est.estimate(e.pose_t_s).position - truth(now)[0]))
        est.note_input(now, truth(now)[1])
    rms_with = float(np.sqrt(np.mean(np.square(with_prediction))))
    rms_without = float(np.sqrt(np.mean(np.square(without))))
    assert rms_without == pytest.approx(1.0 * latency, rel=0.05)  # 1 m/s for 4 ms
    assert rms_with < 0.05 * rms_without


def test_rejects_non_finite_jumps_and_out_of_order_poses() -> None:
    est = StateEstimator()
    assert est.update(0.00, [0.0, 0.0, 1.0], LEVEL).reason == "initialised"
    assert est.update(0.01, [0.0, 0.0, 1.0], LEVEL).reason == "fused"
    verdict = est.update(0.02, [math.nan, 0.0, 1.0], LEVEL)
    assert not verdict.accepted and verdict.reason.startswith("non-finite")
    assert not est.update(0.03, [0.0, 0.0, 1.0], [math.nan, 0, 0, 0]).accepted
    assert not est.update(0.03, [0.0, 0.0, 1.0], [0.0, 0, 0, 0]).accepted
    verdict = est.update(0.04, [0.5, 0.0, 1.0], LEVEL)
    assert not verdict.accepted and verdict.reason.startswith("jump")
    assert not est.update(0.005, [0.0, 0.0, 1.0], LEVEL).accepted  # older than the last
    verdict = est.update(0.01, [0.0, 0.0, 1.0], LEVEL)  # a duplicate
    assert verdict.reason.startswith("out-of-order")
    assert est.update(0.05, [0.0, 0.0, 1.0], LEVEL).accepted
    c = est.counters
    assert (c.accepted, c.non_finite, c.jumps, c.out_of_order, c.reinitialised) == (3, 3, 1, 2, 0)
    e = est.estimate(0.05)
    np.testing.assert_allclose(e.position, [0.0, 0.0, 1.0], atol=1e-9)
    assert e.pose_t_s == 0.05


def test_reinitialises_after_consecutive_jumps() -> None:
    config = EstimatorConfig(reinit_after=5)
    est = StateEstimator(config)
    for k in range(10):
        est.update(0.01 * k, [0.0, 0.0, 1.0], LEVEL)
    verdicts = [est.update(0.1 + 0.01 * k, [1.0, 0.0, 1.0], LEVEL) for k in range(5)]
    assert [v.accepted for v in verdicts] == [False] * 4 + [True]
    assert verdicts[-1].reason.startswith("reinitialised")
    assert est.counters.reinitialised == 1 and est.counters.jumps == 5
    e = est.estimate(0.14)
    np.testing.assert_allclose(e.position, [1.0, 0.0, 1.0])
    np.testing.assert_allclose(e.velocity, 0.0)
    assert est.update(0.15, [1.0, 0.0, 1.0], LEVEL).reason == "fused"


def test_yaw_from_the_pose_and_nan_before_the_first_pose() -> None:
    est = StateEstimator()
    before = est.estimate(0.0)
    assert not before.initialised and np.all(np.isnan(before.position))
    est.update(0.0, [0.0, 0.0, 0.0], quaternion_from_euler([0.05, -0.1, 0.7]))
    assert est.estimate(0.01).yaw_rad == pytest.approx(0.7)
    est.reset()
    assert not est.estimate(0.0).initialised and est.counters.accepted == 0


def test_config_and_input_errors_name_the_value() -> None:
    with pytest.raises(ValueError, match="position_noise_m = -1"):
        EstimatorConfig(position_noise_m=-1.0)
    with pytest.raises(ValueError, match="reinit_after = 0"):
        EstimatorConfig(reinit_after=0)
    with pytest.raises(ValueError, match="min_gate_m = 0.5"):
        EstimatorConfig(min_gate_m=0.5, max_jump_m=0.2)
    with pytest.raises(ValueError, match="nan"):
        StateEstimator().note_input(0.0, [0.0, math.nan, 0.0])


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(
        st.tuples(
            st.floats(1e-6, 2.0),  # dt to the next pose
            st.floats(-0.01, 0.01),  # position offset
            st.floats(-20.0, 20.0),  # input
            st.booleans(),  # note an input before the pose
        ),
        min_size=1,
        max_size=40,
    )
)
def test_covariance_stays_symmetric_positive_definite(steps) -> None:
    est = StateEstimator()
    t = 0.0
    est.update(t, [0.0, 0.0, 0.0], LEVEL)
    for dt, offset, a, note in steps:
        if note:
            est.note_input(t + 0.5 * dt, [a, -a, 0.0])
        t += dt
        est.update(t, est.estimate(t).position + offset, LEVEL)
        P = est.covariance
        np.testing.assert_allclose(P, P.T, rtol=0, atol=0)
        np.linalg.cholesky(P)  # raises unless positive definite
        e = est.estimate(t + dt)
        assert np.all(np.isfinite(e.position)) and np.all(np.isfinite(e.velocity))
        assert np.all(e.position_std_m > 0.0)


def _fly_fbmpc_with_the_estimator(duration_s: float, settle_s: float = 2.0):
    """FB-MPC (Ref. 1, Table III) on the ``crazyflie`` plant with the estimator in the
    loop: poses at 100 Hz from ``measure_pose()`` (0.3 mm noise, 4 ms latency), the
    estimate predicted to each control instant. Returns the estimate's errors against
    the true state at the control instants of ``t >= 0`` and the estimated ``d``."""
    reference = get_reference("ref1")
    controller, _ = build_controller(RunSpec("ref1"), reference, InputLimits())
    ts = controller.sample_time_s
    plant = Plant(
        PROFILES["crazyflie"],
        seed=3,
        position_ned=world_flu_to_ned(reference.sample(0.0).position[0]),
    )
    est = StateEstimator()
    period = 0.01

    def take_pose() -> None:
        pose = plant.measure_pose()
        euler = euler_flu_from_quaternion_ned_frd(np.asarray(pose.q_ned_frd))
        est.update(pose.time_s, world_ned_to_flu(pose.position_ned), quaternion_from_euler(euler))

    take_pose()
    rows = []
    for k in range(-round(settle_s / ts), round(duration_s / ts)):
        now = plant.time_s
        e = est.estimate(now)
        true = plant.state
        if k >= 0:
            position_error = e.position - world_ned_to_flu(true.position_ned)
            velocity_error = e.velocity - world_ned_to_flu(true.velocity_ned)
            rows.append((position_error, velocity_error, e.disturbance))
        result = controller.step(VehicleState.from_parts(e.position, e.velocity, e.yaw_rad), k * ts)
        est.note_input(now, result.v)
        command = attitude_target_from_flu(*(float(c) for c in result.u), 0.0)
        target = AttitudeTarget(tuple(float(c) for c in command.q_ned_frd), command.thrust_norm)
        for _ in range(round(ts / period)):
            plant.step(target, period)
            take_pose()
    position, velocity, disturbance = (np.array(c) for c in zip(*rows, strict=True))
    return position, velocity, disturbance, est.counters


def test_closed_loop_on_the_crazyflie_plant_tracks_the_true_state() -> None:
    position, velocity, disturbance, counters = _fly_fbmpc_with_the_estimator(10.0)
    rms_position = np.sqrt(np.mean(position**2, axis=0))
    rms_velocity = np.sqrt(np.mean(velocity**2, axis=0))
    assert np.all(rms_position < 0.002), rms_position
    assert np.all(rms_velocity < 0.03), rms_velocity
    # the thrust shortfall (2.3 % of ~g) plus drag shows in d_z
    assert np.mean(disturbance[:, 2]) == pytest.approx(-0.23, abs=0.05)
    assert counters.jumps == 0 and counters.non_finite == 0


@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    st.lists(st.floats(1e-4, 2.0), min_size=3, max_size=3),
    st.floats(0.0, 0.5),
)
@settings(max_examples=100, deadline=None)
def test_scalar_covariance_prediction_is_the_matrix_one(corr, std, dt) -> None:
    """``predicted_covariance`` (plain floats) is ``F P F^T + Q`` of the matrices."""
    c01, c02, c12 = (0.9 * c for c in corr)
    C = np.array([[1.0, c01, c02], [c01, 1.0, c12], [c02, c12, 1.0]])
    if np.min(np.linalg.eigvalsh(C)) <= 0.0:
        return
    P = C * np.outer(std, std)
    q_a, q_d = 4.0, 0.3
    F = transition(dt)
    expected = F @ P @ F.T + process_noise(dt, q_a, q_d)
    upper = (P[0, 0], P[0, 1], P[0, 2], P[1, 1], P[1, 2], P[2, 2])
    got = predicted_covariance(upper, dt, q_a, q_d)
    want = (expected[0, 0], expected[0, 1], expected[0, 2], expected[1, 1], expected[1, 2])
    np.testing.assert_allclose(got, (*want, expected[2, 2]), rtol=1e-12, atol=1e-15)
