"""The simulated Crazyflie's CRTP codec and endpoint, byte by byte over a raw UDP socket.

Malformed and hostile packets are counted and dropped and the vehicle keeps answering;
TOC CRCs are stable; parameter writes are echoed. No cflib here (see
test_cflib_interop.py): these are the protocol details cflib relies on.
"""

from __future__ import annotations

import math
import socket
import struct
import threading

import pytest

from sitl.config import CrazyflieConfig, MocapConfig, SitlConfig
from sitl.crazyflie import crtp
from sitl.crazyflie.log_blocks import LogBlocks
from sitl.crazyflie.log_variables import LOG_VARIABLES
from sitl.crazyflie.params import ParamTable
from sitl.crazyflie.simulation import CrazyflieSimulation
from sitl.crazyflie.toc import LOG_FLOAT, Variable

WAIT_S = 10.0


def test_codec_reads_either_reserved_bits_and_refuses_what_is_no_packet():
    assert crtp.decode(bytes([0x3C, 1, 2])) == crtp.Packet(3, 0, b"\x01\x02")  # cflib's
    assert crtp.decode(bytes([0x31])) == crtp.Packet(3, 1, b"")  # firmware's
    assert crtp.encode(crtp.Packet(15, 3, b"")) == b"\xf3"
    assert crtp.decode(crtp.encode(crtp.Packet(5, 2, bytes(30)))).data == bytes(30)
    for bad in (b"", bytes(32)):
        with pytest.raises(crtp.CrtpError):
            crtp.decode(bad)


def test_toc_crc_is_stable_and_changes_with_the_table():
    assert LogBlocks(LOG_VARIABLES).toc.crc == LogBlocks(LOG_VARIABLES).toc.crc
    assert ParamTable().toc.crc == ParamTable().toc.crc
    more = LogBlocks((*LOG_VARIABLES, Variable("extra", "v", LOG_FLOAT))).toc.crc
    assert more != LogBlocks(LOG_VARIABLES).toc.crc


