"""An emulated Qualisys QTM real-time (RT) server: 6DOF bodies over TCP, little endian.

Enough of the QTM RT protocol (version 1.25, as the ``qtm-rt`` 3.1.0 client speaks
it) for the official SDK to connect, read the 6DOF body parameters and stream 6D
frames. Written from the client's source (``qtm_rt/protocol.py``, ``packet.py``,
``receiver.py``, ``qrt.py``):

- Every packet is ``<II`` (size including this 8-byte header, type) + payload; types
  0 error, 1 command, 2 XML, 3 data, 6 event. Text payloads end with NUL.
- On connect the server says ``QTM RT Interface connected`` (the client ignores it);
  each command then gets exactly one answer, in order (the client pairs them FIFO):
  ``version X`` -> ``Version set to X``; ``getparameters ...`` -> XML; ``qtmversion``,
  ``byteorder``, ``takecontrol``, ``releasecontrol``, ``getstate`` (an event) answer as
  QTM does; ``getcurrentframe 6d`` -> one data packet. ``streamframes
  allframes|frequency:N|frequencydivisor:N 6d`` gets no answer: the first data packet
  is the answer. ``streamframes stop`` gets none. Anything else: an error packet.
- A data packet is ``<qII`` (timestamp µs, frame number, component count = 1), then
  the 6D component ``<II`` (size including its header, type 5), ``<ihh`` (body count,
  2D drop rate, out-of-sync rate) and per body position ``<3f`` (mm) and rotation
  ``<9f``: the 3x3 matrix ``R_world_body`` (body axes in world coordinates) in
  *column-major* order, as QTM sends it (Bitcraze's and Qualisys' Crazyflie examples
  read it as ``[[r0, r3, r6], [r1, r4, r7], [r2, r5, r8]]``).

Frames: the mocap's world is z-up with ``x_world = x_ned``, ``y_world = -y_ned``,
``z_world = -z_ned``; the body frame is FLU (x forward, y left, z up). Both are the
NED/FRD frames turned by pi about x, so ``R_world_flu = C R_ned_frd C`` with
``C = diag(1, -1, -1)``. The one body is named ``cf1`` unless configured otherwise; a
fleet (:mod:`sitl.fleet`) serves several bodies, every frame carrying all of them in the
order of the parameters, an untracked one as NaN (as QTM sends a body it lost).

The server owns no clock and no thread: the simulation calls :meth:`QtmServer.publish`
at each frame time and feeds it socket events from its own ``select`` loop. A frame
published with ``hold=True`` is queued but not sent: the next frame that is not held,
or :meth:`QtmServer.flush`, sends everything queued in one write (a lockstep simulation
holds the frames it streams between two waits, so a control period's frames cost one
``send`` here and one ``recv`` at the client; the bytes on the stream are the same).
"""

from __future__ import annotations

import socket
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

from sitl import quaternion as quat
from sitl.dynamics import PoseSample

HEADER = struct.Struct("<II")
DATA_HEADER = struct.Struct("<qII")
COMPONENT_HEADER = struct.Struct("<II")
SIXD_HEADER = struct.Struct("<ihh")
SIXD_BODY = struct.Struct("<3f9f")

PACKET_ERROR, PACKET_COMMAND, PACKET_XML, PACKET_DATA, PACKET_EVENT = 0, 1, 2, 3, 6
COMPONENT_6D = 5
EVENT_CONNECTED = 1
MAX_OUTPUT_BYTES = 1 << 20
"""A client further behind than this is sent no more frames until it catches up."""
MAX_COMMAND_BYTES = 4096
"""A client packet larger than this (header included) is no command: the client is dropped."""
MAX_ANSWER_BACKLOG = 4 * MAX_OUTPUT_BYTES
"""A client that sends commands but leaves this much of their answers unread is dropped."""
MAX_ECHO_CHARS = 64
"""How much of a bad command an error packet quotes."""


def pack_packet(packet_type: int, payload: bytes) -> bytes:
    """One QTM RT packet: ``<II`` header then ``payload``."""
    return HEADER.pack(HEADER.size + len(payload), packet_type) + payload


def pack_text(packet_type: int, text: str) -> bytes:
    """A command, error or XML packet (NUL-terminated text)."""
    return pack_packet(packet_type, text.encode() + b"\0")


