r"""Point-to-point references for the flight around a trajectory: take-off, hover, landing.

:class:`MinimumJerkTransfer` moves from rest at ``start`` to rest at ``end`` along the
straight line with the minimum-jerk profile
:math:`s(\tau) = 10\tau^3 - 15\tau^4 + 6\tau^5`, :math:`\tau = t / T`, whose velocity and
acceleration vanish at both ends (so the take-off starts and the landing ends at rest).
A zero distance is a hover (:func:`hold`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import ParameterError
from controllers.references.base import ReferenceSample


@dataclass(frozen=True, eq=False)
class MinimumJerkTransfer:
    """From rest at ``start_m`` to rest at ``end_m`` in ``duration_s`` (z-up world, m)."""

    name: str
    start_m: NDArray[np.float64]
    end_m: NDArray[np.float64]
    duration_s: float

    def __post_init__(self) -> None:
        start = np.asarray(self.start_m, dtype=float).reshape(3)
        end = np.asarray(self.end_m, dtype=float).reshape(3)
        if not (np.all(np.isfinite(start)) and np.all(np.isfinite(end))):
            raise ParameterError(f"transfer {self.name!r}: start {start} or end {end} not finite")
        if not (np.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ParameterError(f"transfer {self.name!r}: duration {self.duration_s!r} s")
        object.__setattr__(self, "start_m", start)
        object.__setattr__(self, "end_m", end)

    def sample(self, t: ArrayLike) -> ReferenceSample:
        """The reference at the times ``t`` (s); it holds its ends outside ``[0, T]``."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        T = self.duration_s
        tau = np.clip(t / T, 0.0, 1.0)[:, None]
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = tau**2 * (30 - 60 * tau + 30 * tau**2) / T
        dds = tau * (60 - 180 * tau + 120 * tau**2) / T**2
        delta = (self.end_m - self.start_m)[None, :]
        return ReferenceSample(t, self.start_m + s * delta, ds * delta, dds * delta)


def transfer(
    name: str, start_m: ArrayLike, end_m: ArrayLike, speed_m_s: float, min_duration_s: float = 1.0
) -> MinimumJerkTransfer:
    """A minimum-jerk transfer at the mean speed ``speed_m_s`` (at least ``min_duration_s``)."""
    if not speed_m_s > 0.0:
        raise ParameterError(f"transfer {name!r}: speed {speed_m_s!r} m/s must be positive")
    distance = float(np.linalg.norm(np.asarray(end_m, float) - np.asarray(start_m, float)))
    return MinimumJerkTransfer(name, start_m, end_m, max(min_duration_s, distance / speed_m_s))


def hold(name: str, point_m: ArrayLike, duration_s: float = 1.0) -> MinimumJerkTransfer:
    """Hover at ``point_m``: a transfer of zero length."""
    return MinimumJerkTransfer(name, point_m, point_m, duration_s)
