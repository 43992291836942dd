"""The Crazyflie's lockstep contract (:mod:`sitl.crazyflie`): frames answered by order,
same seed, same flight; the fault knobs act on the CRTP link; hostile bytes never crash it."""

from __future__ import annotations

import argparse
import asyncio
import math
import socket
import struct
import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.battery import Battery
from sitl.cli import add_arguments, config_from_args
from sitl.config import (
    CrazyflieConfig,
    FaultConfig,
    MocapConfig,
    SitlConfig,
    SitlConfigError,
    load_config,
)
from sitl.crazyflie import crtp
from sitl.crazyflie.endpoint import CrtpCounts
from sitl.crazyflie.firmware import Firmware
from sitl.crazyflie.services import Services
from sitl.crazyflie.simulation import CrazyflieSimulation
from sitl.crazyflie.thrust_model import CF21_BRUSHED
from sitl.dynamics import Plant
from sitl.profiles import CRAZYFLIE

qtm_rt = pytest.importorskip("qtm_rt", reason="qtm-rt not installed")

WAIT_S = 10.0


class Running:
    def __init__(self, config: SitlConfig) -> None:
        self.sim = CrazyflieSimulation(config, record_trajectory=True)
        self.thread = threading.Thread(target=self.sim.run, daemon=True)
        self.thread.start()
        self.peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peer.connect(("127.0.0.1", int(self.sim.link.uri.rsplit(":", 1)[1])))

    def send(self, port: int, channel: int, data: bytes) -> None:
        self.peer.send(bytes([(port << 4) | 0x0C | channel]) + data)

    def close(self) -> None:
        self.peer.close()
        self.sim.stop()
        self.thread.join(WAIT_S)
        assert not self.thread.is_alive()
        self.sim.close()


def _config(seed: int, **faults) -> SitlConfig:
    return SitlConfig(
        vehicle_type="crazyflie",
        lockstep=True,
        lockstep_timeout_s=2.0,  # a loaded machine must not turn an answer into a timeout
        seed=seed,
        mocap=MocapConfig(port=0, dropouts=((1.0, 0.05),)),
        crazyflie=CrazyflieConfig(port=0),
        faults=FaultConfig(**faults),
    )


def _setpoint(t: float) -> bytes:
    """cflib's send_setpoint(roll, pitch, yawrate, thrust) bytes, an open-loop plan."""
    if t < 0.05:
        roll, pitch, thrust = 0.0, 0.0, 0
    elif t < 0.6:
        roll, pitch, thrust = 0.0, 0.0, 46000
    else:
        roll, pitch, thrust = 3.0 * math.sin(3 * t), 3.0 * math.cos(2 * t), 39500
    return struct.pack("<fffH", roll, -pitch, 0.0, thrust)


async def _stream(running: Running, end_s: float, extpose: bool) -> list[tuple[int, int]]:
    connection = await qtm_rt.connect("127.0.0.1", running.sim.mocap.address[1], timeout=WAIT_S)
    seen: list[tuple[int, int]] = []
    done = asyncio.get_running_loop().create_future()

    def on_packet(packet) -> None:
        seen.append((packet.timestamp, packet.framenumber))
        t = packet.timestamp * 1e-6
        if done.done():
            return
        if extpose:  # other packets first, the setpoint last (contract item 4)
            _, bodies = packet.get_6d()
            p = bodies[0][0]
            running.send(
                6, 1, b"\x08" + struct.pack("<7f", p.x / 1e3, p.y / 1e3, p.z / 1e3, 0, 0, 0, 1)
            )
        running.send(3, 0, _setpoint(t))
        if t >= end_s:
            done.set_result(None)

    await connection.stream_frames(frames="allframes", components=["6d"], on_packet=on_packet)
    await asyncio.wait_for(done, 60.0)
    await connection.stream_frames_stop()
    connection.disconnect()
    return seen


def _fly(seed: int, end_s: float = 2.0, extpose: bool = False, **faults):
    running = Running(_config(seed, **faults))
    try:
        seen = asyncio.run(_stream(running, end_s, extpose))
    finally:
        running.close()
    end_us = round(end_s * 1e6)
    return running.sim, [p for p in running.sim.trajectory if p.time_us <= end_us], seen


