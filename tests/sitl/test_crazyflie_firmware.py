"""The simulated Crazyflie's pure parts with a fake clock: thrust model, setpoint signs,
thrust lock, supervisor and watchdog, high-level commander."""

from __future__ import annotations

import math
import struct

import pytest

from sitl import quaternion as quat
from sitl.battery import Battery
from sitl.crazyflie import frames
from sitl.crazyflie.firmware import Firmware
from sitl.crazyflie.setpoints import Mode, decode_generic, decode_rpyt, decompress_quaternion
from sitl.crazyflie.supervisor import Conditions, State, Supervisor
from sitl.crazyflie.thrust_model import CF21_BRUSHED
from sitl.dynamics import AttitudeTarget, Plant
from sitl.profiles import CRAZYFLIE


def test_thrust_model_is_a_crazyflie_21():
    m = CF21_BRUSHED
    assert m.motors * m.motor_force_n(65535) == pytest.approx(0.48)
    assert m.acceleration(65535) == pytest.approx(16.55, abs=0.01)
    assert m.command_for(9.81) == 38842  # hover at 29 g: 65535 * 0.029 * 9.81 / 0.48
    assert m.motor_force_n(6000) == 0.0 and m.motor_force_n(7000) > 0.0  # THRUST_MIN 12.8 mN
    assert m.acceleration(60000) * m.mass_kg == pytest.approx(0.4395, abs=1e-4)


def test_legacy_setpoint_signs_limits_and_modes():
    data = struct.pack("<fffH", 5.0, -10.0, 20.0, 30000)  # cflib send_setpoint(5, 10, 20, ..)
    sp = decode_rpyt(data, CF21_BRUSHED)
    assert (sp.roll, sp.pitch, sp.thrust) == (5.0, -10.0, 30000)
    assert sp.mode_yaw == Mode.VELOCITY and sp.yaw_rate == -20.0  # legacy rate inverted
    absolute = decode_rpyt(data, CF21_BRUSHED, stab_yaw_angle=True)
    assert absolute.mode_yaw == Mode.ABS and absolute.yaw == 20.0
    assert decode_rpyt(data, CF21_BRUSHED, thrust_locked=True).thrust == 0
    assert decode_rpyt(struct.pack("<fffH", 0, 0, 0, 999), CF21_BRUSHED).thrust == 0
    assert decode_rpyt(struct.pack("<fffH", 0, 0, 0, 65535), CF21_BRUSHED).thrust == 60000
    manual = decode_generic(b"\x0b" + struct.pack("<fffHB", 5, -10, 20, 35000, 0))
    assert (manual.pitch, manual.yaw_rate, manual.thrust) == (-10, 20, 35000)  # not inverted
    assert decode_generic(b"\x00").is_null and decode_generic(b"\x03" + bytes(28)).is_null


@pytest.mark.parametrize(
    "roll,pitch,axis,sign",
    [
        (0.0, -10.0, 0, +1),  # wire pitch -10 (cflib pitch +10, nose down): towards +x
        (10.0, 0.0, 1, -1),  # roll +10 (right wing down): towards -y
    ],
)
def test_firmware_angles_tilt_the_plant_the_right_way(roll, pitch, axis, sign):
    plant = Plant(CRAZYFLIE, position_ned=(0.0, 0.0, -1.0))
    target = frames.q_ned_from_legacy_deg(roll, pitch, 0.0)
    state = plant.step(AttitudeTarget(target, 0.6), 0.5)
    velocity_flu = frames.flu_from_ned(state.velocity_ned)
    assert sign * velocity_flu[axis] > 0.05


def test_frames_report_legacy_euler_and_a_z_up_quaternion():
    q = quat.from_euler(0.1, 0.2, 0.3)  # NED/FRD: roll right, nose up, heading east of north
    roll, pitch, yaw = frames.legacy_euler_deg(q)
    assert (roll, pitch, yaw) == pytest.approx(
        (math.degrees(0.1), math.degrees(0.2), -math.degrees(0.3))
    )
    w, x, y, z = frames.quaternion_flu(q)
    assert quat.to_euler((w, x, y, z)) == pytest.approx((0.1, -0.2, -0.3))


def _run(sup: Supervisor, t: float, age: float, thrust: bool = True, up: float = 1.0):
    return sup.update(t, Conditions(motors_above_idle=thrust, setpoint_age_s=age, body_z_up=up))


