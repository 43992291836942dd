r"""The vehicle's response from commanded to achieved flat input: a first-order lag per axis.

The paper's model applies the flat input at once, :math:`\ddot\sigma = v`. A real
quadcopter reaches a commanded acceleration only through its attitude loop (the tilt
sets the horizontal acceleration) and its motors (the thrust sets the vertical one).
Modelled as one first-order lag per world axis, with the commanded ``v`` as input and
the achieved acceleration ``a`` as a third state per axis:

.. math::
    \dot\sigma = \dot\sigma,\qquad \ddot\sigma = a,\qquad
    \dot a = (v - a) / \tau_i,\qquad i \in \{x, y, z\}.

With ``v`` held over a sample :math:`t_s` (zero-order hold) and
:math:`\alpha = e^{-t_s/\tau}`, the exact discretisation per axis is

.. math::
    a^+ &= \alpha a + (1 - \alpha) v \\
    \dot\sigma^+ &= \dot\sigma + \tau (1 - \alpha) a + (t_s - \tau (1 - \alpha)) v \\
    \sigma^+ &= \sigma + t_s \dot\sigma + \tau (t_s - \tau (1 - \alpha)) a
              + (t_s^2 / 2 - \tau t_s + \tau^2 (1 - \alpha)) v,

(integrate :math:`a(t) = v + (a_0 - v) e^{-t/\tau}` twice; checked against the matrix
exponential in the tests). As :math:`\tau \to 0` the ``a`` column vanishes and the
``v`` column becomes ``eq:discrete``'s :math:`(t_s^2/2, t_s)`: the paper's model.

Drag (optional, ``drag_per_s`` = :math:`k`): the vehicle's linear drag
:math:`\ddot\sigma = a - k\dot\sigma` (rotor drag, proportional to the velocity; the
``crazyflie`` profile's 0.24 1/s) is linear too, so it joins the model exactly:
:func:`lag_drag_model` discretises :math:`(\sigma, \dot\sigma, a)` with the matrix
exponential of the augmented system (C. Van Loan, "Computing integrals involving the
matrix exponential", IEEE TAC 1978). A constant disturbance ``d`` on top then shifts
the predictions by :func:`drag_disturbance_response`. Unmodelled, the drag is a
velocity-proportional acceleration that the estimator's slowly varying ``d`` follows
late: on the ``crazyflie`` figure-eight at 95 % of the tilt limit it cost the lag-aware
MPC 35.7 mm RMS against 7.4 mm without drag in the plant.

State order of the lag-aware model: :math:`\xi = (\sigma, \dot\sigma, a) \in
\mathbb{R}^9` (positions, velocities, achieved accelerations, each ``(x, y, z)``).

Where the lag comes from: a step test (``scripts/identify_lag.py``): command a step of
the attitude (or of the thrust) and take the mean delay of the achieved acceleration's
response (:func:`identify_mean_delay`, the area above the normalised response) or the
time it needs to reach :math:`1 - e^{-1} = 63.2\,\%` of its change
(:func:`identify_time_constant`). For a first-order lag after a dead time both are their
sum. A first-order lag reaches 90 % after :math:`\tau \ln 10 = 2.30\,\tau`; a response
whose 90 % time is longer (rotorpy's Crazyflie: 63 % after 0.142 s, 90 % after 0.364 s)
has a slower tail than the model, and then the mean delay (0.180 s there) is the lag to
use: flown with 0.142 s the lag-aware MPC tracked rotorpy's fastest figure-eight to
15.3 mm RMS, with 0.177 s to 4.4 mm.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.discrete import validate_sample_time
from controllers.errors import ParameterError

MAX_LAG_S = 2.0
"""A time constant above this (s) is certainly a unit mistake (milliseconds)."""


def validate_lag(lag_s: float | ArrayLike) -> NDArray[np.float64]:
    """``(3,)`` per-axis time constants (s) from a scalar or three values, each in
    ``[0, MAX_LAG_S]``; raise :class:`ParameterError` naming the value otherwise."""
    try:
        values = np.broadcast_to(np.asarray(lag_s, dtype=float), (3,)).copy()
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"lag_s = {lag_s!r} must be one or three numbers (s)") from exc
    if not np.all(np.isfinite(values)) or np.any(values < 0.0) or np.any(values > MAX_LAG_S):
        raise ParameterError(f"lag_s = {values.tolist()} s: each must lie in [0, {MAX_LAG_S}] s")
    return values


def lag_coefficients(ts: float, tau: float) -> tuple[float, float, float, float, float]:
    """Per-axis coefficients ``(alpha, pa, pv, va, vv)`` of the module docstring:
    ``a+ = alpha a + (1 - alpha) v``, ``p+ = p + ts p' + pa a + pv v``,
    ``p'+ = p' + va a + vv v``."""
    ts = validate_sample_time(ts)
    if tau <= 0.0:
        return 0.0, 0.0, 0.5 * ts * ts, 0.0, ts
    alpha = math.exp(-ts / tau)
    one = -math.expm1(-ts / tau)  # 1 - alpha without cancellation for small ts / tau
    va = tau * one
    vv = ts - va
    pa = tau * vv
    pv = 0.5 * ts * ts - tau * ts + tau * tau * one
    return alpha, pa, pv, va, vv


def lagged_double_integrator(
    ts: float, lag_s: float | ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(A, B)``, ``(9, 9)`` and ``(9, 3)``, of the lag-aware model (module docstring)."""
    taus = validate_lag(lag_s)
    A = np.zeros((9, 9))
    B = np.zeros((9, 3))
    for i, tau in enumerate(taus):
        alpha, pa, pv, va, vv = lag_coefficients(ts, float(tau))
        p, v, a = i, 3 + i, 6 + i
        A[p, p] = 1.0
        A[p, v] = ts
        A[p, a] = pa
        A[v, v] = 1.0
        A[v, a] = va
        A[a, a] = alpha
        B[p, i] = pv
        B[v, i] = vv
        B[a, i] = 1.0 - alpha
    return A, B


