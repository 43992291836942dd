"""The simulated firmware's position and velocity controller (for the high-level commander
and the position, velocity, z-distance and hover setpoints).

Not the firmware's cascaded PID (``position_controller_pid.c``): a simple PD law of our
own that produces what the firmware's produces, an attitude and a 16-bit thrust, so the
plant sees the same kind of command as from a station. Per world axis (z up)::

    a = a_ref + kp (p_ref - p) + kd (v_ref - v)   position mode (a_ref, v_ref: feed-forward)
    a = kv (v_ref - v)                        velocity mode

then the tilt that points the thrust along ``(a_x, a_y, g + a_z)`` in the heading frame,
limited to 20 degrees (the firmware's ``rpLimit``), and the thrust that gives the
vertical part, through the vehicle's own thrust model (it knows its mass).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.crazyflie.setpoints import Mode, Setpoint
from sitl.crazyflie.thrust_model import ThrustModel

KP_XY, KD_XY, KV_XY = 6.0, 4.5, 3.0  # 1/s^2, 1/s, 1/s [assumed: about 0.4 Hz, damped]
KP_Z, KD_Z, KV_Z = 10.0, 6.0, 4.0  # 1/s^2, 1/s, 1/s [assumed: about 0.5 Hz, damped]
TILT_LIMIT_DEG = 20.0  # the firmware's rpLimit
CLIMB_ACCEL_LIMIT = 6.0  # m/s^2, |a_z| at most [assumed]


@dataclass(frozen=True)
class Estimate:
    """The on-board state estimate in the z-up world (m, m/s, degrees yaw)."""

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    yaw_deg: float


@dataclass(frozen=True)
class AttitudeCommand:
    """Firmware-convention roll, pitch (legacy, > 0 nose up) in degrees and the thrust."""

    roll_deg: float
    pitch_deg: float
    thrust: float


def _axis(
    mode: Mode,
    ref: tuple[float, float, float],
    p: float,
    v: float,
    gains: tuple[float, float, float],
) -> float:
    """One axis' acceleration: ``ref`` = (position, velocity, acceleration) wanted."""
    kp, kd, kv = gains
    if mode == Mode.ABS:
        return ref[2] + kp * (ref[0] - p) + kd * (ref[1] - v)
    if mode == Mode.VELOCITY:
        return kv * (ref[1] - v)
    return 0.0


def control(sp: Setpoint, est: Estimate, model: ThrustModel, g: float) -> AttitudeCommand:
    """The attitude and thrust that fly ``sp``'s enabled position/velocity axes."""
    yaw = math.radians(est.yaw_deg)
    vx, vy, vz = sp.velocity
    if sp.velocity_body:  # hover: body-frame velocities, turned into the world
        vx, vy = vx * math.cos(yaw) - vy * math.sin(yaw), vx * math.sin(yaw) + vy * math.cos(yaw)
    p, v = est.position, est.velocity
    acc, xy, z = sp.acceleration, (KP_XY, KD_XY, KV_XY), (KP_Z, KD_Z, KV_Z)
    ax = _axis(sp.mode_x, (sp.position[0], vx, acc[0]), p[0], v[0], xy)
    ay = _axis(sp.mode_y, (sp.position[1], vy, acc[1]), p[1], v[1], xy)
    az = _axis(sp.mode_z, (sp.position[2], vz, acc[2]), p[2], v[2], z)
    az = max(-CLIMB_ACCEL_LIMIT, min(CLIMB_ACCEL_LIMIT, az))
    forward = math.cos(yaw) * ax + math.sin(yaw) * ay
    left = -math.sin(yaw) * ax + math.cos(yaw) * ay
    limit = math.radians(TILT_LIMIT_DEG)
    nose_down = max(-limit, min(limit, math.atan2(forward, g + az)))
    roll = max(-limit, min(limit, math.atan2(-left, g + az)))
    roll_deg, pitch_deg = (
        (sp.roll, sp.pitch)
        if sp.mode_x == Mode.DISABLE
        else (math.degrees(roll), -math.degrees(nose_down))
    )
    if sp.mode_z == Mode.DISABLE:
        return AttitudeCommand(roll_deg, pitch_deg, sp.thrust)
    tilt = math.cos(math.radians(roll_deg)) * math.cos(math.radians(pitch_deg))
    return AttitudeCommand(roll_deg, pitch_deg, float(model.command_for((g + az) / tilt)))
