r"""In-process closed-loop evaluation: a reference, a controller and the plant (paper §IV-C).

One run, :func:`run_closed_loop`, flies a controller from ``controllers`` against the
plant of ``sitl.dynamics`` with the same conversions as over MAVLink
(:mod:`links.frames`), in lockstep: each control period the controller sees the state,
its ``u = (T, roll, pitch)`` and the commanded yaw (0, as in the paper's experiments) go
to the plant as ``SET_ATTITUDE_TARGET``'s quaternion and normalised thrust, and the
plant is advanced by ``ts``. The controller's computation takes no simulated time.

Start: the plant is placed at the reference's start point, level, at rest, with zero
yaw. The plant's motors start at zero thrust, so the loop first flies a settling period
of :data:`SETTLE_S` seconds on the reference's pre-start hold (every reference holds
its start point before ``t = 0``); the run proper, and every metric, starts at ``t = 0``
of the reference, with the vehicle hovering at its start point.

State fed to the controller, ``xi = (position, velocity)`` in our z-up frame:

* ``"true"``: the plant's true position and velocity (NED -> z-up by :mod:`links.frames`).
* ``"mocap"``: what a station without a full estimator would have: the plant's mocap
  pose (with the profile's noise and latency) sampled at :data:`MOCAP_RATE_HZ`, the
  velocity and position from a least-squares line through the last
  :data:`MOCAP_WINDOW` poses, evaluated at the control instant (a stand-in until
  ``groundstation.estimator`` exists).
* ``"auto"`` (default): ``"true"`` on the noise-free ``ideal`` profile, else ``"mocap"``.

End: every reference stops at its end point (it holds it, at rest), and the MPC sees
that stop one horizon ``Np ts`` ahead and brakes for it; the metrics of a run cover
``0 <= t <= duration`` and so include that braking, as they include the start.
:meth:`RunResult.metrics_between` gives the metrics of a window (e.g. the steady
tracking between the start transient and the last horizon).

Metrics (:class:`RunMetrics`) use the true position at the control instants: the
tracking error :math:`e_q = q^\mathrm{ref} - q` per axis, its RMS per axis and in total
(:math:`\sqrt{\overline{\lVert e \rVert^2}}`), the largest :math:`\lVert e \rVert`, the
share of steps whose ``u`` lies on the boundary of ``U`` (within
:data:`BOUNDARY_REL_TOL` of a bound's range), the controller's whole step time (median,
p99) and the fallbacks.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.constraint_sets import SET_NAMES, YAW_FRAME_SETS, build_constraint_set
from controllers.errors import ControllersError
from controllers.fbmpc import FBMPC
from controllers.input_sets import in_u
from controllers.interface import Controller, ControlResult
from controllers.interface import VehicleState as ControllerState
from controllers.limits import InputLimits
from controllers.presets import get_preset
from controllers.pwampc import PWAMPC
from controllers.references import Reference, get_reference, reference_names
from links.frames import (
    attitude_target_from_flu,
    euler_flu_from_quaternion_ned_frd,
    world_flu_to_ned,
    world_ned_to_flu,
)
from sitl.dynamics import PROFILES, AttitudeTarget, Plant

SETTLE_S = 2.0
"""Seconds of hover on the reference's start point flown before ``t = 0`` (see above)."""

MOCAP_RATE_HZ = 100.0
"""Rate of the emulated mocap poses in the ``"mocap"`` state source (Hz)."""

MOCAP_WINDOW = 5
"""Poses in the least-squares line of the ``"mocap"`` state source (40 ms at 100 Hz)."""

BOUNDARY_REL_TOL = 1e-3
"""A bound of ``U`` counts as reached within this fraction of its range (saturation)."""

COMMANDED_YAW_RAD = 0.0
"""The commanded yaw: 0, as in the paper's experiments (§IV-C)."""

CONTROLLER_NAMES = ("fbmpc", "pwampc")
"""Controllers :func:`run_closed_loop` can build."""


STATE_SOURCES = ("auto", "true", "mocap")
"""Where the controller's state comes from (module docstring)."""


class EvaluationError(ValueError):
    """A run that cannot be set up (unknown name, bad option); the message names it."""


