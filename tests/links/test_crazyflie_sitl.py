"""The Crazyflie link, real cflib, against the bundled SITL as a Crazyflie (lockstep, on
127.0.0.1): connect, telemetry, arm, setpoints that move the vehicle the right way, the
vehicle's own landing, the kill, and a close that does not trip the firmware's watchdog.

``flight`` is the one fixture a conformance suite would take: it yields a connected
link (and its lockstep driver), started and stopped by the test.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import pytest

pytest.importorskip("cflib", reason="the crazyflie backend needs cflib")

from controllers.flatness import GRAVITY  # noqa: E402 -- after pytest.importorskip
from links.clock import MonotonicClock, SettableClock  # noqa: E402 -- after pytest.importorskip
from links.crazyflie.link import CrazyflieLink  # noqa: E402 -- after pytest.importorskip
from links.crazyflie.telemetry import ARMED, AUTO_ARM, LOCKED  # noqa: E402 -- after pytest.importorskip
from links.mocap.qualisys import QualisysSource  # noqa: E402 -- after pytest.importorskip
from links.vehicle import VehicleLink  # noqa: E402 -- after pytest.importorskip
from tests.links.crazyflie_sitl import LIMITS, WAIT_S, CrazyflieSitl, Flight  # noqa: E402 -- ditto

IDLE = (0.0, 0.0, 0.0, 0.0)


@pytest.fixture
def cf_sitl() -> Iterator[CrazyflieSitl]:
    sitl = CrazyflieSitl("--lockstep", "--seed", "1")
    yield sitl
    sitl.stop()


@pytest.fixture
def flight(cf_sitl, tmp_path) -> Iterator[Flight]:
    clock = SettableClock()
    link = CrazyflieLink(cf_sitl.uri, limits=LIMITS, clock=clock, rw_cache=str(tmp_path))
    assert link.connect(WAIT_S), link.connect_error
    mocap = QualisysSource(cf_sitl.mocap_host, cf_sitl.mocap_port, "cf1", clock=clock)
    assert mocap.connect(WAIT_S), getattr(mocap, "last_error", None)
    run = Flight(link, mocap, clock)
    yield run
    run.close()
    link.close()
    mocap.close()


def take_off(run: Flight, height_m: float = 0.5) -> None:
    """Arm, take the commander, climb on a simple P-D thrust law to ``height_m``."""
    run.fly(lambda t: IDLE, 0.3)
    assert run.command(run.link.arm).accepted
    assert run.command(run.link.start_offboard).accepted
    z0 = run.poses[-1].position_m[2]

    def climb(t: float) -> tuple[float, float, float, float]:
        p = run.poses[-1]
        vz = _vz(run)
        thrust = GRAVITY + 6.0 * (z0 + height_m - p.position_m[2]) - 3.0 * vz
        return (min(max(thrust, 0.0), LIMITS.thrust_max), 0.0, 0.0, 0.0)

    run.fly(climb, 3.0)
    assert abs(run.poses[-1].position_m[2] - (z0 + height_m)) < 0.1, run.poses[-1].position_m
    run.hover = climb  # type: ignore[attr-defined]


def _vz(run: Flight) -> float:
    if len(run.poses) < 3:
        return 0.0
    a, b = run.poses[-3], run.poses[-1]
    return float((b.position_m[2] - a.position_m[2]) / max(b.t_s - a.t_s, 1e-3))


def test_connects_and_reports(flight: Flight):
    link = flight.link
    assert isinstance(link, VehicleLink)
    assert link.params_set["stabilizer.estimator"] == 2
    assert link.params_set["flightmode.stabModeYaw"] == 1
    flight.fly(lambda t: IDLE, 0.5)
    tel = link.telemetry()
    assert tel.connected and tel.link_age_s is not None
    assert tel.mode == "CF_IDLE" and tel.landed_state == "ON_GROUND"
    assert not tel.armed  # a brushed Crazyflie arms itself; the station has not armed it
    assert tel.battery is not None and 3.0 < tel.battery.voltage_v < 4.3
    assert tel.position_m is not None and tel.attitude_rad is not None
    assert tel.vehicle_time_boot_ms is not None and tel.heartbeat_age_s is not None
    # the on-board estimate shares the mocap's world (external poses every frame)
    pose = flight.poses[-1].position_m
    assert math.dist(tel.position_m, pose) < 0.05
    assert tel.counters.setpoints_sent == len(flight.poses)


def test_setpoints_move_the_vehicle_the_right_way(flight: Flight):
    take_off(flight)
    hover = flight.hover
    lean = math.radians(5)

    def tilt(roll: float, pitch: float):
        def plan(t):
            thrust = hover(t)[0] / (math.cos(roll) * math.cos(pitch))
            return (min(thrust, LIMITS.thrust_max), roll, pitch, 0.0)

        return plan

    for roll, pitch, axis, sign in (
        (0.0, lean, 0, +1),
        (0.0, -lean, 0, -1),
        (lean, 0.0, 1, -1),
        (-lean, 0.0, 1, +1),
    ):
        start = flight.poses[-1].position_m.copy()
        flight.fly(tilt(roll, pitch), 0.6)
        moved = flight.poses[-1].position_m - start
        assert sign * moved[axis] > 0.03, (roll, pitch, moved)
        assert abs(moved[1 - axis]) < abs(moved[axis]) / 2, (roll, pitch, moved)
        flight.fly(tilt(-roll, -pitch), 0.6)  # brake
        flight.fly(hover, 0.5)
    tel = flight.link.telemetry()
    assert tel.mode == "OFFBOARD" and tel.landed_state == "UNDEFINED" and tel.armed


def test_yaw_is_absolute(flight: Flight):
    take_off(flight)
    hover = flight.hover
    yaw = math.radians(30)
    flight.fly(lambda t: (*hover(t)[:3], yaw), 2.0)
    assert flight.link.telemetry().attitude_rad[2] == pytest.approx(yaw, abs=math.radians(3))


def test_the_vehicle_lands_itself(flight: Flight):
    take_off(flight)
    result = flight.command(flight.link.land, flight.hover(0.0))
    assert result.accepted, result
    assert flight.link.telemetry().mode == "LAND"
    tel = flight.until(lambda t: t.landed_state == "ON_GROUND" and not t.armed, IDLE, 8.0)
    assert flight.poses[-1].position_m[2] < 0.05
    assert tel.mode == "CF_IDLE" and not (flight.link._tracker.info or 0) & LOCKED


def test_hold_hovers_where_it_is(flight: Flight):
    take_off(flight)
    here = flight.poses[-1].position_m.copy()
    assert flight.command(flight.link.hold, flight.hover(0.0)).accepted
    flight.fly(lambda t: IDLE, 2.0)  # the station's setpoints fly nothing now
    assert flight.link.telemetry().mode == "HOLD"
    assert math.dist(flight.poses[-1].position_m, here) < 0.1


def test_kill_stops_the_motors_in_the_air(flight: Flight):
    take_off(flight)
    result = flight.command(flight.link.kill, flight.hover(0.0))
    assert result.accepted, result
    flight.fly(lambda t: IDLE, 1.0)
    tel = flight.link.telemetry()
    assert tel.mode == "CF_LOCKED" and not tel.armed
    assert flight.poses[-1].position_m[2] < 0.05


def _touch_down_and_stop(run: Flight) -> None:
    """The station's own landing: descend on the P-D law, then idle thrust; the motors
    ran within the last 2 s, so the firmware still counts the vehicle as flying."""
    z0 = 0.0

    def descend(t):
        p, vz = run.poses[-1].position_m, _vz(run)
        return (
            min(max(GRAVITY + 6.0 * (z0 - p[2]) - 3.0 * vz, 0.0), LIMITS.thrust_max),
            0.0,
            0.0,
            0.0,
        )

    run.fly(descend, 2.0)
    run.fly(lambda t: IDLE, 0.2)
    assert run.link.telemetry().landed_state == "UNDEFINED"  # motors above idle < 2 s ago


def _locked_after_silence(sitl: CrazyflieSitl, tmp_path) -> bool:
    time.sleep(2.5)  # no client streams: the SITL runs in real time, its watchdog too
    again = CrazyflieLink(sitl.uri, limits=LIMITS, clock=MonotonicClock(), rw_cache=str(tmp_path))
    try:
        assert again.connect(WAIT_S), again.connect_error
        bits = again._confirm(lambda b: True)
        assert bits is not None
        return bool(bits & LOCKED)
    finally:
        again.close()


def test_close_right_after_flying_does_not_trip_the_watchdog(cf_sitl, flight, tmp_path):
    take_off(flight, 0.3)
    _touch_down_and_stop(flight)
    flight.link.close()  # notify-setpoint-stop, then the driver closes
    flight.mocap.close()
    assert not _locked_after_silence(cf_sitl, tmp_path)


def test_a_bare_cflib_close_right_after_flying_locks_the_vehicle(cf_sitl, flight, tmp_path):
    # The control for the test above: cflib's close_link() alone (a zero legacy
    # setpoint, then silence) lets the firmware's 2 s watchdog lock the vehicle.
    take_off(flight, 0.3)
    _touch_down_and_stop(flight)
    cf, flight.link._cf = flight.link._cf, None
    cf.close_link()
    flight.mocap.close()
    assert _locked_after_silence(cf_sitl, tmp_path)


def test_every_answer_releases_exactly_one_frame(flight: Flight):
    # The lockstep contract: one setpoint packet per frame. Arming, the estimator
    # reset and start_offboard send none of their own, so no frame is skipped.
    take_off(flight, 0.3)
    frames = [p.frame for p in flight.poses]
    assert frames == list(range(frames[0], frames[0] + len(frames)))
    sent = flight.link.telemetry().counters.setpoints_sent
    assert sent == len(frames)


def test_a_vehicle_that_needs_arming(tmp_path):
    # --crtp-require-arming: no auto-arm (a Crazyflie 2.1 Brushless, a Bolt). Armed is then
    # the vehicle's own bit, the arming request really arms it, and after the
    # high-level land the firmware disarms it itself (Landed, then Reset).
    sitl = CrazyflieSitl("--lockstep", "--seed", "2", "--crtp-require-arming")
    clock = SettableClock()
    link = CrazyflieLink(sitl.uri, limits=LIMITS, clock=clock, rw_cache=str(tmp_path))
    mocap = QualisysSource(sitl.mocap_host, sitl.mocap_port, "cf1", clock=clock)
    run = Flight(link, mocap, clock)
    try:
        assert link.connect(WAIT_S), link.connect_error
        assert mocap.connect(WAIT_S)
        run.fly(lambda t: IDLE, 0.3)
        assert not link.telemetry().armed
        assert run.command(link.start_offboard).result == "DENIED"  # not armed yet
        take_off(run)
        assert (link._tracker.info or 0) & ARMED and not (link._tracker.info or 0) & AUTO_ARM
        assert run.command(link.land, run.hover(0.0)).accepted
        run.until(lambda t: not t.armed, IDLE, 10.0)
        assert run.poses[-1].position_m[2] < 0.05
    finally:
        run.close()
        link.close()
        mocap.close()
        sitl.stop()
