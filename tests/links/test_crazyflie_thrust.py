"""The Crazyflie thrust model: command <-> mass-normalised thrust, T_max, the profiles."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controllers.flatness import GRAVITY
from links.crazyflie.thrust import (
    BITCRAZE_PWM_THRUST_G,
    CRAZYFLIE_21,
    CRAZYFLIE_21_FW_2025_02,
    GRAM_FORCE_N,
    PROFILES,
    RPYT_MAX_THRUST,
    ThrustError,
    ThrustModel,
)


def test_crazyflie_21_constants_are_the_firmwares():
    # platform_defaults_cf2.h: CF_MASS 0.029 kg, THRUST_MAX 0.12 N per motor
    assert CRAZYFLIE_21.mass_kg == 0.029
    assert CRAZYFLIE_21.force_per_count_n == pytest.approx(4 * 0.12 / 65535)
    # 7.32e-6 N per count; 60000 -> 0.44 N (44.8 g)
    assert CRAZYFLIE_21.force_per_count_n == pytest.approx(7.324e-6, rel=1e-3)
    assert CRAZYFLIE_21.force_n(60000) / GRAM_FORCE_N == pytest.approx(44.8, abs=0.05)


def test_t_max_is_the_force_at_the_rpyt_cap():
    m = CRAZYFLIE_21
    assert m.thrust_max_m_s2 == pytest.approx(4 * 0.12 * 60000 / 65535 / 0.029)
    assert m.thrust_max_m_s2 == pytest.approx(15.154, abs=1e-3)
    assert m.command(m.thrust_max_m_s2) == RPYT_MAX_THRUST
    # nothing beyond it: the cap of crtp_commander_rpyt.c
    assert m.thrust_m_s2(65535) == m.thrust_max_m_s2


def test_hover_command_matches_the_firmware_figure():
    # about 38 800 at 29 g (2.1+ propellers, firmware >= 2026.04)
    assert CRAZYFLIE_21.hover_command == pytest.approx(38800, abs=100)
    assert CRAZYFLIE_21.thrust_m_s2(CRAZYFLIE_21.hover_command) == pytest.approx(GRAVITY, abs=3e-4)


@pytest.mark.parametrize("model", list(PROFILES.values()), ids=list(PROFILES))
def test_round_trip_within_one_count(model: ThrustModel):
    lo = max(model.thrust_min_m_s2, model.thrust_m_s2(1000))
    for i in range(2001):
        t = lo + (model.thrust_max_m_s2 - lo) * i / 2000
        c = model.command(t)
        assert abs(model.thrust_m_s2(c) - t) <= model.thrust_per_count_m_s2 / 2 + 1e-12
        assert abs(model.command(model.thrust_m_s2(c)) - c) <= 1


@given(st.floats(0.0, CRAZYFLIE_21.thrust_max_m_s2), st.floats(0.0, CRAZYFLIE_21.thrust_max_m_s2))
def test_command_is_monotone(a: float, b: float):
    lo, hi = sorted((a, b))
    assert CRAZYFLIE_21.command(lo) <= CRAZYFLIE_21.command(hi)


def test_force_is_monotone_over_every_command():
    forces = [CRAZYFLIE_21.force_n(c) for c in range(0, 65536, 7)]
    assert all(a <= b for a, b in zip(forces, forces[1:], strict=False))


def test_zero_is_exactly_zero_and_the_dead_zone_is_off():
    assert CRAZYFLIE_21.command(0.0) == 0  # the thrust lock opens on exactly 0
    # motorsCompensateBatteryVoltage: below THRUST_MIN per motor the motor is off
    assert CRAZYFLIE_21.thrust_m_s2(6999) == 0.0
    assert CRAZYFLIE_21.thrust_m_s2(7001) > 0.0
    assert CRAZYFLIE_21.thrust_m_s2(999) == 0.0


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, CRAZYFLIE_21.thrust_max_m_s2 + 0.01])
def test_out_of_range_thrust_raises(bad: float):
    with pytest.raises(ThrustError):
        CRAZYFLIE_21.command(bad)


def test_old_firmware_profile_is_the_papers_two_g():
    # motors.c <= 2025.02: t = c / 65536 * 60 g; CF_MASS 0.027 kg
    assert CRAZYFLIE_21_FW_2025_02.thrust_max_m_s2 == pytest.approx(
        60000 / 65536 * 60 * GRAM_FORCE_N / 0.027
    )
    assert CRAZYFLIE_21_FW_2025_02.thrust_max_m_s2 >= 2 * GRAVITY


def test_bitcraze_measurements_cover_t_max():
    # Bitcraze measured 57.9 g at 93.75 % PWM on a 3.3-4.0 V supply: the profile's
    # 44.8 g at the cap asks no more than the motors gave.
    _, grams = BITCRAZE_PWM_THRUST_G[-1]
    assert CRAZYFLIE_21.force_n(RPYT_MAX_THRUST) < grams * GRAM_FORCE_N
    table = [g for _, g in BITCRAZE_PWM_THRUST_G]
    assert table == sorted(table)


def test_motor_voltage_for_full_force_is_about_3_1_v():
    v = CRAZYFLIE_21.motor_voltage_v(0.12)
    assert v == pytest.approx(3.08, abs=0.01)
    a0, a1, a2, a3 = CRAZYFLIE_21.vmotor_to_thrust
    assert a0 + a1 * v + a2 * v**2 + a3 * v**3 == pytest.approx(0.12, abs=1e-9)
    assert CRAZYFLIE_21_FW_2025_02.motor_voltage_v(0.1) is None