@dataclass(frozen=True)
class RunSpec:
    """What to fly.

    Attributes
    ----------
    reference
        ``"ref1"``..``"ref4"`` or a way-point file.
    controller
        ``"fbmpc"`` or ``"pwampc"``.
    constraint_set
        FB-MPC's set: ``"sv"`` (default), ``"pv"``, ``"bv"``, ``"inscribed"``, ``"yaw"``.
    profile
        Plant profile (``sitl.dynamics.PROFILES``).
    backend
        QP backend (``"daqp"``, ``"osqp"``) or ``None`` for the controller's default.
    seed
        Seeds the plant's noise and gusts.
    duration_s
        Length of the run (s) or ``None`` for the reference's duration.
    state_source
        ``"auto"``, ``"true"`` or ``"mocap"`` (module docstring).
    """

    reference: str
    controller: str = "fbmpc"
    constraint_set: str = "sv"
    profile: str = "crazyflie"
    backend: str | None = None
    seed: int = 0
    duration_s: float | None = None
    state_source: str = "auto"

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLER_NAMES:
            raise EvaluationError(
                f"unknown controller {self.controller!r}: use one of {', '.join(CONTROLLER_NAMES)}"
            )
        if self.constraint_set not in SET_NAMES:
            raise EvaluationError(
                f"unknown constraint set {self.constraint_set!r}: use one of {', '.join(SET_NAMES)}"
            )
        if self.profile not in PROFILES:
            raise EvaluationError(
                f"unknown profile {self.profile!r}: use one of {', '.join(PROFILES)}"
            )
        if self.state_source not in STATE_SOURCES:
            raise EvaluationError(
                f"unknown state source {self.state_source!r}: use one of {', '.join(STATE_SOURCES)}"
            )
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0.0
        ):
            raise EvaluationError(f"duration_s = {self.duration_s!r} must be positive")

    @property
    def label(self) -> str:
        """Short name for tables and legends, e.g. ``"FB-MPC(S_v)"``, ``"PWA-MPC"``."""
        if self.controller == "pwampc":
            return "PWA-MPC"
        names = {"sv": "S_v", "pv": "P_v", "bv": "B_v", "inscribed": "inscribed", "yaw": "yaw"}
        return f"FB-MPC({names[self.constraint_set]})"


@dataclass(frozen=True, eq=False)
class RunTrace:
    """Per control step of the run proper (``t >= 0``), arrays of ``n`` rows.

    Attributes
    ----------
    t
        ``(n,)`` reference time (s).
    position, velocity
        ``(n, 3)`` true position (m) and velocity (m/s), z-up.
    position_ref
        ``(n, 3)`` reference position (m).
    v
        ``(n, 3)`` the flat input the controller asked for (m/s^2).
    u
        ``(n, 3)`` ``(T, roll, pitch)`` sent (m/s^2, rad).
    yaw
        ``(n,)`` measured yaw (rad).
    step_time_s
        ``(n,)`` wall time of each controller step (s).
    fallback
        ``(n,)`` whether the step returned a fallback.
    status
        ``(n,)`` the solver status of each step (strings).
    """

    t: NDArray[np.float64]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    position_ref: NDArray[np.float64]
    v: NDArray[np.float64]
    u: NDArray[np.float64]
    yaw: NDArray[np.float64]
    step_time_s: NDArray[np.float64]
    fallback: NDArray[np.bool_]
    status: NDArray[np.str_]

    @property
    def error(self) -> NDArray[np.float64]:
        """``(n, 3)`` tracking error ``e_q = q_ref - q`` (m)."""
        return self.position_ref - self.position


@dataclass(frozen=True)
class RunMetrics:
    """The paper's numbers for one run (module docstring).

    Attributes
    ----------
    rms_m
        ``(x, y, z)`` RMS tracking error (m).
    rms_total_m
        RMS of the error's norm (m).
    max_error_m
        Largest error norm (m).
    saturation_share
        Share of steps with ``u`` on the boundary of ``U``.
    outside_u
        Steps whose ``u`` was outside ``U`` (must be 0).
    step_time_median_s, step_time_p99_s
        Controller step wall time (s).
    fallbacks
        Steps that returned a fallback.
    steps
        Steps counted.
    from_s
        Start of the window the metrics cover (s of reference time).
    """

    rms_m: tuple[float, float, float]
    rms_total_m: float
    max_error_m: float
    saturation_share: float
    outside_u: int
    step_time_median_s: float
    step_time_p99_s: float
    fallbacks: int
    steps: int
    from_s: float


