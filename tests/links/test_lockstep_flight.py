"""A lockstep flight through both links at once: the Qualisys adapter reads the SITL's
emulated QTM stream, every frame is answered with a setpoint echoing its time.

The physical check of the frame conventions (docs/architecture.md): in our FLU frames a positive
roll accelerates the vehicle towards -y (right), a positive pitch towards +x, read
back through mocap and through LOCAL_POSITION_NED; the mocap pose equals the
vehicle's LOCAL_POSITION_NED converted to our frame.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil

from controllers.flatness import GRAVITY
from links.clock import SettableClock
from links.mavlink_link import MavlinkLink
from links.mocap.qualisys import QualisysSource
from tests.support.lockstep import LIMITS, fly_lockstep
from tests.support.processes import start_sitl
from tests.support.waits import WAIT_S

# under pytest-xdist (make test) every test here is on one worker: the module-scoped
# flight is flown once
pytestmark = pytest.mark.xdist_group("lockstep_flight")

TILT = math.radians(5.0)


def plan(t_s: float) -> tuple[float, float, float, float]:
    """Climb and stop (0-1 s), roll +5 deg (1-2 s), level, pitch +5 deg (2-3 s)."""
    if t_s < 0.5:
        return 1.2 * GRAVITY, 0.0, 0.0, 0.0
    if t_s < 1.0:
        return 0.8 * GRAVITY, 0.0, 0.0, 0.0
    if t_s < 2.0:
        return GRAVITY / math.cos(TILT), TILT, 0.0, 0.0
    return GRAVITY / math.cos(TILT), 0.0, TILT, 0.0


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    s = start_sitl(
        "--lockstep", "--profile", "ideal", "--mavlink", "udp:127.0.0.1:0", "--mocap-port", "0"
    )
    clock = SettableClock()
    tlog = tmp_path_factory.mktemp("flight") / "flight.tlog"
    link = MavlinkLink(s.endpoints.mavlink_url, limits=LIMITS, clock=clock, tlog_path=tlog)
    mocap = QualisysSource("127.0.0.1", s.endpoints.mocap_port, "cf1", clock=clock)
    try:
        assert link.connect(WAIT_S)
        # at t = 0, frozen until the mocap stream starts: stream, arm, offboard
        assert link.send_setpoint(*plan(0.0), 0)
        assert link.arm().accepted
        assert link.start_offboard().accepted
        assert mocap.connect(WAIT_S), mocap.last_error
        run = fly_lockstep(link, mocap, clock, plan, 3.0)
        telemetry = link.telemetry()
        stats = mocap.stats()
        assert link.send_mocap(run.poses[-1])
        killed = link.kill()
    finally:
        mocap.close()
        link.close()  # the .tlog complete on disk before any test reads it
        s.stop()
    yield run, telemetry, stats, killed, tlog


def _at(run, t_s: float) -> np.ndarray:
    pose = min(run.poses, key=lambda p: abs(p.t_s - t_s))
    assert pose.valid
    return pose.position_m


def test_every_frame_answered_and_in_offboard(flight):
    run, telemetry, stats, killed, _ = flight
    frames = [p.frame for p in run.poses]
    assert frames == list(range(frames[0], frames[0] + len(frames)))  # none skipped
    assert len(frames) >= 300 and stats.dropped == 0 and stats.invalid == 0
    assert telemetry.armed and telemetry.mode == "OFFBOARD" and telemetry.connected
    assert telemetry.landed_state == "IN_AIR"
    assert telemetry.counters.setpoints_refused == 0
    assert killed.accepted  # forced disarm in the air


def test_positive_roll_moves_towards_minus_y_and_pitch_towards_plus_x(flight):
    run, telemetry, *_ = flight
    p1, p2, p3 = _at(run, 1.0), _at(run, 2.0), _at(run, 3.0)
    assert p1[2] > 0.3  # climbed (z up)
    # roll: 0.5 g tan(5 deg) t^2 = 0.43 m to the right (-y), nothing along x
    assert p2[1] - p1[1] == pytest.approx(-0.5 * GRAVITY * math.tan(TILT), rel=0.05)
    assert abs(p2[0] - p1[0]) < 1e-3
    # pitch: 0.43 m forward (+x) while the sideways drift keeps going
    assert p3[0] - p2[0] == pytest.approx(0.5 * GRAVITY * math.tan(TILT), rel=0.05)
    # and the vehicle's own LOCAL_POSITION_NED says the same, in our frame
    x, y, z = telemetry.position_m
    assert x > 0.3 and y < -0.6 and z > 0.3
    vx, vy, _ = telemetry.velocity_m_s
    assert vx > 0.6 and vy < -0.6


def test_mocap_pose_matches_local_position_ned(flight):
    """Every LOCAL_POSITION_NED of the flight (the .tlog holds each one the link
    received, whatever its receive thread was doing when a frame came) equals, in our
    frame, the mocap pose of the same millisecond."""
    run, _, _, _, tlog = flight
    by_ms = {round(p.t_s * 1000): p for p in run.poses}
    log = mavutil.mavlink_connection(str(tlog))
    compared = 0
    while (msg := log.recv_match(type="LOCAL_POSITION_NED")) is not None:
        if msg.time_boot_ms in by_ms:
            pose = by_ms[msg.time_boot_ms]
            np.testing.assert_allclose(pose.position_m, (msg.x, -msg.y, -msg.z), atol=1e-4)
            compared += 1
    # 50 Hz over the 3 s the frames cover, on a 10 ms frame grid: about 150
    assert compared >= 140, compared


def test_attitude_telemetry_in_our_frame(flight):
    run, telemetry, *_ = flight
    roll, pitch, yaw = telemetry.attitude_rad
    assert (roll, pitch, yaw) == pytest.approx((0.0, TILT, 0.0), abs=1e-4)
    pose = run.poses[-1]
    # the mocap quaternion of a pure pitch: (cos, 0, sin, 0) of half the angle
    np.testing.assert_allclose(
        pose.q_wxyz, [math.cos(TILT / 2), 0, math.sin(TILT / 2), 0], atol=1e-4
    )


def test_flight_tlog_has_every_setpoint(flight):
    run, telemetry, _, _, tlog = flight
    log = mavutil.mavlink_connection(str(tlog))
    counts: dict[str, int] = {}
    while (msg := log.recv_match()) is not None:
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    assert counts["SET_ATTITUDE_TARGET"] == telemetry.counters.setpoints_sent
    assert counts["LOCAL_POSITION_NED"] > 100 and "BAD_DATA" not in counts


def test_mocap_forwarded_in_ned(flight):
    run, _, _, _, tlog = flight
    log = mavutil.mavlink_connection(str(tlog))
    msg = log.recv_match(type="ATT_POS_MOCAP")
    x, y, z = run.poses[-1].position_m
    assert (msg.x, msg.y, msg.z) == pytest.approx((x, -y, -z), abs=1e-5)
    assert msg.time_usec == round(run.poses[-1].t_s * 1e6)
    # our +5 deg pitch is FRD's -5 deg: nose down in NED
    np.testing.assert_allclose(msg.q, [math.cos(TILT / 2), 0, -math.sin(TILT / 2), 0], atol=1e-4)
