"""Raw pymavlink against the SITL: every command and its ACK, offboard rules, failsafe, kill,
and garbage datagrams that must not hide good traffic."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl.px4_modes import HOLD, LAND, OFFBOARD
from tests.support.sim import free_config
from tests.support.waits import WAIT_S

ACCEPTED, DENIED, UNSUPPORTED = 0, 2, 3
LEVEL = (1.0, 0.0, 0.0, 0.0)


def _connect(start_sim, gcs_factory, **config):
    sim = start_sim(free_config(profile="ideal", **config))
    gcs = gcs_factory(sim.mavlink_port)
    gcs.wait_for("HEARTBEAT", poke=gcs.heartbeat)
    return sim, gcs


def _stream_until(gcs, thrust, condition, timeout_s=WAIT_S):
    """Stream a level setpoint (about 20 Hz) until ``condition(msg)`` holds for a message."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        gcs.attitude(LEVEL, thrust)
        for msg in gcs.recv(0.05):
            if condition(msg):
                return msg
    raise AssertionError("condition not reached while streaming")


def _mode_is(mode):
    return lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == mode.custom_mode


def test_every_command_is_acked(start_sim, gcs_factory):
    sim, gcs = _connect(start_sim, gcs_factory, speed=4.0)
    hb = gcs.wait_for("HEARTBEAT")
    assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    assert hb.custom_mode == HOLD.custom_mode and not hb.base_mode & 128
    # telemetry streams
    for kind in (
        "SYS_STATUS",
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
        "EXTENDED_SYS_STATE",
    ):
        gcs.wait_for(kind)
    assert gcs.wait_for("EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert gcs.command(512, 148) == ACCEPTED  # REQUEST_MESSAGE AUTOPILOT_VERSION
    gcs.wait_for("AUTOPILOT_VERSION")
    assert gcs.command(512, 242) == UNSUPPORTED  # HOME_POSITION
    assert gcs.command(511, 32, 100_000) == ACCEPTED  # LOCAL_POSITION_NED at 10 Hz
    assert sim.sim._schedule.interval_us(32) == 100_000
    assert gcs.command(511, 9999, 1000) == UNSUPPORTED
    assert gcs.command(22, 0, 0, 0, 0, 0, 0, 1.0) == UNSUPPORTED  # NAV_TAKEOFF: not here
    # arm, idempotent under re-sends
    assert gcs.command(400, 1) == ACCEPTED
    assert gcs.command(400, 1) == ACCEPTED
    gcs.wait_for("HEARTBEAT", lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    # offboard refused without a stream, then accepted with one
    assert gcs.command(176, 129, 6) == DENIED
    gcs.wait_for("STATUSTEXT", lambda m: "Offboard denied" in m.text)
    for _ in range(3):
        gcs.attitude(LEVEL, 0.5)
    assert gcs.command(176, 129, 6) == ACCEPTED
    assert gcs.command(176, 129, 6) == ACCEPTED
    gcs.wait_for("HEARTBEAT", _mode_is(OFFBOARD), poke=lambda: gcs.attitude(LEVEL, 0.5))
    # hold, land (both forms), disarm on the ground
    assert gcs.command(176, 129, 4, 3) == ACCEPTED
    gcs.wait_for("HEARTBEAT", _mode_is(HOLD))
    assert gcs.command(176, 129, 4, 6) == ACCEPTED
    gcs.wait_for("HEARTBEAT", _mode_is(LAND))
    assert gcs.command(21) == ACCEPTED
    assert gcs.command(176, 0, 6) == DENIED  # custom mode flag missing
    assert gcs.command(400, 0) == ACCEPTED
    assert gcs.command(400, 0) == ACCEPTED
    gcs.wait_for("HEARTBEAT", lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def test_offboard_loss_triggers_failsafe_hold_then_land_then_disarm(start_sim, gcs_factory):
    sim, gcs = _connect(start_sim, gcs_factory, speed=2.0)
    assert gcs.command(400, 1) == ACCEPTED
    gcs.attitude(LEVEL, 0.6)
    assert gcs.command(176, 129, 6) == ACCEPTED
    _stream_until(gcs, 0.6, lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -0.4)
    # stream stops: COM_OF_LOSS_T later the failsafe holds, then lands, then disarms
    text = gcs.wait_for("STATUSTEXT", lambda m: "offboard signal lost" in m.text).text
    assert text.startswith("Failsafe")
    gcs.wait_for("HEARTBEAT", _mode_is(HOLD))
    gcs.wait_for("STATUSTEXT", lambda m: m.text == "Failsafe: landing")
    gcs.wait_for("HEARTBEAT", _mode_is(LAND))
    gcs.wait_for("EXTENDED_SYS_STATE", lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_LANDING)
    gcs.wait_for(
        "HEARTBEAT", lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, timeout_s=20.0
    )
    assert sim.sim.state.on_ground


def test_kill_cuts_thrust_in_the_air(start_sim, gcs_factory):
    sim, gcs = _connect(start_sim, gcs_factory)
    assert gcs.command(400, 1) == ACCEPTED
    gcs.attitude(LEVEL, 0.6)
    assert gcs.command(176, 129, 6) == ACCEPTED
    _stream_until(gcs, 0.6, lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -0.3)
    assert gcs.command(400, 0) == DENIED  # normal disarm in the air: refused
    assert gcs.command(400, 0, 21196) == ACCEPTED  # the kill
    gcs.wait_for("STATUSTEXT", lambda m: m.text.startswith("Kill"))
    # it falls although the setpoint stream (thrust 0.6) goes on
    _stream_until(gcs, 0.6, lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z == 0.0)
    assert sim.sim.state.on_ground and not sim.sim.commander.armed


def test_setpoints_outside_offboard_do_not_move_the_vehicle(start_sim, gcs_factory):
    sim, gcs = _connect(start_sim, gcs_factory)
    assert gcs.command(400, 1) == ACCEPTED
    _stream_until(gcs, 1.0, lambda m: sim.sim.stats.setpoints >= 10)
    assert sim.sim.state.on_ground and sim.sim.commander.armed


def test_type_mask_ignore_thrust_keeps_previous_thrust(start_sim, gcs_factory):
    sim, gcs = _connect(start_sim, gcs_factory)
    assert gcs.command(400, 1) == ACCEPTED
    gcs.attitude(LEVEL, 0.6)
    assert gcs.command(176, 129, 6) == ACCEPTED
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        gcs.attitude(LEVEL, 0.0, type_mask=7 | 64)  # thrust field ignored: still 0.6
        gcs.recv(0.05)
    assert not sim.sim.state.on_ground


def test_garbage_and_truncated_datagrams_do_not_hide_good_frames(start_sim, gcs_factory):
    sim, gcs = _connect(start_sim, gcs_factory)
    good = gcs.mav.command_long_encode(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
    frame = bytes(good.pack(gcs.mav))
    bad = [
        b"\xfd" + bytes(range(20)),  # v2 magic, then junk (the pitfall)
        frame[: len(frame) // 2],  # truncated
        b"\xfd\xff" + b"\x00" * 6,  # v2 header claiming 255 bytes
        bytes(frame[:-2]) + b"\x00\x00",  # bad CRC
        b"\x00\x01\x02garbage",  # no magic at all
    ]
    n = 60
    for i in range(n):
        gcs.send_raw(bad[i % len(bad)])
        gcs.send(gcs.mav.command_long_encode(1, 1, 512, i, 148, 0, 0, 0, 0, 0, 0))
    acks = set()
    deadline = time.monotonic() + WAIT_S
    while len(acks) < n and time.monotonic() < deadline:
        for msg in gcs.recv(0.05):
            if msg.get_type() == "COMMAND_ACK" and msg.command == 512:
                acks.add(len(acks))
    assert len(acks) == n
    assert sim.sim.link.stats.bad_frames >= n
    # the count is visible over the link too: SYS_STATUS.errors_comm
    assert gcs.wait_for("SYS_STATUS").errors_comm >= n


@pytest.mark.parametrize("uri", ["tcp:1.2.3.4:5", "udp:localhost", "udpout:127.0.0.1:0"])
def test_bad_uris_are_named(uri):
    from sitl.mavlink_endpoint import parse_uri

    with pytest.raises(ValueError, match="MAVLink URI"):
        parse_uri(uri)
