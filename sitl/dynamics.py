"""The plant: translational rigid-body dynamics of a quadcopter driven by attitude + thrust.

Frames are those of a real autopilot: world LOCAL_NED (x north, y east, z down; the
ground is the plane ``z_ned = 0`` and up is ``-z``), body FRD (x forward, y right,
z down). A quaternion ``q_ned_frd = (w, x, y, z)`` is MAVLink's "rotation from
LOCAL_NED to BODY_FRD": it maps body vectors into NED (``v_ned = R(q) v_frd``).

Dynamics (``eq:drone_dyna`` of the paper, written in NED/FRD, plus the effects the
controller's model leaves out)::

    p' = v
    v' = R(q) (0, 0, -T_true) + (0, 0, g) - drag * (v - wind - gust)
    T_true = thrust_norm * thrust_max * thrust_gain
    q' = 1/2 q (x) (0, w),   w = log(conj(q) (x) q_cmd(t - delay)) / attitude_time_constant_s
    delay = attitude_delay_s
    thrust_norm' = (thrust_cmd - thrust_norm) / thrust_time_constant_s

A time constant of 0 applies the command at once (then that state is not integrated).
The attitude delay is a dead time on the attitude command, a whole number of internal
steps (``round(attitude_delay_s / internal_step_s)``): the lag follows the command of
that many steps before.
The gust is an Ornstein-Uhlenbeck process held constant over one internal step.
Integration runs on a fixed time grid ``t = n * internal_step_s``, whatever durations
the caller asks for. While the vehicle is airborne and there are no gusts, a held
command is integrated over many steps at once (numpy for a long call, as ``gs eval``'s
control periods; plain floats for a short one, as the SITL's 10 ms frames, where numpy's
cost per call would outweigh the arithmetic; the same bits either way): under a constant command
the attitude lag has a closed form, the geodesic
``q(t) = q0 (x) exp(s(t) log(conj(q0) (x) q_cmd) / 2)`` with ``s = 1 - exp(-t / tau)``,
the thrust lag is the exponential ``thrust_cmd + (thrust0 - thrust_cmd) exp(-t / tau)``,
and position and velocity take the classical RK4 step at ``internal_step_s`` with these
exact values at the stage times (linear in the stage forces, so a run is a cumulative
sum). On the ground, in gusts and on touching down, each internal step is classical RK4
of the whole state. The two agree to a few nanometres over 40 s of flight
(``tests/sitl/test_dynamics.py`` holds them together): the closed form is the exact
solution that RK4 approximates to ``O(h^4)``.

The floor: the vehicle cannot go below ``z_ned = 0``. On the ground it rests (velocity
zero, friction holds it horizontally) as long as the net vertical force does not lift
it; touching down removes its velocity.

Profiles whose ``plant`` is ``"rotorpy"`` are simulated by :mod:`sitl.rotorpy_plant`
(the optional rotorpy package) behind the same interface, :class:`PlantModel`;
:func:`make_plant` builds the right one for a profile and imports rotorpy only then.

This module imports nothing from ``controllers``, ``links`` or ``groundstation``: it is
the independent check of the controller's model (``docs/architecture.md``).
Why one module of about 650 lines: the plant's state, its model and its integrator are
read together; the profiles are in :mod:`sitl.profiles`, rotorpy's plant in
:mod:`sitl.rotorpy_plant`.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sitl import quaternion as quat
from sitl.profiles import PROFILES, VehicleProfile
from sitl.quaternion import Vector3

__all__ = [
    "PROFILES",
    "AttitudeTarget",
    "MocapSensor",
    "Plant",
    "PlantModel",
    "PlantUnavailableError",
    "PoseSample",
    "VehicleProfile",
    "PlantState",
    "make_plant",
]

INTEGRATORS = ("runs", "rk4")
"""How a :class:`Plant` integrates (its ``integrator``; module docstring)."""

MAX_RUN_STEPS = 4096
"""Most internal steps integrated at once (bounds a run's arrays)."""

FLOAT_RUN_STEPS = 12
"""Most steps of a call that a run computes on floats rather than arrays (below about
this many, numpy's cost per call outweighs the arithmetic; ``benchmarks/plant_step.py``).
The SITL advances a frame (5 steps) at a time, ``gs eval`` a control period."""

_Rows = list[Sequence[float]]
"""Positions or attitudes along a run, one row (tuple or list) of floats per step."""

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


def _frozen(values: Sequence[float] | Sequence[Sequence[float]]) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


class PlantUnavailableError(ValueError):
    """A profile whose plant cannot be built here (an optional package is missing)."""


class PlantModel(Protocol):
    """What the SITL and the in-process evaluation need of a plant (:class:`Plant`,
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


def make_plant(
    profile: VehicleProfile,
    seed: int = 0,
    position_ned: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
    yaw_rad: float = 0.0,
) -> PlantModel:
    """The plant that simulates ``profile``: :class:`Plant`, or rotorpy's multirotor for a
    profile whose ``plant`` is ``"rotorpy"`` (imported only then).

    Raises
    ------
    PlantUnavailableError
        The profile needs rotorpy and it is not installed.
    """
    if profile.plant == "rotorpy":
        try:
            from sitl.rotorpy_plant import RotorpyPlant
        except ImportError as exc:
            raise PlantUnavailableError(
                f"profile {profile.name!r} needs the optional rotorpy package ({exc}); "
                "install it with: pip install 'fbmpc-groundstation[rotorpy]'"
            ) from None
        return RotorpyPlant(profile, seed=seed, position_ned=position_ned, yaw_rad=yaw_rad)
    return Plant(profile, seed=seed, position_ned=position_ned, yaw_rad=yaw_rad)


class MocapSensor:
    """The mocap's view of a plant: each pose ``pose_latency_s`` old, with the profile's
    noise. The plant records its pose after every internal step.

    Parameters
    ----------
    profile : VehicleProfile
        Noise, latency and the internal step.
    rng : numpy.random.Generator
        The noise stream (the plant's second seeded stream).
    time_s, position_ned, q_ned_frd
        The first pose.
    """

    def __init__(
        self,
        profile: VehicleProfile,
        rng: np.random.Generator,
        time_s: float,
        position_ned: tuple[float, float, float],
        q_ned_frd: quat.Quaternion,
    ) -> None:
        self._profile = profile
        self._rng = rng
        # the normal draws per pose: 3 for the position, 3 for the attitude, if noisy
        self._noise_draws = (
            3 if profile.pose_noise_pos_m > 0.0 else 0,
            3 if profile.pose_noise_rot_rad > 0.0 else 0,
        )
        self._latency_steps = round(profile.pose_latency_s / profile.internal_step_s)
        self._history: deque[tuple[float, tuple[float, float, float], quat.Quaternion]] = deque(
            maxlen=self._latency_steps + 1
        )
        self.record(time_s, position_ned, q_ned_frd)

    def record(
        self, time_s: float, position_ned: tuple[float, float, float], q_ned_frd: quat.Quaternion
    ) -> None:
        """Remember the true pose at ``time_s`` (after each internal step)."""
        self._history.append((time_s, position_ned, q_ned_frd))

    @property
    def latency_steps(self) -> int:
        """The latency in internal steps."""
        return self._latency_steps

    def history(self) -> list[tuple[float, tuple[float, float, float], quat.Quaternion]]:
        """The true poses kept, oldest first: ``(time_s, position_ned, q_ned_frd)``."""
        return list(self._history)

    def measure(self) -> PoseSample:
        """The pose ``pose_latency_s`` ago (the oldest kept, early on), noisy."""
        t, p, q = (
            self._history[0]
            if len(self._history) <= self._latency_steps
            else (self._history[-1 - self._latency_steps])
        )
        return self.noisy(t, p, q)

    def noisy(
        self, time_s: float, position_ned: tuple[float, float, float], q_ned_frd: quat.Quaternion
    ) -> PoseSample:
        """The true pose ``(time_s, position_ned, q_ned_frd)`` with the profile's noise: the
        position's 3 normal draws, then the attitude's 3 (the SITL's one pose a frame)."""
        n_pos, n_rot = self._noise_draws
        z = self._rng.standard_normal(n_pos + n_rot).tolist()
        p, q = self._with_noise(position_ned, q_ned_frd, z)
        return PoseSample(time_s=time_s, position_ned=_frozen(p), q_ned_frd=q)

    def noisy_many(
        self,
        times_s: list[float],
        positions_ned: list[tuple[float, float, float]],
        qs_ned_frd: list[quat.Quaternion],
    ) -> list[PoseSample]:
        """:meth:`noisy` of each true pose in turn, the noise drawn in one call (the same
        stream as pose by pose; ``gs eval``'s ten poses a control period)."""
        n_pos, n_rot = self._noise_draws
        draws = self._rng.standard_normal((len(times_s), n_pos + n_rot)).tolist()
        noisy_positions, noisy_qs = [], []
        for p, q, z in zip(positions_ned, qs_ned_frd, draws, strict=True):
            p, q = self._with_noise(p, q, z)
            noisy_positions.append(p)
            noisy_qs.append(q)
        rows = _frozen(noisy_positions)  # one read-only array; each pose holds a row of it
        return [
            PoseSample(time_s=t, position_ned=row, q_ned_frd=q)
            for t, row, q in zip(times_s, rows, noisy_qs, strict=True)
        ]

    def _with_noise(
        self, p: Sequence[float], q: quat.Quaternion, z: list[float]
    ) -> tuple[Sequence[float], quat.Quaternion]:
        """``(p, q)`` with the noise of the standard normal draws ``z`` (the position's,
        then the attitude's, those the profile has)."""
        prof = self._profile
        n_pos, n_rot = self._noise_draws
        if n_pos:
            sigma = prof.pose_noise_pos_m
            p = (p[0] + sigma * z[0], p[1] + sigma * z[1], p[2] + sigma * z[2])
        if n_rot:
            sigma = prof.pose_noise_rot_rad
            kx, ky, kz = sigma * z[n_pos], sigma * z[n_pos + 1], sigma * z[n_pos + 2]
            # quat.normalize(quat.multiply(q, quat.from_rotation_vector(kick))) written out,
            # operation for operation
            angle = math.sqrt(kx * kx + ky * ky + kz * kz)
            if angle < 1e-12:
                bw, bx, by, bz = 1.0, 0.5 * kx, 0.5 * ky, 0.5 * kz
            else:
                sin_c = math.sin(angle / 2) / angle
                bw, bx, by, bz = math.cos(angle / 2), kx * sin_c, ky * sin_c, kz * sin_c
            aw, ax, ay, az = q
            q = quat.normalize(
                (
                    aw * bw - ax * bx - ay * by - az * bz,
                    aw * bx + ax * bw + ay * bz - az * by,
                    aw * by - ax * bz + ay * bw + az * bx,
                    aw * bz + ax * by - ay * bx + az * bw,
                )
            )
        return p, q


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


def rk4_linear_coefficients(
    h: float, drag_per_s: float
) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
    """One classical RK4 step of ``p' = v, v' = F(t) - drag v`` as the linear map it is:
    ``v1 = a v + b0 F(0) + bm F(h/2) + b1 F(h)`` and
    ``p1 - p = c v + e0 F(0) + em F(h/2) + e1 F(h)``; returns ``(a, b0, bm, b1), (c, e0, em, e1)``.
    """

    def step(v: float, f0: float, fm: float, f1: float) -> tuple[float, float]:
        k1 = f0 - drag_per_s * v
        k2 = fm - drag_per_s * (v + 0.5 * h * k1)
        k3 = fm - drag_per_s * (v + 0.5 * h * k2)
        k4 = f1 - drag_per_s * (v + h * k3)
        dv = h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        dp = h / 6.0 * (v + 2.0 * (v + 0.5 * h * k1) + 2.0 * (v + 0.5 * h * k2) + (v + h * k3))
        return v + dv, dp

    basis = [step(*unit) for unit in ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))]
    return (
        (basis[0][0], basis[1][0], basis[2][0], basis[3][0]),
        (basis[0][1], basis[1][1], basis[2][1], basis[3][1]),
    )


def grid_steps(time_s: float, step_s: float) -> int:
    """The last point ``n`` of the grid ``n * step_s`` at or before ``time_s``."""
    return math.floor(time_s / step_s + _GRID_TOLERANCE)


class Plant:
    """The simulated vehicle's physics; deterministic for a given seed.

    Parameters
    ----------
    profile : VehicleProfile
        Physical parameters (``sitl.profiles.PROFILES`` has the bundled ones).
    seed : int
        Seeds the gusts and the pose noise (two independent streams).
    position_ned : sequence of 3 float
        Initial position, m; ``z_ned`` must be ``<= 0`` (0 = on the ground).
    yaw_rad : float
        Initial heading, rad (level attitude).
    integrator : str
        ``"runs"`` (default): held commands integrated over many steps at once;
        ``"rk4"``: every internal step by classical RK4 of the whole state (module
        docstring; the reference the runs are tested against).
    """

    def __init__(
        self,
        profile: VehicleProfile,
        seed: int = 0,
        position_ned: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
        yaw_rad: float = 0.0,
        *,
        integrator: str = "runs",
    ) -> None:
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator = {integrator!r}: use one of {', '.join(INTEGRATORS)}")
        self._vectorised = integrator == "runs" and profile.gust_std == 0.0
        p = check_start(position_ned)
        self._profile = profile
        gust_seed, pose_seed = np.random.SeedSequence(seed).spawn(2)
        self._gust_rng = np.random.default_rng(gust_seed)
        self._h = profile.internal_step_s
        self._n = 0
        self._requested_s = 0.0
        self._p = p
        self._v = (0.0, 0.0, 0.0)
        self._q = quat.from_euler(0.0, 0.0, float(yaw_rad))
        self._thrust = 0.0
        self._gust = (0.0, 0.0, 0.0)
        self._on_ground = p[2] >= 0.0
        delay_steps = round(profile.attitude_delay_s / self._h)
        # the attitude commands of the last ``delay_steps`` steps, oldest first
        self._q_pending: deque[quat.Quaternion] = deque([self._q] * delay_steps)
        self._sensor = MocapSensor(profile, np.random.default_rng(pose_seed), 0.0, self._p, self._q)
        self._run: _LagRun | None = None
        self._state: PlantState | None = None  # the state's object, until the plant moves
        self._rk4_linear = rk4_linear_coefficients(self._h, profile.drag_per_s)
        # a run's a^-m (a ~ exp(-drag h)) at most e: the recurrence keeps its precision
        drag_h = profile.drag_per_s * self._h
        self._max_run = (
            MAX_RUN_STEPS if drag_h == 0.0 else max(1, min(MAX_RUN_STEPS, int(1.0 / drag_h)))
        )
        # what a run needs at its stage times (multiples of h / 2 from its start), once
        stage_s = np.arange(2 * self._max_run + 1) * (0.5 * self._h)
        thrust_decay = (
            np.exp(stage_s * (-1.0 / profile.thrust_time_constant_s))
            if profile.thrust_time_constant_s > 0.0
            else None
        )
        powers = self._rk4_linear[0][0] ** np.arange(self._max_run + 1, dtype=float)
        self._tables = _RunTables(
            attitude=-np.expm1(stage_s * (-1.0 / profile.attitude_time_constant_s))
            if profile.attitude_time_constant_s > 0.0
            else None,
            thrust_decay=thrust_decay,
            powers=powers,
            powers_column=powers[:, None],
            thrust_decay_list=None if thrust_decay is None else thrust_decay.tolist(),
            powers_list=powers.tolist(),
        )

    @property
    def profile(self) -> VehicleProfile:
        """The profile this plant simulates."""
        return self._profile

    @property
    def time_s(self) -> float:
        """Simulation time of the current state, s (a point of the internal grid)."""
        return self._n * self._h

    @property
    def state(self) -> PlantState:
        """The true state now (one object until the plant moves: it is immutable, and the
        SITL asks for it several times a frame)."""
        if self._state is None:
            self._state = PlantState(
                time_s=self.time_s,
                position_ned=_frozen(self._p),
                velocity_ned=_frozen(self._v),
                q_ned_frd=self._q,
                on_ground=self._on_ground,
                thrust_norm=self._thrust,
            )
        return self._state

    def step(self, target: AttitudeTarget, duration_s: float) -> PlantState:
        """Hold ``target`` for ``duration_s`` seconds and return the state reached.

        The plant advances to the last grid point at or before the requested time;
        a remainder is carried to the next call, so many short calls reach the same
        states as one long one.
        """
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"duration_s = {duration_s!r} is not a finite, non-negative time")
        return self.step_to(target, self._requested_s + duration_s)

    def step_to(self, target: AttitudeTarget, time_s: float) -> PlantState:
        """Hold ``target`` until simulation time ``time_s`` (see :meth:`step`)."""
        self.step_to_measuring(target, time_s, ())
        return self.state

    def step_to_measuring(
        self, target: AttitudeTarget, time_s: float, pose_times_s: Sequence[float]
    ) -> list[PoseSample]:
        """Hold ``target`` until ``time_s``, measuring a pose on the way at each of
        ``pose_times_s`` (ascending, none after ``time_s``).

        The poses, their noise included, are those of ``step_to(target, t)`` followed by
        :meth:`measure_pose` for each ``t`` in turn, then ``step_to(target, time_s)``; in
        one call the plant integrates the whole interval at once (the mocap instants of a
        control period cost no more than the period).
        """
        if time_s < self._requested_s:
            raise ValueError(
                f"time_s = {time_s!r} is before the plant's time {self._requested_s!r}"
            )
        previous = self._requested_s
        for pose_s in pose_times_s:
            if not previous <= pose_s <= time_s:
                raise ValueError(
                    f"pose time {pose_s!r} is not in order within [{previous!r}, {time_s!r}]"
                )
            previous = pose_s
        self._requested_s = time_s
        n0 = self._n
        history = self._sensor.history()  # the poses of steps n0 - len + 1 .. n0
        oldest = n0 - len(history) + 1
        p_new, q_new = self._advance(
            quat.normalize(target.q_ned_frd), target.thrust, grid_steps(time_s, self._h)
        )
        latency = self._sensor.latency_steps
        times, positions, attitudes = [], [], []
        for pose_s in pose_times_s:
            n = max(oldest, grid_steps(pose_s, self._h) - latency)
            if n <= n0:
                t, p, q = history[n - oldest]
            else:
                row = n - n0 - 1
                t, p, q = n * self._h, tuple(p_new[row]), tuple(q_new[row])
            times.append(t)
            positions.append(p)
            attitudes.append(q)
        poses = (
            self._sensor.noisy_many(times, positions, attitudes)  # type: ignore[arg-type]
            if times
            else []
        )
        for n in range(max(n0 + 1, self._n - latency), self._n + 1):
            row = n - n0 - 1
            self._sensor.record(n * self._h, tuple(p_new[row]), tuple(q_new[row]))
        return poses

    def measure_pose(self) -> PoseSample:
        """A mocap sample: the pose ``pose_latency_s`` ago, with the profile's noise."""
        return self._sensor.measure()

    # -- integration ---------------------------------------------------------------

    def _advance(
        self, q_cmd: quat.Quaternion, thrust_cmd: float, n_target: int
    ) -> tuple[_Rows, _Rows]:
        """Integrate to the grid point ``n_target``; the positions and attitudes reached at
        the ``m`` grid points after the current one, a row of floats each."""
        m = n_target - self._n
        if m <= 0:
            return [], []
        self._state = None
        vectorised = self._vectorised
        positions: _Rows = []
        attitudes: _Rows = []
        for q_run, steps in self._command_runs(q_cmd, m):
            while steps > 0:
                if vectorised and not self._on_ground:
                    run = self._run
                    if run is None or run.command != (q_run, thrust_cmd) or run.full:
                        run = self._run = _LagRun(self, q_run, thrust_cmd)
                    p_rows, q_rows = run.advance(self, min(steps, run.room))
                    if p_rows:
                        positions += p_rows
                        attitudes += q_rows
                        steps -= len(p_rows)
                        continue
                self._run = None  # the floor (or gusts): one step at a time
                self._internal_step(q_run, thrust_cmd)
                positions.append(self._p)
                attitudes.append(self._q)
                steps -= 1
        return positions, attitudes

    def _command_runs(self, q_cmd: quat.Quaternion, m: int) -> list[tuple[quat.Quaternion, int]]:
        """The attitude commands applied over the next ``m`` steps (the dead time's queue,
        then ``q_cmd``) as ``(command, steps)`` runs; the queue moves on by ``m``."""
        pending = self._q_pending
        runs: list[tuple[quat.Quaternion, int]] = []
        for q in itertools.islice(pending, m):
            if runs and runs[-1][0] == q:
                runs[-1] = (q, runs[-1][1] + 1)
            else:
                runs.append((q, 1))
        if m > len(pending):
            if runs and runs[-1][0] == q_cmd:
                runs[-1] = (q_cmd, runs[-1][1] + m - len(pending))
            else:
                runs.append((q_cmd, m - len(pending)))
        if m >= len(pending):  # the whole queue moves on: it holds q_cmd only
            n = len(pending)
            pending.clear()
            pending.extend(itertools.repeat(q_cmd, n))
        else:
            for _ in range(m):
                pending.popleft()
                pending.append(q_cmd)
        return runs

    def _internal_step(self, q_cmd: quat.Quaternion, thrust_cmd: float) -> None:
        prof = self._profile
        h = self._h
        if prof.gust_std > 0.0:
            phi = math.exp(-h / prof.gust_time_constant_s)
            kick = self._gust_rng.standard_normal(3) * (prof.gust_std * math.sqrt(1 - phi * phi))
            g = self._gust
            self._gust = (
                g[0] * phi + float(kick[0]),
                g[1] * phi + float(kick[1]),
                g[2] * phi + float(kick[2]),
            )
        air = (
            prof.wind_ned[0] + self._gust[0],
            prof.wind_ned[1] + self._gust[1],
            prof.wind_ned[2] + self._gust[2],
        )
        lag_att = prof.attitude_time_constant_s > 0.0
        lag_thr = prof.thrust_time_constant_s > 0.0
        if not lag_att:
            self._q = q_cmd
        if not lag_thr:
            self._thrust = thrust_cmd

        x0 = (*self._p, *self._v, *self._q, self._thrust)

        def f(x: tuple[float, ...]) -> tuple[float, ...]:
            return self._derivative(x, q_cmd, thrust_cmd, air, lag_att, lag_thr)

        k1 = f(x0)
        k2 = f(tuple(a + 0.5 * h * b for a, b in zip(x0, k1, strict=True)))
        k3 = f(tuple(a + 0.5 * h * b for a, b in zip(x0, k2, strict=True)))
        k4 = f(tuple(a + h * b for a, b in zip(x0, k3, strict=True)))
        x1 = tuple(
            a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            for a, b1, b2, b3, b4 in zip(x0, k1, k2, k3, k4, strict=True)
        )
        q1 = quat.normalize((x1[6], x1[7], x1[8], x1[9])) if lag_att else q_cmd
        thrust1 = min(1.0, max(0.0, x1[10])) if lag_thr else thrust_cmd
        p1, v1 = (x1[0], x1[1], x1[2]), (x1[3], x1[4], x1[5])

        if self._on_ground and k1[5] >= 0.0:
            # Resting: the floor carries what thrust does not; friction holds it.
            p1, v1 = (self._p[0], self._p[1], 0.0), (0.0, 0.0, 0.0)
        elif p1[2] >= 0.0:
            p1, v1 = (p1[0], p1[1], 0.0), (0.0, 0.0, 0.0)
            self._on_ground = True
        else:
            self._on_ground = False
        self._p, self._v, self._q, self._thrust = p1, v1, q1, thrust1
        self._n += 1

    def _derivative(
        self,
        x: tuple[float, ...],
        q_cmd: quat.Quaternion,
        thrust_cmd: float,
        air: tuple[float, float, float],
        lag_att: bool,
        lag_thr: bool,
    ) -> tuple[float, ...]:
        prof = self._profile
        w, qx, qy, qz = x[6], x[7], x[8], x[9]
        thrust_norm = x[10]
        accel = thrust_norm * prof.thrust_max * prof.thrust_gain
        # Body z (FRD, down) in NED is R's third column; thrust acts along body -z.
        bz = (2 * (qx * qz + w * qy), 2 * (qy * qz - w * qx), 1 - 2 * (qx * qx + qy * qy))
        d = prof.drag_per_s
        ax = -accel * bz[0] - d * (x[3] - air[0])
        ay = -accel * bz[1] - d * (x[4] - air[1])
        az = -accel * bz[2] + prof.g - d * (x[5] - air[2])
        if lag_att:
            q = (w, qx, qy, qz)
            err = quat.to_rotation_vector(quat.multiply(quat.conjugate(q), q_cmd))
            k = 1.0 / prof.attitude_time_constant_s
            dq = quat.multiply(q, (0.0, 0.5 * k * err[0], 0.5 * k * err[1], 0.5 * k * err[2]))
        else:
            dq = (0.0, 0.0, 0.0, 0.0)
        dthrust = (thrust_cmd - thrust_norm) / prof.thrust_time_constant_s if lag_thr else 0.0
        return (x[3], x[4], x[5], ax, ay, az, *dq, dthrust)