def test_supervisor_auto_arms_flies_levels_out_then_locks():
    sup = Supervisor()
    assert _run(sup, 0.0, 0.0, thrust=False) == State.PRE_FLIGHT_CHECKS_PASSED
    assert _run(sup, 0.01, 0.0, thrust=False) == State.READY_TO_FLY and sup.armed
    assert sup.info() == 0x020E
    assert _run(sup, 0.02, 0.0) == State.FLYING
    assert _run(sup, 0.52, 0.5) == State.FLYING  # not older than 0.5 s yet
    assert _run(sup, 0.53, 0.51) == State.WARNING_LEVEL_OUT
    assert _run(sup, 0.54, 0.0) == State.FLYING  # a fresh setpoint: back
    assert _run(sup, 1.0, 0.6) == State.WARNING_LEVEL_OUT
    assert _run(sup, 2.5, 2.01) == State.EXCEPT_FREE_FALL and not sup.can_fly
    assert _run(sup, 2.51, 0.0) == State.LOCKED
    assert _run(sup, 10.0, 0.0) == State.LOCKED and not sup.request_arming(True)


def test_supervisor_lands_without_locking_and_stops_on_request():
    sup = Supervisor()
    for t in (0.0, 0.01, 0.02):
        _run(sup, t, 0.0, thrust=t >= 0.02)
    assert sup.state == State.FLYING
    assert _run(sup, 2.0, 0.0, thrust=False) == State.FLYING  # idle for < 2 s
    assert _run(sup, 2.03, 0.0, thrust=False) == State.LANDED
    assert _run(sup, 5.1, 0.0, thrust=False) == State.RESET
    states = [_run(sup, t, 0.0, thrust=False) for t in (5.11, 5.12, 5.13)]
    assert states == [
        State.PRE_FLIGHT_CHECKS_NOT_PASSED,
        State.PRE_FLIGHT_CHECKS_PASSED,
        State.READY_TO_FLY,
    ]  # and armed again by itself
    _run(sup, 5.14, 0.0)
    sup.request_emergency_stop()
    assert _run(sup, 5.15, 0.0) == State.EXCEPT_FREE_FALL
    assert _run(sup, 5.16, 0.0) == State.LOCKED


def test_supervisor_crashes_when_tumbled_and_recovers_upright():
    sup = Supervisor()
    for t in (0.0, 0.01, 0.02):
        _run(sup, t, 0.0)
    _run(sup, 0.1, 0.0, up=-0.9)
    assert _run(sup, 0.25, 0.0, up=-0.9) == State.CRASHED and sup.tumbled
    assert not sup.request_crash_recovery()
    _run(sup, 0.3, 0.0, thrust=False, up=1.0)
    assert sup.request_crash_recovery()
    assert _run(sup, 0.31, 0.0, thrust=False) == State.PRE_FLIGHT_CHECKS_NOT_PASSED


def test_firmware_thrust_lock_and_take_off_with_the_high_level_commander():
    plant = Plant(CRAZYFLIE)
    fw = Firmware(CF21_BRUSHED, CRAZYFLIE, Battery())
    fw.update(0.0, plant.state)
    fw.commander.on_legacy(0.0, struct.pack("<fffH", 0, 0, 0, 45000), True, True, False)
    assert fw.update(0.01, plant.state).thrust == 0.0  # locked
    fw.commander.on_legacy(0.02, struct.pack("<fffH", 0, 0, 0, 0), True, True, False)
    fw.commander.on_legacy(0.03, struct.pack("<fffH", 0, 0, 0, 45000), True, True, False)
    assert fw.update(0.03, plant.state).thrust > 0.5  # unlocked
    fw.commander.on_meta(0.04, b"\x00" + bytes(4))  # hand over to the high-level commander
    t = 0.04
    fw.high_level.handle(
        b"\x07\x00" + struct.pack("<ff?f", 0.5, 0.0, False, 2.0),
        t,
        (0.0, 0.0, 0.0),
        0.0,
        fw.supervisor.can_fly,
    )
    while t < 4.0:
        target = fw.update(t, plant.state)
        plant.step_to(target, t + 0.01)
        t += 0.01
    assert -plant.state.position_ned[2] == pytest.approx(0.5, abs=0.03)
    assert fw.supervisor.state == State.FLYING and fw.high_level.active


@pytest.mark.parametrize("mirror_y", [False, True])
def test_high_level_flies_on_the_external_pose_so_a_frame_error_shows(mirror_y):
    """A station that sends its mocap with y flipped (NED for ENU) turns the vehicle's y
    feedback positive: it runs away sideways, as a real Crazyflie fed so would."""
    plant = Plant(CRAZYFLIE)
    fw = Firmware(CF21_BRUSHED, CRAZYFLIE, Battery())
    fw.update(0.0, plant.state)
    fw.commander.on_meta(0.0, b"\x00" + bytes(4))
    t, sign = 0.0, -1.0 if mirror_y else 1.0
    while t < 5.0:
        x, y, z = frames.flu_from_ned(plant.state.position_ned)
        fw.on_external_position((x, sign * y, z), plant.state)
        est = fw.estimate(plant.state)
        if abs(t - 0.1) < 1e-6:
            fw.high_level.handle(
                b"\x07\x00" + struct.pack("<ff?f", 0.5, 0.0, False, 1.5),
                t,
                est.position,
                est.yaw_deg,
                fw.supervisor.can_fly,
            )
        if abs(t - 2.0) < 1e-6:
            fw.high_level.handle(
                b"\x0c\x00\x00\x00" + struct.pack("<5f", 0, 0.3, 0.5, 0, 1.5),
                t,
                est.position,
                est.yaw_deg,
                fw.supervisor.can_fly,
            )
        plant.step_to(fw.update(t, plant.state), t + 0.01)
        t = round(t + 0.01, 9)
    true_y = frames.flu_from_ned(plant.state.position_ned)[1]
    if mirror_y:
        assert abs(true_y) > 1.0
    else:
        assert true_y == pytest.approx(0.3, abs=0.03)


