"""Lockstep: a station that answers every mocap frame drives the clock; same seed, same flight."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from sitl import quaternion as quat
from sitl.config import FaultConfig, MocapConfig
from tests.support.raw_gcs import RawGcs
from tests.support.sim import RunningSim, free_config
from tests.support.waits import WAIT_S

qtm_rt = pytest.importorskip("qtm_rt", reason="qtm-rt not installed")

FLIGHT_S = 30.0


def _setpoint(t_s: float) -> tuple[tuple[float, float, float, float], float]:
    """A fixed open-loop plan: climb, hover, then roll and pitch to and fro."""
    if t_s < 1.0:
        return quat.IDENTITY, 0.6
    if t_s < 2.0:
        return quat.IDENTITY, 0.44
    roll = 0.05 * math.sin(0.5 * t_s)
    pitch = 0.05 * math.cos(0.3 * t_s)
    return quat.from_euler(roll, pitch, 0.0), 0.52 / (math.cos(roll) * math.cos(pitch))


async def _fly(sim: RunningSim, gcs: RawGcs, flight_s: float) -> list[tuple[int, int]]:
    # at t = 0 (frozen until the mocap stream starts): stream, arm, offboard
    gcs.attitude(quat.IDENTITY, 0.0, time_boot_ms=0)
    assert gcs.command(400, 1) == 0
    assert gcs.command(176, 129, 6) == 0
    connection = await qtm_rt.connect("127.0.0.1", sim.mocap_port, timeout=WAIT_S)
    assert connection is not None
    seen: list[tuple[int, int]] = []
    done = asyncio.get_running_loop().create_future()
    end_us = int(flight_s * 1e6)

    def on_packet(packet):
        seen.append((packet.timestamp, packet.framenumber))
        q, thrust = _setpoint(packet.timestamp * 1e-6)
        gcs.attitude(q, thrust, time_boot_ms=packet.timestamp // 1000)  # echo the frame time
        if packet.timestamp >= end_us and not done.done():
            done.set_result(None)

    await connection.stream_frames(frames="allframes", components=["6d"], on_packet=on_packet)
    await asyncio.wait_for(done, 60.0)
    await connection.stream_frames_stop()
    connection.disconnect()
    return seen


def _run(seed: int, flight_s: float = FLIGHT_S, gust_std: float = 0.0):
    config = free_config(
        profile="crazyflie",
        lockstep=True,
        seed=seed,
        mocap=MocapConfig(port=0, dropouts=((10.0, 0.25),)),
        faults=FaultConfig(gust_std=gust_std),
    )
    sim = RunningSim(config, record_trajectory=True)
    gcs = RawGcs(sim.mavlink_port)
    try:
        gcs.wait_for("HEARTBEAT", poke=gcs.heartbeat)
        t0 = time.perf_counter()
        seen = asyncio.run(_fly(sim, gcs, flight_s))
        wall = time.perf_counter() - t0
    finally:
        sim.close()
        gcs.close()
    return sim.sim, seen, wall


def test_same_seed_same_trajectory_bit_for_bit():
    a, seen_a, wall_a = _run(seed=5)
    b, seen_b, wall_b = _run(seed=5)
    print(f"30 s lockstep flight: {wall_a:.2f} s and {wall_b:.2f} s of wall time")
    end_us = int(FLIGHT_S * 1e6)
    traj_a = [p for p in a.trajectory if p.time_us <= end_us]
    traj_b = [p for p in b.trajectory if p.time_us <= end_us]
    assert traj_a == traj_b  # exact float equality, every frame
    assert [s for s in seen_a if s[0] <= end_us] == [s for s in seen_b if s[0] <= end_us]
    assert len(traj_a) == 3001 - 25
    # it flew: off the ground, armed, offboard all along
    assert min(p.position_ned[2] for p in a.trajectory) < -0.3
    assert a.commander.armed
    # every published frame was answered (but perhaps the last, when the client left)
    assert a.stats.lockstep_timeouts <= 1
    assert a.stats.lockstep_releases >= a.stats.frames_published - 1
    # the dropout's 25 frames were neither published nor waited for
    assert a.stats.frames_dropped == 25
    numbers = [n for _, n in seen_a]
    assert 1000 not in numbers and 1024 not in numbers and 1025 in numbers
    # frame timestamps are simulation time: 10 ms apart at 100 Hz
    assert all(t == round(n * 1e4) for t, n in seen_a)


def test_gusts_are_seeded():
    a, _, _ = _run(seed=1, flight_s=3.0, gust_std=0.2)
    b, _, _ = _run(seed=2, flight_s=3.0, gust_std=0.2)
    assert a.trajectory != b.trajectory