@dataclass(frozen=True, eq=False)
class RunResult:
    """One evaluated run.

    Attributes
    ----------
    spec
        What was flown.
    sample_time_s, horizon
        The controller's ``ts`` (s) and ``Np``.
    limits
        The input box ``U`` the run was held against.
    trace
        The per-step record of the run proper.
    metrics
        The metrics over the whole run proper (``t >= 0``).
    """

    spec: RunSpec
    sample_time_s: float
    horizon: int
    limits: InputLimits
    trace: RunTrace
    metrics: RunMetrics = field(repr=False)

    def metrics_between(self, from_s: float, to_s: float = math.inf) -> RunMetrics:
        """The metrics over ``from_s <= t <= to_s`` only (e.g. after the start transient)."""
        t = self.trace.t
        return compute_metrics(
            self.trace, self.limits, mask=(t >= from_s) & (t <= to_s), from_s=from_s
        )

    def to_json(self) -> dict[str, Any]:
        """Spec, ``ts``, ``Np`` and metrics as JSON-ready values."""
        return {
            "spec": asdict(self.spec),
            "label": self.spec.label,
            "sample_time_s": self.sample_time_s,
            "horizon": self.horizon,
            "metrics": asdict(self.metrics),
        }


# ----- one run ---------------------------------------------------------------------------------


def run_closed_loop(spec: RunSpec, limits: InputLimits | None = None) -> RunResult:
    """Fly ``spec`` in-process (module docstring) and return the trace and metrics.

    Raises
    ------
    EvaluationError
        A name that the reference registry or the controllers do not know.
    """
    limits = InputLimits() if limits is None else limits
    try:
        reference = get_reference(spec.reference)
    except ValueError as exc:
        raise EvaluationError(str(exc)) from exc
    controller, horizon = build_controller(spec, reference, limits)
    profile = PROFILES[spec.profile]
    source = spec.state_source
    if source == "auto":
        source = "true" if spec.profile == "ideal" else "mocap"

    ts = float(controller.sample_time_s)
    duration = reference.duration_s if spec.duration_s is None else spec.duration_s
    start = reference.sample(0.0).position[0]
    plant = Plant(profile, seed=spec.seed, position_ned=world_flu_to_ned(start), yaw_rad=0.0)
    estimator = _MocapEstimator(plant) if source == "mocap" else None
    controller.reset()

    n_settle = int(round(SETTLE_S / ts))
    n_run = int(math.floor(duration / ts + 1e-9)) + 1
    rows: list[tuple[Any, ...]] = []
    for k in range(-n_settle, n_run):
        t = k * ts
        true = plant.state
        position = world_ned_to_flu(true.position_ned)
        velocity = world_ned_to_flu(true.velocity_ned)
        yaw = float(euler_flu_from_quaternion_ned_frd(np.asarray(true.q_ned_frd))[2])
        if estimator is not None:
            est_position, est_velocity, yaw = estimator.estimate()
        else:
            est_position, est_velocity = position, velocity
        state = ControllerState.from_parts(est_position, est_velocity, yaw)
        tic = time.perf_counter()
        result: ControlResult = controller.step(state, t)
        step_time = time.perf_counter() - tic
        thrust, roll, pitch = (float(c) for c in result.u)
        command = attitude_target_from_flu(
            thrust, roll, pitch, COMMANDED_YAW_RAD, thrust_max=limits.thrust_max
        )
        target = AttitudeTarget(tuple(float(c) for c in command.q_ned_frd), command.thrust_norm)
        if k >= 0:
            rows.append(
                (
                    t,
                    position,
                    velocity,
                    reference.sample(t).position[0],
                    np.asarray(result.v),
                    np.asarray(result.u),
                    yaw,
                    step_time,
                    bool(result.fallback),
                    str(result.status),
                )
            )
        if estimator is not None:
            estimator.advance(target, ts)
        else:
            plant.step(target, ts)

    columns = list(zip(*rows, strict=True))
    trace = RunTrace(
        t=np.array(columns[0]),
        position=np.array(columns[1]),
        velocity=np.array(columns[2]),
        position_ref=np.array(columns[3]),
        v=np.array(columns[4]),
        u=np.array(columns[5]),
        yaw=np.array(columns[6]),
        step_time_s=np.array(columns[7]),
        fallback=np.array(columns[8], dtype=bool),
        status=np.array(columns[9]),
    )
    metrics = compute_metrics(trace, limits)
    return RunResult(
        spec=spec, sample_time_s=ts, horizon=horizon, limits=limits, trace=trace, metrics=metrics
    )