@dataclass(frozen=True, eq=False)
class _RunTables:
    """A plant's runs' values at the stage times ``k h / 2`` of a run (its index ``k``)
    and at its steps ``j`` (``powers``): computed once, sliced by every run. The lists
    are the same values as floats, for the short runs (:data:`FLOAT_RUN_STEPS`)."""

    attitude: np.ndarray | None  # s = 1 - exp(-t / tau_att), the share of the way
    thrust_decay: np.ndarray | None  # exp(-t / tau_thrust)
    powers: np.ndarray  # a^j, a the RK4 step's velocity factor (rk4_linear_coefficients)
    powers_column: np.ndarray  # the same, shape (n, 1)
    thrust_decay_list: list[float] | None
    powers_list: list[float]


class _LagRun:
    """Steps of a :class:`Plant` under one held command, airborne and without gusts,
    computed in closed form from the run's first state (module docstring: the attitude
    and thrust lags exactly, translation by RK4 on them).

    Every value of step ``j`` is a function of the first state and ``j`` alone, and the
    running sums are accumulated in the same order however the run is cut into calls:
    one long call and many short ones reach the same states, bit for bit. A call of at
    most :data:`FLOAT_RUN_STEPS` steps computes on floats (:meth:`_advance_floats`), a
    longer one on arrays (:meth:`_advance_arrays`): the same operations in the same
    order on IEEE doubles, so the same bits (``tests/sitl/test_dynamics.py``); the cosines
    and sines are numpy's in both.
    """

    def __init__(self, plant: Plant, q_cmd: quat.Quaternion, thrust_cmd: float) -> None:
        prof = plant.profile
        self.command = (q_cmd, thrust_cmd)
        self.room = plant._max_run  # steps left in this run
        self.full = False
        self._j = 0
        self._thrust0 = plant._thrust
        self._p0 = plant._p
        self._v0 = plant._v
        self._sum_v = (0.0, 0.0, 0.0)  # sum_{i<j} a^-(i+1) u_i
        self._sum_p = (0.0, 0.0, 0.0)  # sum_{i<j} (c v_i + y_i)
        # attitude along the run: q(t) = q0 (x) (cos(phi/2), n sin(phi/2)), the geodesic to
        # q_cmd = q0 (x) exp(theta n / 2), phi = theta s(t), s = 1 - exp(-t / tau_att)
        q0 = plant._q if prof.attitude_time_constant_s > 0.0 else q_cmd  # else at once
        self._q0 = q0
        self._theta = 0.0
        R = quat.to_matrix(q0)
        bz = (R[0][2], R[1][2], R[2][2])  # body z (FRD, down) in NED
        self._bz = (bz, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._qn = (0.0, 0.0, 0.0, 0.0)
        if prof.attitude_time_constant_s > 0.0:
            e = quat.to_rotation_vector(quat.multiply(quat.conjugate(q0), q_cmd))
            theta = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            if theta > 0.0:
                nx, ny, nz = e[0] / theta, e[1] / theta, e[2] / theta
                # Rodrigues: R(phi) e3 = nz n + cos(phi) (e3 - nz n) + sin(phi) (n x e3),
                # in the world through R(q0)
                k0 = (nz * nx, nz * ny, nz * nz)
                kc = (-nz * nx, -nz * ny, 1.0 - nz * nz)
                ks = (ny, -nx, 0.0)
                r0, r1, r2 = R

                def world(k: Vector3) -> Vector3:
                    return (
                        r0[0] * k[0] + r0[1] * k[1] + r0[2] * k[2],
                        r1[0] * k[0] + r1[1] * k[1] + r1[2] * k[2],
                        r2[0] * k[0] + r2[1] * k[1] + r2[2] * k[2],
                    )

                self._bz = (world(k0), world(kc), world(ks))
                self._theta = theta
                self._qn = quat.multiply(q0, (0.0, nx, ny, nz))
        self._tables = plant._tables
        self._prof = prof
        self._coefficients = plant._rk4_linear
        # v' = F - drag v, F = -T bz + g e3 + drag wind: the thrust's factor and the rest
        self._thrust_factor = -prof.thrust_max * prof.thrust_gain
        drag, wind = prof.drag_per_s, prof.wind_ned
        self._force_const = (drag * wind[0], drag * wind[1], prof.g + drag * wind[2])

    def advance(self, plant: Plant, m: int) -> tuple[_Rows, _Rows]:
        """Up to ``m`` more steps: the positions and attitudes reached (fewer if the floor
        would be reached: the plant stops before it); the plant's state follows."""
        if m <= FLOAT_RUN_STEPS:
            return self._advance_floats(plant, m)
        return self._advance_arrays(plant, m)

    def _advance_arrays(self, plant: Plant, m: int) -> tuple[_Rows, _Rows]:
        tables, j0 = self._tables, self._j
        stages = slice(2 * j0, 2 * (j0 + m) + 1)  # RK4's stage times from the run's start
        b0_, bc_, bs_ = self._bz
        if self._theta > 0.0:
            phi = self._theta * tables.attitude[stages]  # type: ignore[index]
            bz = np.multiply.outer(np.cos(phi), bc_)
            bz += np.multiply.outer(np.sin(phi), bs_)
            bz += b0_
            half = 0.5 * phi[2::2]
            Q = np.multiply.outer(np.cos(half), self._q0)
            Q += np.multiply.outer(np.sin(half), self._qn)
        else:
            bz = np.broadcast_to(b0_, (2 * m + 1, 3))
            Q = np.broadcast_to(self._q0, (m, 4))
        thrust_cmd = self.command[1]
        if tables.thrust_decay is not None:
            thrust = thrust_cmd + (self._thrust0 - thrust_cmd) * tables.thrust_decay[stages]
        else:
            thrust = np.full(2 * m + 1, thrust_cmd)
        F = bz * (thrust * self._thrust_factor)[:, None]
        F += self._force_const
        (_, b0, bm, b1), (cv, e0, em, e1) = self._coefficients
        F0, Fm, F1 = F[0:-1:2], F[1::2], F[2::2]
        powers = tables.powers_column[j0 : j0 + m + 1]
        # v_j = a^j (v_0 + sum_{i<j} a^-(i+1) u_i) with v_{j+1} = a v_j + u_j; in place,
        # in the order of ((b0 F0 + bm Fm) + b1 F1) / a^(j+1)
        sum_v = np.empty((m + 1, 3))
        sum_v[0] = self._sum_v
        u = sum_v[1:]
        np.multiply(F0, b0, out=u)
        u += bm * Fm
        u += b1 * F1
        u /= powers[1:]
        sum_v.cumsum(axis=0, out=sum_v)
        V = sum_v + self._v0
        V *= powers
        sum_p = np.empty((m + 1, 3))
        sum_p[0] = self._sum_p
        y = sum_p[1:]  # ((c v + e0 F0) + em Fm) + e1 F1
        np.multiply(V[:-1], cv, out=y)
        y += e0 * F0
        y += em * Fm
        y += e1 * F1
        sum_p.cumsum(axis=0, out=sum_p)
        P = sum_p[1:] + self._p0
        z = P[:, 2]
        n = m  # steps kept: those before the first on or under the floor (not NaN)
        if z.max() >= 0.0:
            n = int((z >= 0.0).argmax())
            if n == 0:
                return [], []
        positions = P[:n].tolist()
        attitudes = Q[:n].tolist()
        self._finish(
            plant,
            n,
            m,
            tuple(sum_v[n].tolist()),
            tuple(sum_p[n].tolist()),
            tuple(positions[-1]),
            tuple(V[n].tolist()),
            tuple(attitudes[-1]),
            float(thrust[2 * n]),
        )
        return positions, attitudes  # rows as lists: the caller takes the rows it needs

    def _advance_floats(self, plant: Plant, m: int) -> tuple[_Rows, _Rows]:
        """:meth:`_advance_arrays` on floats, operation for operation (a short call's
        arrays cost more than their arithmetic)."""
        tables, j0 = self._tables, self._j
        lo, hi = 2 * j0, 2 * (j0 + m) + 1
        thrust_cmd = self.command[1]
        if tables.thrust_decay_list is not None:
            gap = self._thrust0 - thrust_cmd
            thrust = [thrust_cmd + gap * decay for decay in tables.thrust_decay_list[lo:hi]]
        else:
            thrust = [thrust_cmd] * (hi - lo)
        k = self._thrust_factor
        thrust_force = [t * k for t in thrust]
        cx, cy, cz = self._force_const
        # F = bz * (T k) + const with bz = cos(phi) bc + sin(phi) bs + b0 (the arrays' order)
        (b0x, b0y, b0z), (bcx, bcy, bcz), (bsx, bsy, bsz) = self._bz
        if self._theta > 0.0:
            phi = self._theta * tables.attitude[lo:hi]  # type: ignore[index]
            half = 0.5 * phi[2::2]
            F = [
                (
                    (c * bcx + s * bsx + b0x) * tk + cx,
                    (c * bcy + s * bsy + b0y) * tk + cy,
                    (c * bcz + s * bsz + b0z) * tk + cz,
                )
                for c, s, tk in zip(
                    np.cos(phi).tolist(), np.sin(phi).tolist(), thrust_force, strict=True
                )
            ]
            (q0w, q0x, q0y, q0z), (qnw, qnx, qny, qnz) = self._q0, self._qn
            Q = [
                (c * q0w + s * qnw, c * q0x + s * qnx, c * q0y + s * qny, c * q0z + s * qnz)
                for c, s in zip(np.cos(half).tolist(), np.sin(half).tolist(), strict=True)
            ]
        else:
            F = [(b0x * tk + cx, b0y * tk + cy, b0z * tk + cz) for tk in thrust_force]
            Q = [self._q0] * m
        (_, b0, bm, b1), (cv, e0, em, e1) = self._coefficients
        powers = tables.powers_list
        svx, svy, svz = self._sum_v
        spx, spy, spz = self._sum_p
        vx0, vy0, vz0 = self._v0
        px0, py0, pz0 = self._p0
        a = powers[j0]
        vx, vy, vz = (svx + vx0) * a, (svy + vy0) * a, (svz + vz0) * a  # V_j0
        positions: _Rows = []
        sv_before, sp_before = self._sum_v, self._sum_p  # the sums at the last step kept
        n = m
        for i in range(m):
            (f0x, f0y, f0z), (fmx, fmy, fmz), (f1x, f1y, f1z) = F[2 * i : 2 * i + 3]
            a = powers[j0 + i + 1]
            svx += (b0 * f0x + bm * fmx + b1 * f1x) / a
            svy += (b0 * f0y + bm * fmy + b1 * f1y) / a
            svz += (b0 * f0z + bm * fmz + b1 * f1z) / a
            spx += cv * vx + e0 * f0x + em * fmx + e1 * f1x
            spy += cv * vy + e0 * f0y + em * fmy + e1 * f1y
            spz += cv * vz + e0 * f0z + em * fmz + e1 * f1z
            p = (spx + px0, spy + py0, spz + pz0)
            if p[2] >= 0.0:  # on or under the floor: stop before it
                n = i
                break
            sv_before, sp_before = (svx, svy, svz), (spx, spy, spz)
            vx, vy, vz = (svx + vx0) * a, (svy + vy0) * a, (svz + vz0) * a
            positions.append(p)
        if n == 0:
            return [], []
        attitudes = Q[:n]
        self._finish(
            plant, n, m, sv_before, sp_before, positions[-1], (vx, vy, vz), attitudes[-1],
            thrust[2 * n],
        )  # fmt: skip
        return positions, attitudes

    def _finish(
        self,
        plant: Plant,
        n: int,
        m: int,
        sum_v: Vector3,
        sum_p: Vector3,
        p: Vector3,
        v: Vector3,
        q: quat.Quaternion,
        thrust: float,
    ) -> None:
        """Move the run and the plant on by the ``n`` steps kept of the ``m`` asked for."""
        self._j += n
        self._sum_v, self._sum_p = sum_v, sum_p
        self.room -= n
        self.full = self.room == 0 or n < m
        plant._p = p
        plant._v = v
        plant._q = quat.normalize(q)
        plant._thrust = min(1.0, max(0.0, thrust))
        plant._n += n