def test_same_seed_same_flight_bit_for_bit_and_every_frame_answered():
    a, traj_a, seen_a = _fly(seed=3, extpose=True)
    b, traj_b, _ = _fly(seed=3, extpose=True)
    assert traj_a == traj_b and len(traj_a) == 201 - 5  # 5 frames in the dropout
    assert min(p.position_ned[2] for p in traj_a) < -0.1  # it flew
    assert a.stats.frames_dropped == 5 and a.stats.lockstep_timeouts <= 1
    assert a.stats.lockstep_releases >= a.stats.frames_published - 1
    assert a.link.stats.external_poses >= 195 and a.link.stats.setpoints >= 195
    assert all(t == n * 10_000 for t, n in seen_a)
    # an attitude flight does not read the (seeded) mocap noise; gusts change it
    _, gusty_a, _ = _fly(seed=3, end_s=1.0, gust_std=0.2)
    _, gusty_b, _ = _fly(seed=4, end_s=1.0, gust_std=0.2)
    assert gusty_a != gusty_b


def test_link_loss_alias_and_blackout_act_on_the_crtp_link(tmp_path):
    toml = tmp_path / "cf.toml"
    toml.write_text('vehicle_type = "crazyflie"\n[crazyflie]\nport = 0\nthrust_model = "cf21"\n')
    assert load_config(toml).crazyflie == CrazyflieConfig(port=0)
    toml.write_text('vehicle_type = "crazyflie"\n[crazyflie]\nthrust_model = "big"\n')
    with pytest.raises(SitlConfigError, match="crazyflie.thrust_model"):
        load_config(toml)
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    config = config_from_args(
        parser.parse_args(
            [
                "--vehicle",
                "crazyflie",
                "--crtp-port",
                "0",
                "--link-loss",
                "0.25",
                "--link-blackout",
                "1:2",
                "--mavlink-latency",
                "0.01",
            ]
        )
    )
    assert config.vehicle_type == "crazyflie" and config.crazyflie.port == 0
    assert config.faults.mavlink_loss == 0.25 and config.faults.mavlink_blackouts == ((1, 2),)
    assert config.faults.mavlink_latency_s == 0.01
    default = config_from_args(parser.parse_args([]))
    assert default.vehicle_type == "px4" and default.mavlink == ("udp:127.0.0.1:14550",)
    sim = CrazyflieSimulation(
        SitlConfig(
            vehicle_type="crazyflie",
            mocap=MocapConfig(port=0),
            crazyflie=CrazyflieConfig(port=0),
            faults=FaultConfig(mavlink_loss=0.5, mavlink_blackouts=((1.0, 1.0),)),
        )
    )
    try:
        link = sim.link
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sender.connect(("127.0.0.1", int(link.uri.rsplit(":", 1)[1])))
        got = 0
        for _ in range(200):
            sender.send(b"\xfc\x00")
            sim._poll(1.0)
            got += len(sim._incoming)
            sim._incoming.clear()
        assert link.stats.lost_in + got == 200 and 60 < link.stats.lost_in < 140
        assert link.blacked_out(1.5) and not link.blacked_out(2.0)
        sender.close()
    finally:
        sim.close()


@pytest.mark.bad_setpoints("a fuzzer: random packets include non-finite setpoints")
@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=31), min_size=1, max_size=8))
def test_services_survive_any_datagram(datagrams):
    plant = Plant(CRAZYFLIE, position_ned=(0.0, 0.0, -0.5))
    firmware = Firmware(CF21_BRUSHED, CRAZYFLIE, Battery())
    stats = CrtpCounts()
    services = Services(firmware, stats)
    t = 0.0
    for data in datagrams:
        try:
            packet = crtp.decode(data)
        except crtp.CrtpError:
            continue
        t += 0.01
        replies, _ = services.handle(packet, t, plant.state)
        assert all(len(r.data) <= crtp.MAX_DATA for r in replies)
        target = firmware.update(t, plant.state)
        assert all(math.isfinite(c) for c in target.q_ned_frd) and 0 <= target.thrust <= 1
        plant.step_to(target, t)
    for name in ("stateEstimate.x", "pm.vbat", "supervisor.info"):
        assert math.isfinite(firmware.log_value(name))
