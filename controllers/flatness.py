r"""The flat mapping of the quadcopter's translational dynamics.

Forward, ``eq:drone_dyna``: the accelerations produced by the inputs
:math:`u = (T, \phi, \theta)` at yaw :math:`\psi`,

.. math::
    h_\psi(u) = \begin{bmatrix}
        T(\cos\phi \sin\theta \cos\psi + \sin\phi \sin\psi) \\
        T(\cos\phi \sin\theta \sin\psi - \sin\phi \cos\psi) \\
        T \cos\phi \cos\theta - g \end{bmatrix}.

Inverse, ``eq:linearization``: the inputs that realise a flat input
:math:`v = \ddot\sigma`,

.. math::
    T = \sqrt{v_1^2 + v_2^2 + (v_3 + g)^2},\quad
    \phi = \arcsin\frac{v_1 \sin\psi - v_2 \cos\psi}{T},\quad
    \theta = \arctan\frac{v_1 \cos\psi + v_2 \sin\psi}{v_3 + g}.

Frames are the paper's (z up, x forward, y left; ZYX Euler angles), see docs/architecture.md.

Domain of the inverse (defined behaviour, never NaN):

* ``v3 + g > 0``: the formulas above.
* ``v3 + g == 0`` with horizontal acceleration: pure sideways thrust, the pitch is
  ``+-pi/2`` (``arctan2`` is used for ``theta``).
* ``v = (0, 0, -g)`` (free fall, ``T = 0``): roll and pitch are ``0/0``; we define them
  as 0 (level attitude at zero thrust). Within :data:`FREE_FALL_TOL` of that point the
  thrust is reported as exactly 0 and the attitude as level.
* ``v3 + g < -DOMAIN_TOL``: no thrust direction with ``|phi|, |theta| < pi/2`` produces
  it; :func:`phi_psi` raises :class:`FlatnessDomainError` naming the value.

All functions are vectorised: ``u`` and ``v`` are arrays of shape ``(..., 3)`` and
``yaw`` broadcasts against their leading shape.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import FlatnessDomainError

GRAVITY = 9.81
"""Gravitational acceleration in m/s^2 (Table I)."""

FREE_FALL_TOL = 1e-12
"""Thrust (m/s^2) below which the attitude of ``phi_psi`` is defined as level."""

DOMAIN_TOL = 1e-9
"""How far below ``-g`` (m/s^2) ``v3`` may lie from rounding before it is an error."""


def h_psi(u: ArrayLike, yaw_rad: ArrayLike = 0.0, g: float = GRAVITY) -> NDArray[np.float64]:
    """Accelerations (m/s^2) from thrust, roll and pitch at a yaw, ``eq:drone_dyna``.

    Parameters
    ----------
    u
        ``(..., 3)``: mass-normalised thrust ``T`` (m/s^2), roll ``phi`` and pitch
        ``theta`` (rad).
    yaw_rad
        Yaw ``psi`` (rad), broadcast against ``u[..., 0]``.
    g
        Gravity (m/s^2).

    Returns
    -------
    ``(..., 3)`` array of ``(x'', y'', z'')`` in the z-up world frame.
    """
    u = np.asarray(u, dtype=float)
    thrust, roll, pitch = u[..., 0], u[..., 1], u[..., 2]
    psi = np.asarray(yaw_rad, dtype=float)
    cphi, sphi = np.cos(roll), np.sin(roll)
    cth, sth = np.cos(pitch), np.sin(pitch)
    cpsi, spsi = np.cos(psi), np.sin(psi)
    return np.stack(
        np.broadcast_arrays(
            thrust * (cphi * sth * cpsi + sphi * spsi),
            thrust * (cphi * sth * spsi - sphi * cpsi),
            thrust * cphi * cth - g,
        ),
        axis=-1,
    )


def phi_psi(v: ArrayLike, yaw_rad: ArrayLike = 0.0, g: float = GRAVITY) -> NDArray[np.float64]:
    """Thrust, roll and pitch that realise the flat input ``v``, ``eq:linearization``.

    Parameters
    ----------
    v
        ``(..., 3)`` flat input (m/s^2), the desired acceleration in the world frame.
    yaw_rad
        Yaw ``psi`` (rad) at which the inputs are applied.
    g
        Gravity (m/s^2).

    Returns
    -------
    ``(..., 3)`` array of ``(T, phi, theta)``; see the module docstring for the
    singular point and the domain.

    Raises
    ------
    FlatnessDomainError
        If some ``v3 < -g - DOMAIN_TOL`` (downward acceleration beyond free fall).
    """
    v = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(v)):
        bad = v[~np.all(np.isfinite(v), axis=-1)] if v.ndim > 1 else v
        raise FlatnessDomainError(f"flat input is not finite: v = {bad.tolist()}")
    w = v[..., 2] + g
    if np.any(w < -DOMAIN_TOL):
        worst = float(np.min(v[..., 2]))
        raise FlatnessDomainError(
            f"v3 = {worst!r} m/s^2 is below -g = {-g!r}: no thrust with |roll|, |pitch| "
            "< pi/2 produces a downward acceleration beyond free fall"
        )
    w = np.maximum(w, 0.0)
    psi = np.asarray(yaw_rad, dtype=float)
    cpsi, spsi = np.cos(psi), np.sin(psi)
    v1, v2 = v[..., 0], v[..., 1]
    thrust = np.sqrt(v1**2 + v2**2 + w**2)
    lateral = v1 * spsi - v2 * cpsi  # eq:linearization_b numerator
    forward = v1 * cpsi + v2 * spsi  # eq:linearization_c numerator
    free_fall = thrust <= FREE_FALL_TOL
    # arcsin(lateral / T) written as an arctan2: T cos(phi) = hypot(forward, w), so the
    # roll stays well conditioned up to 90 deg, where arcsin loses half its digits.
    roll = np.where(free_fall, 0.0, np.arctan2(lateral, np.hypot(forward, w)))
    pitch = np.where(free_fall, 0.0, np.arctan2(forward, w))
    thrust = np.where(free_fall, 0.0, thrust)
    return np.stack(np.broadcast_arrays(thrust, roll, pitch), axis=-1)


def phi_psi_scalar(
    v1: float, v2: float, v3: float, yaw_rad: float = 0.0, g: float = GRAVITY
) -> tuple[float, float, float] | None:
    """:func:`phi_psi` for one flat input in scalar arithmetic, for the control loop.

    About 1 µs against tens of µs for the vectorised function on a ``(3,)`` array. Same
    formulas and the same free-fall convention (tested equal); returns ``None`` where
    :func:`phi_psi` raises (``v3 < -g - DOMAIN_TOL`` or a non-finite input), so that the
    caller must handle it.
    """
    w = v3 + g
    if not (math.isfinite(v1) and math.isfinite(v2) and math.isfinite(w)) or w < -DOMAIN_TOL:
        return None
    w = max(w, 0.0)
    thrust = math.sqrt(v1 * v1 + v2 * v2 + w * w)
    if thrust <= FREE_FALL_TOL:
        return (0.0, 0.0, 0.0)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    lateral = v1 * s - v2 * c  # eq:linearization_b numerator
    forward = v1 * c + v2 * s  # eq:linearization_c numerator
    return (thrust, math.atan2(lateral, math.hypot(forward, w)), math.atan2(forward, w))