def test_full_state_quaternion_decompresses_what_cflib_compresses():
    encoding = pytest.importorskip("cflib.utils.encoding", reason="cflib not installed")
    for q in ([0.0, 0.0, 0.0, 1.0], [0.1, -0.2, 0.3, 0.927], [-0.7, 0.1, 0.1, 0.7]):
        n = math.sqrt(sum(c * c for c in q))
        q = [c / n for c in q]
        back = decompress_quaternion(int(encoding.compress_quaternion(q)))
        sign = 1.0 if sum(a * b for a, b in zip(q, back, strict=True)) > 0 else -1.0
        assert [sign * c for c in back] == pytest.approx(q, abs=2e-3)


def _fly_setpoint(packet: bytes, seconds: float = 4.0) -> Plant:
    """Hover at 0.5 m from the high-level commander, then stream ``packet`` (7:0)."""
    plant = Plant(CRAZYFLIE)
    fw = Firmware(CF21_BRUSHED, CRAZYFLIE, Battery())
    fw.update(0.0, plant.state)
    fw.commander.on_meta(0.0, b"\x00" + bytes(4))
    t = 0.0
    while t < 2.5 + seconds:
        if abs(t - 0.1) < 1e-6:
            fw.high_level.handle(
                b"\x07\x00" + struct.pack("<ff?f", 0.5, 0.0, False, 1.5),
                t,
                (0.0, 0.0, 0.0),
                0.0,
                fw.supervisor.can_fly,
            )
        if t >= 2.5:
            fw.commander.on_generic(t, packet)
        plant.step_to(fw.update(t, plant.state), t + 0.01)
        t = round(t + 0.01, 9)
    assert fw.supervisor.state == State.FLYING
    return plant


@pytest.mark.parametrize(
    "packet,position,yaw_deg",
    [
        (b"\x07" + struct.pack("<4f", 0.4, -0.3, 0.8, 30.0), (0.4, -0.3, 0.8), 30.0),
        (b"\x09" + struct.pack("<4f", 0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 1.0), 0.0),
    ],
)
def test_position_and_z_distance_setpoints_are_flown(packet, position, yaw_deg):
    plant = _fly_setpoint(packet)
    assert frames.flu_from_ned(plant.state.position_ned) == pytest.approx(position, abs=0.03)
    assert frames.legacy_euler_deg(plant.state.q_ned_frd)[2] == pytest.approx(yaw_deg, abs=1.0)


def test_full_state_and_hover_setpoints_are_flown():
    yaw_q = 3 << 30  # w largest, x = y = z = 0: level, yaw 0
    full = b"\x06" + struct.pack("<9hI3h", 300, 200, 700, 0, 0, 0, 0, 0, 0, yaw_q, 0, 0, 0)
    plant = _fly_setpoint(full)
    assert frames.flu_from_ned(plant.state.position_ned) == pytest.approx((0.3, 0.2, 0.7), abs=0.03)
    hover = b"\x0a" + struct.pack("<4f", 0.2, 0.0, 0.0, 0.6)  # body vx 0.2 m/s at z 0.6
    plant = _fly_setpoint(hover, seconds=3.0)
    v = frames.flu_from_ned(plant.state.velocity_ned)
    assert v == pytest.approx((0.2, 0.0, 0.0), abs=0.02)
    assert frames.flu_from_ned(plant.state.position_ned)[2] == pytest.approx(0.6, abs=0.03)


def test_stabilizer_stop_parameter_is_an_emergency_stop():
    plant = Plant(CRAZYFLIE)
    fw = Firmware(CF21_BRUSHED, CRAZYFLIE, Battery())
    fw.update(0.0, plant.state)
    fw.commander.on_legacy(0.0, struct.pack("<fffH", 0, 0, 0, 0), True, True, False)
    for k in range(1, 5):
        fw.commander.on_legacy(k / 100, struct.pack("<fffH", 0, 0, 0, 45000), True, True, False)
        assert fw.update(k / 100, plant.state).thrust > 0
    assert fw.supervisor.state == State.FLYING
    fw.params.set("stabilizer.stop", 1)
    fw.commander.on_legacy(0.05, struct.pack("<fffH", 0, 0, 0, 45000), True, True, False)
    assert fw.update(0.05, plant.state).thrust == 0.0
    fw.update(0.06, plant.state)
    assert fw.supervisor.state == State.LOCKED
