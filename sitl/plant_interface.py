"""What a plant is to its callers: the values that cross it, the protocol, the shared rules.

The SITL's vehicles, the in-process evaluation (``gs eval``) and the two plants
(:class:`sitl.dynamics.Plant`, :class:`sitl.rotorpy_plant.RotorpyPlant`) meet here: the
command a plant holds (:class:`AttitudeTarget`), the state it reaches
(:class:`PlantState`), the mocap's measurement of it (:class:`PoseSample`), the
:class:`PlantModel` protocol both plants honour, and the two rules both apply the same
way (a start position above the floor, :func:`check_start`; the fixed time grid,
:func:`grid_steps`). Frames and units are :mod:`sitl.dynamics`'s (NED/FRD).

Why apart from the plant: these are read by every module that touches a plant (the
telemetry, the PX4 modes, the QTM server, the Crazyflie firmware), none of which needs
the integrator; and rotorpy's plant takes them without importing the native one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sitl import quaternion as quat
from sitl.profiles import VehicleProfile

__all__ = [
    "AttitudeTarget",
    "PlantModel",
    "PlantState",
    "PlantUnavailableError",
    "PoseSample",
    "check_start",
    "frozen_array",
    "grid_steps",
]

_GRID_TOLERANCE = 1e-9
"""Fraction of a step by which a requested time may fall short of a grid point."""


@dataclass(frozen=True)
class AttitudeTarget:
    """An attitude + collective thrust command, as in MAVLink ``SET_ATTITUDE_TARGET``.

    Attributes
    ----------
    q_ned_frd : tuple of 4 float
        ``(w, x, y, z)``, rotation from LOCAL_NED to BODY_FRD (need not be normalised).
    thrust : float
        Normalised collective thrust in ``[0, 1]`` (1.0 = ``thrust_max``).
    """

    q_ned_frd: tuple[float, float, float, float] = quat.IDENTITY
    thrust: float = 0.0

    def __post_init__(self) -> None:
        q = self.q_ned_frd
        if len(q) != 4 or not (
            math.isfinite(q[0])
            and math.isfinite(q[1])
            and math.isfinite(q[2])
            and math.isfinite(q[3])
        ):
            raise ValueError(
                f"AttitudeTarget.q_ned_frd = {self.q_ned_frd!r} is not a finite "
                "(w, x, y, z) quaternion"
            )
        quat.normalize(self.q_ned_frd)  # raises on a zero quaternion
        if not (math.isfinite(self.thrust) and 0.0 <= self.thrust <= 1.0):
            raise ValueError(f"AttitudeTarget.thrust = {self.thrust!r} is outside [0, 1]")

    @classmethod
    def from_euler(
        cls, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float
    ) -> AttitudeTarget:
        """A target from ZYX Euler angles in NED/FRD (roll right-wing-down, pitch nose-up)."""
        return cls(quat.from_euler(roll_rad, pitch_rad, yaw_rad), thrust)


@dataclass(frozen=True)
class PlantState:
    """The true state of the plant at one instant.

    Attributes
    ----------
    time_s : float
        Simulation time, s.
    position_ned : numpy.ndarray
        Shape (3,), m, read-only.
    velocity_ned : numpy.ndarray
        Shape (3,), m/s, read-only.
    q_ned_frd : tuple of 4 float
        ``(w, x, y, z)``, unit quaternion, rotation from LOCAL_NED to BODY_FRD.
    on_ground : bool
        True while the vehicle rests on the floor ``z_ned = 0``.
    thrust_norm : float
        The normalised thrust actually produced now (after the motor lag), 0..1.
    """

    time_s: float
    position_ned: np.ndarray
    velocity_ned: np.ndarray
    q_ned_frd: tuple[float, float, float, float]
    on_ground: bool
    thrust_norm: float = 0.0


@dataclass(frozen=True)
class PoseSample:
    """A mocap measurement: the pose at ``time_s`` (``latency`` before it was taken), noisy.

    Attributes
    ----------
    time_s : float
        Simulation time the pose describes, s.
    position_ned : numpy.ndarray
        Shape (3,), m, read-only.
    q_ned_frd : tuple of 4 float
        ``(w, x, y, z)`` unit quaternion, rotation from LOCAL_NED to BODY_FRD.
    """

    time_s: float
    position_ned: np.ndarray
    q_ned_frd: tuple[float, float, float, float]


def frozen_array(values: Sequence[float] | Sequence[Sequence[float]]) -> np.ndarray:
    """``values`` as a read-only float array (a state's or a pose's vectors)."""
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


class PlantUnavailableError(ValueError):
    """A profile whose plant cannot be built here (an optional package is missing)."""


class PlantModel(Protocol):
    """What the SITL and the in-process evaluation need of a plant (:class:`sitl.dynamics.Plant`,
    :class:`sitl.rotorpy_plant.RotorpyPlant`)."""

    @property
    def profile(self) -> VehicleProfile: ...

    @property
    def time_s(self) -> float: ...

    @property
    def state(self) -> PlantState: ...

    def step(self, target: AttitudeTarget, duration_s: float) -> PlantState: ...

    def step_to(self, target: AttitudeTarget, time_s: float) -> PlantState: ...

    def step_to_measuring(
        self, target: AttitudeTarget, time_s: float, pose_times_s: Sequence[float]
    ) -> list[PoseSample]: ...

    def measure_pose(self) -> PoseSample: ...


def check_start(
    position_ned: tuple[float, float, float] | np.ndarray,
) -> tuple[float, float, float]:
    """``position_ned`` as 3 floats; raises ``ValueError`` naming it when it is not finite
    or below the ground."""
    p = tuple(float(c) for c in position_ned)
    if len(p) != 3 or not all(math.isfinite(c) for c in p):
        raise ValueError(f"position_ned = {position_ned!r} is not 3 finite numbers")
    if p[2] > 0.0:
        raise ValueError(f"position_ned z = {p[2]!r} is below the ground (z_ned > 0)")
    return p  # type: ignore[return-value]


def grid_steps(time_s: float, step_s: float) -> int:
    """The last point ``n`` of the grid ``n * step_s`` at or before ``time_s``."""
    return math.floor(time_s / step_s + _GRID_TOLERANCE)
