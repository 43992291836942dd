"""rotorpy's Crazyflie as the SITL's plant: conventions at the boundary, the two
integrators against each other, the floor, and our ``crazyflie`` profile identified
against it (``scripts/identify_profile.py``)."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

pytest.importorskip("rotorpy", reason="rotorpy (the optional extra [rotorpy]) is not installed")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402 -- after pytest.importorskip
from scipy.spatial.transform import Rotation  # noqa: E402 -- after pytest.importorskip

from sitl import quaternion as quat  # noqa: E402 -- after pytest.importorskip
from sitl.dynamics import (  # noqa: E402 -- after pytest.importorskip
    PROFILES,
    AttitudeTarget,
    PlantUnavailableError,
    make_plant,
)
from sitl.plant_response import (  # noqa: E402 -- after pytest.importorskip
    attitude_frequency_response,
    attitude_step,
    hover_thrust_norm,
    thrust_step,
)
from sitl.rotorpy_plant import (  # noqa: E402 -- after pytest.importorskip
    RotorpyPlant,
    load_rotorpy_crazyflie,
    max_collective_thrust_n,
    ned_quaternion,
    rotorpy_quaternion,
)
from tests.support.sim import free_config  # noqa: E402 -- after pytest.importorskip
from tests.support.waits import WAIT_S  # noqa: E402 -- after pytest.importorskip

LEVEL = (1.0, 0.0, 0.0, 0.0)
ROTORPY = PROFILES["rotorpy"]
CRAZYFLIE = PROFILES["crazyflie"]

STEP_RMS_TOL = 0.05
"""The identified profile's attitude step may differ from rotorpy's by this RMS over
1 s (fraction of the step; the fit leaves 4.2 %)..."""
STEP_MAX_TOL = 0.13
"""...and by this at most (the fit leaves 11.5 %, in the first 50 ms: rotorpy's
third-order start against the dead time)."""


def _hovering(integrator: str = "rk4") -> RotorpyPlant:
    plant = RotorpyPlant(ROTORPY, position_ned=(0.0, 0.0, -50.0), integrator=integrator)
    plant.step(AttitudeTarget.from_euler(0.0, 0.0, 0.0, hover_thrust_norm(ROTORPY)), 1.0)
    return plant


def test_profile_thrust_is_rotorpys_maximum_collective_thrust():
    _, params = load_rotorpy_crazyflie()
    true_max = max_collective_thrust_n(params) / params["mass"]  # m/s^2
    assert true_max == pytest.approx(4 * 2.3e-8 * 2500**2 / 0.03)
    for profile in (ROTORPY, CRAZYFLIE):
        assert profile.thrust_max * profile.thrust_gain == pytest.approx(true_max, rel=1e-3)
    # and the plant hovers at the thrust the profile says
    plant = _hovering()
    v0 = plant.state.velocity_ned[2]
    s = plant.step(AttitudeTarget.from_euler(0.0, 0.0, 0.0, hover_thrust_norm(ROTORPY)), 1.0)
    assert s.thrust_norm == pytest.approx(hover_thrust_norm(ROTORPY), rel=1e-4)
    assert abs(s.velocity_ned[2]) < abs(v0)  # only the spin-up's sink left, drag damps it


@pytest.mark.parametrize(
    "roll,pitch,yaw", [(0.3, 0.0, 0.0), (0.0, -0.2, 0.0), (0.2, 0.3, 1.0), (-0.4, 0.1, -2.5)]
)
def test_quaternion_conversion_is_the_half_turn_about_x(roll, pitch, yaw):
    q = quat.from_euler(roll, pitch, yaw)
    R_ned_frd = np.array(quat.to_matrix(q))
    F = np.diag([1.0, -1.0, -1.0])
    R_up = Rotation.from_quat(rotorpy_quaternion(q)).as_matrix()  # scalar-last, as rotorpy
    np.testing.assert_allclose(R_up, F @ R_ned_frd @ F, atol=1e-12)
    np.testing.assert_allclose(ned_quaternion(rotorpy_quaternion(q)), q, atol=1e-12)


def test_signs_agree_with_our_plant():
    """Roll right accelerates east, pitch up backwards, more thrust climbs: as ideal."""
    for name in ("ideal", "rotorpy"):
        profile = PROFILES[name]
        hover = hover_thrust_norm(profile)
        for roll, pitch, thrust, axis, sign in (
            (0.2, 0.0, hover, 1, +1),
            (0.0, 0.2, hover, 0, -1),
            (0.0, 0.0, hover + 0.1, 2, -1),
        ):
            plant = make_plant(profile, position_ned=(0.0, 0.0, -50.0))
            plant.step(AttitudeTarget.from_euler(0.0, 0.0, 0.0, hover), 1.0)
            p0, v0 = plant.state.position_ned.copy(), plant.state.velocity_ned.copy()
            s = plant.step(AttitudeTarget.from_euler(roll, pitch, 0.0, thrust), 0.8)
            moved = s.position_ned - p0 - 0.8 * v0
            assert sign * moved[axis] > 0.05, (name, roll, pitch, thrust, moved)
            others = [i for i in range(3) if i != axis and i != 2]
            assert all(abs(moved[i]) < 0.02 for i in others), (name, moved)


def test_rk4_agrees_with_rotorpys_own_step():
    """An aggressive second: attitude and thrust steps, both integrators, same states."""
    plants = [_hovering("rk4"), _hovering("rotorpy")]
    hover = hover_thrust_norm(ROTORPY)
    commands = [
        (0.35, 0.0, hover * 1.2),
        (-0.3, 0.25, hover * 1.4),
        (0.0, -0.35, 0.2),
        (0.1, 0.1, 0.95),
    ]
    for roll, pitch, thrust in commands:
        target = AttitudeTarget.from_euler(roll, pitch, 0.3, thrust)
        a, b = (p.step(target, 0.25) for p in plants)
        np.testing.assert_allclose(a.position_ned, b.position_ned, atol=2e-3)
        np.testing.assert_allclose(a.velocity_ned, b.velocity_ned, atol=5e-3)
        angle = quat.to_rotation_vector(quat.multiply(quat.conjugate(a.q_ned_frd), b.q_ned_frd))
        assert math.degrees(math.sqrt(sum(c * c for c in angle))) < 0.2
        assert a.thrust_norm == pytest.approx(b.thrust_norm, abs=2e-3)


def test_floor_rest_lift_off_and_touch_down():
    plant = RotorpyPlant(ROTORPY)
    s = plant.step(AttitudeTarget.from_euler(0.0, 0.0, 0.0, 0.0), 1.0)
    assert s.on_ground and s.position_ned.tolist() == [0.0, 0.0, 0.0]
    # a tilted command on the ground below hover thrust: it stays put, level
    s = plant.step(AttitudeTarget.from_euler(0.3, 0.0, 0.0, 0.3), 1.0)
    assert s.on_ground and s.position_ned.tolist() == [0.0, 0.0, 0.0]
    assert s.q_ned_frd == pytest.approx((1.0, 0.0, 0.0, 0.0))
    s = plant.step(AttitudeTarget.from_euler(0.0, 0.0, 0.0, 0.7), 1.0)
    assert not s.on_ground and s.position_ned[2] < -0.3
    s = plant.step(AttitudeTarget.from_euler(0.0, 0.0, 0.0, 0.0), 3.0)
    assert s.on_ground and s.position_ned[2] == 0.0 and s.velocity_ned.tolist() == [0, 0, 0]


def test_gusts_are_refused_not_ignored():
    with pytest.raises(PlantUnavailableError, match="gust"):
        make_plant(dataclasses.replace(ROTORPY, gust_std=0.5))


def test_seeded_pose_noise_and_latency_come_from_the_profile():
    a, b = RotorpyPlant(ROTORPY, seed=4), RotorpyPlant(ROTORPY, seed=4)
    target = AttitudeTarget.from_euler(0.0, 0.0, 0.0, 0.7)
    for plant in (a, b):
        plant.step(target, 0.5)
    pa, pb = a.measure_pose(), b.measure_pose()
    assert pa.position_ned.tolist() == pb.position_ned.tolist()
    assert pa.time_s == pytest.approx(0.5 - ROTORPY.pose_latency_s)
    assert 0.0 < np.max(np.abs(pa.position_ned - a.state.position_ned)) < 0.05


# ----- the identified profile --------------------------------------------------------------


@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_identified_attitude_step_matches_rotorpy(axis):
    ours, theirs = attitude_step(CRAZYFLIE, axis), attitude_step(ROTORPY, axis)
    d = ours.y - theirs.y
    assert np.sqrt(np.mean(d * d)) < STEP_RMS_TOL
    assert np.max(np.abs(d)) < STEP_MAX_TOL
    # the times rotorpy 3.0.0 takes, and ours: the same 90 % time; the dead time puts our
    # 63 % 34 ms later (rotorpy's lightly damped 4.3 Hz mode lifts its early rise)
    assert theirs.time_to(1 - math.exp(-1)) == pytest.approx(0.144, abs=0.004)
    assert theirs.time_to(0.9) == pytest.approx(0.368, abs=0.006)
    assert ours.time_to(0.9) == pytest.approx(theirs.time_to(0.9), abs=0.015)
    assert ours.time_to(1 - math.exp(-1)) == pytest.approx(
        theirs.time_to(1 - math.exp(-1)), abs=0.04
    )


def test_identified_thrust_step_matches_rotorpy():
    ours, theirs = thrust_step(CRAZYFLIE), thrust_step(ROTORPY)
    assert np.max(np.abs(ours.y - theirs.y)) < 0.01


def test_identified_frequency_response_matches_rotorpy_below_1_hz():
    # One period to settle and two to fit, not the default 2 and 4: the attitude's
    # transient (0.145 s lag, 0.032 s dead time) is gone well inside the slowest period
    # (4 s), and both plants are noise-free, so the fit is the same to 1e-4 in gain and
    # 0.01 degrees in phase at half rotorpy's 13 s of CPU.
    frequencies, fit = (0.25, 0.5, 1.0), {"settle_periods": 1, "periods": 2}
    g_ours, p_ours = attitude_frequency_response(CRAZYFLIE, frequencies, **fit)
    g_rp, p_rp = attitude_frequency_response(ROTORPY, frequencies, **fit)
    np.testing.assert_allclose(g_ours, g_rp, atol=0.04)
    np.testing.assert_allclose(np.degrees(p_ours), np.degrees(p_rp), atol=4.0)


def test_the_lag_fields_are_the_identified_ones():
    """What a lag-aware controller reads: ``crazyflie``'s and ``rotorpy``'s are the same."""
    for field in ("attitude_time_constant_s", "attitude_delay_s", "thrust_time_constant_s"):
        assert getattr(ROTORPY, field) == getattr(CRAZYFLIE, field)
    theirs = attitude_step(ROTORPY, "roll").y
    with_delay = attitude_step(CRAZYFLIE, "roll").y
    without = attitude_step(dataclasses.replace(CRAZYFLIE, attitude_delay_s=0.0), "roll").y
    # the dead time earns its place: without it the same lag is further from rotorpy
    assert np.sqrt(np.mean((without - theirs) ** 2)) > 1.3 * np.sqrt(
        np.mean((with_delay - theirs) ** 2)
    )


# ----- the SITL flies it ------------------------------------------------------------------


def test_the_sitl_flies_rotorpy_offboard_then_its_failsafe_lands_it(start_sim, gcs_factory):
    """``--profile rotorpy``: armed and offboard it climbs on a level setpoint; when the
    setpoints stop, the autopilot's failsafe holds, lands and disarms it on the floor."""
    sim = start_sim(free_config(profile="rotorpy", speed=2.0))
    assert isinstance(sim.sim.plant, RotorpyPlant) and "profile=rotorpy" in sim.sim.ready_line()
    gcs = gcs_factory(sim.mavlink_port)
    gcs.wait_for("HEARTBEAT", poke=gcs.heartbeat)
    assert gcs.command(400, 1) == mavlink.MAV_RESULT_ACCEPTED  # arm
    gcs.attitude(LEVEL, 0.6)
    assert gcs.command(176, 129, 6) == mavlink.MAV_RESULT_ACCEPTED  # PX4 offboard
    deadline = time.monotonic() + WAIT_S
    climbed = False
    while not climbed and time.monotonic() < deadline:
        gcs.attitude(LEVEL, 0.6)
        climbed = any(m.get_type() == "LOCAL_POSITION_NED" and m.z < -0.4 for m in gcs.recv(0.05))
    assert climbed, "no climb on rotorpy"
    gcs.wait_for("STATUSTEXT", lambda m: m.text == "Failsafe: landing")
    gcs.wait_for(
        "HEARTBEAT", lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, timeout_s=20.0
    )
    state = sim.sim.state
    assert state.on_ground and state.position_ned[2] == 0.0
    assert np.hypot(*state.position_ned[:2]) < 0.5  # it came down about where it went up
