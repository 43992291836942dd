"""The MAVSDK backend flies a short offboard hover against the SITL, in real time.

MAVSDK cannot echo ``time_boot_ms`` (it stamps and re-sends setpoints itself), so this
is the one links test that does not run in lockstep; ``--speed 2`` halves its wall time.
The SITL sends to MAVSDK's ``udpin`` listener (``--mavlink udpout:...``).
"""

from __future__ import annotations

import math

import pytest

pytest.importorskip("mavsdk.asyncio", reason="the MAVSDK backend needs mavsdk>=4")

from controllers.flatness import GRAVITY  # noqa: E402 -- after pytest.importorskip
from links.mavsdk_link import MavsdkLink, mavsdk_url  # noqa: E402 -- after pytest.importorskip
from links.vehicle import VehicleLink  # noqa: E402 -- after pytest.importorskip
from tests.support.lockstep import LIMITS  # noqa: E402 -- after pytest.importorskip
from tests.support.ports import free_udp_port  # noqa: E402 -- after pytest.importorskip
from tests.support.waits import WAIT_S, wait_until  # noqa: E402 -- after pytest.importorskip


def test_urls():
    assert mavsdk_url("udpin:0.0.0.0:14540") == "udpin://0.0.0.0:14540"
    assert mavsdk_url("udpout:10.0.0.1:14540") == "udpout://10.0.0.1:14540"
    assert mavsdk_url("tcp:127.0.0.1:5760") == "tcpout://127.0.0.1:5760"
    assert mavsdk_url("/dev/ttyACM0:57600") == "serial:///dev/ttyACM0:57600"


@pytest.mark.bad_setpoints("offers a NaN setpoint to check the MAVSDK backend refuses it")
def test_mavsdk_link_refuses_a_setpoint_outside_u_and_counts_it():
    link = MavsdkLink("udpin:127.0.0.1:9", limits=LIMITS)  # never connected: no MAVSDK
    assert not link.send_setpoint(math.nan, 0.0, 0.0, 0.0, 0)
    tel = link.telemetry()
    assert tel.counters.setpoints_refused == 1 and tel.counters.setpoints_sent == 0
    assert tel.last_refusal == "thrust = nan is not finite"


def test_mavsdk_link_flies_an_offboard_hover(sitl, closing):
    port = free_udp_port()
    sitl(
        "--profile",
        "ideal",
        "--speed",
        "2",
        "--mavlink",
        f"udpout:127.0.0.1:{port}",
        "--mocap-port",
        "0",
    )
    link = closing(MavsdkLink(f"udpin:127.0.0.1:{port}", limits=LIMITS))
    assert isinstance(link, VehicleLink)
    assert link.connect(WAIT_S)
    tel = wait_until(
        lambda: (t := link.telemetry()).connected and t.mode == "HOLD" and t,
        WAIT_S,
        "connected in HOLD",
    )
    assert tel.system_id == 1 and tel.counters.bad_frames is None
    # MAVSDK refuses offboard before any setpoint, without asking the vehicle
    assert link.start_offboard().result == "NO_SETPOINT_SET"
    assert link.send_setpoint(1.2 * GRAVITY, 0.0, 0.0, 0.0, 0)
    assert link.arm().accepted
    assert link.start_offboard().accepted
    wait_until(lambda: link.telemetry().mode == "OFFBOARD", WAIT_S, "in OFFBOARD")
    wait_until(
        lambda: (p := link.telemetry().position_m) is not None and p[2] > 0.3,
        WAIT_S,
        "above 0.3 m",
    )
    assert link.send_setpoint(0.8 * GRAVITY, 0.0, 0.0, 0.0, 0)  # brake the climb
    wait_until(lambda: link.telemetry().velocity_m_s[2] < 0.05, WAIT_S, "braked")
    assert link.send_setpoint(GRAVITY, 0.0, 0.0, 0.0, 0)  # hover: ideal profile, exact
    hover = link.telemetry()
    assert hover.armed and hover.mode == "OFFBOARD" and hover.position_m[2] > 0.3
    assert hover.heartbeat_age_s < 1.5 and hover.counters.messages_received > 10
    assert hover.vehicle_time_boot_ms is not None and hover.attitude_rad is not None
    assert link.land().accepted
    wait_until(lambda: link.telemetry().mode == "LAND", WAIT_S, "in LAND")
    wait_until(lambda: not link.telemetry().armed, 20.0, "disarmed after landing")
    final = link.telemetry()
    assert final.landed_state == "ON_GROUND"
    assert final.counters.setpoints_refused == 0 and final.counters.setpoints_sent == 3
    assert any("Land" in text for _, text in final.status_texts)
