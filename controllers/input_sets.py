r"""The input constraint sets of §II: ``U``, its image ``V`` and the convex subset ``V-tilde``.

* ``U`` (``eq:orginal_input_constr``): the box :math:`0 \le T \le T_{max}`,
  :math:`|\phi| \le \phi_{max}`, :math:`|\theta| \le \theta_{max}`.
* ``V`` (``eq:constraint_in_v``): the flat inputs whose image
  :math:`\varphi_\psi(v)` lies in ``U``. It depends on the yaw and is not convex.
* ``V-tilde`` (``eq:constraint_convex``): the ball of radius :math:`T_{max}` centred at
  :math:`(0, 0, -g)` intersected with the cone

  .. math:: v_1^2 + v_2^2 \le (v_3 + g)^2 \tan^2\epsilon_{max},\quad v_3 \ge -g.

  The paper prints the cone with :math:`(v_3^2 + g)^2`; that is a typo:
  :func:`in_v_tilde_as_printed` keeps the printed formula only so that a test can show
  it admits points outside ``V``. ``V-tilde`` is a spherical sector (apex
  :math:`(0,0,-g)`, radius :math:`T_{max}`, half-angle :math:`\epsilon_{max}`), of volume
  :math:`\tfrac{2\pi}{3} T_{max}^3 (1 - \cos\epsilon_{max})`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.flatness import phi_psi
from controllers.limits import InputLimits


def in_u(u: ArrayLike, limits: InputLimits, tol: float = 1e-9) -> NDArray[np.bool_]:
    """Whether inputs ``(..., 3)`` = ``(T, roll, pitch)`` lie in the box ``U``."""
    u = np.asarray(u, dtype=float)
    return (
        np.all(np.isfinite(u), axis=-1)
        & (u[..., 0] >= -tol)
        & (u[..., 0] <= limits.thrust_max + tol)
        & (np.abs(u[..., 1]) <= limits.roll_max_rad + tol)
        & (np.abs(u[..., 2]) <= limits.pitch_max_rad + tol)
    )


def in_v(
    v: ArrayLike, yaw_rad: ArrayLike, limits: InputLimits, tol: float = 1e-9
) -> NDArray[np.bool_]:
    """Whether flat inputs ``(..., 3)`` lie in ``V`` at the yaw, ``eq:constraint_in_v``."""
    v = np.asarray(v, dtype=float)
    reachable = v[..., 2] + limits.g >= -tol
    safe = np.where(reachable[..., None], v, np.array([0.0, 0.0, -limits.g]))
    return reachable & in_u(phi_psi(safe, yaw_rad, limits.g), limits, tol)


def v_tilde_constraints(v: ArrayLike, limits: InputLimits) -> NDArray[np.float64]:
    r"""The three constraint values of ``V-tilde`` (each ``<= 0`` inside), shape ``(..., 3)``.

    ``[ |v + g e_3|^2 - T_max^2,  v_1^2 + v_2^2 - (v_3 + g)^2 tan^2(eps),  -(v_3 + g) ]``.
    """
    v = np.asarray(v, dtype=float)
    w = v[..., 2] + limits.g
    horizontal = v[..., 0] ** 2 + v[..., 1] ** 2
    tan2 = math.tan(limits.tilt_max_rad) ** 2
    return np.stack(
        [horizontal + w**2 - limits.thrust_max**2, horizontal - w**2 * tan2, -w], axis=-1
    )


def in_v_tilde(v: ArrayLike, limits: InputLimits, tol: float = 1e-9) -> NDArray[np.bool_]:
    """Whether flat inputs ``(..., 3)`` lie in ``V-tilde`` (``eq:constraint_convex``, corrected)."""
    return np.all(v_tilde_constraints(v, limits) <= tol, axis=-1)


def in_v_tilde_as_printed(v: ArrayLike, limits: InputLimits) -> NDArray[np.bool_]:
    """``eq:constraint_convex`` exactly as printed, with ``(v_3^2 + g)^2`` (the typo)."""
    v = np.asarray(v, dtype=float)
    horizontal = v[..., 0] ** 2 + v[..., 1] ** 2
    ball = horizontal + (v[..., 2] + limits.g) ** 2 - limits.thrust_max**2 <= 0
    cone = horizontal - (v[..., 2] ** 2 + limits.g) ** 2 * math.tan(limits.tilt_max_rad) ** 2 <= 0
    return ball & cone & (v[..., 2] >= -limits.g)


def v_tilde_volume(limits: InputLimits) -> float:
    """Volume of the spherical sector ``V-tilde``: ``(2 pi / 3) T_max^3 (1 - cos eps)``."""
    return 2.0 * math.pi / 3.0 * limits.thrust_max**3 * (1.0 - math.cos(limits.tilt_max_rad))
