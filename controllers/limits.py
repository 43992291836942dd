"""The input limits of the quadcopter: the parameters of the box U (``eq:orginal_input_constr``).

Defaults are Table I of the paper: ``g = 9.81 m/s^2``, ``T_max = 2 g = 19.62 m/s^2``,
``theta_max = phi_max = 10 deg``. The paper prints ``0.1745 rad``; we use ``10 deg``
exactly, which is what reproduces Table II's boxes in the third decimal (0.1745 rad
instead would show in the third decimal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.errors import ParameterError
from controllers.flatness import GRAVITY


@dataclass(frozen=True)
class InputLimits:
    """Bounds of the input box ``U``; every field in SI units.

    Attributes
    ----------
    thrust_max
        ``T_max``, mass-normalised thrust bound (m/s^2). Must exceed ``g`` to hover.
    roll_max_rad, pitch_max_rad
        ``phi_max``, ``theta_max`` (rad), each in ``(0, pi/2)``.
    g
        Gravity (m/s^2).
    """

    thrust_max: float = 2.0 * GRAVITY
    roll_max_rad: float = math.radians(10.0)
    pitch_max_rad: float = math.radians(10.0)
    g: float = GRAVITY

    def __post_init__(self) -> None:
        for name in ("thrust_max", "roll_max_rad", "pitch_max_rad", "g"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ParameterError(f"{name} = {value!r} is not finite")
        if self.g <= 0.0:
            raise ParameterError(f"g = {self.g!r} m/s^2 must be positive")
        if self.thrust_max <= self.g:
            raise ParameterError(
                f"thrust_max = {self.thrust_max!r} m/s^2 must exceed g = {self.g!r}: "
                "the vehicle could not hover"
            )
        for name in ("roll_max_rad", "pitch_max_rad"):
            value = getattr(self, name)
            if not 0.0 < value < math.pi / 2:
                raise ParameterError(f"{name} = {value!r} rad must lie in (0, pi/2)")

    @property
    def tilt_max_rad(self) -> float:
        """``eps_max = min(theta_max, phi_max)`` of ``eq:constraint_convex`` (rad)."""
        return min(self.roll_max_rad, self.pitch_max_rad)
