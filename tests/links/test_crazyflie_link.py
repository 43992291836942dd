"""The Crazyflie link's protocol methods against a fake Crazyflie that builds its packets
with cflib's own classes (``tests/links/crazyflie_fake.py``): which packets each method
sends, in which order, what it refuses and how it counts."""

from __future__ import annotations

import concurrent.futures
import math
import struct
import threading
import time

import numpy as np
import pytest

from controllers.flatness import GRAVITY

pytest.importorskip("cflib", reason="the crazyflie backend needs cflib")

from links.clock import SettableClock  # noqa: E402 -- after pytest.importorskip
from links.crazyflie.link import CrazyflieLink  # noqa: E402 -- after pytest.importorskip
from links.crazyflie.telemetry import FLYING  # noqa: E402 -- after pytest.importorskip
from links.crazyflie.thrust import CRAZYFLIE_21  # noqa: E402 -- after pytest.importorskip
from links.mocap.pose import Pose  # noqa: E402 -- after pytest.importorskip
from links.vehicle import LinkError, SetpointLimits, VehicleLink, boundary_counts  # noqa: E402 -- after pytest.importorskip
from tests.links.crazyflie_fake import IDLE_BRUSHED, FakeCrazyflie  # noqa: E402 -- after pytest.importorskip

LIMITS = SetpointLimits(
    thrust_max=15.0, roll_max_rad=math.radians(10), pitch_max_rad=math.radians(10)
)
NOTIFY_STOP = (7, 1, b"\x00\x00\x00\x00\x00")


@pytest.fixture
def fake() -> FakeCrazyflie:
    return FakeCrazyflie()


@pytest.fixture
def link(fake, closing) -> CrazyflieLink:
    made = closing(
        CrazyflieLink(
            "udp://127.0.0.1:19850",
            limits=LIMITS,
            clock=SettableClock(),
            crazyflie_factory=lambda **kw: fake,
            command_timeout_s=0.05,
        )
    )
    assert made.connect(1.0)
    return made


def setpoints(fake: FakeCrazyflie) -> list[tuple[int, int, bytes]]:
    """The commander packets (3:0 legacy, 7:x generic), in order."""
    return [p for p in fake.packets() if p[0] in (3, 7)]


def test_is_a_vehicle_link(link):
    assert isinstance(link, VehicleLink)


def test_connect_configures_the_vehicle_and_starts_the_logs(link, fake):
    assert fake.uri == "udp://127.0.0.1:19850"
    assert fake.param.values["stabilizer.estimator"] == 2
    assert fake.param.values["stabilizer.controller"] == 1
    assert fake.param.values["flightmode.stabModeYaw"] == 1
    assert fake.param.values["locSrv.extQuatStdDev"] == pytest.approx(8e-3)
    assert len(fake.log.configs) == 2
    assert all(c.period_in_ms == 50 for c in fake.log.configs)
    assert fake.packets(3) == []  # no setpoint on connecting


def test_connect_times_out(closing):
    link = closing(
        CrazyflieLink(
            "udp://127.0.0.1:19850",
            limits=LIMITS,
            crazyflie_factory=lambda **kw: FakeCrazyflie(connects=False),
        )
    )
    assert not link.connect(0.1)
    assert "not fully connected" in link.connect_error


def test_connect_fails_without_a_parameter_echo(closing):
    cf = FakeCrazyflie()
    cf.param.echo = False
    link = closing(
        CrazyflieLink(
            "udp://127.0.0.1:19850",
            limits=LIMITS,
            crazyflie_factory=lambda **kw: cf,
            command_timeout_s=0.01,
        )
    )
    assert not link.connect(1.0)
    assert "no echo" in link.connect_error and cf.closed


def test_refuses_a_bad_url_or_a_thrust_max_beyond_the_vehicle():
    with pytest.raises(LinkError, match="cflib URI"):
        CrazyflieLink("udpout:127.0.0.1:14550", limits=LIMITS)
    with pytest.raises(LinkError, match="T_max = 15.154"):
        CrazyflieLink(
            "radio://0/80/2M/E7E7E7E7E7",
            limits=SetpointLimits(2 * GRAVITY, LIMITS.roll_max_rad, LIMITS.pitch_max_rad),
        )


