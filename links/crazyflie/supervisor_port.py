"""The Crazyflie's supervisor port (CRTP port 9): its answers, and the requests that wait
for them.

Two requests carry an answer in CRTP, both on this port: the arming request (9:1,
answered ``81 success armed``) and the supervisor's bitfield (9:0 ``0C``, answered ``8C
u16``: the ``supervisor.info`` bits of :mod:`links.crazyflie.telemetry`). The link's
commands confirm what they can with the bitfield: it is asked for before
start_offboard and after land, hold and kill; high-level commands carry no
acknowledgement, so land and hold are ACCEPTED when the bitfield shows the high-level
commander active (b8), "UNCONFIRMED" otherwise.

:class:`SupervisorPort` takes the answers from cflib's receive thread
(:meth:`SupervisorPort.on_packet`) and hands them to the command waiting for them.
Why a module of its own: this is the one place where a request meets its answer across
threads (a condition, counted answers, attempts and timeouts); the link's commands
(:mod:`links.crazyflie.link`) only say what they send and what answer they accept.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from links.clock import Clock
from links.crazyflie.deadline import POLL_S, Deadline
from links.crazyflie.telemetry import CrazyflieTelemetry
from links.vehicle import CommandResult

PORT_SUPERVISOR = 9
"""CRTP port of the supervisor (arming, bitfield, emergency stop)."""


class SupervisorPort:
    """The supervisor port's answers and the requests that wait for them (module
    docstring).

    Parameters
    ----------
    tracker
        The link's telemetry: a bitfield answer is fed to it (``on_info``), and a
        confirmation reads the bits from it.
    clock
        The station's clock (each wait is bounded on it and on the wall clock).
    count_commands
        Called with the number of packets each request sent (the link's
        ``commands_sent``).
    """

    def __init__(
        self,
        tracker: CrazyflieTelemetry,
        clock: Clock,
        count_commands: Callable[[int], None],
    ) -> None:
        self._tracker = tracker
        self._clock = clock
        self._count = count_commands
        self._answer = threading.Condition()
        self._arm_answers: list[tuple[bool, bool]] = []
        self._info_answers = 0

    def on_packet(self, packet: Any) -> None:
        """cflib's callback for the port (its receive thread): take an answer."""
        data = bytes(packet.data)
        if not data:
            return
        if packet.channel == 0 and data[0] == 0x8C and len(data) >= 3:
            info = int.from_bytes(data[1:3], "little")
            self._tracker.on_info(info)
            with self._answer:
                self._info_answers += 1
                self._answer.notify_all()
        elif packet.channel == 1 and data[0] == 0x81 and len(data) >= 3:
            with self._answer:
                self._arm_answers.append((bool(data[1]), bool(data[2])))
                self._answer.notify_all()

    def confirm(
        self, cf: Any, test: Callable[[int], bool], *, attempts: int, timeout_s: float
    ) -> int | None:
        """Ask ``cf`` for the supervisor's bitfield until ``test`` holds (the bitfield) or
        the ``attempts`` of ``timeout_s`` each run out (None)."""
        for _ in range(attempts):
            if cf is None:
                return None
            with self._answer:
                seen = self._info_answers
            try:
                cf.supervisor.read_bitfield()  # sends 9:0 0C; on_packet takes the answer
            except Exception:
                return None
            self._count(1)
            deadline = Deadline(self._clock, timeout_s)
            with self._answer:
                while self._info_answers == seen and not deadline.expired():
                    self._answer.wait(POLL_S)
            bits = self._tracker.info
            if bits is not None and test(bits):
                return bits
            while not deadline.expired():  # the state may need a moment to change
                time.sleep(POLL_S)
                bits = self._tracker.info
                if bits is not None and test(bits):
                    return bits
        return None

    def arming_request(
        self, cf: Any, arm: bool, name: str, *, attempts: int, timeout_s: float
    ) -> CommandResult:
        """Ask ``cf`` to arm (or disarm) and wait for its answer: ACCEPTED or DENIED as
        the vehicle says, TIMEOUT after ``attempts`` of ``timeout_s`` each."""
        for attempt in range(1, attempts + 1):
            if cf is None:
                return CommandResult(False, "NOT_CONNECTED", attempt - 1, name)
            with self._answer:
                self._arm_answers.clear()
            cf.supervisor.send_arming_request(arm)
            self._count(1)
            deadline = Deadline(self._clock, timeout_s)
            with self._answer:
                while not self._arm_answers and not deadline.expired():
                    self._answer.wait(POLL_S)
                answers = list(self._arm_answers)
            if answers:
                success, _ = answers[0]
                return CommandResult(success, "ACCEPTED" if success else "DENIED", attempt, name)
        return CommandResult(False, "TIMEOUT", attempts, name)
