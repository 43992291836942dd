r"""A sequence of step set points: Ref. 2.

The position reference is piecewise constant: :math:`\sigma(t) = w_k` for
:math:`t_k \le t < t_{k+1}`, and the last point from the last time on. Its derivatives
are zero wherever they exist, so the reference gives :math:`\dot\sigma_\mathrm{ref} = 0`
and :math:`v_\mathrm{ref} = \ddot\sigma_\mathrm{ref} = 0` everywhere (the steps are not
differentiated: an impulse would be no reference a vehicle could follow). The nominal
input is then the hover, :math:`u_\mathrm{ref} = \varphi_\psi(0) = (g, 0, 0)`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import ParameterError
from controllers.references.base import ReferenceSample


@dataclass(frozen=True, eq=False)
class StepReference:
    """Piecewise-constant set points ``points_m[k]`` from ``times_s[k]`` on.

    Attributes
    ----------
    name
        Short name.
    duration_s
        Length of the run (s); at least the last step time.
    times_s
        ``(n,)`` strictly increasing step times (s), the first one 0.
    points_m
        ``(n, 3)`` set points (m).
    """

    name: str
    duration_s: float
    times_s: NDArray[np.float64]
    points_m: NDArray[np.float64]

    def __post_init__(self) -> None:
        times = np.asarray(self.times_s, dtype=float).reshape(-1)
        points = np.asarray(self.points_m, dtype=float)
        if points.shape != (times.size, 3):
            raise ParameterError(
                f"step points of shape {points.shape} do not match {times.size} step times"
            )
        if times.size == 0 or times[0] != 0.0:
            raise ParameterError(f"the first step time must be 0 s, got {times[:1].tolist()}")
        if np.any(np.diff(times) <= 0.0) or not np.all(np.isfinite(times)):
            raise ParameterError(f"step times must increase strictly: {times.tolist()}")
        if not np.all(np.isfinite(points)):
            raise ParameterError("step set points must be finite")
        if not self.duration_s >= times[-1]:
            raise ParameterError(
                f"duration_s = {self.duration_s!r} ends before the last step at {times[-1]!r} s"
            )
        object.__setattr__(self, "times_s", times)
        object.__setattr__(self, "points_m", points)

    def sample(self, t: ArrayLike) -> ReferenceSample:
        """The set point in force at each time ``t`` (s), with zero derivatives."""
        times = np.atleast_1d(np.asarray(t, dtype=float))
        index = np.clip(np.searchsorted(self.times_s, times, side="right") - 1, 0, None)
        zeros = np.zeros((times.size, 3))
        return ReferenceSample(
            t=times, position=self.points_m[index], velocity=zeros, acceleration=zeros.copy()
        )
