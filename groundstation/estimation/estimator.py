r"""The state estimator: position, velocity and a disturbance acceleration from mocap poses.

Model, per world axis (z-up FLU, docs/architecture.md Conventions), with the commanded flat input
``a`` (the controller's ``v``, m/s^2) as a known input:

.. math::
    \dot p = v,\qquad \dot v = a + d + w_a,\qquad \dot d = w_d,

with white noises of spectral densities :math:`q_a` (m^2/s^3) and :math:`q_d`
(m^2/s^5). ``d`` is a random walk: it absorbs what the flat model leaves out (the thrust
or mass mismatch, drag, wind, the ground's reaction), so a controller that adds ``-d``
to its input tracks without offset. ``w_a`` covers the fast part of the mismatch, above
all the vehicle's attitude and motor lag between the commanded and the actual
acceleration. A pose measures ``p`` with noise of standard deviation
``position_noise_m``.

Discretisation is exact for every interval ``dt`` between two instants (irregular
timestamps need no resampling): with :math:`F = e^{A\,dt}` of the triple integrator,

.. math::
    F = \begin{pmatrix}1 & dt & dt^2/2\\ 0 & 1 & dt\\ 0 & 0 & 1\end{pmatrix},\quad
    Q = q_a \begin{pmatrix}dt^3/3 & dt^2/2 & 0\\ dt^2/2 & dt & 0\\ 0&0&0\end{pmatrix}
      + q_d \begin{pmatrix}dt^5/20 & dt^4/8 & dt^3/6\\ dt^4/8 & dt^3/3 & dt^2/2\\
                           dt^3/6 & dt^2/2 & dt\end{pmatrix},

and the input held constant between the instants where it was noted (zero-order hold,
as the vehicle holds a setpoint): the mean is propagated piecewise over those instants,
the covariance in one step (the integrated process noise composes exactly). The three
axes share the model and every pose measures all three, so they share one ``3 x 3``
covariance. The update uses the Joseph form and is symmetrised, so the covariance stays
symmetric positive definite whatever the timestamps.

Latency: a pose is stamped with the time it was captured (the mocap's timestamp, e.g.
QTM's), so it is fused at that time; :meth:`StateEstimator.estimate` then predicts from
the last fused pose to the control instant with the inputs noted since. Poses at or
before the last fused one (out of order, duplicates) are ignored and counted.

Rejection:

* a pose with a non-finite position or quaternion (or a zero quaternion) is rejected;
* a jump: the innovation ``|z - p|`` (3-D) beyond the gate radius
  ``min(max_jump_m, max(gate_sigma * sigma, min_gate_m))`` with ``sigma`` the
  innovation's standard deviation per axis. The floor ``min_gate_m`` keeps a pose that
  the model mispredicts by millimetres (take-off, touch-down, a bump) from being
  rejected; ``max_jump_m`` rejects a marker swap or a reflection however long the
  dropout before it;
* after ``reinit_after`` consecutive jumps the poses agree with each other and not with
  the filter: a genuine relocation (the body was re-identified, the filter diverged). The
  filter re-initialises on the last of them exactly as on a first pose (velocity and
  ``d`` zero, their initial uncertainty), the pose counts as accepted, its verdict says
  ``"reinitialised"`` and ``counters.reinitialised`` is incremented (the runtime records
  it as an event). Non-finite poses neither extend nor break that streak.

Yaw is that of the last fused pose (``links.frames``), not predicted.

Before the vehicle is airborne the runtime should note a zero input (or none): with the
motors idle the commanded ``v`` is about ``-g`` and the floor's reaction would load
``d`` with ``+g``, which take-off then has to unlearn.

Pure: no threads, no I/O, no clock; every time is an argument.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.estimation.estimator_config import EstimatorConfig
from links.frames import FrameError, yaw_from_quaternion

Vector3 = tuple[float, float, float]
Vector9 = tuple[float, float, float, float, float, float, float, float, float]
Sym3 = tuple[float, float, float, float, float, float]
"""A symmetric 3 x 3 matrix by its upper triangle ``(p00, p01, p02, p11, p12, p22)``."""

INPUT_HISTORY = 4096
"""Inputs kept after the last fused pose (20 s at 200 Hz); beyond that the oldest are
dropped, the last dropped one standing for the gap."""


@dataclass(frozen=True, eq=False)
class Estimate:
    """The estimated state at one instant (arrays read-only; NaN before initialisation).

    Attributes
    ----------
    t_s
        The instant the estimate is for (s).
    position, velocity, disturbance
        ``(3,)`` position (m), velocity (m/s), disturbance acceleration ``d`` (m/s^2),
        z-up world.
    yaw_rad
        Yaw of the last fused pose (rad).
    pose_t_s
        Time of the last fused pose (s); ``t_s - pose_t_s`` is the prediction horizon.
    initialised
        False until the first valid pose; then every array is NaN.
    position_std_m
        ``(3,)`` standard deviation of the position estimate (m).
    """

    t_s: float
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    disturbance: NDArray[np.float64]
    yaw_rad: float
    pose_t_s: float
    initialised: bool
    position_std_m: NDArray[np.float64]


@dataclass(frozen=True)
class PoseVerdict:
    """What :meth:`StateEstimator.update` did with a pose.

    Attributes
    ----------
    accepted
        Whether the pose was fused (or initialised the filter).
    reason
        ``"initialised"``, ``"fused"``, ``"reinitialised"``, ``"non-finite"``,
        ``"jump"`` (with the innovation and the gate), ``"out-of-order"``.
    """

    accepted: bool
    reason: str


@dataclass(frozen=True)
class EstimatorCounts:
    """Pose counters since construction or :meth:`StateEstimator.reset`.

    Attributes
    ----------
    accepted
        Poses fused, including the initialising and re-initialising ones.
    non_finite
        Poses rejected for a non-finite (or zero) position or quaternion.
    jumps
        Poses rejected by the jump gate.
    out_of_order
        Poses at or before the last fused one (duplicates included), ignored.
    reinitialised
        Re-initialisations after ``reinit_after`` consecutive jumps.
    """

    accepted: int = 0
    non_finite: int = 0
    jumps: int = 0
    out_of_order: int = 0
    reinitialised: int = 0


def transition(dt: float) -> NDArray[np.float64]:
    """``F = exp(A dt)`` of ``(p, v, d)``: the triple integrator over ``dt`` (s)."""
    return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])


def process_noise(dt: float, q_a: float, q_d: float) -> NDArray[np.float64]:
    """``Q(dt)``: the process noise of ``(p, v, d)`` integrated exactly over ``dt`` (s)."""
    dt2 = dt * dt
    dt3 = dt2 * dt
    qa = q_a * np.array([[dt3 / 3.0, dt2 / 2.0, 0.0], [dt2 / 2.0, dt, 0.0], [0.0, 0.0, 0.0]])
    qd = q_d * np.array(
        [
            [dt3 * dt2 / 20.0, dt2 * dt2 / 8.0, dt3 / 6.0],
            [dt2 * dt2 / 8.0, dt3 / 3.0, dt2 / 2.0],
            [dt3 / 6.0, dt2 / 2.0, dt],
        ]
    )
    return qa + qd


_FUSED = PoseVerdict(True, "fused")
_INITIALISED = PoseVerdict(True, "initialised")


class StateEstimator:
    """The Kalman filter of the module docstring.

    Parameters
    ----------
    config
        Noise and gating; the defaults fly the SITL's ``crazyflie`` profile.
    """

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self._config = EstimatorConfig() if config is None else config
        c = self._config
        self._q_a = c.accel_noise**2
        self._q_d = c.disturbance_rate_noise**2
        self._r = c.position_noise_m**2
        self.reset()

    @property
    def config(self) -> EstimatorConfig:
        """The configuration."""
        return self._config

    @property
    def counters(self) -> EstimatorCounts:
        """Pose counters since construction or the last :meth:`reset`."""
        return EstimatorCounts(**self._counts)

    @property
    def initialised(self) -> bool:
        """Whether a valid pose has initialised the filter."""
        return self._x is not None

    @property
    def covariance(self) -> NDArray[np.float64]:
        """``(3, 3)`` covariance of ``(p, v, d)`` of every axis at the last fused pose."""
        p00, p01, p02, p11, p12, p22 = self._P
        return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])

    def reset(self) -> None:
        """Forget everything: state, inputs, counters; the next valid pose initialises."""
        # (p, v, d) of the three axes at self._t, as 9 floats: the filter works on plain
        # floats, where numpy's per-call cost would be most of the work (100 poses/s)
        self._x: Vector9 | None = None
        self._P: Sym3 = (1.0, 0.0, 0.0, 1.0, 0.0, 1.0)  # p00, p01, p02, p11, p12, p22
        self._t = -math.inf
        self._yaw = math.nan
        self._inputs: deque[tuple[float, Vector3]] = deque()
        self._before: Vector3 = (0.0, 0.0, 0.0)  # the input in force before the first note
        self._jump_streak = 0
        self._counts = dict.fromkeys(
            ("accepted", "non_finite", "jumps", "out_of_order", "reinitialised"), 0
        )

    # ----- inputs ------------------------------------------------------------------------------

    def note_input(self, t_s: float, accel: ArrayLike) -> None:
        """Record that the flat input ``accel`` ``(3,)`` (m/s^2) is commanded from ``t_s`` on.

        A note at or before an earlier one supersedes it from ``t_s`` on.

        Raises
        ------
        ValueError
            ``t_s`` or ``accel`` not finite, or ``accel`` not of shape ``(3,)``.
        """
        a = np.asarray(accel, dtype=float)
        values = a.tolist()
        if (
            a.shape != (3,)
            or not (math.isfinite(values[0]) and math.isfinite(values[1]))
            or not (math.isfinite(values[2]) and math.isfinite(t_s))
        ):
            raise ValueError(
                f"note_input(t_s={t_s!r}, accel={values!r}): need a finite "
                "time and a finite (3,) acceleration"
            )
        while self._inputs and self._inputs[-1][0] >= t_s:
            self._inputs.pop()
        if len(self._inputs) >= INPUT_HISTORY:
            self._before = self._inputs.popleft()[1]
        ax, ay, az = values
        self._inputs.append((float(t_s), (ax, ay, az)))

    # ----- poses -------------------------------------------------------------------------------

    def update(self, t_s: float, position: ArrayLike, quaternion: ArrayLike) -> PoseVerdict:
        """Fuse the pose captured at ``t_s`` (s): position ``(3,)`` (m) and the body FLU
        attitude in the world, ``(w, x, y, z)``; see the module docstring for the rules."""
        if (
            type(position) is tuple
            and len(position) == 3
            and type(quaternion) is tuple
            and len(quaternion) == 4
            and math.isfinite(t_s)
        ):  # plain numbers: no arrays needed
            z_list, q_list = list(position), list(quaternion)
        else:
            z = np.asarray(position, dtype=float).reshape(-1)
            q = np.asarray(quaternion, dtype=float).reshape(-1)
            if z.shape != (3,) or q.shape != (4,) or not math.isfinite(t_s):
                self._counts["non_finite"] += 1
                return PoseVerdict(
                    False,
                    f"non-finite: t_s={t_s!r}, position shape {z.shape}, "
                    f"quaternion shape {q.shape}",
                )
            z_list, q_list = z.tolist(), q.tolist()
        qw, qx, qy, qz = q_list
        try:
            yaw = yaw_from_quaternion(float(qw), float(qx), float(qy), float(qz))
        except FrameError as exc:
            self._counts["non_finite"] += 1
            return PoseVerdict(False, f"non-finite: {exc}")
        zx, zy, zz = z_list
        zx, zy, zz = float(zx), float(zy), float(zz)
        if not (math.isfinite(zx) and math.isfinite(zy) and math.isfinite(zz)):
            self._counts["non_finite"] += 1
            return PoseVerdict(False, f"non-finite: position {z_list!r}")
        if self._x is None:
            self._initialise(t_s, (zx, zy, zz), yaw)
            return _INITIALISED
        if t_s <= self._t:
            self._counts["out_of_order"] += 1
            return PoseVerdict(False, f"out-of-order: t_s={t_s!r} <= last fused {self._t!r}")

        x, P = self._predict(t_s)
        ix, iy, iz = zx - x[0], zy - x[1], zz - x[2]  # the innovation
        p00, p01, p02, p11, p12, p22 = P
        r = self._r
        s = p00 + r
        c = self._config
        gate = min(c.max_jump_m, max(c.gate_sigma * math.sqrt(s), c.min_gate_m))
        size = math.sqrt(ix * ix + iy * iy + iz * iz)
        if size > gate:
            self._counts["jumps"] += 1
            self._jump_streak += 1
            if self._jump_streak >= c.reinit_after:
                self._initialise(t_s, (zx, zy, zz), yaw)
                self._counts["reinitialised"] += 1
                return PoseVerdict(
                    True,
                    f"reinitialised after {c.reinit_after} consecutive jumps, at {z_list!r}",
                )
            return PoseVerdict(False, f"jump: innovation {size:.4g} m > gate {gate:.4g} m")
        self._jump_streak = 0

        k0, k1, k2 = p00 / s, p01 / s, p02 / s  # Kalman gain, the same for every axis
        self._x = (
            x[0] + k0 * ix, x[1] + k0 * iy, x[2] + k0 * iz,
            x[3] + k1 * ix, x[4] + k1 * iy, x[5] + k1 * iz,
            x[6] + k2 * ix, x[7] + k2 * iy, x[8] + k2 * iz,
        )  # fmt: skip
        # Joseph form (I - K H) P (I - K H)^T + r K K^T with H = (1, 0, 0), written out:
        # entry ij = P_ij - k_i P_0j - k_j P_0i + k_i k_j (P_00 + r); symmetric by construction
        self._P = (
            p00 - 2.0 * k0 * p00 + k0 * k0 * s,
            p01 - k0 * p01 - k1 * p00 + k0 * k1 * s,
            p02 - k0 * p02 - k2 * p00 + k0 * k2 * s,
            p11 - 2.0 * k1 * p01 + k1 * k1 * s,
            p12 - k1 * p02 - k2 * p01 + k1 * k2 * s,
            p22 - 2.0 * k2 * p02 + k2 * k2 * s,
        )
        self._t = float(t_s)
        self._yaw = yaw
        self._counts["accepted"] += 1
        self._prune_inputs()
        return _FUSED

    def estimate(self, t_s: float) -> Estimate:
        """The state predicted to ``t_s`` (s) with the inputs noted since the last pose.

        A ``t_s`` before the last fused pose gives the state at that pose (no prediction
        backwards). Before the first valid pose every array is NaN and ``initialised`` is
        False.
        """
        if self._x is None:
            nan3 = _frozen(np.full(3, np.nan))
            return Estimate(float(t_s), nan3, nan3, nan3, math.nan, math.nan, False, nan3)
        x, P = self._predict(max(float(t_s), self._t))
        std = math.sqrt(P[0])
        # one read-only array, a row per field (one array rather than four, per control step)
        position, velocity, disturbance, position_std = _frozen((*x, std, std, std)).reshape(4, 3)
        return Estimate(
            t_s=float(t_s),
            position=position,
            velocity=velocity,
            disturbance=disturbance,
            yaw_rad=self._yaw,
            pose_t_s=self._t,
            initialised=True,
            position_std_m=position_std,
        )

    # ----- internals ---------------------------------------------------------------------------

    def _initialise(self, t_s: float, z: Vector3, yaw: float) -> None:
        c = self._config
        self._x = (z[0], z[1], z[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._P = (
            self._r, 0.0, 0.0, c.initial_velocity_std_m_s**2, 0.0,
            c.initial_disturbance_std_m_s2**2,
        )  # fmt: skip
        self._t = float(t_s)
        self._yaw = yaw
        self._jump_streak = 0
        self._counts["accepted"] += 1
        self._prune_inputs()

    def _predict(self, t_s: float) -> tuple[Vector9, Sym3]:
        """Mean and covariance at ``t_s >= self._t``, not stored."""
        assert self._x is not None
        x = self._x
        t = self._t
        a = self._input_at(t)
        for t_in, a_in in self._inputs:
            if t_in <= t:
                continue
            if t_in >= t_s:
                break
            x = _propagate(x, a, t_in - t)
            t, a = t_in, a_in
        x = _propagate(x, a, t_s - t)
        return x, predicted_covariance(self._P, t_s - self._t, self._q_a, self._q_d)

    def _input_at(self, t_s: float) -> Vector3:
        """The input in force at ``t_s``: the last note at or before it (zero before the
        first note)."""
        current = self._before
        for t_in, a_in in self._inputs:
            if t_in > t_s:
                break
            current = a_in
        return current

    def _prune_inputs(self) -> None:
        """Drop the inputs before the one in force at the last fused pose."""
        while self._inputs and self._inputs[0][0] <= self._t:
            self._before = self._inputs.popleft()[1]


def predicted_covariance(P: Sym3, dt: float, q_a: float, q_d: float) -> Sym3:
    """``F(dt) P F(dt)^T + Q(dt)`` (:func:`transition`, :func:`process_noise`) for the
    symmetric ``P`` given by its upper triangle ``(p00, p01, p02, p11, p12, p22)``."""
    p00, p01, p02, p11, p12, p22 = P
    h2 = 0.5 * dt * dt
    dt3, dt4 = h2 * dt * 2.0, h2 * h2 * 4.0
    r00 = p00 + dt * p01 + h2 * p02  # rows of F P
    r01 = p01 + dt * p11 + h2 * p12
    r02 = p02 + dt * p12 + h2 * p22
    r11 = p11 + dt * p12
    r12 = p12 + dt * p22
    return (
        r00 + dt * r01 + h2 * r02 + q_a * dt3 / 3.0 + q_d * dt4 * dt / 20.0,
        r01 + dt * r02 + q_a * h2 + q_d * dt4 / 8.0,
        r02 + q_d * dt3 / 6.0,
        r11 + dt * r12 + q_a * dt + q_d * dt3 / 3.0,
        r12 + q_d * h2,
        p22 + q_d * dt,
    )


def _propagate(x: Vector9, a: Vector3, dt: float) -> Vector9:
    """Mean of ``(p, v, d)`` of the three axes after ``dt`` with input ``a`` held."""
    ax, ay, az = x[6] + a[0], x[7] + a[1], x[8] + a[2]
    h2 = 0.5 * dt * dt
    return (
        x[0] + dt * x[3] + h2 * ax, x[1] + dt * x[4] + h2 * ay, x[2] + dt * x[5] + h2 * az,
        x[3] + dt * ax, x[4] + dt * ay, x[5] + dt * az,
        x[6], x[7], x[8],
    )  # fmt: skip


def _frozen(array: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.array(array, dtype=float)
    out.setflags(write=False)
    return out


__all__ = [
    "Estimate",
    "EstimatorConfig",
    "EstimatorCounts",
    "PoseVerdict",
    "StateEstimator",
    "predicted_covariance",
    "process_noise",
    "transition",
]