class Peer:
    """A connected UDP socket, as cflib's driver uses (replies must come from the port)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.sock.settimeout(WAIT_S)

    def send(self, port: int, channel: int, data: bytes = b"") -> None:
        self.sock.send(bytes([(port << 4) | 0x0C | channel]) + data)

    def request(self, port: int, channel: int, data: bytes = b"") -> crtp.Packet:
        """Send and return the first reply on the same port (skipping log data)."""
        self.send(port, channel, data)
        while True:
            reply = crtp.decode(self.sock.recv(64))
            if reply.port == port:
                return reply

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def crazyflie(request):
    auto_arm = getattr(request, "param", True)
    config = SitlConfig(
        mocap=MocapConfig(port=0),
        vehicle_type="crazyflie",
        crazyflie=CrazyflieConfig(port=0, auto_arm=auto_arm),
    )
    sim = CrazyflieSimulation(config)
    thread = threading.Thread(target=sim.run, daemon=True)
    thread.start()
    peer = Peer(int(sim.link.uri.rsplit(":", 1)[1]))
    yield sim, peer
    peer.close()
    sim.stop()
    thread.join(WAIT_S)
    assert not thread.is_alive()
    sim.close()


def _param_index(peer: Peer, name: str) -> int:
    count = struct.unpack_from("<H", peer.request(2, 0, b"\x03").data, 1)[0]
    for i in range(count):
        item = peer.request(2, 0, b"\x02" + struct.pack("<H", i)).data
        group, param = item[4:].split(b"\0")[:2]
        if f"{group.decode()}.{param.decode()}" == name:
            return i
    raise KeyError(name)


def test_connection_sequence_answers(crazyflie):
    _, peer = crazyflie
    assert peer.request(15, 1, b"\x00").data == b"Bitcraze Crazyflie".ljust(30, b"\0")
    assert peer.request(13, 1, b"\x00").data == b"\x00\x0c\x00\x00\x00"
    assert peer.request(5, 1, b"\x05").data == b"\x05\x00\x00"
    info = peer.request(5, 0, b"\x03").data
    assert info[0] == 3 and struct.unpack_from("<H", info, 1)[0] == len(LOG_VARIABLES)
    assert info[7:] == bytes([16, 128])
    item = peer.request(5, 0, b"\x02\x00\x00").data
    assert item == b"\x02\x00\x00\x07stateEstimate\0x\0"  # bare type code 7 = float
    assert peer.request(4, 0, b"\x01").data == b"\x01\x00"
    assert peer.request(15, 0, b"ping").data == b"ping"


def test_param_write_is_echoed_and_applied(crazyflie):
    sim, peer = crazyflie
    index = struct.pack("<H", _param_index(peer, "flightmode.stabModeYaw"))
    assert peer.request(2, 1, index).data == index + b"\x00\x00"
    assert peer.request(2, 2, index + b"\x01") == crtp.Packet(2, 2, index + b"\x01")
    assert peer.request(2, 1, index).data == index + b"\x00\x01"
    assert sim.firmware.params.value("flightmode.stabModeYaw") == 1
    assert peer.request(2, 1, b"\xff\x7f").data == b"\xff\x7f\x02"  # ENOENT


def test_log_control_errors_are_errnos(crazyflie):
    _, peer = crazyflie
    one_float = bytes([0x77, 0, 0])
    assert peer.request(5, 1, b"\x06\x01" + one_float).data == b"\x06\x01\x00"
    assert peer.request(5, 1, b"\x06\x01" + one_float).data == b"\x06\x01\x11"  # EEXIST
    assert peer.request(5, 1, b"\x03\x09\x0a").data == b"\x03\x09\x02"  # ENOENT
    assert peer.request(5, 1, b"\x06\x02" + one_float * 7).data == b"\x06\x02\x07"  # E2BIG
    assert peer.request(5, 1, b"\x06\x03\x77\xff\x00").data == b"\x06\x03\x02"  # no variable
    assert peer.request(5, 1, b"\x03\x01\x0a").data == b"\x03\x01\x00"  # 100 ms
    data = peer.request(5, 2)  # nothing sent: the first reply on port 5 is log data
    assert data.channel == 2 and data.data[0] == 1 and len(data.data) == 1 + 3 + 4


@pytest.mark.bad_setpoints("sends the SITL's Crazyflie hostile and malformed packets")
def test_malformed_and_hostile_packets_are_counted_and_dropped(crazyflie):
    sim, peer = crazyflie
    stats = sim.link.stats
    nan = struct.pack("<fffH", math.nan, 0.0, 0.0, 30000)
    junk = [
        (None, b""),  # no header
        (None, bytes(40)),  # longer than a CRTP packet
        ((3, 0), nan),  # a non-finite roll
        ((3, 0), bytes(13)),  # one byte short
        ((7, 0), b"\x07" + bytes(15)),  # position setpoint one byte short
        ((7, 1), b"\x00"),  # notify-setpoint-stop without its u32
        ((8, 0), b"\x07"),  # take-off without a group mask
        ((6, 1), b"\x08" + struct.pack("<7f", 0, 0, 0, 0, 0, 0, 0)),  # zero quaternion
        ((2, 2), b"\x00\x00\x01\x02\x03"),  # u8 parameter written with 3 bytes
        ((1, 0), b"\x01"),  # no such port
        ((9, 1), b"\x7f"),  # no such supervisor command
    ]
    for address, data in junk:
        if address is None:
            peer.sock.send(data)
        else:
            peer.send(*address, data)
    # still answering, and everything counted
    assert peer.request(15, 0, b"after").data == b"after"
    assert stats.datagrams_malformed == 2
    assert stats.packets_rejected == 7 and stats.setpoints_non_finite == 1
    assert stats.packets_unknown == 2 and stats.setpoints == 0
    assert sim.firmware.commander.setpoint.is_null


@pytest.mark.parametrize("crazyflie", [False], indirect=True)
def test_without_auto_arming_the_motors_wait_for_an_arming_request(crazyflie):
    sim, peer = crazyflie

    def info() -> int:
        return struct.unpack_from("<H", peer.request(9, 0, b"\x0c").data, 1)[0]

    assert info() == 0x0201  # can be armed, no trajectory: not armed, cannot fly
    peer.send(3, 0, struct.pack("<fffH", 0, 0, 0, 0))
    peer.send(3, 0, struct.pack("<fffH", 0, 0, 0, 45000))
    assert peer.request(15, 0, b"sync").data == b"sync"
    assert sim.firmware.thrust_command == 0.0  # refused by the supervisor
    assert peer.request(9, 1, b"\x01\x01").data == b"\x81\x01\x01"
    assert info() & 0x000A == 0x000A  # armed, can fly


def test_a_scan_probe_is_answered_and_does_not_steal_the_peer(crazyflie):
    sim, peer = crazyflie
    assert peer.request(15, 0, b"mine").data == b"mine"
    probe = Peer(int(sim.link.uri.rsplit(":", 1)[1]))
    try:
        probe.sock.send(b"\xff")  # exactly cflib's UdpDriver.scan_interface probe
        assert probe.sock.recv(64) == b"\xf3"
        assert peer.request(15, 0, b"still mine").data == b"still mine"
        assert sim.link.stats.null_packets == 1
    finally:
        probe.close()
