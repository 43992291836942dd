"""The one interface every reference trajectory honours.

A reference is a time-parameterised flat output ``sigma(t)`` (position, m, z-up world)
with its first two derivatives. ``sigma''`` is the flat input reference ``v_ref``; the
nominal inputs follow from the flat representation ``eq:flat_rep``:
``u_ref = controllers.flatness.phi_psi(acceleration, yaw)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class ReferenceSample:
    """A reference sampled at ``n`` instants.

    Attributes
    ----------
    t
        ``(n,)`` times (s).
    position, velocity, acceleration
        ``(n, 3)`` each: ``sigma`` (m), ``sigma'`` (m/s), ``sigma''`` (m/s^2).
    """

    t: NDArray[np.float64]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]

    @property
    def xi(self) -> NDArray[np.float64]:
        """``(n, 6)`` state reference ``(sigma, sigma')`` of the discrete model."""
        return np.concatenate([self.position, self.velocity], axis=-1)


@runtime_checkable
class Reference(Protocol):
    """A time-parameterised flat output.

    ``sample(t)`` accepts a scalar or an array of times; before 0 it holds the start
    point and after ``duration_s`` the end point, both with zero velocity and
    acceleration (a hover).
    """

    name: str
    duration_s: float

    def sample(self, t: ArrayLike) -> ReferenceSample:
        """The reference at the times ``t`` (s)."""
        ...
