"""The commander as a pure class, driven by a fake clock (PX4's failsafe_test style)."""

from __future__ import annotations

import numpy as np

from sitl.dynamics import PlantState
from sitl.px4_modes import HOLD, LAND, OFFBOARD, Commander, CommanderParams, MavResult, Setpoint

LEVEL = (1.0, 0.0, 0.0, 0.0)


def _state(t: float, z: float = -1.0) -> PlantState:
    return PlantState(t, np.array([0.0, 0.0, z]), np.zeros(3), LEVEL, on_ground=z >= 0.0)


def _airborne_offboard(c: Commander) -> float:
    ground = _state(0.0, 0.0)
    assert c.on_command(0.0, 400, (1, 0, 0, 0, 0, 0, 0), ground) == MavResult.ACCEPTED
    c.on_setpoint(0.0, Setpoint(LEVEL, None, 0.6))
    assert c.on_command(0.0, 176, (129, 6, 0, 0, 0, 0, 0), ground) == MavResult.ACCEPTED
    t = 0.0
    for _ in range(50):  # 20 Hz stream while flying
        t += 0.05
        c.on_setpoint(t, Setpoint(LEVEL, None, 0.6))
        assert c.update(t, _state(t)).thrust == 0.6
    return t


def test_offboard_loss_holds_then_lands_at_the_configured_times():
    c = Commander(CommanderParams(offboard_loss_timeout_s=1.0, failsafe_hold_s=2.0))
    t_last = _airborne_offboard(c)
    t = t_last
    while c.mode == OFFBOARD:
        t += 0.01
        c.update(t, _state(t))
    assert c.mode == HOLD and abs(t - t_last - 1.0) <= 0.011
    t_hold = t
    while c.mode == HOLD:
        t += 0.01
        target = c.update(t, _state(t))
        if c.mode == HOLD:  # level, hover thrust at the held altitude
            assert target.thrust == 0.5 and target.q_ned_frd == LEVEL
    assert c.mode == LAND and abs(t - t_hold - 2.0) <= 0.011
    texts = [text for _, text in c.drain_events()]
    assert "Failsafe: offboard signal lost, holding level" in texts
    assert "Failsafe: landing" in texts


def test_landing_ends_in_disarm_after_com_disarm_land():
    c = Commander(CommanderParams(disarm_land_s=2.0))
    t = _airborne_offboard(c)
    assert c.on_command(t, 21, (0,) * 7, _state(t)) == MavResult.ACCEPTED and c.mode == LAND
    assert c.update(t, _state(t)).thrust < 0.5  # sinking
    t_touch = t + 0.1
    t = t_touch
    while c.armed:
        c.update(t, _state(t, 0.0))
        t += 0.01
    assert abs(t - 0.01 - t_touch - 2.0) <= 0.011


def test_kill_and_disarm_rules():
    c = Commander()
    t = _airborne_offboard(c)
    assert c.on_command(t, 400, (0, 0, 0, 0, 0, 0, 0), _state(t)) == MavResult.DENIED
    assert c.armed
    assert c.on_command(t, 400, (0, 21196, 0, 0, 0, 0, 0), _state(t)) == MavResult.ACCEPTED
    assert not c.armed and c.update(t, _state(t)).thrust == 0.0
    assert c.on_command(t, 400, (1, 0, 0, 0, 0, 0, 0), _state(t)) == MavResult.DENIED  # in air


def test_nan_params_and_unknown_modes():
    c = Commander()
    ground = _state(0.0, 0.0)
    nan = float("nan")
    assert c.on_command(0.0, 400, (1, nan, nan, nan, nan, nan, nan), ground) == MavResult.ACCEPTED
    assert c.on_command(0.0, 176, (1, 5, 0, 0, 0, 0, 0), ground) == MavResult.DENIED  # ACRO
    assert c.on_command(0.0, 999, (0,) * 7, ground) is None


def test_preflight_disarm_when_never_taking_off():
    c = Commander(CommanderParams(disarm_preflight_s=10.0))
    ground = _state(0.0, 0.0)
    c.on_command(0.0, 400, (1, 0, 0, 0, 0, 0, 0), ground)
    c.update(9.99, _state(9.99, 0.0))
    assert c.armed
    c.update(10.0, _state(10.0, 0.0))
    assert not c.armed