def compute_metrics(
    trace: RunTrace,
    limits: InputLimits,
    mask: NDArray[np.bool_] | None = None,
    from_s: float = 0.0,
) -> RunMetrics:
    """The metrics of ``trace`` over the steps in ``mask`` (all by default)."""
    keep = np.ones(trace.t.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if not np.any(keep):
        raise EvaluationError(f"no control step at or after {from_s!r} s to evaluate")
    error = trace.error[keep]
    u = trace.u[keep]
    norm = np.linalg.norm(error, axis=1)
    rms = np.sqrt(np.mean(error**2, axis=0))
    times = trace.step_time_s[keep]
    return RunMetrics(
        rms_m=(float(rms[0]), float(rms[1]), float(rms[2])),
        rms_total_m=float(np.sqrt(np.mean(norm**2))),
        max_error_m=float(np.max(norm)),
        saturation_share=float(np.mean(on_boundary_of_u(u, limits))),
        outside_u=int(np.sum(~in_u(u, limits, tol=1e-9))),
        step_time_median_s=float(np.median(times)),
        step_time_p99_s=float(np.percentile(times, 99)),
        fallbacks=int(np.sum(trace.fallback[keep])),
        steps=int(np.sum(keep)),
        from_s=float(from_s),
    )


def on_boundary_of_u(u: NDArray[np.float64], limits: InputLimits) -> NDArray[np.bool_]:
    """Per row of ``u`` ``(n, 3)``: whether some bound of ``U`` is reached (saturation)."""
    thrust, roll, pitch = u[:, 0], u[:, 1], u[:, 2]
    tol_t = BOUNDARY_REL_TOL * limits.thrust_max
    return (
        (thrust <= tol_t)
        | (thrust >= limits.thrust_max - tol_t)
        | (np.abs(roll) >= limits.roll_max_rad * (1 - 2 * BOUNDARY_REL_TOL))
        | (np.abs(pitch) >= limits.pitch_max_rad * (1 - 2 * BOUNDARY_REL_TOL))
    )


# ----- the paper's matrix ----------------------------------------------------------------------


def paper_matrix(
    profile: str = "crazyflie",
    backend: str | None = None,
    seed: int = 0,
    duration_s: float | None = None,
) -> tuple[RunSpec, ...]:
    """The runs of §IV-C: Ref. 1-4 with FB-MPC (S_v) and PWA-MPC, and FB-MPC with B_v on
    Ref. 4 (the comparison with the box of Greeff 2018)."""
    specs = []
    for ref in ("ref1", "ref2", "ref3", "ref4"):
        for controller in ("fbmpc", "pwampc"):
            specs.append(RunSpec(ref, controller, "sv", profile, backend, seed, duration_s))
    specs.append(RunSpec("ref4", "fbmpc", "bv", profile, backend, seed, duration_s))
    return tuple(specs)


def format_table(results: list[RunResult]) -> str:
    """One text table: a row per run with every metric (errors in mm, times in µs)."""
    header = (
        f"{'reference':<10} {'controller':<14} {'ts':>5} {'Np':>3} {'rms x':>7} {'rms y':>7} "
        f"{'rms z':>7} {'rms':>7} {'max':>7} {'sat %':>6} {'med µs':>7} {'p99 µs':>7} "
        f"{'fallb':>5}"
    )
    lines = [header, "-" * len(header)]
    for result in results:
        m = result.metrics
        rx, ry, rz = (1e3 * c for c in m.rms_m)
        lines.append(
            f"{Path(result.spec.reference).stem:<10} {result.spec.label:<14} "
            f"{result.sample_time_s:>5.2f} {result.horizon:>3d} {rx:>7.2f} {ry:>7.2f} {rz:>7.2f} "
            f"{1e3 * m.rms_total_m:>7.2f} {1e3 * m.max_error_m:>7.2f} "
            f"{100 * m.saturation_share:>6.1f} {1e6 * m.step_time_median_s:>7.0f} "
            f"{1e6 * m.step_time_p99_s:>7.0f} {m.fallbacks:>5d}"
        )
    lines.append(
        "errors in mm (e_q = q_ref - q, true position, t >= 0); step times of the "
        "whole controller step"
    )
    return "\n".join(lines)


# ----- the controllers -------------------------------------------------------------------------


def build_controller(
    spec: RunSpec, reference: Reference, limits: InputLimits
) -> tuple[Controller, int]:
    """The controller of ``spec`` with its Table III preset (:mod:`controllers.presets`),
    and its horizon ``Np``. A way-point file uses Ref. 1's preset (it is smoothed the
    same way)."""
    preset_reference = reference.name if reference.name in reference_names() else "ref1"
    options: dict[str, Any] = {"limits": limits}
    if spec.backend is not None:
        options["backend"] = spec.backend
    try:
        preset = get_preset(preset_reference, spec.controller)
        if spec.controller == "fbmpc":
            input_set = build_constraint_set(spec.constraint_set, limits, n0=2)
            frame = "yaw" if spec.constraint_set in YAW_FRAME_SETS else "world"
            controller: Controller = FBMPC.from_preset(
                preset, reference, input_set, frame=frame, **options
            )
        else:
            controller = PWAMPC.from_preset(preset, reference, **options)
    except ControllersError as exc:  # a bad backend name, a set that cannot be built
        raise EvaluationError(str(exc)) from exc
    return controller, preset.horizon


# ----- the stand-in estimator ------------------------------------------------------------------


class _MocapEstimator:
    """Mocap poses at :data:`MOCAP_RATE_HZ`, a least-squares line through the last
    :data:`MOCAP_WINDOW`: position and velocity at the current time (module docstring)."""

    def __init__(self, plant: Plant) -> None:
        self._plant = plant
        self._period_s = 1.0 / MOCAP_RATE_HZ
        self._times: list[float] = []
        self._positions: list[NDArray[np.float64]] = []
        self._yaws: list[float] = []
        self._sample()

    def advance(self, target: AttitudeTarget, duration_s: float) -> None:
        """Hold ``target`` for ``duration_s``, taking a pose every mocap period."""
        end = self._plant.time_s + duration_s
        while self._plant.time_s + self._period_s <= end + 1e-9:
            self._plant.step(target, self._period_s)
            self._sample()
        if end - self._plant.time_s > 1e-9:
            self._plant.step_to(target, end)

    def estimate(self) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """Position (m), velocity (m/s) and yaw (rad) now, z-up."""
        now = self._plant.time_s
        t = np.array(self._times) - now
        p = np.array(self._positions)
        if t.size < 2:
            return p[-1], np.zeros(3), self._yaws[-1]
        design = np.stack([np.ones_like(t), t], axis=1)
        coef, *_ = np.linalg.lstsq(design, p, rcond=None)
        return coef[0], coef[1], self._yaws[-1]

    def _sample(self) -> None:
        pose = self._plant.measure_pose()
        self._times.append(pose.time_s)
        self._positions.append(world_ned_to_flu(pose.position_ned))
        self._yaws.append(float(euler_flu_from_quaternion_ned_frd(np.asarray(pose.q_ned_frd))[2]))
        del self._times[:-MOCAP_WINDOW], self._positions[:-MOCAP_WINDOW], self._yaws[:-MOCAP_WINDOW]


__all__ = [
    "BOUNDARY_REL_TOL",
    "SET_NAMES",
    "RunMetrics",
    "RunResult",
    "RunSpec",
    "RunTrace",
    "compute_metrics",
    "format_table",
    "on_boundary_of_u",
    "paper_matrix",
    "run_closed_loop",
]
