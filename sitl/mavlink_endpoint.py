"""The vehicle's MAVLink 2 link over UDP: sockets, per-datagram parsing, loss and latency.

Socket roles follow PX4 SITL:

- ``udp:HOST:PORT`` (the default ``udp:127.0.0.1:14550``): the vehicle *listens* on
  ``HOST:PORT`` and sends to whoever sent it the last datagram. A ground station
  connects with pymavlink ``udpout:HOST:PORT`` (it must send first, e.g. a heartbeat).
  Port 0 picks a free port; :meth:`MavlinkEndpoint.bound_uris` says which.
- ``udpout:HOST:PORT``: the vehicle sends to ``HOST:PORT`` from a free local port and
  reads the replies there. Use it for a peer that listens, e.g. MAVSDK's
  ``add_any_connection("udpin://127.0.0.1:14540")`` (PX4 SITL's offboard-API port).
  The local port is bound explicitly, on loopback when ``HOST`` is a loopback address
  (``localhost`` too), so it cannot receive from other interfaces; only a peer
  configured off this machine gets a socket on every interface (the kernel would
  otherwise bind an unbound sender there anyway).

Several URIs may be given; everything the vehicle sends goes to every known peer.

Batching (``batch_bytes``, which :class:`sitl.simulation.Simulation` sets): the messages
sent between two :meth:`MavlinkEndpoint.flush` calls go out together, several frames to a
datagram of at most ``batch_bytes``, as PX4's MAVLink module collects the messages of one
of its loops into one UDP datagram. The simulation flushes before each ``select``, so a
datagram holds the messages of the simulated time between two waits of its loop; the
frames, their order and their bytes are the same, and a peer parses every frame of a
datagram (as this endpoint does). Loss and latency still act per message.

Parsing: each datagram is parsed by itself with the parser's buffer reset at the
datagram boundary, so a truncated or garbage datagram (even one that starts with the
v2 magic byte 0xFD) can never swallow the frames after it (a junk datagram that
starts with 0xFD leaves a stream parser waiting for the length its header declares, and
the good datagrams after it are swallowed; seen with pymavlink). Bad or incomplete
frames are counted in :attr:`stats`.

Signing (:mod:`sitl.signing`): with a key every frame sent is signed and only
properly signed frames are accepted; the refused ones are counted by reason in
:attr:`MavlinkEndpoint.signing_rejects`. A ``udp`` socket replies to the sender of
the last datagram that held an accepted frame, so junk or unsigned datagrams cannot
turn the vehicle's telemetry away from its ground station.

Faults (:mod:`sitl.link_faults`, shared with the Crazyflie's CRTP endpoint): ``loss``
drops each datagram in either direction with that probability (seeded, but over a
wall-clock-timed peer the sequence of draws is only as deterministic as the peer's
traffic); ``latency_s`` delays delivery in simulation time, in both directions;
``blackouts`` (``(start_s, duration_s)`` windows of simulation time) drop every
datagram, both ways, sent or read inside a window: the radio out of range. Blacked-out
datagrams are counted apart from random losses (``blackout_in``, ``blackout_out``).

Witness: every good ``SET_ATTITUDE_TARGET`` frame is judged by :mod:`sitl.boundary`
(not finite, thrust outside ``[0, 1]``, quaternion not of unit norm) and counted in
:attr:`stats` (``setpoints_in``, ``setpoints_non_finite``, ``setpoints_thrust_out_of_range``,
``setpoints_not_unit_quaternion``) and in the process's tally
(:func:`sitl.boundary.witnessed`). The simulation handles it as before.
"""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl import boundary
from sitl.link_faults import LinkFaults
from sitl.signing import SigningMAVLink

MAX_DATAGRAM = 65535
BATCH_BYTES = 1400
"""The largest batched datagram (bytes): below a 1500-byte Ethernet MTU with the IP and UDP
headers, so no batch is fragmented on a real network (one frame is at most 280)."""


@dataclass(frozen=True)
class MavlinkUri:
    """A parsed ``udp:HOST:PORT`` (listen) or ``udpout:HOST:PORT`` (send to) URI."""

    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_uri(text: str) -> MavlinkUri:
    """Parse a MAVLink URI; raises ``ValueError`` naming ``text`` when it is malformed."""
    parts = text.strip().split(":")
    if len(parts) != 3 or parts[0] not in ("udp", "udpin", "udpout") or not parts[1]:
        raise ValueError(f"MAVLink URI {text!r}: expected udp:HOST:PORT or udpout:HOST:PORT")
    try:
        port = int(parts[2])
    except ValueError:
        raise ValueError(f"MAVLink URI {text!r}: port {parts[2]!r} is not a number") from None
    if not 0 <= port <= 65535 or (parts[0] == "udpout" and port == 0):
        raise ValueError(f"MAVLink URI {text!r}: port {port} is out of range")
    kind = "udp" if parts[0] in ("udp", "udpin") else "udpout"
    return MavlinkUri(kind, parts[1], port)


