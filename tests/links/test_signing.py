"""MAVLink 2 signing end to end: the station with the key flies, an intruder without it cannot.

The SITL runs in this process (real time, loopback, a passphrase key); the station is
:class:`links.mavlink_link.MavlinkLink` with the same key; the intruder is raw
pymavlink on another loopback socket, spoofing the station's own system id. It tries
MAVLink 2 unsigned, MAVLink 2 signed with a wrong key (and a far-future timestamp,
which stock pymavlink would record before checking the signature: a lock-out of the
genuine station), and MAVLink 1. A replayed genuine signed frame is refused too.
"""

from __future__ import annotations

import dataclasses
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import all as mavlink

from links.mavlink_link import MavlinkLink
from links.signing import (
    SigningKeyError,
    SigningMAVLink,
    key_from_file,
    key_from_passphrase,
    load_key,
)
from links.vehicle import SetpointLimits
from sitl.config import SitlConfig, SitlConfigError
from sitl.px4_modes import HOLD, OFFBOARD
from tests.support.sim import RunningSim, free_config
from tests.support.waits import WAIT_S, wait_until

PASSPHRASE = "correct horse battery staple"
LIMITS = SetpointLimits(thrust_max=19.0, roll_max_rad=0.3, pitch_max_rad=0.3)
CLIMB_MS2 = 11.0  # m/s^2: a gentle climb with the ideal profile (T_max = 2 g)
ARM, SET_MODE, LAND = 400, 176, 21


class Intruder:
    """A peer on loopback that speaks as the station (system 255) in one of three ways."""

    def __init__(self, port: int, how: str) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.vehicle = ("127.0.0.1", port)
        self.how = how
        self.sent = 0
        if how == "bad_signature":
            self.mav = SigningMAVLink(key_from_passphrase("wrong guess"), 255, 190)
            self.mav.signing.timestamp = 2**48 - 1000  # far future: the lock-out attempt
        else:
            self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.sock.sendto(msg.pack(self.mav, force_mavlink1=self.how == "mavlink1"), self.vehicle)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sent += 1

    def attack(self, armed: bool) -> None:
        """Every state-changing message the vehicle knows, once each."""
        m = self.mav
        if armed:
            self.send(m.command_long_encode(1, 1, ARM, 0, 0, 21196, 0, 0, 0, 0, 0))  # kill
            self.send(m.command_long_encode(1, 1, ARM, 0, 0, 0, 0, 0, 0, 0, 0))  # disarm
        else:
            self.send(m.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))  # arm
        self.send(m.command_long_encode(1, 1, SET_MODE, 0, 129, 4, 3, 0, 0, 0, 0))  # HOLD
        self.send(m.command_long_encode(1, 1, LAND, 0, 0, 0, 0, 0, 0, 0, 0))
        self.send(m.command_int_encode(1, 1, 0, SET_MODE, 0, 0, 129, 4, 6, 0, 0, 0, 0))
        self.send(m.set_mode_encode(1, 129, 4 << 16 | 3 << 24))
        self.send(
            m.set_attitude_target_encode(0, 1, 1, 7, [0.9, 0.43, 0.0, 0.0], 0, 0, 0, 0.0)
        )  # tilt 50 deg, motors off
        self.send(m.heartbeat_encode(6, 8, 0, 0, 4))  # a GCS heartbeat: steals the replies?

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def signed_sim():
    running = RunningSim(
        dataclasses.replace(free_config(profile="ideal"), signing_passphrase=PASSPHRASE)
    )
    yield running
    running.close()


def _station(port: int, key: bytes | None) -> MavlinkLink:
    return MavlinkLink(
        f"udpout:127.0.0.1:{port}",
        limits=LIMITS,
        target_system=1,
        signing_key=key,
        command_timeout_s=0.3,
    )


class Streamer:
    """Streams the station's climb setpoint at about 50 Hz from a thread."""

    def __init__(self, link: MavlinkLink) -> None:
        self.link, self.stop = link, threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.wait(0.02):
            self.link.send_setpoint(CLIMB_MS2, 0.0, 0.0, 0.0, 0)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(WAIT_S)


