"""Unit quaternions as plain ``(w, x, y, z)`` float tuples (Hamilton convention).

A quaternion ``q`` here always means the attitude of a body frame ``B`` in a world
frame ``W``: ``v_W = q * v_B * conj(q)``, so :func:`to_matrix` gives ``R_W_B`` (its
columns are the body axes expressed in the world frame). With ``W`` = LOCAL_NED and
``B`` = BODY_FRD this is exactly MAVLink's "rotation from LOCAL_NED to BODY_FRD"
(``SET_ATTITUDE_TARGET.q``, ``ATTITUDE_QUATERNION``).

Euler angles are ZYX (yaw about z, then pitch about the new y, then roll about the
new x), the aerospace convention PX4 uses for ``ATTITUDE``.

Plain floats and :mod:`math` rather than numpy: the plant calls these thousands of
times per simulated second on 3- and 4-vectors, where numpy's per-call overhead
dominates.
"""

from __future__ import annotations

import math

Quaternion = tuple[float, float, float, float]
Vector3 = tuple[float, float, float]
Matrix3 = tuple[Vector3, Vector3, Vector3]

IDENTITY: Quaternion = (1.0, 0.0, 0.0, 0.0)


def multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """The Hamilton product ``a * b``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def conjugate(q: Quaternion) -> Quaternion:
    """The inverse of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def normalize(q: Quaternion) -> Quaternion:
    """``q / |q|``; raises ``ValueError`` naming ``q`` when it is zero or not finite."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not (n > 1e-12 and math.isfinite(n)):
        raise ValueError(f"quaternion {q!r} cannot be normalised")
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def to_matrix(q: Quaternion) -> Matrix3:
    """The rotation matrix ``R_W_B`` of a unit quaternion, as three row tuples."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def rotate(q: Quaternion, v: Vector3) -> Vector3:
    """``R_W_B v``: a body-frame vector expressed in the world frame."""
    r = to_matrix(q)
    return (
        r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
        r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
        r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
    )


def from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quaternion:
    """The quaternion of ZYX Euler angles (yaw, then pitch, then roll)."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def to_euler(q: Quaternion) -> Vector3:
    """ZYX Euler angles ``(roll, pitch, yaw)`` in radians of a unit quaternion."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return (roll, pitch, yaw)


def from_rotation_vector(v: Vector3) -> Quaternion:
    """``exp(v / 2)``: the rotation by ``|v|`` radians about ``v / |v|``."""
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if angle < 1e-12:
        return (1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2])
    s = math.sin(angle / 2) / angle
    return (math.cos(angle / 2), v[0] * s, v[1] * s, v[2] * s)


def to_rotation_vector(q: Quaternion) -> Vector3:
    """The rotation vector (axis times angle, angle in [0, pi]) of a unit quaternion."""
    w, x, y, z = q
    if w < 0.0:  # the shorter way round
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(s, w) / s
    return (x * k, y * k, z * k)
