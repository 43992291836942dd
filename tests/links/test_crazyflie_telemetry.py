"""Log-block data to the station's Telemetry: armed, mode, landed state, attitude, battery."""

from __future__ import annotations

import math

import pytest

from links.clock import SettableClock
from links.crazyflie.telemetry import (
    ARMED,
    AUTO_ARM,
    CAN_ARM,
    CAN_FLY,
    CRASHED,
    FLYING,
    HL_ACTIVE,
    LOCKED,
    TUMBLED,
    Control,
    CrazyflieTelemetry,
    Sample,
    armed_from,
    landed_state_from,
    mode_from,
)
from links.vehicle import LinkCounts

BRUSHED_IDLE = CAN_ARM | ARMED | AUTO_ARM | CAN_FLY


def test_armed_on_an_auto_arming_vehicle_is_the_stations_intent():
    assert not armed_from(None, True)
    assert not armed_from(BRUSHED_IDLE, False)  # it armed itself: not "armed" for us
    assert armed_from(BRUSHED_IDLE, True)
    assert armed_from(BRUSHED_IDLE | FLYING, False)  # a flying vehicle is armed
    assert not armed_from(BRUSHED_IDLE & ~ARMED, True)


def test_armed_on_a_vehicle_that_needs_arming_is_its_bit():
    assert armed_from(CAN_FLY | ARMED, False)
    assert not armed_from(CAN_ARM, True)


@pytest.mark.parametrize(
    "info, control, mode",
    [
        (BRUSHED_IDLE | LOCKED | FLYING, Control.STREAM, "CF_LOCKED"),
        (CRASHED, Control.STREAM, "CF_CRASHED"),
        (TUMBLED, Control.IDLE, "CF_TUMBLED"),
        (BRUSHED_IDLE | FLYING | HL_ACTIVE, Control.LAND, "LAND"),
        (BRUSHED_IDLE | FLYING | HL_ACTIVE, Control.HOLD, "HOLD"),
        (BRUSHED_IDLE | FLYING, Control.STREAM, "OFFBOARD"),
        (BRUSHED_IDLE | FLYING | HL_ACTIVE, Control.IDLE, "CF_HL"),
        (BRUSHED_IDLE, Control.IDLE, "CF_IDLE"),
        (None, Control.IDLE, "CF_IDLE"),
    ],
)
def test_mode(info, control, mode):
    assert mode_from(info, control) == mode


def test_landed_state():
    assert landed_state_from(None, Control.IDLE) == "UNDEFINED"
    assert landed_state_from(BRUSHED_IDLE, Control.STREAM) == "ON_GROUND"
    # motors running: in the air or held on the floor, the firmware cannot tell
    assert landed_state_from(BRUSHED_IDLE | FLYING, Control.STREAM) == "UNDEFINED"
    assert landed_state_from(BRUSHED_IDLE | FLYING, Control.LAND) == "LANDING"


def test_snapshot_from_samples():
    clock = SettableClock(10.0)
    t = CrazyflieTelemetry(clock, link_timeout_s=1.0)
    assert t.snapshot(Control.IDLE, False, LinkCounts(), None).link_age_s is None
    t.on_packet()
    # yaw 90 deg, pitch 0.1 rad nose down (ours), as the estimator's quaternion
    yaw, pitch = math.pi / 2, 0.1
    qw = math.cos(yaw / 2) * math.cos(pitch / 2)
    qx = -math.sin(yaw / 2) * math.sin(pitch / 2)
    qy = math.cos(yaw / 2) * math.sin(pitch / 2)
    qz = math.sin(yaw / 2) * math.cos(pitch / 2)
    t.on_sample(
        Sample(
            1234,
            {
                "stateEstimate.x": 1.0,
                "stateEstimate.y": -2.0,
                "stateEstimate.z": 0.5,
                "stateEstimate.vx": 0.1,
                "stateEstimate.vy": 0.0,
                "stateEstimate.vz": -0.2,
            },
        )
    )
    t.on_sample(
        Sample(
            1250,
            {
                "stateEstimate.qw": qw,
                "stateEstimate.qx": qx,
                "stateEstimate.qy": qy,
                "stateEstimate.qz": qz,
                "supervisor.info": BRUSHED_IDLE | FLYING,
                "pm.vbat": 3.9,
                "pm.state": 0,
                "pm.batteryLevel": 80,
            },
        )
    )
    clock.set(10.25)
    tel = t.snapshot(Control.STREAM, True, LinkCounts(0, None, 5, 1, 3), "why")
    assert tel.connected and tel.link_age_s == pytest.approx(0.25)
    assert tel.heartbeat_age_s == pytest.approx(0.25)
    assert tel.position_m == (1.0, -2.0, 0.5) and tel.velocity_m_s == (0.1, 0.0, -0.2)
    assert tel.position_time_ms == 1234 and tel.attitude_time_ms == 1250
    assert tel.vehicle_time_boot_ms == 1250
    roll, p, y = tel.attitude_rad
    assert (roll, p, y) == pytest.approx((0.0, pitch, yaw), abs=1e-9)
    assert tel.battery.voltage_v == 3.9 and tel.battery.remaining == pytest.approx(0.8)
    assert tel.armed and tel.mode == "OFFBOARD" and tel.landed_state == "UNDEFINED"
    assert tel.counters == LinkCounts(1, None, 5, 1, 3)
    assert tel.last_refusal == "why" and t.power_state == 0
    clock.set(11.5)
    assert not t.snapshot(Control.STREAM, True, LinkCounts(), None).connected


def test_non_finite_samples_are_ignored():
    t = CrazyflieTelemetry(SettableClock(), 1.0)
    t.on_sample(Sample(1, {"pm.vbat": 3.7}))
    t.on_sample(Sample(2, {"pm.vbat": math.nan}))
    assert t.value("pm.vbat") == 3.7 and t.invalid == 1
    tel = t.snapshot(Control.IDLE, False, LinkCounts(), None)
    assert tel.battery.voltage_v == 3.7 and tel.battery.remaining is None
    assert tel.attitude_rad is None


def test_console_lines_are_status_texts():
    t = CrazyflieTelemetry(SettableClock(), 1.0)
    t.on_console("SYS: Crazyflie 2.1 is up\nSUP: Locked, reb")
    t.on_console("oot required\n")
    tel = t.snapshot(Control.IDLE, False, LinkCounts(), None)
    assert tel.status_texts == (
        (6, "SYS: Crazyflie 2.1 is up"),
        (6, "SUP: Locked, reboot required"),
    )
    assert tel.status_text_count == 2
