r"""The discrete model of the flat system, ``eq:discrete`` with ``h_psi(u) = v`` (§IV-A).

In the flat output space the translational dynamics are a triple double integrator
:math:`\ddot\sigma = v` (``eq:fbL``). With the state
:math:`\xi = (\sigma, \dot\sigma) \in \mathbb{R}^6` and the input held over a sample
:math:`t_s` (zero-order hold), the discretisation is exact:

.. math::
    \xi_{k+1} = A \xi_k + B v_k,\quad
    A = \begin{bmatrix} I_3 & t_s I_3 \\ 0_3 & I_3 \end{bmatrix},\quad
    B = \begin{bmatrix} t_s^2/2\, I_3 \\ t_s I_3 \end{bmatrix}.

The paper obtains the same matrices with RK4, which is exact for this polynomial system.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from controllers.errors import ParameterError

INPUT_DIM = 3
"""Dimension of the flat input ``v`` (and of ``u = (T, roll, pitch)``)."""


def validate_sample_time(ts: float) -> float:
    """Return ``ts`` (s) as a float if it is a finite positive sample time, else raise.

    Raises
    ------
    ParameterError
        If ``ts`` is not a finite number in ``(0, 10]`` s (a sample time above 10 s is
        certainly a unit mistake, e.g. milliseconds).
    """
    try:
        value = float(ts)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"sample time ts = {ts!r} is not a number") from exc
    if not math.isfinite(value) or not 0.0 < value <= 10.0:
        raise ParameterError(f"sample time ts = {ts!r} s must be finite and in (0, 10] s")
    return value


def double_integrator(ts: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The exact ``(A, B)`` of ``eq:discrete`` for the sample time ``ts`` (s).

    Returns
    -------
    A
        ``(6, 6)``.
    B
        ``(6, 3)``.
    """
    ts = validate_sample_time(ts)
    eye = np.eye(3)
    A = np.block([[eye, ts * eye], [np.zeros((3, 3)), eye]])
    B = np.vstack([0.5 * ts**2 * eye, ts * eye])
    return A, B


@dataclass(frozen=True, eq=False)
class DiscreteModel:
    r"""The double-integrator model :math:`\xi_{k+1} = A \xi_k + B v_k` (``eq:discrete``).

    Attributes
    ----------
    ts
        Sample time (s).
    A, B
        ``(6, 6)`` and ``(6, 3)`` matrices, read-only.
    """

    ts: float
    A: NDArray[np.float64] = field(init=False)
    B: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        ts = validate_sample_time(self.ts)
        A, B = double_integrator(ts)
        A.setflags(write=False)
        B.setflags(write=False)
        object.__setattr__(self, "ts", ts)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)

    def step(self, xi: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        """The next state ``A xi + B v`` for ``xi`` ``(..., 6)`` and ``v`` ``(..., 3)``."""
        return np.asarray(xi, float) @ self.A.T + np.asarray(v, float) @ self.B.T


def disturbance_response(ts: float, horizon: int) -> NDArray[np.float64]:
    r"""``(Np, 2)``: the effect of a constant acceleration ``d`` on the predicted states.

    With :math:`\xi_{k+1} = A \xi_k + B (v_k + d)` the states ``i = 1..Np`` are shifted
    by ``((i t_s)^2 / 2) d`` in position and ``(i t_s) d`` in velocity (exact). Row ``i-1``
    holds these two coefficients.
    """
    ts = validate_sample_time(ts)
    t = ts * np.arange(1, int(horizon) + 1)
    return np.stack([0.5 * t**2, t], axis=1)


def shift_for_disturbance(
    xi_ref: NDArray[np.float64], response: NDArray[np.float64], d: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``xi_ref`` minus the predicted effect of ``d``: the model without ``d`` then
    tracks the shifted reference exactly when the true system with ``d`` tracks ``xi_ref``."""
    shift = np.concatenate([response[:, :1] * d, response[:, 1:] * d], axis=1)
    return xi_ref - shift
