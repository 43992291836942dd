"""rotorpy's Crazyflie as the SITL's plant: a vehicle model we did not write.

rotorpy (S. Folk et al., https://github.com/spencerfolk/rotorpy, ``rotorpy>=3.0``) is
an optional dependency (``pip install 'fbmpc-groundstation[rotorpy]'``); this module
imports it when a :class:`RotorpyPlant` is built, never at import time of ``sitl``.

The vehicle is ``rotorpy.vehicles.multirotor.Multirotor`` with
``rotorpy.vehicles.crazyflie_params.quad_params``, the control abstraction
``cmd_ctatt`` (a collective thrust in N and an attitude quaternion, closed by rotorpy's
own attitude PD loop through its motor allocation and first-order motor lag) and its
aerodynamics on (rotor drag, induced inflow). Everything inside the vehicle is
rotorpy's; this module only converts at the boundary and owns the floor and the mocap.

Conventions at the boundary (those of :mod:`sitl.dynamics`, converted here only):

- rotorpy's world is z up and its body frame has z along the thrust; the SITL's are
  LOCAL_NED and BODY_FRD. Both frame changes are the half turn ``F = diag(1, -1, -1)``
  about x: ``x_up = F x_ned``, ``v_up = F v_ned``, ``R_up = F R_ned_frd F``, so a
  quaternion keeps ``w`` and ``x`` and negates ``y`` and ``z``.
- rotorpy orders a quaternion ``[x, y, z, w]`` (scipy's scalar-last); the SITL
  ``(w, x, y, z)``.
- normalised thrust 1.0 is the vehicle's maximum collective thrust
  ``4 k_eta w_max^2`` (0.575 N for the Crazyflie: 19.17 m/s^2 on 0.030 kg); the thrust
  reported in :class:`sitl.dynamics.PlantState` is the produced one,
  ``sum(k_eta w_i^2)`` over that maximum.

Integration. rotorpy's own ``Multirotor.step`` evaluates the attitude loop once at the
start of a step (the motor commands are held over it, so the loop runs at the step
rate) and integrates with ``scipy.integrate.solve_ivp`` (RK45, adaptive). That costs
1.8 to 2.4 ms per 2 ms step (rotorpy 3.0.0 on this project's shared 2-core machine,
``benchmarks/plant_step.py``), too close to real time for lockstep at the SITL's
internal rate. The default integrator, ``"rk4"``, does the same per step -- the motor
commands from rotorpy's ``get_cmd_motor_speeds`` once, clipped to the rotor speed limits
as ``step`` clips them -- and then one classical RK4 step over rotorpy's own state
derivative (``Multirotor._s_dot_fn``), in 0.4 to 1.3 ms depending on the load (1.8 to 4.4
times cheaper). ``integrator="rotorpy"`` calls
``Multirotor.step`` itself; the tests hold the two against each other.

The floor (``z_ned = 0``) is this module's, as :class:`sitl.dynamics.Plant` has it:
resting while the net vertical force does not lift the vehicle (level, at rest, the
motors still integrating their lag), and touching down stops it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from sitl import quaternion as quat
from sitl.mocap_sensor import MocapSensor
from sitl.plant_interface import (
    AttitudeTarget,
    PlantState,
    PlantUnavailableError,
    PoseSample,
    check_start,
    grid_steps,
)
from sitl.profiles import VehicleProfile

INTEGRATORS = ("rk4", "rotorpy")
"""``"rk4"``: fixed-step RK4 over rotorpy's state derivative; ``"rotorpy"``: rotorpy's
own ``Multirotor.step`` (``solve_ivp``)."""

# Slices of rotorpy's packed state vector (``Multirotor._pack_state``).
_X, _V, _Q, _W, _WIND, _ROTORS = (
    slice(0, 3),
    slice(3, 6),
    slice(6, 10),
    slice(10, 13),
    slice(13, 16),
    slice(16, 20),
)


def load_rotorpy_crazyflie() -> tuple[type, dict[str, Any]]:
    """rotorpy's ``Multirotor`` class and its Crazyflie parameters (imports rotorpy)."""
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    return Multirotor, dict(quad_params)


def max_collective_thrust_n(params: dict[str, Any]) -> float:
    """N: ``4 k_eta w_max^2``, the thrust that normalised thrust 1.0 asks for."""
    return params["num_rotors"] * params["k_eta"] * params["rotor_speed_max"] ** 2