def test_before_offboard_setpoints_fly_nothing(link, fake):
    assert link.send_setpoint(GRAVITY, 0.01, 0.02, 0.0, 0)
    assert setpoints(fake) == [NOTIFY_STOP]
    assert link.telemetry().mode == "CF_IDLE"
    assert link.telemetry().counters.setpoints_sent == 1


def test_offboard_needs_an_armed_vehicle_that_can_fly(link, fake):
    fake.info = IDLE_BRUSHED & ~0x8  # cannot fly
    assert link.start_offboard().result == "DENIED"
    fake.info = IDLE_BRUSHED
    assert link.start_offboard().result == "DENIED"  # auto-armed, but the station never armed


def test_arm_then_offboard_unlocks_thrust_with_one_zero_packet(link, fake):
    assert link.arm().accepted
    assert (9, 1, b"\x01\x01") in fake.packets(9)
    assert link.telemetry().armed is False  # no supervisor.info sample yet
    fake.log.push(100, {"supervisor.info": IDLE_BRUSHED})
    assert link.telemetry().armed
    assert link.start_offboard().accepted
    assert link.telemetry().mode == "OFFBOARD"
    before = len(setpoints(fake))
    assert link.send_setpoint(GRAVITY, math.radians(5), math.radians(10), math.radians(20), 0)
    assert link.send_setpoint(GRAVITY, math.radians(5), math.radians(10), math.radians(20), 0)
    first, second = setpoints(fake)[before:]
    assert first == (3, 0, struct.pack("<fffH", 0.0, -0.0, 0.0, 0))
    assert second == (3, 0, struct.pack("<fffH", 5.0, -10.0, 20.0, CRAZYFLIE_21.command(GRAVITY)))


def test_arm_resets_the_estimator_and_waits_for_it(link, fake):
    pose = Pose(0.0, 1, np.array([0.3, -0.2, 0.05]), np.array([1.0, 0, 0, 0]), True)
    assert link.send_mocap(pose)
    fake.log.push(10, {"stateEstimate.x": 0.0, "stateEstimate.y": 0.0, "stateEstimate.z": 0.0})
    link.estimate_timeout_s = 0.1
    result = link.arm()  # the estimate never comes near the pose
    assert result.result == "ESTIMATOR_NOT_CONVERGED" and not result.accepted
    assert [w for w in fake.param.writes if w[0] == "kalman.resetEstimation"] == [
        ("kalman.resetEstimation", 1),
        ("kalman.resetEstimation", 0),
    ]
    assert not [p for p in fake.packets(9) if p[2][:1] == b"\x01"]  # no arming request
    converged = {"stateEstimate.x": 0.31, "stateEstimate.y": -0.2, "stateEstimate.z": 0.05}
    fake.log.push(20, converged)  # before the reset: not evidence
    assert link.arm().result == "ESTIMATOR_NOT_CONVERGED"
    later = threading.Timer(0.03, fake.log.push, (30, converged))
    later.start()
    assert link.arm().accepted
    later.join()


def test_arm_times_out_without_an_answer(link, fake):
    fake.answers = False
    result = link.arm()
    assert (result.result, result.attempts) == ("TIMEOUT", 3)


def test_extpose_bytes(link, fake):
    q = np.array([0.9, 0.1, -0.2, 0.3])
    q /= np.linalg.norm(q)
    pose = Pose(1.0, 5, np.array([1.0, 2.0, 0.5]), q, True)
    assert link.send_mocap(pose)
    (packet,) = fake.packets(6)
    assert packet[:2] == (6, 1)
    kind, *values = struct.unpack("<Bfffffff", packet[2])
    assert kind == 8
    assert np.allclose(values, [1.0, 2.0, 0.5, q[1], q[2], q[3], q[0]], atol=1e-6)
    nan = Pose(1.1, 6, np.full(3, np.nan), np.full(4, np.nan), False)
    assert not link.send_mocap(nan)
    assert len(fake.packets(6)) == 1