def lag_drag_model(
    ts: float, lag_s: float | ArrayLike, drag_per_s: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(A, B)``, ``(9, 9)`` and ``(9, 3)``: the lag-aware model with linear drag ``k``
    (1/s), exact for a held input; equal to :func:`lagged_double_integrator` for ``k = 0``."""
    from scipy.linalg import expm

    ts = validate_sample_time(ts)
    taus = validate_lag(lag_s)
    k = float(drag_per_s)
    if not (math.isfinite(k) and 0.0 <= k <= 10.0):
        raise ParameterError(f"drag_per_s = {drag_per_s!r} 1/s must lie in [0, 10]")
    if k == 0.0:
        return lagged_double_integrator(ts, taus)
    A = np.zeros((9, 9))
    B = np.zeros((9, 3))
    for i, tau in enumerate(taus):
        rows = [i, 3 + i, 6 + i]
        M = np.zeros((4, 4))  # (p, v, a | u): continuous system augmented with the input
        M[0, 1] = 1.0
        M[1, 1] = -k
        if tau > 0.0:
            M[1, 2] = 1.0
            M[2, 2] = -1.0 / tau
            M[2, 3] = 1.0 / tau
        else:  # no lag: the input acts on the velocity at once, a only remembers it
            M[1, 3] = 1.0
        E = expm(M * ts)
        A[np.ix_(rows, rows)] = E[:3, :3]
        B[rows, i] = E[:3, 3]
        if tau <= 0.0:
            A[6 + i, :] = 0.0
            B[6 + i, i] = 1.0
    return A, B


def drag_disturbance_response(ts: float, horizon: int, drag_per_s: float) -> NDArray[np.float64]:
    r"""``(Np, 2)``: the shift of position and velocity by a constant acceleration ``d``
    at the states ``i = 1..Np`` under drag ``k``: :math:`v = d (1 - e^{-kt}) / k`,
    :math:`p = d (t - (1 - e^{-kt}) / k) / k` at :math:`t = i t_s` (``t^2/2``, ``t`` for
    ``k = 0``)."""
    ts = validate_sample_time(ts)
    t = ts * np.arange(1, int(horizon) + 1)
    k = float(drag_per_s)
    if k == 0.0:
        return np.stack([0.5 * t**2, t], axis=1)
    one = -np.expm1(-k * t)
    return np.stack([(t - one / k) / k, one / k], axis=1)


def propagate_lag(
    a: NDArray[np.float64], v: NDArray[np.float64], dt: float, taus: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The achieved acceleration ``(3,)`` after ``dt`` (s) with the command ``v`` held."""
    out = np.array(v, dtype=float)
    lagged = taus > 0.0
    out[lagged] += (a[lagged] - v[lagged]) * np.exp(-dt / taus[lagged])
    return out


def mean_lagged(
    a: NDArray[np.float64], v: NDArray[np.float64], dt: float, taus: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The mean achieved acceleration ``(3,)`` over ``[0, dt]`` from ``a`` with ``v`` held:
    ``v + (a - v) tau (1 - e^{-dt/tau}) / dt`` (the velocity change over ``dt``, over ``dt``)."""
    out = np.array(v, dtype=float)
    lagged = taus > 0.0
    if dt > 0.0:
        t = taus[lagged]
        out[lagged] += (a[lagged] - v[lagged]) * t * -np.expm1(-dt / t) / dt
    return out


def identify_mean_delay(t: ArrayLike, response: ArrayLike) -> float:
    r"""The mean delay (s) of a step response: :math:`\int_0^\infty (1 - y(t))\,dt` of the
    response normalised to go from 0 to 1 (final value: the mean of the last 10 %).

    For a first-order lag after a dead time it is their sum, like the 63 % time; for a
    response with a slower tail (a second-order loop) it weighs the tail, which the 63 %
    time ignores, and is the first-order lag with the same low-frequency phase.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(response, dtype=float)
    if t.shape != y.shape or t.ndim != 1 or t.size < 10:
        raise ParameterError(f"need t and response of the same shape (n >= 10), got {t.shape}")
    final = float(np.mean(y[-max(1, t.size // 10) :]))
    change = final - y[0]
    if change == 0.0:
        raise ParameterError("the response does not change: no step to identify")
    gap = 1.0 - (y - y[0]) / change
    return float(np.sum(0.5 * (gap[1:] + gap[:-1]) * np.diff(t)) + t[0])


def identify_time_constant(
    t: ArrayLike, response: ArrayLike, fraction: float = 1.0 - math.exp(-1.0)
) -> float:
    """The time (s) a step response first reaches ``fraction`` of its final change.

    ``t`` ``(n,)`` starts at the step (the first sample is the value before it),
    ``response`` ``(n,)`` is the achieved quantity; the final value is the mean of the
    last 10 % of the samples. With the default fraction 63.2 % this is the time
    constant of a first-order lag; linear interpolation between samples.

    Raises
    ------
    ParameterError
        A response that never reaches the fraction, or shapes that disagree.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(response, dtype=float)
    if t.shape != y.shape or t.ndim != 1 or t.size < 10:
        raise ParameterError(f"need t and response of the same shape (n >= 10), got {t.shape}")
    y0 = y[0]
    final = float(np.mean(y[-max(1, t.size // 10) :]))
    change = final - y0
    if change == 0.0:
        raise ParameterError("the response does not change: no step to identify")
    progress = (y - y0) / change
    above = np.flatnonzero(progress >= fraction)
    if above.size == 0:
        raise ParameterError(f"the response never reaches {100 * fraction:.1f} % of its change")
    i = int(above[0])
    if i == 0:
        return float(t[0])
    p0, p1 = progress[i - 1], progress[i]
    return float(t[i - 1] + (fraction - p0) / (p1 - p0) * (t[i] - t[i - 1]))
