"""The guard in front of qtm-rt's parser: packet checks, framing, and the adapter over TCP."""

from __future__ import annotations

import asyncio
import socket
import struct
import threading

import numpy as np
import pytest
from qtm_rt.packet import QRTPacketType
from qtm_rt.receiver import Receiver

from links.mocap import qtm_guard
from links.mocap.qualisys import QualisysSource
from sitl.dynamics import PoseSample
from sitl.qtm_server import (
    HEADER,
    PACKET_COMMAND,
    PACKET_DATA,
    PACKET_ERROR,
    PACKET_EVENT,
    PACKET_XML,
    pack_6d_frame,
    pack_packet,
    pack_text,
)
from tests.support.waits import WAIT_S

HANDLED = {0, 1, 2, 3, 4, 6}  # the packet types qtm-rt 3.1.0's QTMProtocol handles
SAMPLE = PoseSample(0.0, np.array([1.0, 2.0, -0.5]), (1.0, 0.0, 0.0, 0.0))


def data(count: int, *components: bytes, timestamp_us: int = 0, frame: int = 1) -> bytes:
    """A data packet's payload: ``<qII`` header then the components as given."""
    return struct.pack("<qII", timestamp_us, frame, count) + b"".join(components)


def component(ctype: int, body: bytes, size: int | None = None) -> bytes:
    """A component: ``<II`` (size including this header, unless given; type), then body."""
    return struct.pack("<II", 8 + len(body) if size is None else size, ctype) + body


def sixd(count: int, bodies: int) -> bytes:
    """A 6D component's body: ``<ihh`` with ``count``, then ``bodies`` identity bodies."""
    body = struct.pack("<3f9f", 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1)
    return struct.pack("<ihh", count, 0, 0) + body * bodies


TRUNCATED = data(1, component(5, sixd(1, 1)))[:20]
"""A 6D frame cut in its component header: qtm-rt raises struct.error, the connection ends."""
HUGE_COUNT = data(2**32 - 1, component(5, b"", size=0))
"""2^32 - 1 components of size 0: qtm-rt reads the same header 2^32 - 1 times."""
UNKNOWN_COMPONENT = data(1, component(99, b""))
"""Component type 99: qtm-rt raises ValueError."""

HOSTILE = [  # (packet type, payload, the fault's words, qtm-rt raises on it)
    (PACKET_DATA, b"", "shorter than its 16-byte header", True),
    (PACKET_DATA, data(1)[:12], "shorter than its 16-byte header", True),
    (PACKET_DATA, HUGE_COUNT, "component count 4294967295 > 1", False),  # it loops
    (PACKET_DATA, data(2, component(5, sixd(0, 0))), "component 1's header at byte 32", True),
    (PACKET_DATA, data(1, component(5, sixd(0, 0), size=0), b"\0" * 8), "of size 0", False),
    (PACKET_DATA, data(1, component(5, sixd(0, 0), size=7)), "of size 7", False),
    (PACKET_DATA, data(2, component(5, sixd(0, 0), size=400), b"\0" * 8), "of size 400", True),
    (PACKET_DATA, UNKNOWN_COMPONENT, "unknown type 99", True),
    (PACKET_DATA, data(1, component(0, b"")), "unknown type 0", True),
    (PACKET_DATA, data(2, component(5, sixd(0, 0)), component(5, sixd(0, 0))), "twice", False),
    (PACKET_DATA, TRUNCATED, "component count 1 > 0", True),
    (PACKET_DATA, data(1, component(5, sixd(1, 1)))[:40], "of size 64", False),  # get_6d raises
    (PACKET_DATA, data(1, component(5, sixd(5, 1))), "body count 5", False),  # get_6d raises
    (PACKET_DATA, data(1, component(5, sixd(-1, 0))), "body count -1", False),
    (PACKET_DATA, data(1, component(5, b"\0" * 4)), "4 bytes, shorter", False),
    (PACKET_DATA, data(1, component(11, sixd(1, 1))), "body count 1, its 56 bytes", False),
    (PACKET_EVENT, b"", "event packet", True),
    (PACKET_EVENT, b"\x00", "event packet", True),
    (PACKET_EVENT, b"\x12", "event packet", True),
    (PACKET_EVENT, b"\x01\x01", "event packet", True),
    (12, b"x", "packet type 12", True),
    (2**32 - 1, b"", "packet type 4294967295", True),
    (5, b"", "packet type 5: qtm-rt has no handler", False),  # logged and dropped
]


@pytest.mark.parametrize(("packet_type", "payload", "words", "sdk_raises"), HOSTILE)
def test_packet_fault_names_what_qtm_rt_would_trip_on(packet_type, payload, words, sdk_raises):
    fault = qtm_guard.packet_fault(packet_type, payload, HANDLED)
    assert fault is not None and words in fault, fault
    if sdk_raises:  # what the guard stands in front of: the SDK's own parse, unguarded
        sdk = Receiver(dict.fromkeys(QRTPacketType, lambda _: None))
        with pytest.raises((struct.error, ValueError)):
            sdk._parse_received(payload, packet_type)