def test_signed_station_flies_and_intruders_change_nothing(signed_sim):
    sim = signed_sim.sim
    port = signed_sim.mavlink_port
    link = _station(port, key_from_passphrase(PASSPHRASE))
    intruders = [Intruder(port, how) for how in ("unsigned", "bad_signature", "mavlink1")]
    try:
        assert link.connect(WAIT_S)
        # on the ground: nobody but the station may arm or switch modes
        for intruder in intruders:
            intruder.attack(armed=False)
        wait_until(
            lambda: sum(sim.link.signing_rejects.values()) == sum(i.sent for i in intruders),
            WAIT_S,
            "every intruder frame rejected",
        )
        assert not sim.commander.armed and sim.commander.mode == HOLD
        assert sim.commander.setpoint_count == 0
        # the station flies: arm, stream, offboard, climb
        assert link.arm().accepted
        streamer = Streamer(link)
        try:
            wait_until(lambda: sim.commander.setpoint_count > 3, WAIT_S, "setpoints in")
            assert link.start_offboard().accepted
            wait_until(lambda: sim.state.position_ned[2] < -0.3, WAIT_S, "above 0.3 m")
            commands_before = sim.stats.commands
            # in the air: kill, disarm, hold, land, steer, in every disguise
            for _ in range(5):
                for intruder in intruders:
                    intruder.attack(armed=True)
            expected = {i.how: i.sent for i in intruders} | {"replay": 0}
            wait_until(lambda: sim.link.signing_rejects == expected, WAIT_S, f"rejects {expected}")
            time.sleep(0.3)  # let any effect show (the vehicle ticks at 100 Hz)
            assert sim.commander.armed and sim.commander.mode == OFFBOARD
            assert sim.commander._m.sp_thrust == pytest.approx(CLIMB_MS2 / 19.62, abs=1e-6)
            assert sim.stats.commands == commands_before  # none reached the commander
            # the station still hears the vehicle and still commands it
            wait_until(lambda: link.telemetry().heartbeat_age_s < 0.5, WAIT_S, "heartbeat fresh")
            assert link.telemetry().connected and link.telemetry().mode == "OFFBOARD"
            assert link.hold().accepted  # not locked out by the far-future timestamps
        finally:
            streamer.close()
        assert link.kill().accepted
        wait_until(lambda: not sim.commander.armed, WAIT_S, "disarmed")
        assert link.rejected()["unsigned"] == 0  # the vehicle only sent signed frames
        assert link.telemetry().counters.bad_frames == 0
    finally:
        link.close()
        for intruder in intruders:
            intruder.close()


def test_a_replayed_signed_command_is_refused(signed_sim):
    sim = signed_sim.sim
    key = key_from_passphrase(PASSPHRASE)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))  # unbound, the kernel would put it on 0.0.0.0
    vehicle = ("127.0.0.1", signed_sim.mavlink_port)
    try:
        genuine = SigningMAVLink(key, 250, 190, link_id=7)
        arm = genuine.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(genuine)
        sock.sendto(arm, vehicle)
        wait_until(lambda: sim.commander.armed, WAIT_S, "armed")
        disarm = genuine.command_long_encode(1, 1, ARM, 0, 0, 0, 0, 0, 0, 0, 0).pack(genuine)
        sock.sendto(disarm, vehicle)
        wait_until(lambda: not sim.commander.armed, WAIT_S, "disarmed")
        sock.sendto(arm, vehicle)  # the captured ARM frame, byte for byte
        wait_until(lambda: sim.link.signing_rejects["replay"] == 1, WAIT_S, "the replay rejected")
        time.sleep(0.1)
        assert not sim.commander.armed
    finally:
        sock.close()


def test_unsigned_station_gets_no_answer_from_a_signed_vehicle(signed_sim):
    link = _station(signed_sim.mavlink_port, None)
    try:
        assert not link.connect(0.5)
        assert signed_sim.sim.link.signing_rejects["unsigned"] >= 2
    finally:
        link.close()


def test_station_refuses_unsigned_vehicle_frames():
    """The station's own parser: v2 unsigned, v1, wrong key and replays are BAD_DATA."""
    key = key_from_passphrase(PASSPHRASE)
    link = _station(9, key)  # never connected: we feed its parser directly
    plain = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    wrong = SigningMAVLink(key_from_passphrase("nope"), 1, 1)
    good = SigningMAVLink(key, 1, 1)
    beat = plain.heartbeat_encode(2, 12, 0, 0, 4)
    frames = [beat.pack(plain), beat.pack(plain, force_mavlink1=True), beat.pack(wrong)]
    signed = beat.pack(good)
    for frame in [*frames, signed, signed]:
        link._on_bytes(frame, True)
    t = link.telemetry()
    assert t.counters.messages_received == 1 and t.counters.bad_frames == 4
    assert link.rejected() == {
        "unsigned": 1,
        "mavlink1": 1,
        "bad_signature": 1,
        "replay": 1,
        "not_vehicle": 0,
        "invalid_value": 0,
    }


def test_keys_from_files_and_passphrases(tmp_path):
    key = bytes(range(32))
    (tmp_path / "k.hex").write_text(key.hex() + "\n")
    (tmp_path / "k.bin").write_bytes(key)
    (tmp_path / "short").write_text("abcd")
    assert key_from_file(tmp_path / "k.hex") == key == key_from_file(tmp_path / "k.bin")
    assert key_from_passphrase("x").hex().startswith("2d711642")  # sha256("x")
    assert load_key(None, None) is None
    with pytest.raises(SigningKeyError, match="short.*4 bytes"):
        key_from_file(tmp_path / "short")
    with pytest.raises(SigningKeyError, match="not both"):
        load_key(tmp_path / "k.hex", "x")
    with pytest.raises(SitlConfigError, match="missing"):
        SitlConfig(signing_key_file=str(tmp_path / "missing"))
