"""The four inbound parsers under fuzz, each behind ``feed(data)`` (see :mod:`tests.fuzzing`).

Every ``feed`` raises ``AssertionError`` when a property fails: the input was not
counted, a good message sent after it did not get through, or state became
non-finite. Anything else it raises is a crash of the parser under test.
"""

from __future__ import annotations

import asyncio
import dataclasses
import heapq
import select
import socket
import struct

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from links.mavlink_link import MavlinkLink
from links.mocap.qualisys import QualisysSource
from links.vehicle import SetpointLimits
from sitl.config import MocapConfig, SitlConfig, VehicleConfig
from sitl.dynamics import PoseSample
from sitl.qtm_server import (
    MAX_ANSWER_BACKLOG,
    MAX_COMMAND_BYTES,
    PACKET_DATA,
    QtmServer,
    pack_6d_frame,
    pack_packet,
)
from sitl.simulation import Simulation
from tests.fuzzing import drain, finite

LEVEL = [1.0, 0.0, 0.0, 0.0]


class StationTarget:
    """The station's receive path: :meth:`MavlinkLink._on_bytes`, one datagram at a time."""

    name = "station MAVLink receive"

    def __init__(self, signing_key: bytes | None = None) -> None:
        self.link = MavlinkLink(
            "udpout:127.0.0.1:9",
            limits=SetpointLimits(19.0, 0.3, 0.3),
            target_system=1,
            signing_key=signing_key,
        )
        self.vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        if signing_key is not None:
            from links.signing import SigningMAVLink  # only when signed

            self.vehicle = SigningMAVLink(signing_key, 1, 1)
        self.good_ms = 0
        self._good(self.vehicle.heartbeat_encode(2, 12, 0, 0, 4))
        assert self.link.telemetry().system_id == 1

    def _good(self, msg: mavlink.MAVLink_message) -> None:
        self.link._on_bytes(bytes(msg.pack(self.vehicle)), True)

    def _handled(self) -> int:
        c = self.link.telemetry().counters
        return c.messages_received + c.bad_frames + sum(self.link.rejected().values())

    def feed(self, data: bytes) -> None:
        before = self._handled()
        self.link._on_bytes(data, True)
        assert self._handled() > before, f"datagram {data!r} was not counted"
        t = self.link.telemetry()
        for name in ("attitude_rad", "position_m", "velocity_m_s"):
            assert finite(getattr(t, name)), f"{name} = {getattr(t, name)!r} from {data!r}"
        self.good_ms += 1
        self._good(self.vehicle.attitude_encode(self.good_ms, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
        t = self.link.telemetry()
        assert t.attitude_time_ms == self.good_ms, f"a good ATTITUDE was lost after {data!r}"
        assert self.link.receive_error is None

    def close(self) -> None:
        self.link.close()


class SitlTarget:
    """The SITL's endpoint and handlers, armed in OFFBOARD: parse, deliver, integrate 10 ms."""

    name = "SITL MAVLink endpoint"

    def __init__(self, signing_key_passphrase: str | None = None) -> None:
        # The vehicle sits armed on the floor at hover thrust for as long as the inputs
        # last; PX4's pre-flight auto-disarm (10 s) would end that mid-campaign.
        config = dataclasses.replace(
            SitlConfig(
                mavlink=("udp:127.0.0.1:0",),
                mocap=MocapConfig(port=0),
                profile="ideal",
                vehicle=VehicleConfig(disarm_preflight_s=0.0),
            ),
            signing_passphrase=signing_key_passphrase,
        )
        self.sim = Simulation(config)
        self.gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        if signing_key_passphrase is not None:
            from sitl.signing import SigningMAVLink, key_from_passphrase

            self.gcs = SigningMAVLink(key_from_passphrase(signing_key_passphrase), 255, 190)
        self._step(self._good_setpoint())
        self._step(self.gcs.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(self.gcs))
        self._step(self.gcs.command_long_encode(1, 1, 176, 0, 129, 6, 0, 0, 0, 0, 0).pack(self.gcs))
        assert self.sim.commander.armed

    def _good_setpoint(self) -> bytes:
        return bytes(
            self.gcs.set_attitude_target_encode(0, 1, 1, 7, LEVEL, 0, 0, 0, 0.5).pack(self.gcs)
        )

    def _step(self, data: bytes) -> None:
        sim = self.sim
        for msg in sim.link.parse_datagram(data):
            sim._order += 1
            heapq.heappush(sim._incoming, (sim.now_us * 1e-6, sim._order, msg))
        sim._deliver_due()
        sim._advance_to(sim.now_us + 10_000)

    def _handled(self) -> int:
        link = self.sim.link.stats
        return link.frames_in + link.bad_frames + sum(self.sim.link.signing_rejects.values())

    def feed(self, data: bytes) -> None:
        before = self._handled()
        self._step(data)
        assert self._handled() > before, f"datagram {data!r} was not counted"
        state = self.sim.state
        for name in ("position_ned", "velocity_ned", "q_ned_frd"):
            assert finite(getattr(state, name)), f"state.{name} not finite after {data!r}"
        count = self.sim.commander.setpoint_count
        self._step(self._good_setpoint())
        assert self.sim.commander.setpoint_count == count + 1, f"good setpoint lost: {data!r}"

    def close(self) -> None:
        self.sim.close()


PROBE_ANSWER_S = 0.1
"""How long the QTM target waits for the answer to a version command after junk (s)."""
ANSWER_S = 1.0
"""How long it waits on a new connection, where the server must answer (s)."""


class QtmTarget:
    """The SITL's QTM RT server over a real loopback TCP socket, fed in-process."""

    name = "SITL QTM server"

    def __init__(self) -> None:
        self.server = QtmServer("127.0.0.1", 0)
        self.client = self._connect()

    def _connect(self) -> socket.socket:
        client = socket.create_connection(self.server.address)
        self._pump()
        drain(client)
        return client

    def _pump(self) -> None:
        for _ in range(50):
            socks = self.server.read_sockets
            ready = select.select(socks, [], [], 0.01)[0]
            if not ready:
                return
            for s in ready:
                self.server.on_readable(s)

    def _ask_version(self, timeout_s: float) -> bool:
        """Whether the server answers a version command within ``timeout_s``. It runs in
        this thread and has answered (or not) by the end of :meth:`_pump`, so the wait
        only covers the answer's way over loopback."""
        self.client.sendall(struct.pack("<II", 8 + 13, 1) + b"Version 1.25\0")
        self._pump()
        self.client.settimeout(timeout_s)
        try:
            answer = self.client.recv(4096)
        except (TimeoutError, ConnectionError):
            return False
        return b"Version set to 1.25" in answer

    def feed(self, data: bytes) -> None:
        try:
            self.client.sendall(data)
        except ConnectionError:
            pass
        self._pump()
        for c in self.server._clients.values():
            assert len(c.inbuf) <= MAX_COMMAND_BYTES, f"{len(c.inbuf)} bytes buffered"
            assert len(c.outbuf) <= MAX_ANSWER_BACKLOG + MAX_COMMAND_BYTES
        if self.client.fileno() >= 0 and self.server._clients:
            drain(self.client)
        # The server cut us off, or our junk ate the question (a packet it announced
        # longer than what came): ask again on a new connection. The first ask is short:
        # a wrong "no" only costs that reconnect, and the second, which the test holds
        # the server to, has the full second. Waiting the full second for the junk that
        # ate the question was 15 of the test's 19 s.
        if not self._ask_version(PROBE_ANSWER_S):
            self.client.close()
            self.client = self._connect()
            assert self._ask_version(ANSWER_S), f"the server no longer answers after {data!r}"
        drain(self.client)

    def close(self) -> None:
        self.client.close()
        self.server.close()


class QualisysTarget:
    """The station's Qualisys adapter's receive path: each payload framed as a data packet
    and fed to the guarded qtm-rt protocol the adapter connects with, then a good frame."""

    name = "station Qualisys adapter"

    def __init__(self) -> None:
        self.source = QualisysSource("127.0.0.1")
        self.source._index = 0
        self.loop = asyncio.new_event_loop()  # never run: a data packet makes no future
        self.protocol = self.source.make_protocol(self.loop)
        self.protocol.set_on_packet(self.source._on_packet)
        self.sdk_parses = 0
        sdk_parse = self.protocol.guard._parse_received

        def parse_if_bounded(payload: bytes, packet_type: int) -> None:
            # Bounded by construction: qtm-rt's QRTPacket() loops over the announced
            # component count, so a count the bytes cannot hold must never reach it.
            if packet_type == PACKET_DATA and len(payload) >= 16:
                count = struct.unpack_from("<I", payload, 12)[0]
                assert count <= (len(payload) - 16) // 8, f"guard let {payload[:24]!r} through"
            self.sdk_parses += 1
            sdk_parse(payload, packet_type)

        self.protocol.guard._parse_received = parse_if_bounded
        self.good_frames = 0

    def _handled(self) -> int:
        return self.source.stats().frames + self.source.packets_rejected

    def feed(self, data: bytes) -> None:
        before = self._handled()
        self.protocol.data_received(pack_packet(PACKET_DATA, data))
        assert self._handled() == before + 1, f"packet {data!r}: not one frame or rejection"
        pose = self.source.latest()
        if pose is not None and pose.valid:
            assert finite(pose.position_m) and finite(pose.q_wxyz), pose
            assert abs(np.linalg.norm(pose.q_wxyz) - 1.0) < 1e-6, pose
        self.good_frames += 1
        sample = PoseSample(0.0, np.array([0.5, -0.25, -1.0]), (1.0, 0.0, 0.0, 0.0))
        self.protocol.data_received(pack_6d_frame(self.good_frames, self.good_frames, [sample]))
        pose = self.source.latest()
        assert pose.frame == self.good_frames and pose.valid, f"good frame lost after {data!r}"

    def close(self) -> None:
        self.source.close()
        self.loop.close()
