"""The plant: frames, signs and the closed form of eq:drone_dyna on the ideal profile."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sitl.dynamics import (
    PROFILES,
    AttitudeTarget,
    Plant,
    PlantUnavailableError,
    VehicleProfile,
    make_plant,
)

IDEAL = PROFILES["ideal"]
ROOT = Path(__file__).resolve().parents[2]


def _rx(a: float) -> np.ndarray:
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def _ry(a: float) -> np.ndarray:
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def _rz(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def _closed_form(roll: float, pitch: float, yaw: float, thrust_norm: float) -> np.ndarray:
    """a = T R (0, 0, -1) + (0, 0, g), R = Rz Ry Rx (body FRD to NED), written independently."""
    R = _rz(yaw) @ _ry(pitch) @ _rx(roll)
    return thrust_norm * 2 * 9.81 * R @ np.array([0.0, 0.0, -1.0]) + np.array([0.0, 0.0, 9.81])


def _measured_accel(
    roll: float, pitch: float, yaw: float, thrust: float, t: float = 0.5
) -> np.ndarray:
    plant = Plant(IDEAL, position_ned=(0.0, 0.0, -10.0))
    p0 = plant.state.position_ned.copy()
    s = plant.step(AttitudeTarget.from_euler(roll, pitch, yaw, thrust), t)
    return 2.0 * (s.position_ned - p0) / t**2  # from rest under constant acceleration


def test_level_half_thrust_holds_altitude_exactly():
    plant = Plant(IDEAL, position_ned=(1.0, 2.0, -1.0))
    s = plant.step(AttitudeTarget((1.0, 0.0, 0.0, 0.0), 0.5), 5.0)
    assert s.position_ned.tolist() == [1.0, 2.0, -1.0]
    assert s.velocity_ned.tolist() == [0.0, 0.0, 0.0]
    assert not s.on_ground and s.time_s == pytest.approx(5.0)


def test_positive_roll_accelerates_east_and_positive_pitch_backwards():
    a_roll = _measured_accel(0.2, 0.0, 0.0, 0.5)
    assert a_roll[1] > 1.0 and abs(a_roll[0]) < 1e-9
    a_pitch = _measured_accel(0.0, 0.2, 0.0, 0.5)
    assert a_pitch[0] < -1.0 and abs(a_pitch[1]) < 1e-9


@pytest.mark.parametrize(
    "roll,pitch,yaw,thrust",
    [
        (0.0, 0.0, 0.0, 0.7),
        (0.3, 0.0, 0.0, 0.5),
        (0.0, -0.25, 0.0, 0.6),
        (0.2, 0.3, 1.0, 0.55),
        (-0.4, 0.1, -2.5, 0.8),
        (0.1, 0.1, math.pi, 0.2),
    ],
)
def test_acceleration_equals_the_closed_form(roll, pitch, yaw, thrust):
    np.testing.assert_allclose(
        _measured_accel(roll, pitch, yaw, thrust), _closed_form(roll, pitch, yaw, thrust), atol=1e-9
    )


def test_floor_holds_the_vehicle_and_it_never_falls_through():
    plant = Plant(IDEAL)
    s = plant.step(AttitudeTarget(thrust=0.3), 1.0)
    assert s.on_ground and s.position_ned[2] == 0.0
    s = plant.step(AttitudeTarget(thrust=0.6), 1.0)
    assert not s.on_ground and s.position_ned[2] < -0.5
    for _ in range(300):
        s = plant.step(AttitudeTarget(thrust=0.0), 0.01)
        assert s.position_ned[2] <= 0.0
    assert s.on_ground and s.velocity_ned.tolist() == [0.0, 0.0, 0.0]


def test_grid_is_independent_of_the_callers_period():
    a, b = Plant(PROFILES["crazyflie"], seed=3), Plant(PROFILES["crazyflie"], seed=3)
    target = AttitudeTarget.from_euler(0.1, -0.05, 0.3, 0.7)
    sa = a.step(target, 1.0)
    for _ in range(700):
        sb = b.step(target, 1.0 / 700)
    assert sa.position_ned.tolist() == sb.position_ned.tolist()
    assert sa.q_ned_frd == sb.q_ned_frd


def test_attitude_lag_reaches_the_command_with_its_time_constant():
    profile = dataclasses.replace(IDEAL, attitude_time_constant_s=0.05)
    plant = Plant(profile, position_ned=(0, 0, -5))
    s = plant.step(AttitudeTarget.from_euler(0.2, 0.0, 0.0, 0.5), 0.05)
    roll = 2 * math.atan2(s.q_ned_frd[1], s.q_ned_frd[0])
    assert roll == pytest.approx(0.2 * (1 - math.exp(-1)), rel=0.01)


def test_attitude_delay_holds_the_command_back_then_the_lag_follows():
    profile = dataclasses.replace(IDEAL, attitude_time_constant_s=0.05, attitude_delay_s=0.03)
    plant = Plant(profile, position_ned=(0, 0, -5))
    target = AttitudeTarget.from_euler(0.2, 0.0, 0.0, 0.5)
    s = plant.step(target, 0.03)
    assert s.q_ned_frd == (1.0, 0.0, 0.0, 0.0)  # nothing yet: 15 steps of dead time
    s = plant.step(target, 0.05)
    roll = 2 * math.atan2(s.q_ned_frd[1], s.q_ned_frd[0])
    assert roll == pytest.approx(0.2 * (1 - math.exp(-1)), rel=0.01)
    # a delay without a lag: the command itself, from 30 ms on (held over each step, so
    # the state shows it at the end of the step that starts at 30 ms)
    plant = Plant(dataclasses.replace(IDEAL, attitude_delay_s=0.03), position_ned=(0, 0, -5))
    assert plant.step(target, 0.030).q_ned_frd == (1.0, 0.0, 0.0, 0.0)
    assert plant.step(target, 0.002).q_ned_frd == pytest.approx(target.q_ned_frd)


def test_rotorpy_is_imported_only_for_its_profile():
    """The project works without the extra: no module imports rotorpy until asked to."""
    code = (
        "import sys; import sitl.dynamics, sitl.simulation, sitl.cli, sitl.plant_response, "
        "groundstation.evaluation.closed_loop, groundstation.cli.main; "
        "assert 'rotorpy' not in sys.modules, 'rotorpy imported'; "
        "assert 'sitl.rotorpy_plant' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=120)


def test_a_missing_rotorpy_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "sitl.rotorpy_plant", None)  # import fails as if absent
    with pytest.raises(PlantUnavailableError, match=r"fbmpc-groundstation\[rotorpy\]"):
        make_plant(PROFILES["rotorpy"])
    assert isinstance(make_plant(PROFILES["crazyflie"]), Plant)


def test_pose_noise_and_latency_are_seeded_and_latent():
    profile = dataclasses.replace(IDEAL, pose_noise_pos_m=0.001, pose_latency_s=0.01)
    samples = []
    for _ in range(2):
        plant = Plant(profile, seed=7, position_ned=(0, 0, -1))
        plant.step(AttitudeTarget(thrust=0.6), 0.5)
        samples.append(plant.measure_pose())
    assert samples[0].position_ned.tolist() == samples[1].position_ned.tolist()
    assert samples[0].time_s == pytest.approx(0.49)


def test_bad_inputs_name_the_value():
    with pytest.raises(ValueError, match="thrust"):
        AttitudeTarget(thrust=1.5)
    with pytest.raises(ValueError, match="quaternion"):
        AttitudeTarget((0.0, 0.0, 0.0, 0.0), 0.5)
    with pytest.raises(ValueError, match="drag_per_s"):
        VehicleProfile(name="x", drag_per_s=-1.0)
    with pytest.raises(ValueError, match="below the ground"):
        Plant(IDEAL, position_ned=(0, 0, 1))


def _script(seed: int, hover: float = 0.512) -> list[tuple[AttitudeTarget, float]]:
    """Take-off from the floor, 10 s of attitude and thrust steps every 0.1 s, a fall."""
    rng = np.random.default_rng(seed)
    script = [(AttitudeTarget.from_euler(0.0, 0.0, 0.3, 0.8), 0.6)]
    for k in range(100):
        roll, pitch = rng.normal(0.0, 0.15, 2)
        thrust = hover + (0.05 if k % 20 < 10 else -0.05) + rng.normal(0.0, 0.02)
        script.append((AttitudeTarget.from_euler(roll, pitch, 0.3, thrust), 0.6 + 0.1 * (k + 1)))
    script.append((AttitudeTarget.from_euler(0.0, 0.0, 0.3, 0.0), 16.0))  # falls to the floor
    return script


def _fly(plant: Plant, script: list[tuple[AttitudeTarget, float]], every_s: float):
    """Fly ``script``, a pose every ``every_s``; the poses and the states at each command."""
    poses, states, k = [], [], 1
    for target, until in script:
        times = []
        while k * every_s <= until + 1e-9:
            times.append(min(k * every_s, until))
            k += 1
        poses += plant.step_to_measuring(target, until, times)
        states.append(plant.state)
    return poses, states


@pytest.mark.parametrize("profile", ["crazyflie", "ideal"])
def test_runs_agree_with_stepwise_rk4(profile):
    """The runs (closed-form lags, RK4 on translation, many steps at once) against classical
    RK4 of the whole state step by step, from the floor through 12 s of steps and back
    down: positions within 1 um, attitudes within 1e-8, the same noise draws."""
    prof = PROFILES[profile]
    runs = Plant(prof, seed=5, position_ned=(0.0, 0.0, 0.0))
    rk4 = Plant(prof, seed=5, position_ned=(0.0, 0.0, 0.0), integrator="rk4")
    script = _script(1, hover=0.5 / prof.thrust_gain)
    poses_runs, states_runs = _fly(runs, script, 0.01)
    poses_rk4, states_rk4 = _fly(rk4, script, 0.01)
    assert states_rk4[-1].on_ground  # it started and ended on the floor
    assert max(-s.position_ned[2] for s in states_rk4) > 0.5  # and flew
    for a, b in zip(states_runs, states_rk4, strict=True):
        assert a.time_s == b.time_s and a.on_ground == b.on_ground
        np.testing.assert_allclose(a.position_ned, b.position_ned, rtol=0.0, atol=1e-6)
        np.testing.assert_allclose(a.velocity_ned, b.velocity_ned, rtol=0.0, atol=1e-6)
        np.testing.assert_allclose(a.q_ned_frd, b.q_ned_frd, rtol=0.0, atol=1e-8)
    assert len(poses_runs) == len(poses_rk4) == 1600
    for a, b in zip(poses_runs, poses_rk4, strict=True):
        assert a.time_s == b.time_s
        np.testing.assert_allclose(a.position_ned, b.position_ned, rtol=0.0, atol=1e-6)


def test_measuring_in_one_call_is_stepping_and_measuring():
    """``step_to_measuring`` gives, bit for bit, the poses and state of ``step_to`` then
    ``measure_pose`` at each pose time, however the interval is cut."""
    script = _script(2)
    one = Plant(PROFILES["crazyflie"], seed=9, position_ned=(0.0, 0.0, -1.0))
    poses_one, _ = _fly(one, script, 0.01)
    many = Plant(PROFILES["crazyflie"], seed=9, position_ned=(0.0, 0.0, -1.0))
    poses_many, k = [], 1
    for target, until in script:
        while k * 0.01 <= until + 1e-9:
            many.step_to(target, min(k * 0.01, until))
            poses_many.append(many.measure_pose())
            k += 1
        many.step_to(target, until)
    assert [(p.time_s, p.position_ned.tolist(), p.q_ned_frd) for p in poses_one] == [
        (p.time_s, p.position_ned.tolist(), p.q_ned_frd) for p in poses_many
    ]
    assert one.state.position_ned.tolist() == many.state.position_ned.tolist()


def test_measuring_refuses_pose_times_out_of_order():
    plant = Plant(PROFILES["crazyflie"], position_ned=(0.0, 0.0, -1.0))
    target = AttitudeTarget.from_euler(0.0, 0.0, 0.0, 0.5)
    with pytest.raises(ValueError, match="pose time 0.2"):
        plant.step_to_measuring(target, 0.1, [0.05, 0.2])
    with pytest.raises(ValueError, match="integrator = 'euler'"):
        Plant(PROFILES["crazyflie"], integrator="euler")


@pytest.mark.parametrize("profile", ["crazyflie", "ideal", "rotorpy"])
def test_runs_on_floats_are_the_runs_on_arrays_bit_for_bit(profile, monkeypatch):
    """A run's short calls compute on floats, its long ones on arrays
    (``FLOAT_RUN_STEPS``): forced to one or the other, the same flight from the floor,
    through 10 s of steps and back down, gives the same states and poses, bit for bit."""
    import sitl.lag_runs  # where the runs read it (sitl.dynamics only re-exports it)

    def fly(float_run_steps: int, every_s: float):
        monkeypatch.setattr(sitl.lag_runs, "FLOAT_RUN_STEPS", float_run_steps)
        prof = PROFILES[profile]
        plant = Plant(prof, seed=4, position_ned=(0.0, 0.0, 0.0))
        poses, states = _fly(plant, _script(3, hover=0.5 / prof.thrust_gain), every_s)
        return (
            [(p.time_s, p.position_ned.tolist(), p.q_ned_frd) for p in poses],
            [
                (s.time_s, s.position_ned.tolist(), s.velocity_ned.tolist(), s.q_ned_frd)
                + (s.on_ground, s.thrust_norm)
                for s in states
            ],
        )

    for every_s in (0.01, 0.05):
        on_floats, on_arrays = fly(10**6, every_s), fly(0, every_s)
        assert on_floats[1][-1][4]  # it ended on the floor
        assert max(-s[1][2] for s in on_floats[1]) > 0.5  # and flew
        assert on_floats == on_arrays


def test_the_state_is_one_object_until_the_plant_moves():
    plant = Plant(PROFILES["crazyflie"], position_ned=(0.0, 0.0, -1.0))
    target = AttitudeTarget.from_euler(0.1, 0.0, 0.0, 0.5)
    before = plant.state
    assert plant.state is before and not before.position_ned.flags.writeable
    plant.step_to(target, 0.0005)  # short of the next grid point: the plant stays
    assert plant.state is before
    after = plant.step_to(target, 0.1)
    assert after is plant.state and after is not before
    assert after.time_s == pytest.approx(0.1) and before.time_s == 0.0
    assert after.position_ned.tolist() != before.position_ned.tolist()
