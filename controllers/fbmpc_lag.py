r"""The lag-aware FB-MPC's two additions: its references and its lag filter.

With ``lag_s > 0`` (:mod:`controllers.fbmpc`, "Lag") the controller predicts with the
lag-aware model of :mod:`controllers.lag`, and two things join the paper's step:

* :class:`LagReference`: the input reference led by the lag,
  :math:`v^{ref} = \ddot\sigma^{ref} + \tau\,\dddot\sigma^{ref}` (plus the drag's
  ``k sigma'``), its lead capped at ``lead_max_m_s2`` (:data:`LEAD_MAX_M_S2`), and the
  achieved-acceleration reference, on the grid once and off it per step;
* :class:`LagFilter`: the achieved acceleration at each step, the controller's own first
  order lag propagated on the inputs it returned (no sensor measures it), and the
  filter's mean over the next sample, the known input an estimator should use.

Why apart from :mod:`controllers.fbmpc`: the paper's controller has neither, and the
filter is the one state the controller carries from step to step besides the plan; here
it is in one place with its reset.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controllers.lag import mean_lagged, propagate_lag
from controllers.reference_window import ReferenceWindow

LEAD_MAX_M_S2 = 1.5
"""Cap (m/s^2, per axis) of the lag-aware input reference's lead ``tau * jerk``. On a
smooth reference the lead is what the lag needs (of the aggressive suite, the fastest
figure-eight asks for 0.57 m/s^2 at 0.177 s, the bounce for 1.27 m/s^2 at 0.073 s in
z); where the reference's velocity jumps (Ref. 3 and 4 start moving at ``t = 0``) the
central difference spikes and an uncapped lead kicks the vehicle. On ``crazyflie`` at
25 Hz: Ref. 4 5.4 mm RMS uncapped, 3.6 mm capped at 0.75 or 1.5; the bounce 18.9 mm
capped at 0.75, 13.0 mm at 1.5; the figure-eight 20.2 mm without any lead, 3.7 mm
with it."""


class LagReference:
    """The lag-aware references of a :class:`ReferenceWindow` (module docstring).

    Attributes
    ----------
    lead
        ``(K, 3)`` the input reference on the grid: each interval's mean acceleration
        (plus ``k`` times its mean speed) led by the lag.
    a_point
        ``(K, 3)`` the achieved-acceleration reference at the grid times.
    """

    def __init__(
        self,
        window: ReferenceWindow,
        lag_s: NDArray[np.float64],
        drag_per_s: float,
        lead_max_m_s2: float,
    ) -> None:
        self.window = window
        self.sample_time_s = window.ts
        self.horizon = window.horizon
        self.lag_s = lag_s
        self.drag_per_s = drag_per_s
        self.lead_max_m_s2 = lead_max_m_s2
        acc = window.acceleration  # interval means; + k * the interval's mean speed
        mean_v = np.diff(window.xi[:, :3], axis=0, append=window.xi[-1:, :3])
        acc = acc + drag_per_s * mean_v / self.sample_time_s
        self.lead = acc + self.lead_term(acc)
        self.a_point = np.vstack([acc[:1], 0.5 * (acc[1:] + acc[:-1])])

    def window_at(
        self, t: float, v_ref: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(input reference led by the lag, achieved-acceleration reference)`` at ``t``,
        ``(Np, 3)`` each; ``v_ref`` is the window's input reference at ``t``."""
        k = self.window.index(t)
        Np = self.horizon
        if k is not None:
            return self.lead[k : k + Np], self.a_point[k + 1 : k + 1 + Np]
        if self.drag_per_s:
            sample = self.window.reference.sample(t + self.sample_time_s * np.arange(Np))
            v_ref = v_ref + self.drag_per_s * np.asarray(sample.velocity)
        return v_ref + (self.lead_term(v_ref) if Np > 1 else 0.0), v_ref

    def lead_term(self, acc: NDArray[np.float64]) -> NDArray[np.float64]:
        """``tau * d/dt acc`` from central differences, capped at ``lead_max_m_s2``."""
        lead = self.lag_s * np.gradient(acc, self.sample_time_s, axis=0)
        return np.clip(lead, -self.lead_max_m_s2, self.lead_max_m_s2)


class LagFilter:
    """The controller's model of the achieved acceleration (module docstring): the last
    command and its time, propagated through the lag to each step.

    Parameters
    ----------
    sample_time_s
        The controller's sample time (s).
    lag_s
        ``(3,)`` the lags (s).
    drag_per_s
        Linear drag (1/s): the predicted acceleration is net of ``k sigma'``.
    """

    def __init__(self, sample_time_s: float, lag_s: NDArray[np.float64], drag_per_s: float) -> None:
        self.sample_time_s = sample_time_s
        self.lag_s = lag_s
        self.drag_per_s = drag_per_s
        self._t: float | None = None
        self._a = np.zeros(3)
        self._v = np.zeros(3)

    def reset(self) -> None:
        """Forget the last command: the next step assumes a steady hover."""
        self._t = None

    def achieved(self, t: float, d: NDArray[np.float64]) -> NDArray[np.float64]:
        """The achieved acceleration at ``t`` under the disturbance ``d``."""
        if self._t is None or t < self._t or t - self._t > 1.0:
            return -d  # first step (or a clock that jumped): assume a steady hover
        return propagate_lag(self._a, self._v, t - self._t, self.lag_s)

    def predicted(
        self,
        t: float,
        a_now: NDArray[np.float64],
        v: NDArray[np.float64],
        velocity: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """Remember the command ``v`` given at ``t`` from the achieved ``a_now`` and
        return the filter's mean acceleration over the next sample, net of the drag at
        the measured ``velocity``."""
        self._t, self._a, self._v = float(t), a_now, np.array(v, dtype=float)
        predicted = mean_lagged(a_now, v, self.sample_time_s, self.lag_s)
        return predicted - self.drag_per_s * velocity
