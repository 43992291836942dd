r"""References made of one sinusoid per axis, with analytic derivatives: Ref. 3 and Ref. 4.

Each axis is

.. math::
    \sigma_i(t) = a_i \sin(\omega_i t + \varphi_i) + c_i,\qquad
    \dot\sigma_i = a_i \omega_i \cos(\cdot),\qquad
    \ddot\sigma_i = -a_i \omega_i^2 \sin(\cdot),

so a cosine is a sine with phase :math:`\pi/2` and a constant axis has ``a_i = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import ParameterError
from controllers.references.base import ReferenceSample


@dataclass(frozen=True, eq=False)
class SinusoidalReference:
    """``sigma_i(t) = amplitude_i sin(rate_i t + phase_i) + offset_i`` on ``[0, duration_s]``.

    Before 0 the reference holds ``sigma(0)``, after ``duration_s`` it holds
    ``sigma(duration_s)``, both with zero velocity and acceleration (the protocol's hover).

    Attributes
    ----------
    name
        Short name.
    duration_s
        Length of the trajectory (s).
    amplitude_m, rate_rad_s, phase_rad, offset_m
        ``(3,)`` each: ``a_i`` (m), ``omega_i`` (rad/s), ``varphi_i`` (rad), ``c_i`` (m).
    """

    name: str
    duration_s: float
    amplitude_m: NDArray[np.float64]
    rate_rad_s: NDArray[np.float64]
    phase_rad: NDArray[np.float64]
    offset_m: NDArray[np.float64]

    def __post_init__(self) -> None:
        for field in ("amplitude_m", "rate_rad_s", "phase_rad", "offset_m"):
            value = np.asarray(getattr(self, field), dtype=float)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise ParameterError(f"{field} = {value.tolist()!r} must be 3 finite numbers")
            object.__setattr__(self, field, value)
        if not (np.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ParameterError(f"duration_s = {self.duration_s!r} must be positive")

    def sample(self, t: ArrayLike) -> ReferenceSample:
        """The reference and its analytic derivatives at the times ``t`` (s)."""
        times = np.atleast_1d(np.asarray(t, dtype=float))
        inside = ((times >= 0.0) & (times <= self.duration_s))[:, None]
        clamped = np.clip(times, 0.0, self.duration_s)[:, None]
        angle = self.rate_rad_s * clamped + self.phase_rad
        a, w = self.amplitude_m, self.rate_rad_s
        return ReferenceSample(
            t=times,
            position=a * np.sin(angle) + self.offset_m,
            velocity=np.where(inside, a * w * np.cos(angle), 0.0),
            acceleration=np.where(inside, -a * w**2 * np.sin(angle), 0.0),
        )
