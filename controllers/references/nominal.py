r"""The nominal inputs of a reference, ``eq:flat_rep``, and their check against ``U``.

:math:`u_\mathrm{ref}(t) = \varphi_\psi(\ddot\sigma_\mathrm{ref}(t))` (``eq:linearization``
applied to the reference's acceleration) is what the vehicle would have to do to follow
the reference exactly; the paper asks of Ref. 1 that it lie in ``U``
(``eq:orginal_input_constr``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.flatness import phi_psi
from controllers.limits import InputLimits
from controllers.references.base import Reference


def nominal_inputs(
    reference: Reference, t: ArrayLike, yaw_rad: ArrayLike = 0.0, g: float | None = None
) -> NDArray[np.float64]:
    """``(n, 3)`` nominal ``(T, phi, theta)`` of ``reference`` at the times ``t`` (s)."""
    sample = reference.sample(t)
    if g is None:
        return phi_psi(sample.acceleration, yaw_rad)
    return phi_psi(sample.acceleration, yaw_rad, g=g)


def within_limits(u: ArrayLike, limits: InputLimits, tol: float = 1e-9) -> NDArray[np.bool_]:
    r"""Per row of ``u`` (``(..., 3)``), whether it lies in ``U`` up to ``tol``.

    .. math:: 0 \le T \le T_{max},\quad |\phi| \le \phi_{max},\quad |\theta| \le \theta_{max}
    """
    u = np.asarray(u, dtype=float)
    thrust, roll, pitch = u[..., 0], u[..., 1], u[..., 2]
    return (
        (thrust >= -tol)
        & (thrust <= limits.thrust_max + tol)
        & (np.abs(roll) <= limits.roll_max_rad + tol)
        & (np.abs(pitch) <= limits.pitch_max_rad + tol)
    )


def reference_within_limits(
    reference: Reference, limits: InputLimits, step_s: float = 0.01, yaw_rad: float = 0.0
) -> bool:
    """Whether the nominal inputs of ``reference`` sampled every ``step_s`` lie in ``U``."""
    n = int(np.ceil(reference.duration_s / step_s)) + 1
    t = np.linspace(0.0, reference.duration_s, n)
    return bool(np.all(within_limits(nominal_inputs(reference, t, yaw_rad, limits.g), limits)))
