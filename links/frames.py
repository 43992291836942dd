r"""The one place the station converts between its frames and MAVLink's.

``docs/architecture.md`` (Conventions) states the frames.

Ours (the paper's and the mocap's): world FLU, z up, x forward, y left; body FLU;
Euler angles ZYX :math:`(\phi, \theta, \psi)` with
:math:`R = R_z(\psi) R_y(\theta) R_x(\phi)` mapping body to world, under which
``eq:drone_dyna`` holds. MAVLink's: world LOCAL_NED, body FRD, the same ZYX convention.

The two are related by the rotation of :math:`\pi` about x, :math:`M =
\mathrm{diag}(1, -1, -1)`, applied to both frames:

.. math::
    p_\mathrm{NED} = M p,\qquad v_\mathrm{FRD} = M v_\mathrm{FLU},\qquad
    R_\mathrm{NED} = M R M,

and since :math:`M R_z(\psi) M = R_z(-\psi)`, :math:`M R_y(\theta) M = R_y(-\theta)`,
:math:`M R_x(\phi) M = R_x(\phi)`: roll is unchanged, pitch and yaw change sign.
Every map here is its own inverse on vectors and angles (:math:`M^2 = I`).

Quaternions are ``(w, x, y, z)``, Hamilton, unit. ``q_ned_frd`` is MAVLink's
``SET_ATTITUDE_TARGET.q``, "the rotation from LOCAL_NED to BODY_FRD": the attitude of
the FRD body in NED, whose matrix :math:`R(q)` maps body FRD coordinates to NED
(equivalently, :math:`R(q)^\top` maps NED coordinates to FRD).

Thrust: ours is the mass-normalised :math:`T` (m/s^2); MAVLink's field is
``thrust_norm = T / T_max`` in ``[0, 1]`` with the vehicle's :math:`T_{max}`
(default 2 g, so 0.5 hovers).

Pure numpy; every function takes arrays with the documented trailing shape and
broadcasts over leading axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

GRAVITY = 9.81
"""m/s^2, the value of the paper's Table I (the station's ``controllers.flatness.GRAVITY``)."""

DEFAULT_THRUST_MAX = 2.0 * GRAVITY
"""m/s^2: the vehicle's ``T_max`` when none is configured (2 g: normalised 0.5 hovers)."""

THRUST_NORM_TOL = 1e-9
"""How far outside ``[0, 1]`` a normalised thrust may lie from rounding before it is an error."""

GIMBAL_LOCK_TOL = 1e-9
"""``cos(pitch)`` below which :func:`euler_from_quaternion` treats the attitude as locked."""

_FLIP = np.array([1.0, -1.0, -1.0])


class FrameError(ValueError):
    """A value that cannot be converted (not finite, thrust out of range); it names the value."""


@dataclass(frozen=True)
class MavlinkAttitudeTarget:
    """The attitude and thrust fields of ``SET_ATTITUDE_TARGET``.

    Attributes
    ----------
    q_ned_frd
        ``(4,)`` unit quaternion ``(w, x, y, z)``, BODY_FRD attitude in LOCAL_NED.
    thrust_norm
        Collective thrust ``T / T_max`` in ``[0, 1]``.
    """

    q_ned_frd: NDArray[np.float64]
    thrust_norm: float


# ----- vectors ---------------------------------------------------------------------------------


def world_flu_to_ned(vector: ArrayLike) -> NDArray[np.float64]:
    """``(..., 3)`` world vector (position, velocity, acceleration) from z-up FLU to NED."""
    return _flip(vector)


def world_ned_to_flu(vector: ArrayLike) -> NDArray[np.float64]:
    """``(..., 3)`` world vector from NED to z-up FLU (the inverse of :func:`world_flu_to_ned`)."""
    return _flip(vector)


