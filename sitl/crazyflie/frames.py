"""The Crazyflie's frames and the plant's, converted in one place.

The Crazyflie's world and body frames are right-handed x forward, y left, z up
(bitcraze/crazyflie-firmware ``docs/functional-areas/lighthouse/
terminology_definitions.md``); the plant is NED/FRD (:mod:`sitl.dynamics`). One maps to
the other by a rotation of pi about x: ``(x, y, z) -> (x, -y, -z)``, a quaternion
``(w, x, y, z) -> (w, x, -y, -z)``.

Euler angles on the wire and in the logs are degrees in the firmware's "legacy"
convention (``stateEstimate.pitch``: "legacy CF2 body coordinate system, where pitch
is inverted"; ``kalman_core.c`` ``.pitch = -pitch``): roll > 0 right wing down, pitch >
0 nose *up*, yaw > 0 counter-clockwise seen from above. So roll and pitch are those of
FRD and yaw is minus the NED yaw.
"""

from __future__ import annotations

import math

from sitl import quaternion as quat

Vector3 = tuple[float, float, float]


def flu_from_ned(v: Vector3) -> Vector3:
    """A NED vector in the Crazyflie's z-up world frame (and back: the map is its inverse)."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


ned_from_flu = flu_from_ned


def quaternion_flu(q_ned_frd: quat.Quaternion) -> quat.Quaternion:
    """``(w, x, y, z)`` of the body in the z-up world, from the plant's NED/FRD one."""
    return (q_ned_frd[0], q_ned_frd[1], -q_ned_frd[2], -q_ned_frd[3])


def quaternion_ned(q_flu: quat.Quaternion) -> quat.Quaternion:
    """The inverse of :func:`quaternion_flu`."""
    return quaternion_flu(q_flu)


def legacy_euler_deg(q_ned_frd: quat.Quaternion) -> Vector3:
    """``(roll, pitch, yaw)`` in degrees as ``stateEstimate.roll/pitch/yaw`` reports them."""
    roll, pitch, yaw = quat.to_euler(q_ned_frd)
    return (math.degrees(roll), math.degrees(pitch), -math.degrees(yaw))


def q_ned_from_legacy_deg(roll_deg: float, pitch_deg: float, yaw_deg: float) -> quat.Quaternion:
    """The NED/FRD attitude of firmware-convention angles (degrees, yaw counter-clockwise)."""
    return quat.from_euler(math.radians(roll_deg), math.radians(pitch_deg), -math.radians(yaw_deg))