def world_pose(sample: PoseSample) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    """Position (mm, z-up world) and column-major ``R_world_flu`` of a NED/FRD pose."""
    p = sample.position_ned
    position_mm = (float(p[0]) * 1000.0, -float(p[1]) * 1000.0, -float(p[2]) * 1000.0)
    r0, r1, r2 = quat.to_matrix(sample.q_ned_frd)
    # (C R C)[i][j] = sign_i sign_j R[i][j] with signs (1, -1, -1); column-major: index
    # 3 j + i. A sign flip is exact: the bits of the product by +-1.0, written out.
    rotation = (r0[0], -r1[0], -r2[0], -r0[1], r1[1], r2[1], -r0[2], r1[2], r2[2])
    return position_mm, rotation


UNTRACKED_BODY = SIXD_BODY.pack(*([float("nan")] * 12))
"""A body QTM does not see in a frame: position and rotation all NaN."""


def _pack_body(sample: PoseSample | None) -> bytes:
    if sample is None:
        return UNTRACKED_BODY
    position_mm, rotation = world_pose(sample)
    return SIXD_BODY.pack(*position_mm, *rotation)


def pack_6d_frame(
    timestamp_us: int, frame_number: int, bodies: Sequence[PoseSample | None]
) -> bytes:
    """A data packet with one 6D component holding ``bodies`` (None: untracked, NaN)."""
    body_bytes = b"".join(map(_pack_body, bodies))
    component = SIXD_HEADER.pack(len(bodies), 0, 0) + body_bytes
    payload = (
        DATA_HEADER.pack(timestamp_us, frame_number & 0xFFFFFFFF, 1)
        + COMPONENT_HEADER.pack(COMPONENT_HEADER.size + len(component), COMPONENT_6D)
        + component
    )
    return pack_packet(PACKET_DATA, payload)


@dataclass
class _Client:
    sock: socket.socket
    inbuf: bytes = b""
    outbuf: bytearray = field(default_factory=bytearray)
    divisor: int | None = None  # streaming every divisor-th frame; None = not streaming
    version: str = "1.25"