def flip_floats(x: float, y: float, z: float, what: str) -> tuple[float, float, float]:
    """The flip every conversion here between NED/FRD and FLU is (:func:`world_ned_to_flu`,
    :func:`euler_ned_to_flu`, ...) on one vector given as three floats, as floats: bit
    for bit the array's result, without numpy's cost per call (the MAVLink receive
    thread converts two vectors per message at 50 Hz each). ``what`` names the vector
    in the :class:`FrameError` a value that is not finite raises."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise FrameError(f"{what} {[x, y, z]!r} is not finite")
    return (float(x), -float(y), -float(z))


def body_flu_to_frd(vector: ArrayLike) -> NDArray[np.float64]:
    """``(..., 3)`` body vector from FLU to FRD."""
    return _flip(vector)


def body_frd_to_flu(vector: ArrayLike) -> NDArray[np.float64]:
    """``(..., 3)`` body vector from FRD to FLU."""
    return _flip(vector)


# ----- Euler angles ----------------------------------------------------------------------------


def euler_flu_to_ned(euler_rad: ArrayLike) -> NDArray[np.float64]:
    """``(..., 3)`` ZYX ``(roll, pitch, yaw)`` from FLU/FLU to NED/FRD: pitch, yaw change sign."""
    return _flip(euler_rad)


def euler_ned_to_flu(euler_rad: ArrayLike) -> NDArray[np.float64]:
    """``(..., 3)`` ZYX ``(roll, pitch, yaw)`` from NED/FRD to FLU/FLU."""
    return _flip(euler_rad)


# ----- quaternions -----------------------------------------------------------------------------


def quaternion_from_euler(euler_rad: ArrayLike) -> NDArray[np.float64]:
    r"""``(..., 4)`` quaternion ``(w, x, y, z)`` of ZYX ``(roll, pitch, yaw)`` (``(..., 3)``).

    :math:`q = q_z(\psi)\, q_y(\theta)\, q_x(\phi)`, so that :math:`R(q) =
    R_z(\psi) R_y(\theta) R_x(\phi)`; valid in any frame pair with that convention.
    """
    e = _finite(euler_rad, "Euler angles")
    half = 0.5 * e
    cr, sr = np.cos(half[..., 0]), np.sin(half[..., 0])
    cp, sp = np.cos(half[..., 1]), np.sin(half[..., 1])
    cy, sy = np.cos(half[..., 2]), np.sin(half[..., 2])
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def euler_from_quaternion(q_wxyz: ArrayLike) -> NDArray[np.float64]:
    r"""``(..., 3)`` ZYX ``(roll, pitch, yaw)`` (rad) of a quaternion ``(..., 4)``.

    The quaternion is normalised first. Roll and yaw lie in :math:`(-\pi, \pi]`, pitch
    in :math:`[-\pi/2, \pi/2]`; at pitch :math:`\pm\pi/2` (gimbal lock) the split
    between roll and yaw is arbitrary: roll 0 and the matching yaw are returned.
    """
    R = rotation_matrix(q_wxyz)
    cos_pitch = np.hypot(R[..., 0, 0], R[..., 1, 0])
    pitch = np.arctan2(-R[..., 2, 0], cos_pitch)
    locked = cos_pitch < GIMBAL_LOCK_TOL
    # At gimbal lock only yaw -+ roll is defined: report roll 0 and all of it as yaw.
    roll = np.where(locked, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.where(
        locked,
        np.arctan2(-R[..., 0, 1], R[..., 1, 1]),
        np.arctan2(R[..., 1, 0], R[..., 0, 0]),
    )
    return np.stack([roll, pitch, yaw], axis=-1)


def yaw_from_quaternion(w: float, x: float, y: float, z: float) -> float:
    """The yaw (rad) of :func:`euler_from_quaternion` for one quaternion ``(w, x, y, z)``,
    in plain floats (the estimator needs it per pose, where numpy's per-call cost is most
    of the work); raises :class:`FrameError` for a zero or non-finite ``q``."""
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm):
        raise FrameError(f"quaternion {[w, x, y, z]!r} is not finite")
    if norm < 1e-12:
        raise FrameError(f"quaternion {[w, x, y, z]!r} has zero norm")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    r00, r10 = 1 - 2 * (y * y + z * z), 2 * (x * y + w * z)
    if math.hypot(r00, r10) < GIMBAL_LOCK_TOL:
        return math.atan2(-2 * (x * y - w * z), 1 - 2 * (x * x + z * z))
    return math.atan2(r10, r00)


def rotation_matrix(q_wxyz: ArrayLike) -> NDArray[np.float64]:
    """``(..., 3, 3)`` matrix ``R(q)`` mapping body coordinates to world coordinates."""
    q = normalize_quaternion(q_wxyz)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def normalize_quaternion(q_wxyz: ArrayLike) -> NDArray[np.float64]:
    """``q / |q|`` for ``(..., 4)``; raises :class:`FrameError` for zero or non-finite ``q``."""
    q = _finite(q_wxyz, "quaternion")
    if q.shape[-1:] != (4,):
        raise FrameError(f"a quaternion has 4 components (w, x, y, z), got shape {q.shape}")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise FrameError(f"quaternion {q.tolist()!r} has zero norm")
    return q / norm


def quaternion_ned_frd_from_flu(euler_flu_rad: ArrayLike) -> NDArray[np.float64]:
    """MAVLink's ``q`` (BODY_FRD in LOCAL_NED) from our ZYX ``(roll, pitch, yaw)`` (FLU/FLU)."""
    return _canonical(quaternion_from_euler(euler_flu_to_ned(euler_flu_rad)))


