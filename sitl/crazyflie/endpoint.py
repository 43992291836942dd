"""The Crazyflie's UDP socket: CRTP datagrams in and out, with the link fault knobs.

The vehicle listens on ``HOST:PORT`` (127.0.0.1 by default; port 0 picks a free one)
and answers from that socket to the address of the last datagram that held a CRTP
packet, as cflib's UDP driver expects: it ``connect()``\\ s its socket, so replies must
come from the exact address it targets (``cflib/crtp/udpdriver.py``).

A null packet (15:3, the single byte ``FF`` cflib's ``scan_interface`` probes ports
19850-19859 with) is answered at once with a null packet to its sender, which does not
become the peer. A datagram that is no CRTP packet (empty, or longer than 31 bytes) is
counted in
``datagrams_malformed`` and dropped. Faults as for MAVLink
(:mod:`sitl.mavlink_endpoint`): ``loss`` drops each datagram in either direction with
that probability (seeded); ``latency_s`` delays delivery in simulation time, both ways;
``blackouts`` (windows of simulation time) drop everything, counted apart.
"""

from __future__ import annotations

import heapq
import math
import socket
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sitl.crazyflie import crtp

MAX_DATAGRAM = 2048
NULL_ADDRESS = (15, 3)
"""The null packet's port and channel (``0xFF`` from cflib)."""
MAX_DATAGRAMS_PER_READ = 256
"""A flooding peer cannot hold the event loop: the rest waits for the next poll."""


@dataclass
class CrtpStats:
    """Counters of the Crazyflie's link and services since start."""

    datagrams_in: int = 0
    datagrams_out: int = 0
    datagrams_malformed: int = 0
    """Datagrams that are no CRTP packet (empty or too long)."""
    lost_in: int = 0
    lost_out: int = 0
    blackout_in: int = 0
    blackout_out: int = 0
    send_errors: int = 0
    packets_in: int = 0
    """Good CRTP packets delivered to the services."""
    packets_unknown: int = 0
    """Packets for a port, channel or command the simulated firmware does not serve."""
    packets_rejected: int = 0
    """Packets of a known kind with a wrong size or a non-finite value (dropped)."""
    setpoints: int = 0
    """Commander setpoints taken (3:0 legacy, 7:0 generic)."""
    setpoints_non_finite: int = 0
    notify_setpoint_stops: int = 0
    high_level_commands: int = 0
    external_poses: int = 0
    emergency_stops: int = 0
    pings: int = 0
    null_packets: int = 0
    """Null packets (15:3), e.g. cflib's scan probes: each answered with a null packet."""


@dataclass(order=True)
class _Queued:
    due_s: float
    order: int
    payload: bytes = field(compare=False)


class CrtpEndpoint:
    """The listening UDP socket, its peer and the fault knobs.

    Parameters
    ----------
    host, port : str, int
        Where to listen.
    loss : float
        Probability in [0, 1) that a datagram is dropped, each direction.
    latency_s : float
        Added one-way latency, s of simulation time.
    seed : int
        Seeds the loss draws.
    blackouts : sequence of (float, float)
        ``(start_s, duration_s)`` windows of simulation time with every datagram lost.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 19850,
        loss: float = 0.0,
        latency_s: float = 0.0,
        seed: int = 0,
        blackouts: Sequence[tuple[float, float]] = (),
    ) -> None:
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"CRTP loss = {loss!r} is outside [0, 1)")
        if not (math.isfinite(latency_s) and latency_s >= 0.0):
            raise ValueError(f"CRTP latency_s = {latency_s!r} must be >= 0")
        self.loss, self.latency_s = loss, latency_s
        self.blackouts = tuple((float(a), float(b)) for a, b in blackouts)
        self.stats = CrtpStats()
        self.peer: tuple[str, int] | None = None
        self._rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])
        self._out: list[_Queued] = []
        self._order = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
            self.sock.setblocking(False)
        except OSError as exc:
            self.sock.close()
            raise OSError(f"CRTP udp://{host}:{port}: {exc.strerror or exc}") from exc

    @property
    def uri(self) -> str:
        """The cflib URI of this Crazyflie, ``udp://HOST:PORT`` (the real port)."""
        host, port = self.sock.getsockname()[:2]
        return f"udp://{host}:{port}"

    def close(self) -> None:
        """Close the socket (idempotent)."""
        self.sock.close()

    def blacked_out(self, now_s: float) -> bool:
        """Whether simulation time ``now_s`` is inside a blackout window."""
        return any(start <= now_s < start + length for start, length in self.blackouts)

    def read(self, now_s: float) -> list[tuple[float, crtp.Packet]]:
        """Every waiting datagram as ``(deliver_at_s, packet)``; lost and bad ones dropped."""
        out = []
        for _ in range(MAX_DATAGRAMS_PER_READ):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable from an earlier send: the peer left
                continue
            self.stats.datagrams_in += 1
            if self.blacked_out(now_s):
                self.stats.blackout_in += 1
                continue
            if self.loss > 0.0 and self._rng.random() < self.loss:
                self.stats.lost_in += 1
                continue
            try:
                packet = crtp.decode(data)
            except crtp.CrtpError:
                self.stats.datagrams_malformed += 1
                continue
            if packet.address == NULL_ADDRESS:
                self._answer_probe(addr)
                continue
            self.peer = addr
            out.append((now_s + self.latency_s, packet))
        return out

    def send(self, packet: crtp.Packet, now_s: float) -> None:
        """Send ``packet`` to the peer, after ``latency_s`` and subject to ``loss``."""
        if self.peer is None:
            return
        if self.blacked_out(now_s):
            self.stats.blackout_out += 1
            return
        if self.loss > 0.0 and self._rng.random() < self.loss:
            self.stats.lost_out += 1
            return
        payload = crtp.encode(packet)
        if self.latency_s > 0.0:
            self._order += 1
            heapq.heappush(self._out, _Queued(now_s + self.latency_s, self._order, payload))
        else:
            self._transmit(payload)

    def next_due_s(self) -> float | None:
        """Simulation time of the next delayed datagram, or None."""
        return self._out[0].due_s if self._out else None

    def flush_due(self, now_s: float) -> None:
        """Transmit the delayed datagrams due at ``now_s`` (a nanosecond of slack, as for
        MAVLink: due times are asked at whole microseconds)."""
        while self._out and self._out[0].due_s <= now_s + 1e-9:
            self._transmit(heapq.heappop(self._out).payload)

    def _answer_probe(self, addr: tuple[str, int]) -> None:
        # cflib's scan_interface() sends a bare null packet from a socket of its own and
        # takes any answer as "a Crazyflie is here"; the answer goes to that socket only,
        # and the probe does not become the peer.
        self.stats.null_packets += 1
        try:
            self.sock.sendto(crtp.encode(crtp.Packet(*NULL_ADDRESS)), addr)
            self.stats.datagrams_out += 1
        except OSError:
            self.stats.send_errors += 1

    def _transmit(self, payload: bytes) -> None:
        try:
            self.sock.sendto(payload, self.peer)
            self.stats.datagrams_out += 1
        except OSError:
            self.stats.send_errors += 1
