"""The vehicle's own simple controllers, used when the ground station is not in charge.

A PX4 multicopter that has no position estimate (ours receives no mocap from the
station) can still hold its altitude from the barometer and accelerometer and keep
itself level. That is what these do: level attitude at the held heading, and a
vertical loop on the true altitude and climb rate (standing in for baro + IMU).
Horizontally the vehicle drifts with whatever velocity and wind it has (drag slows
it down), exactly like PX4's altitude mode with centred sticks.

The vehicle knows only its *nominal* hover thrust (``g / thrust_max``), not the
profile's ``thrust_gain``: a mass mismatch shows as a small altitude offset in hold.
"""

from __future__ import annotations

import math

from sitl import quaternion as quat
from sitl.dynamics import AttitudeTarget, PlantState

ALTITUDE_GAIN_PER_S2 = 4.0
"""1/s^2: vertical position gain of the hold loop (about 0.5 Hz closed loop) [assumed]."""

CLIMB_RATE_GAIN_PER_S = 3.0
"""1/s: vertical velocity gain of the hold and land loops [assumed]."""


def heading_rad(q_ned_frd: quat.Quaternion) -> float:
    """The yaw (ZYX) of an attitude, rad."""
    return quat.to_euler(q_ned_frd)[2]


def _level_target(yaw_rad: float, down_accel: float, g: float, thrust_max: float) -> AttitudeTarget:
    thrust = (g - down_accel) / thrust_max
    return AttitudeTarget(quat.from_euler(0.0, 0.0, yaw_rad), min(1.0, max(0.0, thrust)))


def hold_target(
    state: PlantState, hold_z_ned: float, yaw_rad: float, g: float, thrust_max: float
) -> AttitudeTarget:
    """Level attitude at ``yaw_rad``, thrust that holds the altitude ``hold_z_ned`` (m)."""
    z, vz = float(state.position_ned[2]), float(state.velocity_ned[2])
    down_accel = ALTITUDE_GAIN_PER_S2 * (hold_z_ned - z) - CLIMB_RATE_GAIN_PER_S * vz
    return _level_target(yaw_rad, down_accel, g, thrust_max)


def descend_target(
    state: PlantState, descent_rate_m_s: float, yaw_rad: float, g: float, thrust_max: float
) -> AttitudeTarget:
    """Level attitude at ``yaw_rad``, thrust that sinks at ``descent_rate_m_s`` (m/s, > 0)."""
    vz = float(state.velocity_ned[2])
    down_accel = CLIMB_RATE_GAIN_PER_S * (descent_rate_m_s - vz)
    return _level_target(yaw_rad, down_accel, g, thrust_max)


def idle_target(yaw_rad: float) -> AttitudeTarget:
    """Motors at zero thrust, level at ``yaw_rad`` (disarmed, or landed)."""
    return AttitudeTarget(quat.from_euler(0.0, 0.0, yaw_rad), 0.0)


def integrate_body_rates(
    q_ned_frd: quat.Quaternion, body_rates_rad_s: tuple[float, float, float], dt_s: float
) -> quat.Quaternion:
    """The attitude reached by turning at constant FRD body rates for ``dt_s`` seconds."""
    step = (body_rates_rad_s[0] * dt_s, body_rates_rad_s[1] * dt_s, body_rates_rad_s[2] * dt_s)
    if not all(math.isfinite(c) for c in step):
        raise ValueError(f"body rates {body_rates_rad_s!r} are not finite")
    return quat.normalize(quat.multiply(q_ned_frd, quat.from_rotation_vector(step)))