class QtmServer:
    """The listening socket and its clients; fed by the simulation's ``select`` loop.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0 picks a free one; see :attr:`port`).
    body : str
        Name of the one 6DOF body (QTM's ``The_6D/Body/Name``).
    rate_hz : float
        The capture rate: what ``allframes`` delivers and ``General/Frequency`` says.
    bodies : sequence of str, optional
        Several bodies instead of ``body`` (a fleet), in the order every frame holds them.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 22223,
        body: str = "cf1",
        rate_hz: float = 100.0,
        bodies: Sequence[str] | None = None,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"mocap rate_hz = {rate_hz!r} must be > 0")
        names = (body,) if bodies is None else tuple(bodies)
        if not names or len(set(names)) != len(names):
            raise ValueError(f"mocap body names {names!r}: need at least one, each once")
        for name in names:
            if not name or "<" in name or "&" in name:
                raise ValueError(f"mocap body name {name!r} is empty or not XML-safe")
        self.bodies, self.body, self.rate_hz = names, names[0], rate_hz
        self.frames_skipped_slow_client = 0
        self.clients_dropped = 0
        """Clients cut off for a malformed or oversized packet or an unread answer backlog."""
        self.commands_rejected = 0
        """Packets answered with an error (unknown or malformed command, wrong type)."""
        self._clients: dict[socket.socket, _Client] = {}
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind((host, port))
            self._listener.listen(8)
            self._listener.setblocking(False)
        except OSError as exc:
            self._listener.close()
            raise OSError(f"mocap {host}:{port}: {exc.strerror or exc}") from exc
        self._latest: tuple[int, int, tuple[PoseSample | None, ...]] | None = None

    @property
    def address(self) -> tuple[str, int]:
        """The host and port actually bound."""
        host, port = self._listener.getsockname()[:2]
        return host, port

    @property
    def read_sockets(self) -> list[socket.socket]:
        """The listener and every client."""
        return [self._listener, *self._clients]

    @property
    def write_sockets(self) -> list[socket.socket]:
        """Clients with output waiting."""
        return [c.sock for c in self._clients.values() if c.outbuf]

    @property
    def streaming(self) -> bool:
        """True while at least one client streams frames."""
        return any(c.divisor is not None for c in self._clients.values())

    def wants(self, frame_number: int) -> bool:
        """True when some streaming client will be sent frame ``frame_number``."""
        return any(
            c.divisor is not None and frame_number % c.divisor == 0 for c in self._clients.values()
        )

    def close(self) -> None:
        """Close the listener and every client (idempotent)."""
        for c in list(self._clients.values()):
            c.sock.close()
        self._clients.clear()
        self._listener.close()

    # -- socket events ----------------------------------------------------------------

    def on_readable(self, sock: socket.socket) -> None:
        """Accept a client or read and answer its commands."""
        if sock is self._listener:
            try:
                conn, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client = _Client(conn)
            self._clients[conn] = client
            self._queue(client, pack_text(PACKET_COMMAND, "QTM RT Interface connected"))
            return
        client = self._clients.get(sock)
        if client is None:
            return
        try:
            data = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop(client)
            return
        client.inbuf += data
        while len(client.inbuf) >= HEADER.size:
            size, ptype = HEADER.unpack_from(client.inbuf)
            if not HEADER.size <= size <= MAX_COMMAND_BYTES:
                self.clients_dropped += 1
                self._drop(client)
                return
            if len(client.inbuf) < size:
                break
            payload, client.inbuf = client.inbuf[HEADER.size : size], client.inbuf[size:]
            if ptype == PACKET_COMMAND:
                self._command(client, payload.rstrip(b"\0").decode("ascii", "replace"))
            else:
                self._reject(client, "Command parse error")
            if len(client.outbuf) > MAX_ANSWER_BACKLOG:
                self.clients_dropped += 1
                self._drop(client)
                return

    def on_writable(self, sock: socket.socket) -> None:
        """Send what a client has waiting."""
        client = self._clients.get(sock)
        if client is not None:
            self._flush(client)

    # -- frames -----------------------------------------------------------------------

    def publish(
        self, timestamp_us: int, frame_number: int, sample: PoseSample, hold: bool = False
    ) -> int:
        """Send frame ``frame_number`` of the one body to the clients that stream it (with
        ``hold``, queue it for the next write: module docstring); return how many."""
        return self.publish_bodies(timestamp_us, frame_number, [sample], hold)

    def publish_bodies(
        self,
        timestamp_us: int,
        frame_number: int,
        samples: Sequence[PoseSample | None],
        hold: bool = False,
    ) -> int:
        """Send frame ``frame_number`` with every body (in :attr:`bodies` order; None:
        untracked) to the clients that stream it (with ``hold``, queue it for the next
        write); return how many."""
        if len(samples) != len(self.bodies):
            raise ValueError(
                f"frame {frame_number}: {len(samples)} poses for {len(self.bodies)} bodies"
            )
        samples = tuple(samples)
        self._latest = (timestamp_us, frame_number, samples)
        packet = None
        sent = 0
        for client in list(self._clients.values()):
            if client.divisor is None or frame_number % client.divisor:
                continue
            if len(client.outbuf) > MAX_OUTPUT_BYTES:
                self.frames_skipped_slow_client += 1
                continue
            packet = packet or pack_6d_frame(timestamp_us, frame_number, samples)
            if hold:
                client.outbuf += packet
            else:
                self._queue(client, packet)
            sent += 1
        return sent

    def flush(self) -> None:
        """Send what every client has queued (held frames, answers a full socket kept)."""
        for client in list(self._clients.values()):
            if client.outbuf:
                self._flush(client)

    # -- internals --------------------------------------------------------------------

    def _queue(self, client: _Client, packet: bytes) -> None:
        client.outbuf += packet
        self._flush(client)

    def _flush(self, client: _Client) -> None:
        while client.outbuf:
            try:
                n = client.sock.send(client.outbuf)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._drop(client)
                return
            del client.outbuf[:n]

    def _drop(self, client: _Client) -> None:
        self._clients.pop(client.sock, None)
        client.sock.close()

    def _reject(self, client: _Client, text: str) -> None:
        self.commands_rejected += 1
        self._queue(client, pack_text(PACKET_ERROR, text))

    def _command(self, client: _Client, text: str) -> None:
        words = text.split()
        verb = words[0].lower() if words else ""
        if verb == "version" and len(words) == 2 and not _is_version(words[1]):
            self._reject(client, f"Parse error: version {words[1][:MAX_ECHO_CHARS]!r}")
        elif verb == "version" and len(words) == 2:
            client.version = words[1]
            self._queue(client, pack_text(PACKET_COMMAND, f"Version set to {words[1]}"))
        elif verb == "qtmversion":
            self._queue(client, pack_text(PACKET_COMMAND, "QTM Version is 2024.1 (sitl)"))
        elif verb == "byteorder":
            self._queue(client, pack_text(PACKET_COMMAND, "Byte order is little endian"))
        elif verb == "takecontrol":
            self._queue(client, pack_text(PACKET_COMMAND, "You are now master"))
        elif verb == "releasecontrol":
            self._queue(client, pack_text(PACKET_COMMAND, "You are now a regular client"))
        elif verb == "getstate":
            self._queue(client, pack_packet(PACKET_EVENT, bytes([EVENT_CONNECTED])))
        elif verb == "getparameters":
            self._queue(client, pack_text(PACKET_XML, self._parameters_xml(words[1:], client)))
        elif verb == "getcurrentframe" and self._components_ok(client, words[1:]):
            if self._latest is None:
                self._queue(client, pack_text(PACKET_ERROR, "No current frame"))
            else:
                t_us, number, samples = self._latest
                self._queue(client, pack_6d_frame(t_us, number, samples))
        elif verb == "streamframes" and len(words) >= 2 and words[1].lower() == "stop":
            client.divisor = None
        elif verb == "streamframes" and len(words) >= 3:
            divisor = self._divisor(words[1])
            if divisor is None:
                self._reject(client, f"Parse error: {words[1][:MAX_ECHO_CHARS]}")
            elif self._components_ok(client, words[2:]):
                client.divisor = divisor
        elif verb == "getcurrentframe":
            pass  # _components_ok answered with an error
        else:
            self._reject(client, f"Parse error: {text[:MAX_ECHO_CHARS]!r}")

    def _components_ok(self, client: _Client, components: list[str]) -> bool:
        if [c.lower() for c in components] == ["6d"]:
            return True
        self._reject(
            client, f"Unsupported components {' '.join(components)[:MAX_ECHO_CHARS]!r}: only 6d"
        )
        return False

    def _divisor(self, spec: str) -> int | None:
        spec = spec.lower()
        try:
            if spec == "allframes":
                return 1
            if spec.startswith("frequency:"):
                hz = float(spec.split(":", 1)[1])
                return max(1, round(self.rate_hz / hz)) if hz > 0 else None
            if spec.startswith("frequencydivisor:"):
                n = int(spec.split(":", 1)[1])
                return n if n >= 1 else None
        except (ValueError, OverflowError):  # "frequency:1e-320": rate / hz is inf
            return None
        return None

    def _parameters_xml(self, which: list[str], client: _Client) -> str:
        which = [w.lower() for w in which] or ["all"]
        parts = []
        if "all" in which or "general" in which:
            parts.append(
                f"<General><Frequency>{self.rate_hz:g}</Frequency>"
                "<Capture_Time>0</Capture_Time><Start_On_External_Trigger>false"
                "</Start_On_External_Trigger></General>"
            )
        if "all" in which or "6d" in which:
            bodies = "".join(
                f"<Body><Name>{name}</Name><Enabled>true</Enabled>"
                '<Color R="0" G="0" B="255"/></Body>'
                for name in self.bodies
            )
            parts.append(f"<The_6D><Bodies>{len(self.bodies)}</Bodies>{bodies}</The_6D>")
        tag = "QTM_Parameters_Ver_" + client.version
        return f'<?xml version="1.0" encoding="UTF-8"?><{tag}>{"".join(parts)}</{tag}>'


def _is_version(text: str) -> bool:
    """``MAJOR.MINOR`` in digits (the client puts it into an XML tag name)."""
    major, dot, minor = text.partition(".")
    return bool(dot) and major.isdigit() and minor.isdigit() and len(text) <= 16
