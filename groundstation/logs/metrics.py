r"""The per-step record of an evaluated run and its metrics (paper §IV-C).

:class:`RunTrace` holds what happened at each control instant of a run: the true state,
the reference, the estimate the controller was given, the inputs and the controller's
timings. :func:`compute_metrics` turns it into the paper's numbers (:class:`RunMetrics`),
from the true position at the control instants: the tracking error
:math:`e_q = q^\mathrm{ref} - q` per axis, its RMS per axis and in total
(:math:`\sqrt{\overline{\lVert e \rVert^2}}`), the largest :math:`\lVert e \rVert`, the
share of steps whose ``u`` lies on the boundary of ``U`` (within
:data:`BOUNDARY_REL_TOL` of a bound's range, :func:`on_boundary_of_u`), the
controller's whole step time (median, p99) and the fallbacks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.input_sets import in_u
from controllers.limits import InputLimits

BOUNDARY_REL_TOL = 1e-3
"""A bound of ``U`` counts as reached within this fraction of its range (saturation)."""


class MetricsError(ValueError):
    """Metrics asked of an empty window; the message names it."""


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
    position_est, velocity_est
        ``(n, 3)`` the estimator's position (m) and velocity (m/s) at the control
        instant (what the controller was given when the state source is the estimator).
    disturbance
        ``(n, 3)`` the estimator's disturbance acceleration ``d`` (m/s^2), whether or not
        it was fed to the controller.
    v
        ``(n, 3)`` the flat input the controller asked for (m/s^2).
    u
        ``(n, 3)`` ``(T, roll, pitch)`` sent (m/s^2, rad).
    yaw
        ``(n,)`` yaw given to the controller (rad).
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
    position_est: NDArray[np.float64]
    velocity_est: NDArray[np.float64]
    disturbance: NDArray[np.float64]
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


def compute_metrics(
    trace: RunTrace,
    limits: InputLimits,
    mask: NDArray[np.bool_] | None = None,
    from_s: float = 0.0,
) -> RunMetrics:
    """The metrics of ``trace`` over the steps in ``mask`` (all by default).

    Raises
    ------
    MetricsError
        ``mask`` keeps no step.
    """
    keep = np.ones(trace.t.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if not np.any(keep):
        raise MetricsError(f"no control step at or after {from_s!r} s to evaluate")
    rms_m, rms_total_m, max_error_m = error_statistics(trace.error[keep])
    saturation_share, outside_u = input_statistics(trace.u[keep], limits)
    times = trace.step_time_s[keep]
    return RunMetrics(
        rms_m=rms_m,
        rms_total_m=rms_total_m,
        max_error_m=max_error_m,
        saturation_share=saturation_share,
        outside_u=outside_u,
        step_time_median_s=float(np.median(times)),
        step_time_p99_s=float(np.percentile(times, 99)),
        fallbacks=int(np.sum(trace.fallback[keep])),
        steps=int(np.sum(keep)),
        from_s=float(from_s),
    )


def error_statistics(
    error: NDArray[np.float64],
) -> tuple[tuple[float, float, float], float, float]:
    r"""``(rms per axis, rms of the norm, max of the norm)`` of ``error`` ``(n, 3)``, n >= 1.

    The paper's numbers: :math:`\sqrt{\overline{e_i^2}}` per axis,
    :math:`\sqrt{\overline{\lVert e \rVert^2}}` and :math:`\max \lVert e \rVert` (m).
    """
    norm = np.linalg.norm(error, axis=1)
    rms = np.sqrt(np.mean(error**2, axis=0))
    return (
        (float(rms[0]), float(rms[1]), float(rms[2])),
        float(np.sqrt(np.mean(norm**2))),
        float(np.max(norm)),
    )


def input_statistics(u: NDArray[np.float64], limits: InputLimits) -> tuple[float, int]:
    """``(share of rows on the boundary of U, rows outside U)`` of ``u`` ``(n, 3)``, n >= 1."""
    share = float(np.mean(on_boundary_of_u(u, limits)))
    return share, int(np.sum(~in_u(u, limits, tol=1e-9)))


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


__all__ = [
    "BOUNDARY_REL_TOL",
    "MetricsError",
    "RunMetrics",
    "RunTrace",
    "compute_metrics",
    "error_statistics",
    "input_statistics",
    "on_boundary_of_u",
]