def euler_flu_from_quaternion_ned_frd(q_ned_frd: ArrayLike) -> NDArray[np.float64]:
    """Our ZYX ``(roll, pitch, yaw)`` (FLU/FLU) from MAVLink's ``q`` (BODY_FRD in LOCAL_NED)."""
    return euler_ned_to_flu(euler_from_quaternion(q_ned_frd))


# ----- thrust ----------------------------------------------------------------------------------


def thrust_to_norm(
    thrust: ArrayLike, thrust_max: float = DEFAULT_THRUST_MAX
) -> NDArray[np.float64]:
    """MAVLink's normalised thrust ``T / T_max`` from our mass-normalised ``T`` (m/s^2).

    Raises
    ------
    FrameError
        ``T`` not finite or outside ``[0, T_max]`` (beyond :data:`THRUST_NORM_TOL`): a
        setpoint outside U never leaves the station, so nothing is clipped here.
    """
    _check_thrust_max(thrust_max)
    t = _finite(thrust, "thrust")
    norm = t / thrust_max
    bad = (norm < -THRUST_NORM_TOL) | (norm > 1.0 + THRUST_NORM_TOL)
    if np.any(bad):
        raise FrameError(
            f"thrust T = {np.asarray(t)[bad].tolist()!r} m/s^2 is outside [0, T_max = "
            f"{thrust_max!r}]"
        )
    return np.clip(norm, 0.0, 1.0)


def thrust_from_norm(
    thrust_norm: ArrayLike, thrust_max: float = DEFAULT_THRUST_MAX
) -> NDArray[np.float64]:
    """Our mass-normalised ``T`` (m/s^2) from MAVLink's normalised thrust in ``[0, 1]``."""
    _check_thrust_max(thrust_max)
    n = _finite(thrust_norm, "normalised thrust")
    bad = (n < -THRUST_NORM_TOL) | (n > 1.0 + THRUST_NORM_TOL)
    if np.any(bad):
        raise FrameError(f"normalised thrust {np.asarray(n)[bad].tolist()!r} is outside [0, 1]")
    return np.clip(n, 0.0, 1.0) * thrust_max


# ----- the attitude setpoint -------------------------------------------------------------------


