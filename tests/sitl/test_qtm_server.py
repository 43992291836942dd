"""The emulated QTM RT server, read by the real qtm-rt 3.1.0 client."""

from __future__ import annotations

import asyncio
import math
import select
import socket
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from sitl import quaternion
from sitl.config import MocapConfig, VehicleConfig
from sitl.dynamics import PoseSample
from sitl.qtm_server import PACKET_COMMAND, QtmServer, pack_6d_frame, pack_text, world_pose
from tests.support.sim import free_config
from tests.support.waits import WAIT_S

qtm_rt = pytest.importorskip("qtm_rt", reason="qtm-rt not installed")


async def _read(port: int, frames: str, count: int) -> tuple[str, list]:
    connection = await qtm_rt.connect("127.0.0.1", port, version="1.25", timeout=WAIT_S)
    assert connection is not None, "qtm-rt could not connect"
    try:
        xml = (await connection.get_parameters(parameters=["6d"])).decode()
        packets: list = []
        done = asyncio.get_running_loop().create_future()

        def on_packet(packet):
            packets.append((packet.timestamp, packet.framenumber, packet.get_6d()))
            if len(packets) >= count and not done.done():
                done.set_result(None)

        await connection.stream_frames(frames=frames, components=["6d"], on_packet=on_packet)
        await asyncio.wait_for(done, WAIT_S)
        await connection.stream_frames_stop()
    finally:
        connection.disconnect()
    return xml, packets


def test_qtm_rt_client_reads_parameters_and_frames(start_sim):
    config = free_config(
        profile="ideal",
        mocap=MocapConfig(port=0, rate_hz=200.0, body="cf7"),
        vehicle=VehicleConfig(start_position_ned=(1.0, 2.0, 0.0), start_yaw_rad=0.5),
        speed=4.0,
    )
    sim = start_sim(config)
    xml, packets = asyncio.run(_read(sim.mocap_port, "allframes", 20))
    names = [e.text for e in ET.fromstring(xml).findall("*/Body/Name")]
    assert names == ["cf7"]
    stamps = [p[0] for p in packets]
    numbers = [p[1] for p in packets]
    assert np.all(np.diff(numbers) == 1)
    assert np.all(np.diff(stamps) == 5000)  # µs of simulation time at 200 Hz
    info, bodies = packets[-1][2]
    assert info.body_count == 1
    position, rotation = bodies[0]
    # z-up world: x = x_ned, y = -y_ned, z = -z_ned, millimetres
    assert (position.x, position.y, position.z) == pytest.approx((1000.0, -2000.0, 0.0))
    r = rotation.matrix
    R = np.array([[r[0], r[3], r[6]], [r[1], r[4], r[7]], [r[2], r[5], r[8]]])
    # yaw +0.5 rad in NED (towards east) is yaw -0.5 rad in the z-up world
    expected = np.array(
        [[math.cos(0.5), math.sin(0.5), 0], [-math.sin(0.5), math.cos(0.5), 0], [0, 0, 1]]
    )
    np.testing.assert_allclose(R, expected, atol=1e-6)


def test_frequency_decimates_the_stream(start_sim):
    sim = start_sim(free_config(mocap=MocapConfig(port=0, rate_hz=100.0), speed=4.0))
    _, packets = asyncio.run(_read(sim.mocap_port, "frequency:25", 8))
    assert np.all(np.diff([p[1] for p in packets]) == 4)
    assert np.all(np.diff([p[0] for p in packets]) == 40000)


def test_world_pose_maps_a_roll_to_the_flu_world():
    # roll +0.3 (FRD, right wing down) is roll +0.3 about x in FLU too (x is shared)
    q = (math.cos(0.15), math.sin(0.15), 0.0, 0.0)
    pos, rot = world_pose(PoseSample(0.0, np.array([0.0, 0.0, -1.0]), q))
    assert pos == pytest.approx((0.0, 0.0, 1000.0))
    R = np.array(rot).reshape(3, 3, order="F")
    # body y (left) in world: cos(0.3) y + sin(0.3) z
    np.testing.assert_allclose(R[:, 1], [0.0, math.cos(0.3), math.sin(0.3)], atol=1e-12)


@pytest.mark.parametrize(
    "q",
    [(1.0, 0.0, 0.0, 0.0), (0.0, -1.0, 0.0, 0.0), (0.5, -0.5, 0.5, -0.5), (0.9, 0.1, -0.3, 0.3)],
)
def test_world_pose_rotation_is_c_r_c_bit_for_bit(q):
    """The written-out signs are the products sign_i sign_j R_ij, to the bit (-0.0 too)."""
    norm = math.sqrt(sum(c * c for c in q))
    q = tuple(c / norm for c in q)
    _, rot = world_pose(PoseSample(0.0, np.zeros(3), q))
    r, sign = quaternion.to_matrix(q), (1.0, -1.0, -1.0)
    expected = [sign[i] * sign[j] * r[i][j] for j in range(3) for i in range(3)]
    assert [x.hex() for x in rot] == [x.hex() for x in expected]


def test_held_frames_go_out_in_one_write_with_the_same_bytes():
    """Frames published with ``hold`` are queued, not sent, until the next frame that is
    not held (or ``flush``): then the client reads the same packets, in order, at once."""
    server = QtmServer("127.0.0.1", 0)
    client = socket.create_connection(server.address, timeout=WAIT_S)
    try:
        server.on_readable(server.read_sockets[0])  # accept: the welcome goes out at once
        client.recv(4096)
        client.sendall(pack_text(PACKET_COMMAND, "streamframes allframes 6d"))
        [conn] = server.read_sockets[1:]
        while not server.streaming:
            assert select.select([conn], [], [], WAIT_S)[0], "the command never came"
            server.on_readable(conn)
        sample = PoseSample(0.0, np.array([0.1, -0.2, -1.0]), (1.0, 0.0, 0.0, 0.0))
        expected = b""
        for number in range(3):
            assert server.publish(number * 10_000, number, sample, hold=True) == 1
            expected += pack_6d_frame(number * 10_000, number, [sample])
        assert not select.select([client], [], [], 0.05)[0], "a held frame was sent"
        assert server.publish(30_000, 3, sample) == 1  # not held: sends the three before it
        expected += pack_6d_frame(30_000, 3, [sample])
        received = b""
        while len(received) < len(expected):
            received += client.recv(65536)
        assert received == expected
        server.publish(40_000, 4, sample, hold=True)
        server.flush()
        assert client.recv(65536) == pack_6d_frame(40_000, 4, [sample])
    finally:
        client.close()
        server.close()
