"""The pymavlink backend against the SITL process (lockstep, frozen at t = 0 before any
mocap client streams, so every command is answered at once) and against raw sockets."""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from controllers.flatness import GRAVITY
from links import frames
from links.background_writer import BackgroundWriteError
from links.clock import SettableClock
from links.mavlink_link import MavlinkLink
from links.mocap.qualisys import QualisysSource
from links.modes import FlightMode, LandedState, Px4Mode, decode_mode, px4_mode
from links.transport import LinkAddress, parse_address
from links.vehicle import LinkError, VehicleLink
from tests.support.lockstep import LIMITS, fly_lockstep
from tests.support.waits import WAIT_S, wait_until

SITL_ARGS = (
    "--lockstep",
    "--profile",
    "ideal",
    "--mavlink",
    "udp:127.0.0.1:0",
    "--mocap-port",
    "0",
)


class FakeVehicle:
    """A raw UDP peer that looks like PX4 (HEARTBEAT) and never acknowledges anything."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.peer: tuple[str, int] | None = None

    def close(self) -> None:
        self.sock.close()

    def heartbeat_bytes(self) -> bytes:
        msg = self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_PX4,
            1,
            Px4Mode(4, 3).custom_mode,
            mavlink.MAV_STATE_STANDBY,
        )
        return msg.pack(self.mav)

    def receive(self, timeout_s: float = WAIT_S) -> list[mavlink.MAVLink_message]:
        """Every message waiting, after the first datagram (bounded wait)."""
        out = []
        self.sock.settimeout(timeout_s)
        try:
            while True:
                data, self.peer = self.sock.recvfrom(65535)
                self.parser.buf, self.parser.buf_index = bytearray(), 0
                out.extend(self.parser.parse_buffer(data) or [])
                self.sock.settimeout(0.0)
        except (TimeoutError, BlockingIOError):
            return out

    def answer_heartbeat(self, link: MavlinkLink) -> None:
        assert not link.connect(0.0)  # opens, sends its heartbeat, returns at once
        assert self.receive(), "the link sent nothing"
        self.sock.sendto(self.heartbeat_bytes(), self.peer)
        assert link.connect(WAIT_S)


@pytest.fixture
def fake(closing) -> FakeVehicle:
    return closing(FakeVehicle())


def test_link_honours_the_interface():
    link = MavlinkLink("udpout:127.0.0.1:9", limits=LIMITS)
    assert isinstance(link, VehicleLink)


def test_connect_and_telemetry(sitl, closing):
    s = sitl(*SITL_ARGS)
    link = closing(MavlinkLink(s.endpoints.mavlink_url, limits=LIMITS))
    assert link.connect(WAIT_S)
    tel = link.telemetry()
    assert tel.connected and tel.system_id == 1 and tel.mode == "HOLD" and not tel.armed
    assert 0.0 <= tel.heartbeat_age_s < 1.5
    assert tel.counters.messages_received >= 1 and tel.counters.bad_frames == 0


def test_connect_times_out_when_nothing_answers(fake, closing):
    link = closing(MavlinkLink(f"udpout:127.0.0.1:{fake.port}", limits=LIMITS))
    t0 = time.monotonic()
    assert not link.connect(0.3)
    assert time.monotonic() - t0 < 2.0
    assert not link.telemetry().connected
    assert link.arm().result == "NOT_CONNECTED"  # no vehicle known: nothing is sent


def test_every_command_acknowledged_including_denied(sitl, closing):
    s = sitl(*SITL_ARGS)
    link = closing(MavlinkLink(s.endpoints.mavlink_url, limits=LIMITS))
    assert link.connect(WAIT_S)
    denied = link.start_offboard()  # no setpoint stream yet: PX4 denies the switch
    assert (denied.accepted, denied.result, denied.attempts) == (False, "DENIED", 1)
    assert link.arm().accepted
    assert link.send_setpoint(GRAVITY, 0.0, 0.0, 0.0, 0)
    for command in (link.start_offboard, link.hold, link.disarm, link.arm, link.land, link.kill):
        result = command()
        assert (result.accepted, result.result, result.attempts) == (True, "ACCEPTED", 1), result
    assert link.command_long("bogus", 31999).result == "UNSUPPORTED"
    tel = wait_until(
        lambda: (t := link.telemetry()).status_text_count >= 6 and t, WAIT_S, "6 STATUSTEXTs in"
    )
    assert any("Offboard denied" in text for _, text in tel.status_texts)
    assert tel.counters.commands_sent >= 9


def test_command_timeout_retries_idempotently(fake, closing):
    link = closing(
        MavlinkLink(
            f"udpout:127.0.0.1:{fake.port}",
            limits=LIMITS,
            command_timeout_s=0.05,
            command_attempts=3,
        )
    )
    fake.answer_heartbeat(link)
    result = link.arm()
    assert (result.accepted, result.result, result.attempts) == (False, "TIMEOUT", 3)
    sent = [
        m
        for m in fake.receive()
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    ]
    assert [m.confirmation for m in sent] == [0, 1, 2]
    assert all(m.param1 == 1.0 and m.target_system == 1 for m in sent)


def _commands(fake: FakeVehicle) -> list[mavlink.MAVLink_message]:
    """The arm/disarm COMMAND_LONGs received (not the link's HEARTBEAT request)."""
    return [
        m
        for m in fake.receive()
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    ]


def test_a_kill_goes_out_while_another_command_waits_for_its_ack(fake, closing):
    """The kill does not queue behind a command waiting (here for ever) for its ack."""
    link = closing(
        MavlinkLink(
            f"udpout:127.0.0.1:{fake.port}",
            limits=LIMITS,
            command_timeout_s=WAIT_S,
            command_attempts=1,
        )
    )
    fake.answer_heartbeat(link)
    arm = threading.Thread(target=link.arm, daemon=True)
    arm.start()
    sent = wait_until(lambda: _commands(fake), WAIT_S, "the arm sent")
    assert [m.param1 for m in sent] == [1.0]  # out, unanswered
    kill = threading.Thread(target=link.kill, daemon=True)
    kill.start()
    [forced] = wait_until(lambda: _commands(fake), WAIT_S, "the kill sent")
    assert (forced.param1, forced.param2) == (0.0, 21196.0)
    assert arm.is_alive(), "the kill went out only after the arm's wait ended"
    ack = fake.mav.command_ack_encode(
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_ACCEPTED
    )
    fake.sock.sendto(ack.pack(fake.mav), fake.peer)  # ends the arm's wait
    arm.join(WAIT_S)
    # the kill's own acknowledged attempt
    [again] = wait_until(lambda: _commands(fake), WAIT_S, "the kill re-sent")
    assert again.param2 == 21196.0
    fake.sock.sendto(ack.pack(fake.mav), fake.peer)
    kill.join(WAIT_S)
    assert not arm.is_alive() and not kill.is_alive()


def test_in_lockstep_a_command_attempt_ends_on_the_stations_clock(fake, closing):
    """Simulated time runs faster than the wall in lockstep: a lost command is re-sent
    after command_timeout_s of simulated time, as it would be in real time."""
    clock = SettableClock()
    link = closing(
        MavlinkLink(
            f"udpout:127.0.0.1:{fake.port}",
            limits=LIMITS,
            clock=clock,
            command_timeout_s=60.0,
            command_attempts=2,
        )
    )
    fake.answer_heartbeat(link)
    result: list = []
    arm = threading.Thread(target=lambda: result.append(link.arm()), daemon=True)
    arm.start()
    assert [m.confirmation for m in wait_until(lambda: _commands(fake), WAIT_S, "sent")] == [0]
    clock.set(60.0)  # a minute of simulation: the first attempt is over
    assert [m.confirmation for m in wait_until(lambda: _commands(fake), WAIT_S, "re-sent")] == [1]
    clock.set(120.0)
    arm.join(WAIT_S)
    assert [(r.result, r.attempts) for r in result] == [("TIMEOUT", 2)]


@pytest.mark.bad_setpoints("offers non-finite and out-of-U setpoints to check they are refused")
@pytest.mark.parametrize(
    "setpoint,reason",
    [
        ((math.nan, 0.0, 0.0, 0.0), "thrust"),
        ((GRAVITY, math.inf, 0.0, 0.0), "roll"),
        ((GRAVITY, 0.0, -math.inf, 0.0), "pitch"),
        ((GRAVITY, 0.0, 0.0, math.nan), "yaw"),
        ((2.5 * GRAVITY, 0.0, 0.0, 0.0), "thrust"),
        ((-0.1, 0.0, 0.0, 0.0), "thrust"),
        ((GRAVITY, math.radians(10.5), 0.0, 0.0), "roll"),
        ((GRAVITY, 0.0, -math.radians(11), 0.0), "pitch"),
    ],
)
def test_setpoints_outside_u_are_refused_and_counted(fake, closing, setpoint, reason):
    link = closing(MavlinkLink(f"udpout:127.0.0.1:{fake.port}", limits=LIMITS))
    fake.answer_heartbeat(link)
    fake.receive(0.05)
    assert not link.send_setpoint(*setpoint, 1234)
    assert link.send_setpoint(GRAVITY, math.radians(5), math.radians(-3), 0.5, 1234)
    tel = link.telemetry()
    assert (tel.counters.setpoints_refused, tel.counters.setpoints_sent) == (1, 1)
    assert tel.last_refusal.startswith(reason)
    targets = [m for m in fake.receive() if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(targets) == 1  # only the good one left the process
    m = targets[0]
    assert (m.time_boot_ms, m.type_mask, m.target_system) == (1234, 7, 1)
    assert m.thrust == pytest.approx(0.5)
    T, roll, pitch, yaw = frames.attitude_target_to_flu(
        frames.MavlinkAttitudeTarget(np.array(m.q), m.thrust)
    )
    assert (roll, pitch, yaw) == pytest.approx((math.radians(5), math.radians(-3), 0.5), abs=1e-6)


def test_junk_datagram_starting_with_the_v2_magic_does_not_swallow_good_ones(fake, closing):
    link = closing(MavlinkLink("udpin:127.0.0.1:0", limits=LIMITS))
    assert not link.connect(0.0)
    address = ("127.0.0.1", int(link.local_address.rsplit(":", 1)[1]))
    junk = bytes([0xFD, 0x30, 0, 0, 0, 1, 1]) + b"\x00" * 5  # claims 48 payload bytes
    for _ in range(100):
        fake.sock.sendto(junk, address)
        fake.sock.sendto(fake.heartbeat_bytes(), address)
    tel = wait_until(
        lambda: (t := link.telemetry()).counters.messages_received >= 100 and t,
        WAIT_S,
        "100 messages received",
    )
    assert tel.counters.messages_received == 100
    assert tel.counters.bad_frames >= 100
    assert tel.connected and tel.system_id == 1


def test_tlog_records_both_directions_and_parses_back(sitl, closing, tmp_path):
    s = sitl(*SITL_ARGS)
    path = tmp_path / "flight.tlog"
    link = MavlinkLink(s.endpoints.mavlink_url, limits=LIMITS, tlog_path=path)
    try:
        assert link.connect(WAIT_S)
        assert link.arm().accepted
        assert link.send_setpoint(GRAVITY, 0.0, 0.0, 0.0, 0)
    finally:
        link.close()
    log = mavutil.mavlink_connection(str(path))
    seen = []
    while (msg := log.recv_match()) is not None:
        seen.append((msg.get_srcSystem(), msg.get_type()))
    assert (1, "HEARTBEAT") in seen and (1, "COMMAND_ACK") in seen  # vehicle -> us
    assert (255, "HEARTBEAT") in seen and (255, "COMMAND_LONG") in seen  # us -> vehicle
    assert (255, "SET_ATTITUDE_TARGET") in seen
    assert not any(kind == "BAD_DATA" for _, kind in seen)


def test_a_stream_asked_off_at_first_contact_never_comes(sitl, closing, tmp_path):
    """A lockstep SITL answers the request at t = 0, frozen: in 0.3 s of flight after it
    not one ATTITUDE_QUATERNION, while ATTITUDE comes at its 50 Hz."""
    s = sitl(*SITL_ARGS)
    path = tmp_path / "flight.tlog"
    clock = SettableClock()
    off = {mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: -1}
    link = MavlinkLink(
        s.endpoints.mavlink_url, limits=LIMITS, clock=clock, tlog_path=path, stream_intervals_us=off
    )
    mocap = QualisysSource("127.0.0.1", s.endpoints.mocap_port, "cf1", clock=clock)
    try:
        assert link.connect(WAIT_S)
        [request] = link.stream_requests
        assert (request.accepted, request.result, request.command) == (
            True,
            "ACCEPTED",
            "set_message_interval ATTITUDE_QUATERNION",
        )
        assert link.send_setpoint(0.0, 0.0, 0.0, 0.0, 0)  # the answer frame 0 waits for
        assert mocap.connect(WAIT_S), mocap.last_error
        fly_lockstep(link, mocap, clock, lambda t_s: (0.0, 0.0, 0.0, 0.0), 0.3)
    finally:
        mocap.close()
        link.close()  # the .tlog complete on disk
    log = mavutil.mavlink_connection(str(path))
    kinds = []
    while (msg := log.recv_match()) is not None:
        kinds.append(msg.get_type())
    assert "ATTITUDE_QUATERNION" not in kinds
    assert kinds.count("ATTITUDE") >= 15  # 50 Hz from t = 0 to 0.3 s


def test_a_stream_request_nobody_answers_times_out_and_the_link_stays_up(fake, closing):
    off = {mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: -1}
    link = closing(
        MavlinkLink(
            f"udpout:127.0.0.1:{fake.port}",
            limits=LIMITS,
            command_timeout_s=0.05,
            command_attempts=1,
            stream_intervals_us=off,
        )
    )
    fake.answer_heartbeat(link)
    [request] = link.stream_requests
    assert (request.accepted, request.result) == (False, "TIMEOUT")
    [sent] = [
        m
        for m in fake.receive()
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    ]
    assert (sent.param1, sent.param2) == (mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, -1.0)
    assert link.telemetry().connected


@pytest.mark.parametrize("intervals", [{31: -2}, {31: math.nan}, {99999: -1}])
def test_a_stream_interval_that_is_no_interval_is_refused(intervals):
    with pytest.raises(ValueError, match="stream_intervals_us"):
        MavlinkLink("udpout:127.0.0.1:9", limits=LIMITS, stream_intervals_us=intervals)


def test_a_failed_tlog_write_ends_the_tlog_not_the_link(sitl, closing, tmp_path, monkeypatch):
    """A full disk under the ``.tlog``: the frame still goes out, the receive thread still
    hears the vehicle, and the link says why its ``.tlog`` ended (the station reports it)."""
    s = sitl(*SITL_ARGS)
    link = MavlinkLink(s.endpoints.mavlink_url, limits=LIMITS, tlog_path=tmp_path / "f.tlog")
    try:
        assert link.connect(WAIT_S) and link.tlog_failure is None
        tlog = link._tlog
        assert tlog is not None

        def disk_full(frame: bytes, time_s: float | None = None) -> None:
            raise BackgroundWriteError("writer f.tlog: f.tlog: [Errno 28] No space left on device")

        monkeypatch.setattr(tlog, "write", disk_full)
        assert link.send_setpoint(GRAVITY, 0.0, 0.0, 0.0, 0)  # sent, though not logged
        assert "No space left on device" in (link.tlog_failure or "")
        assert link.tlog_failure.endswith("the .tlog ends there")
        heard = link.telemetry().counters.messages_received
        # a command and its ack (the frozen vehicle's only other messages are its 1 Hz
        # heartbeats): the receive thread still hears the vehicle, without its .tlog
        assert link.arm().accepted
        assert link.telemetry().counters.messages_received > heard and link._tlog is None
    finally:
        link.close()


def test_connection_strings():
    assert parse_address("udp:0.0.0.0:14550") == LinkAddress("udpin", "0.0.0.0", 14550)
    assert parse_address("udpout:10.0.0.2:14555") == LinkAddress("udpout", "10.0.0.2", 14555)
    assert parse_address("tcp:127.0.0.1:5760") == LinkAddress("tcp", "127.0.0.1", 5760)
    assert parse_address("/dev/ttyACM0:57600") == LinkAddress(
        "serial", device="/dev/ttyACM0", baud=57600
    )
    for bad in ("udp:host", "ftp:a:1", "udpout:h:0", "tcp:h:x", "/dev/ttyUSB0", "udp:h:70000"):
        with pytest.raises(LinkError, match=bad.split(":")[0]):
            parse_address(bad)


def test_px4_modes_decode_and_encode():
    assert decode_mode(1, 393216) is FlightMode.OFFBOARD
    assert decode_mode(129, Px4Mode(4, 3).custom_mode) is FlightMode.HOLD
    assert decode_mode(1, Px4Mode(4, 6).custom_mode) is FlightMode.LAND
    assert decode_mode(1, Px4Mode(4, 2).custom_mode) is FlightMode.TAKEOFF
    assert decode_mode(1, Px4Mode(3).custom_mode) is FlightMode.POSCTL
    assert decode_mode(1, Px4Mode(7).custom_mode) is FlightMode.STABILIZED
    assert decode_mode(0, 393216) is FlightMode.UNKNOWN
    assert decode_mode(1, Px4Mode(42).custom_mode) is FlightMode.UNKNOWN
    assert px4_mode(FlightMode.OFFBOARD).custom_mode == 393216
    assert px4_mode("HOLD") == Px4Mode(4, 3)  # a name works too
    with pytest.raises(ValueError, match="WARP"):
        px4_mode("WARP")
    with pytest.raises(ValueError, match="UNKNOWN"):
        px4_mode(FlightMode.UNKNOWN)  # a mode the vehicle may report but not be asked


def test_modes_and_landed_states_are_the_words_logs_and_json_show():
    assert FlightMode.OFFBOARD == "OFFBOARD" and f"{FlightMode.HOLD:<5}|" == "HOLD |"
    assert LandedState.ON_GROUND == "ON_GROUND" and not LandedState.ON_GROUND.flying
    assert {s for s in LandedState if s.flying} == {
        LandedState.IN_AIR,
        LandedState.TAKEOFF,
        LandedState.LANDING,
    }
