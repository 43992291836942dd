"""The Crazyflie's UDP socket: CRTP datagrams in and out, with the link fault knobs.

The vehicle listens on ``HOST:PORT`` (127.0.0.1 by default; port 0 picks a free one)
and answers from that socket to the address of the last datagram that held a CRTP
packet, as cflib's UDP driver expects: it ``connect()``\\ s its socket, so replies must
come from the exact address it targets (``cflib/crtp/udpdriver.py``).

A null packet (15:3, the single byte ``FF`` cflib's ``scan_interface`` probes ports
19850-19859 with) is answered at once with a null packet to its sender, which does not
become the peer. A datagram that is no CRTP packet (empty, or longer than 31 bytes) is
counted in ``datagrams_malformed`` and dropped. Faults as for MAVLink, by the same code
(:mod:`sitl.link_faults`): ``loss`` drops each datagram in either direction with that
probability (seeded); ``latency_s`` delays delivery in simulation time, both ways;
``blackouts`` (windows of simulation time) drop everything, counted apart.
"""

from __future__ import annotations

import socket
from collections.abc import Sequence
from dataclasses import dataclass

from sitl.crazyflie import crtp
from sitl.link_faults import LinkFaults

MAX_DATAGRAM = 2048
NULL_ADDRESS = (15, 3)
"""The null packet's port and channel (``0xFF`` from cflib)."""
MAX_DATAGRAMS_PER_READ = 256
"""A flooding peer cannot hold the event loop: the rest waits for the next poll."""


@dataclass
class CrtpCounts:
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
        self.stats = CrtpCounts()
        self.faults = LinkFaults("CRTP", self.stats, loss, latency_s, seed, blackouts)
        self.peer: tuple[str, int] | None = None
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
        return self.faults.blacked_out(now_s)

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
            deliver_at_s = self.faults.inbound(now_s)
            if deliver_at_s is None:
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
            out.append((deliver_at_s, packet))
        return out

    def send(self, packet: crtp.Packet, now_s: float) -> None:
        """Send ``packet`` to the peer, after ``latency_s`` and subject to ``loss``."""
        if self.peer is None:
            return
        payload = self.faults.outbound(crtp.encode(packet), now_s)
        if payload is not None:
            self._transmit(payload)

    def next_due_s(self) -> float | None:
        """Simulation time of the next delayed datagram, or None."""
        return self.faults.next_due_s()

    def flush_due(self, now_s: float) -> None:
        """Transmit the delayed datagrams due at ``now_s``
        (:data:`sitl.link_faults.DUE_SLACK_S`)."""
        for payload in self.faults.due(now_s):
            self._transmit(payload)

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