def sender_bind_host(peer_host: str) -> str:
    """Where a socket that sends to ``peer_host`` binds: loopback for a loopback peer.

    The peer's own address when ``peer_host`` is (or names, as ``localhost`` does) a
    loopback address; else ``0.0.0.0``, because the peer was configured off this
    machine. An unresolvable name keeps ``0.0.0.0`` (the send then fails and is counted).
    """
    try:
        address = socket.gethostbyname(peer_host)
        loopback = ipaddress.ip_address(address).is_loopback
    except (OSError, ValueError):
        return "0.0.0.0"
    return address if loopback else "0.0.0.0"


@dataclass
class EndpointCounts:
    """Counters of the link since start."""

    datagrams_in: int = 0
    frames_in: int = 0
    bad_frames: int = 0
    lost_in: int = 0
    datagrams_out: int = 0
    lost_out: int = 0
    blackout_in: int = 0
    blackout_out: int = 0
    send_errors: int = 0
    setpoints_in: int = 0
    """Good SET_ATTITUDE_TARGET frames received (any target system)."""
    setpoints_non_finite: int = 0
    setpoints_thrust_out_of_range: int = 0
    setpoints_not_unit_quaternion: int = 0
    """Of those, the invalid ones by fault (:class:`sitl.boundary.SetpointFault`)."""


@dataclass
class _Socket:
    uri: MavlinkUri
    sock: socket.socket
    peer: tuple[str, int] | None = None