def attitude_target_from_flu(
    thrust: float,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    thrust_max: float = DEFAULT_THRUST_MAX,
) -> MavlinkAttitudeTarget:
    """``SET_ATTITUDE_TARGET``'s ``q`` and ``thrust`` from our ``(T, roll, pitch, yaw)``.

    Parameters
    ----------
    thrust
        Mass-normalised thrust ``T`` (m/s^2), in ``[0, thrust_max]``.
    roll_rad, pitch_rad, yaw_rad
        ZYX Euler angles in our FLU world and body frames (rad).
    thrust_max
        The vehicle's ``T_max`` (m/s^2).
    """
    thrust, roll_rad, pitch_rad, yaw_rad = (
        float(c) for c in (thrust, roll_rad, pitch_rad, yaw_rad)
    )
    norm = thrust / thrust_max if thrust_max > 0.0 and math.isfinite(thrust_max) else math.nan
    if not (
        math.isfinite(roll_rad)
        and math.isfinite(pitch_rad)
        and math.isfinite(yaw_rad)
        and -THRUST_NORM_TOL <= norm <= 1.0 + THRUST_NORM_TOL
    ):  # the array functions raise the error that names the bad value
        q = quaternion_ned_frd_from_flu(np.array([roll_rad, pitch_rad, yaw_rad], dtype=float))
        norm = float(thrust_to_norm(thrust, thrust_max))
        raise AssertionError(f"no error for thrust {thrust!r}, angles {q!r}")  # pragma: no cover
    # quaternion_ned_frd_from_flu in plain floats (a setpoint per control step): the ZYX
    # quaternion of the NED/FRD angles (roll, -pitch, -yaw), with w >= 0
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(-0.5 * pitch_rad), math.sin(-0.5 * pitch_rad)
    cy, sy = math.cos(-0.5 * yaw_rad), math.sin(-0.5 * yaw_rad)
    q = (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return MavlinkAttitudeTarget(q_ned_frd=np.array(q), thrust_norm=min(max(norm, 0.0), 1.0))


def pose_ned_frd_to_flu(
    position_ned: tuple[float, float, float], q_ned_frd: tuple[float, float, float, float]
) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """A pose from LOCAL_NED / BODY_FRD to the z-up world and body FLU, in plain floats:
    :func:`world_ned_to_flu` of the position, and the quaternion with ``w`` kept and its
    vector part mapped as any world vector (both frame changes are the half turn
    ``F = diag(1, -1, -1)`` about x, so the rotation becomes ``F R F``). Not checked for
    finiteness: for a consumer that checks (the estimator, 100 poses per second)."""
    x, y, z = position_ned
    w, qx, qy, qz = q_ned_frd
    return (x, -y, -z), (w, qx, -qy, -qz)


def attitude_target_to_flu(
    target: MavlinkAttitudeTarget, thrust_max: float = DEFAULT_THRUST_MAX
) -> tuple[float, float, float, float]:
    """Our ``(T, roll, pitch, yaw)`` from an attitude target: the inverse of
    :func:`attitude_target_from_flu` (up to angle wrapping)."""
    roll, pitch, yaw = euler_flu_from_quaternion_ned_frd(target.q_ned_frd)
    return (
        float(thrust_from_norm(target.thrust_norm, thrust_max)),
        float(roll),
        float(pitch),
        float(yaw),
    )


# ----- mocap -----------------------------------------------------------------------------------


def mocap_pose_to_world(
    position_m: ArrayLike, q_world_body: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A z-up mocap pose (x forward, y left) in our world frame: the identity, checked.

    The mocap's world frame is ours by definition (docs/architecture.md); this exists so that the
    one place of frame conversions says so, and rejects non-finite poses.
    """
    return _finite(position_m, "mocap position"), normalize_quaternion(q_world_body)


# ----- helpers ---------------------------------------------------------------------------------


def _flip(vector: ArrayLike) -> NDArray[np.float64]:
    v = _finite(vector, "vector")
    if v.shape[-1:] != (3,):
        raise FrameError(f"expected a trailing axis of 3, got shape {v.shape}")
    return v * _FLIP


def _canonical(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """``q`` and ``-q`` are the same rotation; return the one with ``w >= 0``."""
    return np.where(q[..., :1] < 0.0, -q, q)


def _finite(value: ArrayLike, what: str) -> NDArray[np.float64]:
    array = np.asarray(value, dtype=float)
    if not np.isfinite(array).all():  # the method: a third of np.all's cost on a 3-vector
        raise FrameError(f"{what} {array.tolist()!r} is not finite")
    return array


def _check_thrust_max(thrust_max: float) -> None:
    if not (np.isfinite(thrust_max) and thrust_max > 0.0):
        raise FrameError(f"thrust_max = {thrust_max!r} m/s^2 must be positive and finite")
