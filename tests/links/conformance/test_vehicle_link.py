"""What every :class:`links.vehicle.VehicleLink` does, against its own SITL.

Written against the protocol alone: the fixture ``vehicle_link`` hands each test a
connected link of one backend (:data:`tests.links.conformance.backends.VEHICLE_LINKS`),
and nothing here knows which. The vehicle starts disarmed; modes are read as the
protocol names them (PX4's: ``"OFFBOARD"``, ``"HOLD"``, ``"LAND"``).
"""

from __future__ import annotations

import math

import pytest

from controllers.flatness import GRAVITY
from links.vehicle import VehicleLink
from tests.support.lockstep import LIMITS
from tests.support.waits import WAIT_S, wait_until

HOVER = (GRAVITY, 0.0, 0.0, 0.0)
"""A setpoint inside ``U``: level, hover thrust (m/s^2, rad)."""


def mode_is(link: VehicleLink, mode: str) -> bool:
    return link.telemetry().mode == mode


def arm(link: VehicleLink) -> None:
    """Arm and wait until the vehicle says so."""
    assert link.arm().accepted
    wait_until(lambda: link.telemetry().armed, WAIT_S, "armed")


def start_offboard(link: VehicleLink) -> None:
    """On a stream of hover setpoints, switch to OFFBOARD; wait until the vehicle says so.

    PX4 takes offboard only once setpoints arrive, and a backend may send them
    asynchronously (MAVSDK): the request is repeated, the stream kept up, until accepted.
    """
    answers = []

    def accepted() -> bool:
        assert link.send_setpoint(*HOVER, 0)
        answers.append(link.start_offboard())
        return answers[-1].accepted

    wait_until(accepted, WAIT_S, "offboard accepted on a setpoint stream", poll_s=0.1)
    assert all(a.result in ("ACCEPTED", "DENIED", "NO_SETPOINT_SET") for a in answers), answers
    wait_until(lambda: mode_is(link, "OFFBOARD"), WAIT_S, "in OFFBOARD")


def test_connect_gives_fresh_telemetry_of_a_disarmed_vehicle(vehicle_link: VehicleLink) -> None:
    assert isinstance(vehicle_link, VehicleLink)
    tel = wait_until(lambda: (t := vehicle_link.telemetry()).connected and t, WAIT_S, "connected")
    assert tel.link_age_s is not None and 0.0 <= tel.link_age_s < 1.5
    assert not tel.armed
    assert tel.counters.setpoints_sent == 0 and tel.counters.setpoints_refused == 0


def test_arm_then_offboard_on_a_setpoint_stream_then_hold(vehicle_link: VehicleLink) -> None:
    result = vehicle_link.arm()
    assert (result.accepted, result.result, result.command) == (True, "ACCEPTED", "arm")
    wait_until(lambda: vehicle_link.telemetry().armed, WAIT_S, "armed")
    start_offboard(vehicle_link)
    assert vehicle_link.hold().accepted
    wait_until(lambda: mode_is(vehicle_link, "HOLD"), WAIT_S, "back in HOLD")
    tel = vehicle_link.telemetry()
    assert tel.armed and tel.counters.setpoints_sent >= 1 and tel.counters.setpoints_refused == 0


OUTSIDE_U = [
    ((2.0 * LIMITS.thrust_max, 0.0, 0.0, 0.0), "thrust"),
    ((-1.0, 0.0, 0.0, 0.0), "thrust"),
    ((GRAVITY, 2.0 * LIMITS.roll_max_rad, 0.0, 0.0), "roll"),
    ((GRAVITY, 0.0, -2.0 * LIMITS.pitch_max_rad, 0.0), "pitch"),
    ((math.inf, 0.0, 0.0, 0.0), "thrust"),
    ((GRAVITY, 0.0, 0.0, math.nan), "yaw"),
]
"""Setpoints no link may send, and the value each refusal must name."""


@pytest.mark.bad_setpoints("offers setpoints outside U and non-finite to check each is refused")
def test_a_setpoint_outside_u_is_refused_and_counted(vehicle_link: VehicleLink) -> None:
    for n, (setpoint, named) in enumerate(OUTSIDE_U, start=1):
        assert not vehicle_link.send_setpoint(*setpoint, 0), setpoint
        tel = vehicle_link.telemetry()
        assert (tel.counters.setpoints_refused, tel.counters.setpoints_sent) == (n, 0), setpoint
        assert tel.last_refusal is not None and tel.last_refusal.startswith(named), setpoint


def test_land_is_accepted_and_reported(vehicle_link: VehicleLink) -> None:
    arm(vehicle_link)
    start_offboard(vehicle_link)
    result = vehicle_link.land()
    assert (result.accepted, result.command) == (True, "land"), result
    wait_until(lambda: mode_is(vehicle_link, "LAND"), WAIT_S, "in LAND")


def test_kill_disarms_at_once(vehicle_link: VehicleLink) -> None:
    arm(vehicle_link)
    result = vehicle_link.kill()
    assert (result.accepted, result.command) == (True, "kill"), result
    wait_until(lambda: not vehicle_link.telemetry().armed, WAIT_S, "disarmed by the kill")


def test_close_is_idempotent(vehicle_link: VehicleLink) -> None:
    vehicle_link.close()
    vehicle_link.close()
