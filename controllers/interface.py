"""The one interface every controller honours: ``reset()`` and ``step(state, t)``.

A controller is a pure object (no I/O, no threads): the loop hands it the estimated
state and the time, it returns a :class:`ControlResult` whose ``u`` is always finite and
inside ``U`` (``eq:orginal_input_constr``), whatever happened in its solver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from types import MappingProxyType
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import ParameterError
from controllers.qp.result import SolveStatus


@dataclass(frozen=True, eq=False)
class VehicleState:
    """The estimated state the controllers act on.

    Attributes
    ----------
    xi
        ``(6,)`` position (m) and velocity (m/s) in the z-up world frame (x forward,
        y left), read-only.
    yaw_rad
        Measured yaw ``psi`` (rad).
    disturbance
        ``(3,)`` estimated constant acceleration (m/s^2, world frame) that acts on top of
        the commanded one: ``sigma'' = v + d`` (thrust mismatch, drag, wind). Zero by
        default; the MPCs compensate it (offset-free tracking).
    """

    xi: NDArray[np.float64]
    yaw_rad: float = 0.0
    disturbance: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        xi = np.array(self.xi, dtype=float)
        if xi.shape != (6,):
            raise ParameterError(f"state xi has shape {xi.shape}, expected (6,)")
        if not np.isfinite(xi).all():  # the method: no dispatch through np.all
            raise ParameterError(f"state xi = {xi.tolist()} is not finite")
        yaw = float(self.yaw_rad)
        if not math.isfinite(yaw):
            raise ParameterError(f"yaw_rad = {self.yaw_rad!r} is not finite")
        xi.setflags(write=False)
        object.__setattr__(self, "xi", xi)
        object.__setattr__(self, "yaw_rad", yaw)
        d = np.zeros(3) if self.disturbance is None else np.array(self.disturbance, dtype=float)
        if d.shape != (3,) or not np.isfinite(d).all():
            raise ParameterError(f"disturbance = {self.disturbance!r} must be 3 finite values")
        d.setflags(write=False)
        object.__setattr__(self, "disturbance", d)

    @classmethod
    def from_parts(
        cls,
        position: ArrayLike,
        velocity: ArrayLike,
        yaw_rad: float = 0.0,
        disturbance: ArrayLike | None = None,
    ) -> VehicleState:
        """A state from position ``(3,)`` (m) and velocity ``(3,)`` (m/s)."""
        xi = np.concatenate([np.ravel(position), np.ravel(velocity)])
        return cls(xi, yaw_rad, None if disturbance is None else np.asarray(disturbance))

    @property
    def position(self) -> NDArray[np.float64]:
        """``(3,)`` position (m)."""
        return self.xi[:3]

    @property
    def velocity(self) -> NDArray[np.float64]:
        """``(3,)`` velocity (m/s)."""
        return self.xi[3:]


class FallbackKind(StrEnum):
    """Which input a step returned when its own solution could not be used."""

    NONE = "none"
    SHIFTED_PLAN = "shifted_plan"
    HOVER = "hover"


@dataclass(frozen=True, eq=False)
class ControlResult:
    """What one controller step did (after qpsolvers' ``Solution``).

    Attributes
    ----------
    v
        ``(3,)`` flat input (m/s^2, world frame): the acceleration the step asks for
        (for PWA-MPC, ``h_psi(u)`` at the measured yaw).
    u
        ``(3,)`` ``(T, roll, pitch)`` (m/s^2, rad, rad); always finite and inside ``U``.
    status
        Status of this step's solve; :attr:`SolveStatus.SOLVED` unless it failed.
    iterations
        Solver iterations of this step's solve.
    solve_time_s
        Wall time of the backend call (data update and solve), s.
    step_time_s
        Wall time of the whole step, s.
    fallback
        Whether ``u`` is a fallback rather than this step's solution.
    fallback_kind
        :class:`FallbackKind`: the previous plan shifted to ``t``, else hover.
    reason
        Why the fallback was used (empty when it was not).
    plan
        ``(Np, 3)`` the planned decision sequence for ``t, t + ts, ...`` in
        ``plan_space``; for a fallback, the previous plan shifted to ``t`` and padded
        with the hover input.
    plan_space
        ``"v"`` (flat inputs, world frame; FB-MPC) or ``"u"`` (``(T, roll, pitch)``;
        PWA-MPC).
    clipped
        Whether ``u`` was moved onto ``U`` from within the tolerance of
        :class:`controllers.input_guard.InputGuard` (solver round-off).
    predicted_acceleration
        ``(3,)`` the mean acceleration (m/s^2, world frame) over ``[t, t + ts]`` that the
        controller's model predicts from this command (a lag-aware model reaches ``v``
        only through the vehicle's lag), or ``None``: ``v`` itself, the paper's model.
        See :attr:`acceleration`.
    """

    v: NDArray[np.float64]
    u: NDArray[np.float64]
    status: SolveStatus
    iterations: int
    solve_time_s: float
    step_time_s: float
    fallback: bool
    fallback_kind: FallbackKind
    reason: str
    plan: NDArray[np.float64]
    plan_space: str
    clipped: bool = False
    predicted_acceleration: NDArray[np.float64] | None = None

    @classmethod
    def solved(
        cls,
        v: NDArray[np.float64],
        u: NDArray[np.float64],
        status: SolveStatus,
        iterations: int,
        solve_time_s: float,
        step_time_s: float,
        plan: NDArray[np.float64],
        clipped: bool,
        predicted_acceleration: NDArray[np.float64] | None,
    ) -> ControlResult:
        """The result of a step whose own solution is used (``fallback=False``, plan in
        ``"v"``): the object the constructor builds, its fields set at once rather than
        one frozen ``__setattr__`` each (2 us of the 7 us an MPC step adds to its solve), the
        constant ones copied from :data:`_SOLVED_CONSTANTS` (0.4 us less than as
        keywords)."""
        result = object.__new__(cls)
        fields = result.__dict__
        fields.update(_SOLVED_CONSTANTS)  # one C-level copy of the constant fields
        fields["v"] = v
        fields["u"] = u
        fields["status"] = status
        fields["iterations"] = iterations
        fields["solve_time_s"] = solve_time_s
        fields["step_time_s"] = step_time_s
        fields["plan"] = plan
        fields["clipped"] = clipped
        fields["predicted_acceleration"] = predicted_acceleration
        return result

    @property
    def acceleration(self) -> NDArray[np.float64]:
        """``(3,)`` what the vehicle is expected to achieve over the next sample (m/s^2):
        :attr:`predicted_acceleration`, or ``v`` when the model has no lag. An estimator
        that takes the commanded acceleration as its known input should be told this."""
        return self.v if self.predicted_acceleration is None else self.predicted_acceleration


@dataclass(frozen=True)
class ControllerCounts:
    """Counters since the last ``reset()``.

    Attributes
    ----------
    steps
        Steps taken.
    fallbacks
        Steps that returned a fallback (``shifted_plan + hover``).
    shifted_plan, hover
        Fallbacks of each kind.
    outside_u
        Solutions the solver called optimal but whose ``u`` was outside ``U``.
    non_finite
        Solutions the solver called optimal but that were not finite.
    clipped
        Solutions within round-off of ``U`` moved onto it.
    """

    steps: int = 0
    fallbacks: int = 0
    shifted_plan: int = 0
    hover: int = 0
    outside_u: int = 0
    non_finite: int = 0
    clipped: int = 0


@runtime_checkable
class Controller(Protocol):
    """A controller: ``reset()``, then ``step(state, t)`` once per sample.

    Attributes
    ----------
    name
        Short name for logs and tables.
    sample_time_s
        The sample time ``ts`` (s) it was designed for.
    """

    name: str
    sample_time_s: float

    def reset(self) -> None:
        """Forget plans, warm starts and counters: the next step is a first step."""
        ...

    def step(self, state: VehicleState, t: float) -> ControlResult:
        """The input for ``state`` at time ``t`` (s, on the reference's clock)."""
        ...

    @property
    def stats(self) -> ControllerCounts:
        """Counters since the last reset."""
        ...


_SOLVED_CONSTANTS = MappingProxyType(
    {"fallback": False, "fallback_kind": FallbackKind.NONE, "reason": "", "plan_space": "v"}
)
"""The fields of :meth:`ControlResult.solved` that are the same in every such result."""