@pytest.mark.parametrize(
    ("packet_type", "payload"),
    [
        (PACKET_DATA, pack_6d_frame(7, 8, [SAMPLE, SAMPLE])[8:]),
        (PACKET_DATA, data(0)),
        (PACKET_DATA, data(1, component(5, sixd(0, 0)))),
        (PACKET_DATA, data(2, component(5, sixd(1, 1)), component(12, sixd(1, 0) + b"\0" * 28))),
        (PACKET_DATA, data(1, component(17, b"\0" * 12), b"trailing")),  # timecode, not ours
        (PACKET_EVENT, b"\x03"),
        (PACKET_COMMAND, b"Version set to 1.25\0"),
        (PACKET_ERROR, b""),
        (PACKET_XML, b"<x/>\0"),
        (4, b""),  # no more data
    ],
)
def test_packet_fault_passes_what_qtm_rt_reads(packet_type, payload):
    assert qtm_guard.packet_fault(packet_type, payload, HANDLED) is None


class Spy:
    """A guarded protocol, its rejections and the packets it delivered; on request, its
    SDK parse replaced by a record of what reached it."""

    def __init__(self, **kwargs) -> None:
        self.rejected: list[str] = []
        self.packets: list = []
        self.parsed: list[tuple[int, bytes]] = []
        self.protocol = qtm_guard.GuardedProtocol(
            on_reject=self.rejected.append, loop=asyncio.new_event_loop(), **kwargs
        )
        self.protocol.set_on_packet(self.packets.append)

    def record_instead_of_parsing(self) -> None:
        self.protocol.guard._parse_received = lambda p, t: self.parsed.append((t, p))

    def close(self) -> None:
        self.protocol.loop.close()


@pytest.fixture
def spy():
    made: list[Spy] = []

    def make(**kwargs) -> Spy:
        made.append(Spy(**kwargs))
        return made[-1]

    yield make
    for s in made:
        s.close()


def test_the_sdk_never_sees_the_huge_count(spy):
    # Bounded by construction: were the guard to let it through, the recording stand-in
    # would take it, not qtm-rt's looping constructor, and the assertion would fail.
    s = spy()
    s.record_instead_of_parsing()
    s.protocol.data_received(pack_packet(PACKET_DATA, HUGE_COUNT))
    assert s.parsed == [] and len(s.rejected) == 1 and "count 4294967295" in s.rejected[0]


GOOD = [pack_6d_frame(n, n, [SAMPLE]) for n in range(4)]
STREAM = b"".join(
    [
        pack_text(PACKET_COMMAND, "QTM RT Interface connected"),
        GOOD[0],
        pack_packet(PACKET_DATA, TRUNCATED),
        GOOD[1],
        pack_packet(PACKET_DATA, HUGE_COUNT),
        pack_packet(PACKET_DATA, UNKNOWN_COMPONENT),
        GOOD[2],
        pack_packet(PACKET_EVENT, b"\x63"),
        pack_packet(99, b"junk"),
        GOOD[3],
    ]
)


@pytest.mark.parametrize("chunk", [1, 3, 7, 8, 61, len(STREAM)])
def test_the_guard_frames_a_stream_however_it_is_cut(spy, chunk):
    s = spy()
    for i in range(0, len(STREAM), chunk):
        s.protocol.data_received(STREAM[i : i + chunk])
    assert [p.framenumber for p in s.packets] == [0, 1, 2, 3]
    assert len(s.rejected) == 5
    assert s.protocol.guard._pending == bytearray()


def test_an_impossible_size_costs_its_header_only(spy):
    s = spy(max_packet_bytes=4096)
    for size in (0, 3, 7, 4097, 2**32 - 1):
        s.protocol.data_received(HEADER.pack(size, PACKET_DATA) + GOOD[1])
    assert [p.framenumber for p in s.packets] == [1] * 5
    assert len(s.rejected) == 5 and all("header dropped" in r for r in s.rejected)
    s.protocol.data_received(GOOD[2][:20])  # a legal packet still waits for its end
    assert len(s.packets) == 5 and len(s.protocol.guard._pending) == 20
    s.protocol.data_received(GOOD[2][20:])
    assert s.packets[-1].framenumber == 2


def test_an_exception_out_of_qtm_rt_costs_one_packet(spy):
    s = spy()

    def on_packet(packet) -> None:
        if packet.framenumber == 1:
            raise RuntimeError("callback failed")
        s.packets.append(packet)

    s.protocol.set_on_packet(on_packet)
    s.protocol.data_received(GOOD[0] + GOOD[1] + GOOD[2])
    assert [p.framenumber for p in s.packets] == [0, 2]
    assert s.rejected == ["qtm-rt raised RuntimeError on a type 3 packet: callback failed"]