def half_turn_x(v: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """``F v``: a LOCAL_NED (BODY_FRD) vector in rotorpy's z-up world (body), and back
    (``F`` is its own inverse)."""
    return np.array([v[0], -v[1], -v[2]], dtype=float)


def rotorpy_quaternion(q_ned_frd: quat.Quaternion) -> np.ndarray:
    """rotorpy's ``[x, y, z, w]`` of a ``(w, x, y, z)`` NED/FRD attitude (``F R F``)."""
    w, x, y, z = q_ned_frd
    return np.array([x, -y, -z, w], dtype=float)


def ned_quaternion(q_xyzw: np.ndarray) -> quat.Quaternion:
    """The ``(w, x, y, z)`` NED/FRD attitude of rotorpy's ``[x, y, z, w]``."""
    x, y, z, w = (float(c) for c in q_xyzw)
    return quat.normalize((w, x, -y, -z))


class RotorpyPlant:
    """rotorpy's Crazyflie behind :class:`sitl.dynamics.PlantModel` (module docstring).

    Parameters
    ----------
    profile : VehicleProfile
        Its mocap noise and latency and ``internal_step_s`` (the step rate of rotorpy's
        attitude loop and of the integration) are used; rotorpy's parameters give the
        vehicle. ``wind_ned`` is used as the air's velocity; gusts are not modelled, and a
        profile with ``gust_std > 0`` is refused.
    seed : int
        Seeds the pose noise (rotorpy's vehicle is deterministic: motor noise is 0).
    position_ned : sequence of 3 float
        Initial position, m; ``z_ned <= 0``.
    yaw_rad : float
        Initial heading, rad (level, at rest, motors stopped).
    integrator : str
        One of :data:`INTEGRATORS`.

    Raises
    ------
    ImportError
        rotorpy is not installed.
    PlantUnavailableError
        The profile asks for gusts.
    """

    def __init__(
        self,
        profile: VehicleProfile,
        seed: int = 0,
        position_ned: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
        yaw_rad: float = 0.0,
        integrator: str = "rk4",
    ) -> None:
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator = {integrator!r}: use one of {', '.join(INTEGRATORS)}")
        p = check_start(position_ned)
        if profile.gust_std > 0.0:
            raise PlantUnavailableError(
                f"profile {profile.name!r}: gusts (gust_std = {profile.gust_std!r}) are not "
                "modelled on the rotorpy plant; use wind_ned"
            )
        multirotor, params = load_rotorpy_crazyflie()
        self._profile = profile
        self._integrator = integrator
        self._h = profile.internal_step_s
        self._n = 0
        self._requested_s = 0.0
        q0 = quat.from_euler(0.0, 0.0, float(yaw_rad))
        state0 = {
            "x": half_turn_x(p),
            "v": np.zeros(3),
            "q": rotorpy_quaternion(q0),
            "w": np.zeros(3),
            "wind": half_turn_x(profile.wind_ned),
            "rotor_speeds": np.zeros(params["num_rotors"]),
        }
        self._vehicle = multirotor(
            params,
            initial_state=state0,
            control_abstraction="cmd_ctatt",
            aero=True,
            enable_ground=False,
        )
        self._pack = multirotor._pack_state
        self._unpack = multirotor._unpack_state
        self._s = self._pack(state0)
        self._speed_min = float(params["rotor_speed_min"])
        self._speed_max = float(params["rotor_speed_max"])
        self._thrust_max_n = max_collective_thrust_n(params)
        self._mass_kg = float(params["mass"])
        self._on_ground = p[2] >= 0.0
        _, pose_seed = np.random.SeedSequence(seed).spawn(2)
        self._sensor = MocapSensor(profile, np.random.default_rng(pose_seed), 0.0, p, q0)

    # -- the plant interface -----------------------------------------------------------

    @property
    def profile(self) -> VehicleProfile:
        """The profile this plant simulates (its mocap and step; rotorpy's vehicle)."""
        return self._profile

    @property
    def time_s(self) -> float:
        """Simulation time of the current state, s (a point of the internal grid)."""
        return self._n * self._h

    @property
    def thrust_max_n(self) -> float:
        """N: the collective thrust of normalised thrust 1.0 (``4 k_eta w_max^2``)."""
        return self._thrust_max_n

    @property
    def mass_kg(self) -> float:
        """kg: rotorpy's vehicle mass."""
        return self._mass_kg

    @property
    def state(self) -> PlantState:
        """The true state now, in NED/FRD."""
        s = self._s
        position = half_turn_x(s[_X])
        velocity = half_turn_x(s[_V])
        position.setflags(write=False)
        velocity.setflags(write=False)
        speeds = s[_ROTORS]
        return PlantState(
            time_s=self.time_s,
            position_ned=position,
            velocity_ned=velocity,
            q_ned_frd=ned_quaternion(s[_Q]),
            on_ground=self._on_ground,
            thrust_norm=float(self._vehicle.k_eta * np.sum(speeds * speeds) / self._thrust_max_n),
        )

    def step(self, target: AttitudeTarget, duration_s: float) -> PlantState:
        """Hold ``target`` for ``duration_s`` seconds (as :meth:`sitl.dynamics.Plant.step`)."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"duration_s = {duration_s!r} is not a finite, non-negative time")
        return self.step_to(target, self._requested_s + duration_s)

    def step_to(self, target: AttitudeTarget, time_s: float) -> PlantState:
        """Hold ``target`` until simulation time ``time_s`` (the last grid point before)."""
        if time_s < self._requested_s:
            raise ValueError(
                f"time_s = {time_s!r} is before the plant's time {self._requested_s!r}"
            )
        self._requested_s = time_s
        n_target = grid_steps(time_s, self._h)
        control = {
            "cmd_thrust": float(target.thrust) * self._thrust_max_n,
            "cmd_q": rotorpy_quaternion(quat.normalize(target.q_ned_frd)),
        }
        while self._n < n_target:
            self._internal_step(control)
        return self.state

    def step_to_measuring(
        self, target: AttitudeTarget, time_s: float, pose_times_s: Sequence[float]
    ) -> list[PoseSample]:
        """Hold ``target`` until ``time_s``, measuring a pose at each of ``pose_times_s``
        (as :meth:`sitl.dynamics.Plant.step_to_measuring`)."""
        if any(t > time_s for t in pose_times_s):
            raise ValueError(f"pose times {list(pose_times_s)!r} go beyond time_s = {time_s!r}")
        poses = []
        for pose_s in pose_times_s:
            self.step_to(target, pose_s)
            poses.append(self.measure_pose())
        self.step_to(target, time_s)
        return poses

    def measure_pose(self) -> PoseSample:
        """A mocap sample: the pose ``pose_latency_s`` ago, with the profile's noise."""
        return self._sensor.measure()

    # -- integration ---------------------------------------------------------------------

    def _internal_step(self, control: dict[str, Any]) -> None:
        vehicle, h, s0 = self._vehicle, self._h, self._s
        state = self._unpack(s0)
        # As Multirotor.step: the attitude loop once per step, its output held.
        cmd = np.clip(
            vehicle.get_cmd_motor_speeds(state, control), self._speed_min, self._speed_max
        )
        k1 = vehicle._s_dot_fn(0.0, s0, cmd)
        if self._on_ground and k1[5] <= 0.0:
            # Resting: the floor carries what thrust does not; level, at rest.
            s1 = s0.copy()
            s1[_ROTORS] = self._motor_lag(s0, cmd, h)
            s1[_V] = 0.0
            s1[_W] = 0.0
            s1[_Q] = self._level(s0[_Q])
            s1[2] = 0.0
        else:
            if self._integrator == "rk4":
                s1 = self._rk4(s0, k1, cmd, h)
            else:
                s1 = self._pack(vehicle.step(state, control, h))
            s1[_Q] /= np.linalg.norm(s1[_Q])
            s1[_ROTORS] = np.clip(s1[_ROTORS], self._speed_min, self._speed_max)
            if s1[2] <= 0.0:  # z up: touched down
                s1[2] = 0.0
                s1[_V] = 0.0
                s1[_W] = 0.0
                s1[_Q] = self._level(s1[_Q])
                self._on_ground = True
            else:
                self._on_ground = False
        self._s = s1
        self._n += 1
        self._sensor.record(
            self.time_s, tuple(half_turn_x(s1[_X]).tolist()), ned_quaternion(s1[_Q])
        )

    def _rk4(self, s0: np.ndarray, k1: np.ndarray, cmd: np.ndarray, h: float) -> np.ndarray:
        f = self._vehicle._s_dot_fn
        k2 = f(0.5 * h, s0 + 0.5 * h * k1, cmd)
        k3 = f(0.5 * h, s0 + 0.5 * h * k2, cmd)
        k4 = f(h, s0 + h * k3, cmd)
        return s0 + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def _motor_lag(self, s0: np.ndarray, cmd: np.ndarray, h: float) -> np.ndarray:
        # The motors' first-order lag alone, exactly (its input is held over the step).
        tau = self._vehicle.tau_m
        return cmd + (s0[_ROTORS] - cmd) * math.exp(-h / tau)

    @staticmethod
    def _level(q_xyzw: np.ndarray) -> np.ndarray:
        """The level attitude with the heading of ``q_xyzw`` (rotorpy's order)."""
        x, y, z, w = q_xyzw
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return np.array([0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)])