@pytest.mark.bad_setpoints("refusals at the Crazyflie link's boundary")
@pytest.mark.parametrize(
    "setpoint, why",
    [
        ((math.nan, 0.0, 0.0, 0.0, 0), "not finite"),
        ((GRAVITY, math.inf, 0.0, 0.0, 0), "not finite"),
        ((15.01, 0.0, 0.0, 0.0, 0), "outside"),
        ((-0.1, 0.0, 0.0, 0.0, 0), "outside"),
        ((GRAVITY, 0.2, 0.0, 0.0, 0), "outside"),
        ((GRAVITY, 0.0, -0.2, 0.0, 0), "outside"),
        ((GRAVITY, 0.0, 0.0, 0.0, -1), "uint32"),
    ],
)
def test_refused_setpoints_send_nothing_and_are_counted(link, fake, setpoint, why):
    before = boundary_counts()
    assert not link.send_setpoint(*setpoint)
    assert setpoints(fake) == []
    tel = link.telemetry()
    assert tel.counters.setpoints_refused == 1 and tel.counters.setpoints_sent == 0
    assert why in tel.last_refusal
    delta = boundary_counts().since(before)
    assert delta.checked == 1
    assert delta.refused_non_finite + delta.refused_outside_u == (why != "uint32")


def _flying(link, fake):
    assert link.arm().accepted
    fake.log.push(100, {"supervisor.info": IDLE_BRUSHED, "stateEstimate.z": 0.9})
    assert link.start_offboard().accepted
    link.send_setpoint(0.0, 0.0, 0.0, 0.0, 0)
    link.send_setpoint(GRAVITY, 0.0, 0.0, 0.0, 0)
    fake.info = IDLE_BRUSHED | FLYING
    fake.log.push(200, {"supervisor.info": fake.info})


def test_land_hands_over_to_the_high_level_commander(link, fake):
    _flying(link, fake)
    assert link.telemetry().landed_state == "UNDEFINED"
    n = len(fake.packets())
    result = link.land()
    assert result.accepted and result.result == "ACCEPTED"
    after = [p for p in fake.packets()[n:] if p[0] in (3, 7, 8)]
    assert after[0] == NOTIFY_STOP
    assert after[1][:2] == (8, 0)
    cmd, group, height, yaw, use_yaw, duration = struct.unpack("<BBff?f", after[1][2])
    assert (cmd, group, height) == (8, 0, 0.0) and duration == pytest.approx(3.0)
    tel = link.telemetry()
    assert tel.mode == "LAND" and tel.landed_state == "LANDING" and tel.armed
    assert link.send_setpoint(GRAVITY, 0.0, 0.0, 0.0, 0)  # the station's stream flies nothing now
    assert fake.packets()[-1] == NOTIFY_STOP
    fake.info = IDLE_BRUSHED  # down: not flying, the planner finished
    fake.log.push(300, {"supervisor.info": fake.info})
    tel = link.telemetry()
    assert fake.packets(8)[-1] == (8, 0, b"\x03\x00")  # planner stopped: motors off
    assert tel.landed_state == "ON_GROUND" and not tel.armed and tel.mode == "CF_IDLE"


def test_hold_is_a_take_off_to_the_current_height(link, fake):
    _flying(link, fake)
    n = len(fake.packets())
    assert link.hold().accepted
    assert link.telemetry().mode == "HOLD"
    after = [p for p in fake.packets()[n:] if p[0] in (3, 7, 8)]
    assert after[0] == NOTIFY_STOP and after[1][:2] == (8, 0)
    cmd, group, height, yaw, use_current_yaw, duration = struct.unpack("<BBff?f", after[1][2])
    assert (cmd, height, use_current_yaw) == (7, pytest.approx(0.9), True)
    assert duration == pytest.approx(1.0)