class ScriptedQtm:
    """Just enough QTM RT on 127.0.0.1 for qtm-rt and the adapter, on its own thread.

    It answers ``version`` (or refuses it), ``getparameters 6d`` and ``streamframes``
    (with ``on_stream``: the first packets of the stream); the test sends the rest with
    :meth:`send`. Every command it got is in :attr:`commands`.
    """

    def __init__(self, on_stream: bytes, body: str = "cf1", refuse_version: bool = False) -> None:
        self.on_stream, self.body, self.refuse_version = on_stream, body, refuse_version
        self.commands: list[str] = []
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.settimeout(WAIT_S)
        self.port = self._listener.getsockname()[1]
        self._conn: socket.socket | None = None
        self._thread = threading.Thread(target=self._serve, name="scripted-qtm", daemon=True)
        self._thread.start()

    def send(self, data: bytes) -> None:
        assert self._conn is not None, "no client"
        self._conn.sendall(data)

    def close(self) -> None:
        """Wait (bounded) for the client to hang up, then close everything."""
        self._thread.join(WAIT_S)
        if self._conn is not None:
            self._conn.close()
        self._listener.close()

    def _serve(self) -> None:
        try:
            self._conn, _ = self._listener.accept()
        except OSError:
            return
        self._conn.settimeout(WAIT_S)
        self.send(pack_text(PACKET_COMMAND, "QTM RT Interface connected"))
        pending = b""
        while True:
            try:
                chunk = self._conn.recv(4096)
            except OSError:
                return
            if not chunk:
                return
            pending += chunk
            while len(pending) >= HEADER.size and len(pending) >= HEADER.unpack_from(pending)[0]:
                size = HEADER.unpack_from(pending)[0]
                text, pending = pending[HEADER.size : size].rstrip(b"\0").decode(), pending[size:]
                self.commands.append(text)
                self._answer(text)

    def _answer(self, text: str) -> None:
        if text.startswith("version"):
            self.send(
                pack_text(PACKET_ERROR, "Version not supported")
                if self.refuse_version
                else pack_text(PACKET_COMMAND, f"Version set to {text.split()[1]}")
            )
        elif text == "getparameters 6d":
            self.send(
                pack_text(
                    PACKET_XML,
                    "<QTM_Parameters_Ver_1.25><The_6D><Body><Name>"
                    f"{self.body}</Name></Body></The_6D></QTM_Parameters_Ver_1.25>",
                )
            )
        elif text.startswith("streamframes") and text != "streamframes stop":
            self.send(self.on_stream)
        elif text != "streamframes stop":
            self.send(pack_text(PACKET_ERROR, f"Parse error: {text!r}"))


def test_the_adapter_stays_connected_through_hostile_packets(closing):
    first = pack_packet(PACKET_DATA, TRUNCATED) + GOOD[0]  # the stream's answer comes second
    server = closing(ScriptedQtm(first))
    source = QualisysSource("127.0.0.1", server.port, "cf1")
    try:
        assert source.connect(WAIT_S), source.last_error
        assert source.wait_next(-1, WAIT_S).frame == 0 and source.packets_rejected == 1
        server.send(pack_packet(PACKET_DATA, HUGE_COUNT) + GOOD[1])
        assert source.wait_next(0, WAIT_S).frame == 1
        assert source.packets_rejected == 2 and "4294967295" in source.last_rejection
        server.send(
            pack_packet(PACKET_DATA, UNKNOWN_COMPONENT)
            + HEADER.pack(0, PACKET_DATA)
            + pack_packet(77, b"?")
            + GOOD[2][:30]
        )
        server.send(GOOD[2][30:] + GOOD[3])
        pose = source.wait_next(2, WAIT_S)
        assert pose is not None and pose.frame == 3 and pose.valid
        np.testing.assert_allclose(pose.position_m, [1.0, -2.0, 0.5], atol=1e-6)  # z-up world
        stats = source.stats()
        assert (stats.frames, stats.invalid, stats.dropped) == (4, 0, 0)
        assert source.packets_rejected == 5 and source.last_error is None
    finally:
        source.close()
    server.close()  # returns once the adapter hung up, having stopped the stream first
    assert server.commands == [
        "version 1.25",
        "getparameters 6d",
        "streamframes allframes 6d",
        "streamframes stop",
    ]


def test_a_refused_version_fails_the_connect(closing):
    server = closing(ScriptedQtm(b"", refuse_version=True))
    source = closing(QualisysSource("127.0.0.1", server.port, "cf1"))
    assert not source.connect(WAIT_S)
    assert "refused RT protocol version 1.25" in source.last_error
