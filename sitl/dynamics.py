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
Integration is classical RK4 at ``profile.internal_step_s`` on a fixed time grid
``t = n * internal_step_s``, whatever durations the caller asks for.

The floor: the vehicle cannot go below ``z_ned = 0``. On the ground it rests (velocity
zero, friction holds it horizontally) as long as the net vertical force does not lift
it; touching down removes its velocity.

Profiles whose ``plant`` is ``"rotorpy"`` are simulated by :mod:`sitl.rotorpy_plant`
(the optional rotorpy package) behind the same interface, :class:`PlantModel`;
:func:`make_plant` builds the right one for a profile and imports rotorpy only then.

This module imports nothing from ``controllers``, ``links`` or ``groundstation``: it is
the independent check of the controller's model (``docs/architecture.md``).
Why one module of about 450 lines: the plant's state, its model and its integrator are
read together; the profiles are in :mod:`sitl.profiles`, rotorpy's plant in
:mod:`sitl.rotorpy_plant`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sitl import quaternion as quat
from sitl.profiles import PROFILES, VehicleProfile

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
        if len(self.q_ned_frd) != 4 or not all(math.isfinite(c) for c in self.q_ned_frd):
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


def _frozen(values: tuple[float, ...]) -> np.ndarray:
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

    def measure(self) -> PoseSample:
        """The pose ``pose_latency_s`` ago (the oldest kept, early on), noisy."""
        t, p, q = (
            self._history[0]
            if len(self._history) <= self._latency_steps
            else (self._history[-1 - self._latency_steps])
        )
        prof = self._profile
        if prof.pose_noise_pos_m > 0.0:
            noise = self._rng.normal(0.0, prof.pose_noise_pos_m, 3)
            p = (p[0] + float(noise[0]), p[1] + float(noise[1]), p[2] + float(noise[2]))
        if prof.pose_noise_rot_rad > 0.0:
            r = self._rng.normal(0.0, prof.pose_noise_rot_rad, 3)
            kick = (float(r[0]), float(r[1]), float(r[2]))
            q = quat.normalize(quat.multiply(q, quat.from_rotation_vector(kick)))
        return PoseSample(time_s=t, position_ned=_frozen(p), q_ned_frd=q)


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
    """

    def __init__(
        self,
        profile: VehicleProfile,
        seed: int = 0,
        position_ned: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
        yaw_rad: float = 0.0,
    ) -> None:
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
        """The true state now."""
        return PlantState(
            time_s=self.time_s,
            position_ned=_frozen(self._p),
            velocity_ned=_frozen(self._v),
            q_ned_frd=self._q,
            on_ground=self._on_ground,
            thrust_norm=self._thrust,
        )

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
        if time_s < self._requested_s:
            raise ValueError(
                f"time_s = {time_s!r} is before the plant's time {self._requested_s!r}"
            )
        self._requested_s = time_s
        n_target = grid_steps(time_s, self._h)
        q_cmd = quat.normalize(target.q_ned_frd)
        while self._n < n_target:
            if self._q_pending:
                self._q_pending.append(q_cmd)
                self._internal_step(self._q_pending.popleft(), target.thrust)
            else:
                self._internal_step(q_cmd, target.thrust)
        return self.state

    def measure_pose(self) -> PoseSample:
        """A mocap sample: the pose ``pose_latency_s`` ago, with the profile's noise."""
        return self._sensor.measure()

    # -- integration ---------------------------------------------------------------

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
        self._sensor.record(self.time_s, self._p, self._q)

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
