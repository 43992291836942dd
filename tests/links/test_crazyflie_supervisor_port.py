"""The Crazyflie link's supervisor port (answers matched to requests, attempts, counts) and
its two-clock deadline, against a vehicle that answers on the calling thread: no cflib,
no sockets, no sleeps (a wait that must run out is given a zero timeout)."""

from __future__ import annotations

from types import SimpleNamespace

from links.clock import SettableClock
from links.crazyflie.deadline import Deadline
from links.crazyflie.supervisor_port import SupervisorPort
from links.crazyflie.telemetry import ARMED, CAN_FLY, CrazyflieTelemetry

HOUR_S = 3600.0
BOUND_S = 1.0
"""A wait that the answer ends at once; the bound only keeps a broken port from hanging."""


def packet(channel: int, data: bytes) -> SimpleNamespace:
    return SimpleNamespace(channel=channel, data=data)


class Vehicle:
    """Answers the supervisor's requests through ``port.on_packet`` as cflib's receive
    thread would, here at once: the bitfield with ``bits``, arming with ``arm_ok``
    (None: no answer)."""

    def __init__(self, port: SupervisorPort, bits: int | None, arm_ok: bool | None) -> None:
        self.port, self.bits, self.arm_ok = port, bits, arm_ok
        self.sent: list[str] = []
        self.supervisor = self

    def read_bitfield(self) -> None:
        self.sent.append("bitfield")
        if self.bits is not None:
            self.port.on_packet(packet(0, bytes([0x8C]) + self.bits.to_bytes(2, "little")))

    def send_arming_request(self, arm: bool) -> None:
        self.sent.append(f"arm {arm}")
        if self.arm_ok is not None:
            self.port.on_packet(packet(1, bytes([0x81, self.arm_ok, arm and self.arm_ok])))


def make_port() -> tuple[SupervisorPort, CrazyflieTelemetry, list[int]]:
    clock = SettableClock()
    tracker = CrazyflieTelemetry(clock, 1.0)
    counted: list[int] = []
    return SupervisorPort(tracker, clock, counted.append), tracker, counted


def test_a_deadline_ends_on_whichever_clock_reaches_it_first() -> None:
    clock = SettableClock(10.0)
    station = Deadline(clock, 1.0, wall_timeout_s=HOUR_S)
    assert not station.expired()
    clock.set(10.5)
    assert not station.expired()
    clock.set(11.0)
    assert station.expired()
    assert Deadline(clock, HOUR_S, wall_timeout_s=0.0).expired()  # the wall's end
    assert not Deadline(clock, HOUR_S).expired()  # the wall's timeout is the station's


def test_answers_are_taken_and_malformed_packets_ignored() -> None:
    port, tracker, _ = make_port()
    for ignored in (b"", b"\x8c\x01", b"\x81\x01"):  # empty, a short bitfield, short arming
        port.on_packet(packet(0, ignored))
        port.on_packet(packet(1, ignored))
    port.on_packet(packet(1, bytes([0x8C, 0x0F, 0x00])))  # a bitfield on the wrong channel
    assert tracker.info is None
    port.on_packet(packet(0, bytes([0x8C, 0x0A, 0x01])))
    assert tracker.info == 0x010A  # little-endian u16


def test_confirm_returns_the_bits_once_the_test_holds_and_counts_each_request() -> None:
    port, _, counted = make_port()
    vehicle = Vehicle(port, bits=CAN_FLY | ARMED, arm_ok=None)
    bits = port.confirm(vehicle, lambda b: bool(b & CAN_FLY), attempts=3, timeout_s=BOUND_S)
    assert bits == CAN_FLY | ARMED
    assert vehicle.sent == ["bitfield"] and counted == [1]


def test_confirm_gives_up_after_its_attempts() -> None:
    port, _, counted = make_port()
    vehicle = Vehicle(port, bits=ARMED, arm_ok=None)
    assert port.confirm(vehicle, lambda b: bool(b & CAN_FLY), attempts=3, timeout_s=0.0) is None
    assert vehicle.sent == ["bitfield"] * 3 and counted == [1, 1, 1]
    assert port.confirm(None, lambda b: True, attempts=3, timeout_s=0.0) is None

    class Broken:
        class supervisor:
            @staticmethod
            def read_bitfield() -> None:
                raise OSError("driver closed")

    assert port.confirm(Broken(), lambda b: True, attempts=3, timeout_s=BOUND_S) is None
    assert counted == [1, 1, 1]  # nothing went out


def test_arming_request_says_what_the_vehicle_answered() -> None:
    port, _, counted = make_port()
    yes = Vehicle(port, bits=None, arm_ok=True)
    result = port.arming_request(yes, True, "arm", attempts=3, timeout_s=BOUND_S)
    assert (result.accepted, result.result, result.attempts, result.command) == (
        True,
        "ACCEPTED",
        1,
        "arm",
    )
    no = Vehicle(port, bits=None, arm_ok=False)
    result = port.arming_request(no, False, "disarm", attempts=3, timeout_s=BOUND_S)
    assert (result.accepted, result.result, result.attempts) == (False, "DENIED", 1)
    assert yes.sent == ["arm True"] and no.sent == ["arm False"] and counted == [1, 1]


def test_arming_request_times_out_after_every_attempt() -> None:
    port, _, counted = make_port()
    silent = Vehicle(port, bits=None, arm_ok=None)
    result = port.arming_request(silent, True, "arm", attempts=2, timeout_s=0.0)
    assert (result.accepted, result.result, result.attempts) == (False, "TIMEOUT", 2)
    assert silent.sent == ["arm True"] * 2 and counted == [1, 1]
    result = port.arming_request(None, True, "arm", attempts=2, timeout_s=0.0)
    assert (result.accepted, result.result, result.attempts) == (False, "NOT_CONNECTED", 0)
