"""The reference over the MPC horizon, precomputed on the sample grid.

An MPC step at time ``t`` needs the state reference at ``t + ts, ..., t + Np ts`` and the
input reference at ``t, ..., t + (Np - 1) ts``. Steps run on the grid ``t = k ts``, so
the reference is sampled once on that grid at construction and each step takes two
slices (views, no allocation). A time off the grid is sampled from the reference
itself (slower, same values).

The input reference of the interval ``[t, t + ts)`` is the interval's mean acceleration
``(sigma'(t + ts) - sigma'(t)) / ts``, not ``sigma''(t)``: the discrete model holds ``v``
constant over the interval, and with the mean the model's velocity follows the
reference's exactly at every sample. On the circle of Ref. 3 (``omega ts = 0.19 rad``)
``sigma''(t)`` left a steady 1.35 mm tracking error on the exact plant, the mean 0.12 mm.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from controllers.errors import ParameterError
from controllers.references.base import Reference

GRID_TOL = 1e-6
"""A time within ``GRID_TOL * ts`` of ``k ts`` counts as on the grid."""


class ReferenceWindow:
    """Horizon windows of a :class:`Reference` for a sample time and a horizon.

    Parameters
    ----------
    reference
        The reference; held at its end point after ``duration_s``.
    ts
        Sample time (s).
    horizon
        ``Np``.

    Attributes
    ----------
    times
        ``(K,)`` the grid ``k ts``, covering the reference plus one horizon.
    xi, acceleration
        ``(K, 6)`` the state reference on the grid and ``(K, 3)`` each interval's mean
        acceleration (the input reference, see the module docstring).
    """

    def __init__(self, reference: Reference, ts: float, horizon: int) -> None:
        duration = float(reference.duration_s)
        if not math.isfinite(duration) or duration < 0.0:
            raise ParameterError(f"reference {reference.name!r} has duration {duration!r} s")
        self.reference = reference
        self.ts = float(ts)
        self.horizon = int(horizon)
        n = int(math.ceil(duration / self.ts)) + self.horizon + 2
        self.times = np.arange(n) * self.ts
        sample = reference.sample(np.append(self.times, n * self.ts))
        self.xi = np.ascontiguousarray(sample.xi[:-1], dtype=float)
        self.acceleration = np.ascontiguousarray(_interval_mean(sample.velocity, self.ts))
        if self.xi.shape != (n, 6) or self.acceleration.shape != (n, 3):
            raise ParameterError(
                f"reference {reference.name!r} sampled at {n} times gave xi "
                f"{self.xi.shape} and acceleration {self.acceleration.shape}"
            )
        if not (np.all(np.isfinite(self.xi)) and np.all(np.isfinite(self.acceleration))):
            raise ParameterError(f"reference {reference.name!r} is not finite on the grid")
        self.xi.setflags(write=False)
        self.acceleration.setflags(write=False)
        self._offsets = np.arange(self.horizon + 1) * self.ts

    def index(self, t: float) -> int | None:
        """``k`` if ``t`` is the grid time ``k ts`` with a whole horizon on the grid."""
        k = round(t / self.ts)
        if abs(t - k * self.ts) <= GRID_TOL * self.ts and 0 <= k < self.times.size - self.horizon:
            return int(k)
        return None

    def window(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(xi_ref, a_ref)``: ``(Np, 6)`` at ``t + ts .. t + Np ts`` and ``(Np, 3)`` at
        ``t .. t + (Np - 1) ts``."""
        k = self.index(t)
        if k is not None:
            return self.xi[k + 1 : k + 1 + self.horizon], self.acceleration[k : k + self.horizon]
        sample = self.reference.sample(t + self._offsets)
        return np.asarray(sample.xi)[1:], _interval_mean(np.asarray(sample.velocity), self.ts)


def _interval_mean(velocity: NDArray[np.float64], ts: float) -> NDArray[np.float64]:
    """Mean acceleration of each interval between consecutive velocity samples."""
    return np.diff(velocity, axis=0) / ts
