"""The mocap's view of a plant: each pose a fixed latency old, with the profile's noise.

:class:`MocapSensor` keeps the plant's true poses of the last ``pose_latency_s`` (one
per internal step, recorded by the plant) and returns the oldest with noise drawn from
its own seeded stream: the position's 3 normal draws, then the attitude's 3, those the
profile has. Both plants (:class:`sitl.dynamics.Plant`,
:class:`sitl.rotorpy_plant.RotorpyPlant`) measure through it, so their poses are noisy
in the same way, draw for draw.

Why apart from the plant: the sensor is a model of its own (latency and noise, not
physics) with its own random stream; the plant only records into it and asks it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from sitl import quaternion as quat
from sitl.plant_interface import PoseSample, frozen_array
from sitl.profiles import VehicleProfile

__all__ = ["MocapSensor"]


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
        return PoseSample(time_s=time_s, position_ned=frozen_array(p), q_ned_frd=q)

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
        rows = frozen_array(noisy_positions)  # one read-only array; each pose holds a row of it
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