def test_hl_commands_unconfirmed_when_the_vehicle_does_not_show_them(link, fake):
    _flying(link, fake)
    fake.answers = False
    assert link.land().result == "UNCONFIRMED"


def test_disarm_is_refused_in_the_air_and_ends_the_stream_on_the_ground(link, fake):
    _flying(link, fake)  # motors running at 0.9 m
    assert link.disarm().result == "DENIED"
    assert link.telemetry().mode == "OFFBOARD"
    fake.log.push(300, {"stateEstimate.z": 0.02})  # on the floor, motors still running
    n = len(fake.packets())
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        disarm = pool.submit(link.disarm)
        deadline = time.monotonic() + 5.0
        while len(fake.packets()) <= n:  # polling the fake's packets from the worker
            assert time.monotonic() < deadline
            time.sleep(0.005)
        assert fake.packets()[n] == NOTIFY_STOP and link.telemetry().mode == "CF_IDLE"
        # No arming request while the firmware says flying: in its Flying state a
        # disarm locks the vehicle. The motors ran < 2 s ago: the bit still says armed.
        time.sleep(0.05)
        assert len(fake.packets()) == n + 1 and not disarm.done()
        assert link.telemetry().armed
        fake.info = IDLE_BRUSHED  # 2 s later: no motor above idle, state Landed
        fake.log.push(400, {"supervisor.info": fake.info})
        assert disarm.result(5.0).accepted
    assert fake.packets()[n + 1] == (9, 1, b"\x01\x00")
    assert not link.telemetry().armed


def test_disarm_is_refused_when_the_motors_never_stop(link, fake):
    _flying(link, fake)
    fake.log.push(300, {"stateEstimate.z": 0.02})
    link.motors_idle_timeout_s = 0.05
    link.clock.set(1.0)
    n = len(fake.packets())
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        disarm = pool.submit(link.disarm)
        deadline = time.monotonic() + 5.0
        while len(fake.packets()) <= n:  # polling the fake's packets from the worker
            assert time.monotonic() < deadline
            time.sleep(0.005)
        link.clock.set(2.0)  # the station's clock moves on, the bit stays set
        assert disarm.result(5.0).result == "DENIED"
    assert fake.packets()[n:] == [NOTIFY_STOP]  # no arming request was sent


def test_kill_is_the_emergency_stop(link, fake):
    _flying(link, fake)
    result = link.kill()
    assert result.accepted
    assert (9, 1, b"\x03") in fake.packets(9)
    fake.log.push(300, {"supervisor.info": fake.info})
    tel = link.telemetry()
    assert tel.mode == "CF_LOCKED" and not tel.armed


def test_close_ends_with_notify_stop_and_no_zero_setpoint(fake, closing):
    link = CrazyflieLink(
        "udp://127.0.0.1:19850",
        limits=LIMITS,
        crazyflie_factory=lambda **kw: fake,
        command_timeout_s=0.05,
        rw_cache="",
    )
    assert link.connect(1.0)
    _flying(link, fake)
    link.close()
    assert setpoints(fake)[-1] == NOTIFY_STOP
    assert fake.driver.closed and fake.closed
    assert not link.telemetry().connected
    link.close()  # idempotent
    assert not link.send_setpoint(GRAVITY, 0.0, 0.0, 0.0, 0)


def test_link_age_counts_every_packet(link, fake):
    clock = link.clock
    assert link.telemetry().link_age_s is None
    fake.deliver(15, 0, b"\x00")  # a ping's echo
    clock.set(0.4)
    tel = link.telemetry()
    assert tel.link_age_s == pytest.approx(0.4) and tel.connected
    assert tel.counters.messages_received == 1
    clock.set(2.0)
    assert not link.telemetry().connected


def test_commands_before_connect_are_not_connected():
    link = CrazyflieLink("udp://127.0.0.1:19850", limits=LIMITS, rw_cache="")
    for command in (link.arm, link.disarm, link.kill, link.start_offboard, link.hold, link.land):
        assert command().result == "NOT_CONNECTED"