class MavlinkEndpoint:
    """The UDP sockets of the vehicle and its MAVLink encoder and parser.

    Parameters
    ----------
    uris : sequence of MavlinkUri
        Where to listen or send (see the module docstring).
    system_id, component_id : int
        The vehicle's MAVLink address (PX4: 1, 1).
    loss : float
        Probability in [0, 1) that a datagram is dropped, each direction.
    latency_s : float
        Added one-way latency, s of simulation time.
    seed : int
        Seeds the loss draws.
    blackouts : sequence of (float, float)
        ``(start_s, duration_s)`` windows of simulation time in which every datagram is
        lost, both ways.
    signing_key : bytes or None
        The 32-byte MAVLink 2 signing key; None: no signing.
    batch_bytes : int
        Collect what is sent until :meth:`flush`, in datagrams of at most this many bytes
        (module docstring); 0: one datagram per message, sent at once.
    """

    def __init__(
        self,
        uris: Sequence[MavlinkUri],
        system_id: int = 1,
        component_id: int = 1,
        loss: float = 0.0,
        latency_s: float = 0.0,
        seed: int = 0,
        blackouts: Sequence[tuple[float, float]] = (),
        signing_key: bytes | None = None,
        batch_bytes: int = 0,
    ) -> None:
        if batch_bytes < 0:
            raise ValueError(f"batch_bytes = {batch_bytes!r} must be >= 0")
        self.batch_bytes = batch_bytes
        self._batch = bytearray()
        self.stats = EndpointCounts()
        self.faults = LinkFaults("MAVLink", self.stats, loss, latency_s, seed, blackouts)
        if not uris:
            raise ValueError("at least one MAVLink URI is needed")
        self._encoder = SigningMAVLink(signing_key, system_id, component_id)
        self._parser = SigningMAVLink(signing_key)
        self._parser.robust_parsing = True
        self._sockets: list[_Socket] = []
        try:
            for uri in uris:
                self._sockets.append(self._open(uri))
        except OSError:
            self.close()
            raise

    @staticmethod
    def _open(uri: MavlinkUri) -> _Socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if uri.kind == "udp":
                sock.bind((uri.host, uri.port))
                peer = None
            else:
                sock.bind((sender_bind_host(uri.host), 0))
                peer = (uri.host, uri.port)
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise OSError(f"MAVLink {uri}: {exc.strerror or exc}") from exc
        return _Socket(uri, sock, peer)

    # -- sockets ----------------------------------------------------------------------

    @property
    def sockets(self) -> list[socket.socket]:
        """The sockets to watch for reading."""
        return [s.sock for s in self._sockets]

    def bound_uris(self) -> list[str]:
        """The URIs with the ports actually bound (``udp``) or targeted (``udpout``)."""
        out = []
        for s in self._sockets:
            if s.uri.kind == "udp":
                host, port = s.sock.getsockname()[:2]
                out.append(f"udp:{host}:{port}")
            else:
                out.append(str(s.uri))
        return out

    def close(self) -> None:
        """Close every socket (idempotent)."""
        for s in self._sockets:
            s.sock.close()
        self._sockets = []

    # -- receiving --------------------------------------------------------------------

    def read(
        self, sock: socket.socket, now_s: float
    ) -> list[tuple[float, mavlink.MAVLink_message]]:
        """Read every waiting datagram of ``sock``; return ``(deliver_at_s, message)`` pairs.

        Lost datagrams are dropped here; ``deliver_at_s`` is ``now_s + latency_s``.
        """
        entry = next((s for s in self._sockets if s.sock is sock), None)
        if entry is None:
            return []
        out: list[tuple[float, mavlink.MAVLink_message]] = []
        while True:
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable from an earlier send
                continue
            self.stats.datagrams_in += 1
            deliver_at_s = self.faults.inbound(now_s)
            if deliver_at_s is None:
                continue
            msgs = self.parse_datagram(data)
            if msgs and entry.uri.kind == "udp":
                entry.peer = addr
            out.extend((deliver_at_s, msg) for msg in msgs)
        return out

    @property
    def signing_rejects(self) -> dict[str, int]:
        """Frames refused by signing, by reason (:data:`sitl.signing.REJECT_REASONS`)."""
        return dict(self._parser.rejects)

    def blacked_out(self, now_s: float) -> bool:
        """Whether simulation time ``now_s`` is inside a blackout window."""
        return self.faults.blacked_out(now_s)

    def parse_datagram(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """The good frames of one datagram; bad and truncated ones are counted."""
        p = self._parser
        p.buf, p.buf_index = bytearray(), 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2
        p.have_prefix_error = False
        good = []
        try:
            msgs = p.parse_buffer(data) or []
        except mavlink.MAVError:
            msgs = []
            self.stats.bad_frames += 1
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.stats.bad_frames += 1
            else:
                good.append(msg)
        if p.buf_len() > 0:  # a frame cut short by the datagram's end
            self.stats.bad_frames += 1
        self.stats.frames_in += len(good)
        for msg in good:
            if msg.get_type() == "SET_ATTITUDE_TARGET":
                self._witness(msg)
        return good

    def _witness(self, msg: mavlink.MAVLink_message) -> None:
        fault = boundary.setpoint_fault(
            msg.type_mask,
            tuple(msg.q),
            msg.thrust,
            (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
        )
        self.stats.setpoints_in += 1
        if fault is boundary.SetpointFault.NON_FINITE:
            self.stats.setpoints_non_finite += 1
        elif fault is boundary.SetpointFault.THRUST_OUT_OF_RANGE:
            self.stats.setpoints_thrust_out_of_range += 1
        elif fault is boundary.SetpointFault.NOT_UNIT_QUATERNION:
            self.stats.setpoints_not_unit_quaternion += 1
        boundary.record(fault)

    # -- sending ----------------------------------------------------------------------

    @property
    def encoder(self) -> mavlink.MAVLink:
        """The pymavlink object whose ``*_encode`` methods build outgoing messages."""
        return self._encoder

    def send(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        """Send ``msg`` to every known peer, after ``latency_s`` and subject to ``loss``."""
        buf = msg.pack(self._encoder)
        self._encoder.seq = (self._encoder.seq + 1) % 256
        payload = self.faults.outbound(bytes(buf), now_s)
        if payload is not None:
            self._out(payload)

    def next_due_s(self) -> float | None:
        """Simulation time of the next delayed datagram, or None."""
        return self.faults.next_due_s()

    def flush_due(self, now_s: float) -> None:
        """Transmit the delayed datagrams due at ``now_s``
        (:data:`sitl.link_faults.DUE_SLACK_S`)."""
        for payload in self.faults.due(now_s):
            self._out(payload)

    def flush(self) -> None:
        """Transmit the batched messages (nothing without ``batch_bytes``)."""
        if self._batch:
            payload = bytes(self._batch)
            self._batch.clear()
            self._transmit(payload)

    def _out(self, payload: bytes) -> None:
        if not self.batch_bytes:
            self._transmit(payload)
            return
        if self._batch and len(self._batch) + len(payload) > self.batch_bytes:
            self.flush()
        self._batch += payload

    def _transmit(self, payload: bytes) -> None:
        for s in self._sockets:
            if s.peer is None:
                continue
            try:
                s.sock.sendto(payload, s.peer)
                self.stats.datagrams_out += 1
            except OSError:
                self.stats.send_errors += 1
