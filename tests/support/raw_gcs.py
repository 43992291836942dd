"""A minimal raw MAVLink peer: one UDP socket, per-datagram parsing, bounded waits.

What the SITL's own tests speak to it with, so that neither of the station's links is
in the loop when the vehicle's side is tested.
"""

from __future__ import annotations

import socket
import time
from collections import deque
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from tests.support.waits import WAIT_S


class RawGcs:
    """A ground-station end of the link: one UDP socket, per-datagram parsing."""

    def __init__(self, vehicle_port: int, system_id: int = 255, target_system: int = 1) -> None:
        self.target = target_system
        """The vehicle's system id, which commands and setpoints address."""
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.received: list[mavlink.MAVLink_message] = []
        self._unread: deque[mavlink.MAVLink_message] = deque()
        """Messages :meth:`wait_for` parsed but has not looked at yet: a datagram may hold
        several (the SITL batches what it sends between two polls)."""

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.send_raw(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.vehicle)

    def heartbeat(self) -> None:
        self.send(
            self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        )

    def recv(self, timeout_s: float) -> list[mavlink.MAVLink_message]:
        """The messages :meth:`wait_for` left unread, else those of the next datagram."""
        if self._unread:
            msgs = list(self._unread)
            self._unread.clear()
            return msgs
        self.sock.settimeout(timeout_s)
        try:
            data, _ = self.sock.recvfrom(65535)
        except TimeoutError:
            return []
        self.parser.buf, self.parser.buf_index = bytearray(), 0
        self.parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        msgs = [m for m in (self.parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        self.received.extend(msgs)
        return msgs

    def wait_for(
        self,
        kind: str,
        predicate: Callable[[mavlink.MAVLink_message], bool] = (lambda m: True),
        timeout_s: float = WAIT_S,
        poke: Callable[[], None] | None = None,
    ) -> mavlink.MAVLink_message:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if poke is not None:
                poke()
            if not self._unread:
                self._unread.extend(self.recv(0.05))  # recv() takes the unread first
            while self._unread:
                msg = self._unread.popleft()
                if msg.get_type() == kind and predicate(msg):
                    return msg
        raise AssertionError(f"no {kind} matching within {timeout_s} s")

    def command(self, command: int, *params: float, timeout_s: float = WAIT_S) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(self.target, 1, command, 0, *p))
        ack = self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s)
        return ack.result

    def attitude(
        self,
        q: tuple[float, float, float, float],
        thrust: float,
        time_boot_ms: int = 0,
        type_mask: int = 7,
    ) -> None:
        self.send(
            self.mav.set_attitude_target_encode(
                time_boot_ms, self.target, 1, type_mask, list(q), 0.0, 0.0, 0.0, thrust
            )
        )
