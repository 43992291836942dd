"""MAVSDK 4.1 (an independent MAVLink client) flies the SITL over loopback UDP, real time.

The SITL sends to MAVSDK's ``udpin://`` listener (``--mavlink udpout:...``), as PX4
SITL does on 14540. Profile ``ideal`` so that thrust 0.5 level is exact hover.
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from sitl.config import SitlConfig

mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio", reason="mavsdk>=4 not installed")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402 -- after pytest.importorskip
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402 -- after pytest.importorskip
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402 -- after pytest.importorskip
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402 -- after pytest.importorskip
from mavsdk.plugins.offboard import Attitude  # noqa: E402 -- after pytest.importorskip
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402 -- after pytest.importorskip

from tests.support.ports import free_udp_port  # noqa: E402 -- after pytest.importorskip
from tests.support.sim import free_config  # noqa: E402 -- after pytest.importorskip
from tests.support.waits import WAIT_S, wait_until_async  # noqa: E402 -- after pytest.importorskip


async def _pv(telemetry):
    return await telemetry.position_velocity_ned()


async def _fly(port: int) -> dict:
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    out: dict = {}
    try:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=WAIT_S)
        assert system is not None, "MAVSDK found no autopilot"
        telemetry, action, offboard = (
            TelemetryAsync(system),
            ActionAsync(system),
            OffboardAsync(system),
        )
        out["mode_before"] = await wait_until_async(telemetry.flight_mode, WAIT_S, "a flight mode")
        await action.arm()
        await wait_until_async(telemetry.armed, WAIT_S, "armed")
        # take off in offboard, then let the vehicle's Hold settle it at rest
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.6))
        await offboard.start()
        out["mode_offboard"] = await wait_until_async(
            lambda: _mode_is(telemetry, FlightMode.OFFBOARD), WAIT_S, "in OFFBOARD"
        )

        async def high():
            return (await _pv(telemetry)).position.down_m < -0.5

        await wait_until_async(high, WAIT_S, "high")
        await offboard.stop()
        await wait_until_async(lambda: _mode_is(telemetry, FlightMode.HOLD), WAIT_S, "in HOLD")

        async def settled():
            pv = await _pv(telemetry)
            return (
                abs(pv.velocity.down_m_s) < 0.005
                and abs(pv.position.down_m - out.setdefault("z", 0)) < 1e9
            )

        await wait_until_async(settled, WAIT_S, "settled")
        # level, thrust 0.5: altitude held
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
        await offboard.start()
        await wait_until_async(
            lambda: _mode_is(telemetry, FlightMode.OFFBOARD), WAIT_S, "back in OFFBOARD"
        )
        z0 = (await _pv(telemetry)).position.down_m
        zs = []
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            zs.append((await _pv(telemetry)).position.down_m)
            await asyncio.sleep(0.05)
        out["z_drift"] = max(abs(z - z0) for z in zs)
        out["mode_during"] = await telemetry.flight_mode()
        # roll +10 deg (right wing down) with the thrust that keeps altitude
        tilt = math.radians(10.0)
        await offboard.set_attitude(Attitude(10.0, 0.0, 0.0, 0.5 / math.cos(tilt)))
        await asyncio.sleep(0.5)  # fly for a while (the assertion is on the state reached)
        out["v_roll"] = (await _pv(telemetry)).velocity
        await offboard.set_attitude(Attitude(0.0, 10.0, 0.0, 0.5 / math.cos(tilt)))
        await asyncio.sleep(1.0)
        out["v_pitch"] = (await _pv(telemetry)).velocity
        await offboard.stop()
        await action.land()
        await wait_until_async(lambda: _mode_is(telemetry, FlightMode.LAND), WAIT_S, "in LAND")

        async def disarmed():
            return not await telemetry.armed()

        await wait_until_async(disarmed, 20.0, "disarmed after landing")
        out["landed_down_m"] = (await _pv(telemetry)).position.down_m
    finally:
        mavsdk.destroy()
    return out


async def _mode_is(telemetry, mode) -> bool:
    return await telemetry.flight_mode() == mode


def test_mavsdk_flies_the_sitl(start_sim):
    port = free_udp_port()
    config: SitlConfig = free_config(profile="ideal", mavlink=(f"udpout:127.0.0.1:{port}",))
    sim = start_sim(config)
    out = asyncio.run(_fly(port))

    assert out["mode_before"] == FlightMode.HOLD
    assert out["mode_during"] == FlightMode.OFFBOARD
    assert out["z_drift"] < 0.03, out
    # roll right (FRD) accelerates east (+y NED), pitch up accelerates north-negative
    assert out["v_roll"].east_m_s > 0.3 and abs(out["v_roll"].north_m_s) < 0.05, out
    assert out["v_pitch"].north_m_s < -0.3, out
    assert out["landed_down_m"] == pytest.approx(0.0, abs=1e-6)
    assert sim.sim.stats.commands > 0 and sim.sim.link.stats.bad_frames == 0
