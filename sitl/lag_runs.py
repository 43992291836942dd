"""Held-command runs: many internal steps of the plant under one command, in closed form.

While the vehicle is airborne and there are no gusts, :class:`sitl.dynamics.Plant`
integrates a held command over many internal steps at once (:mod:`sitl.dynamics`'s
docstring has the mathematics): the attitude lag's geodesic and the thrust lag's
exponential are exact, and position and velocity take the classical RK4 step on them
(:func:`rk4_linear_coefficients`), a cumulative sum. :class:`LagRun` is one such run;
:class:`RunTables` holds the values every run of a plant slices (the lags at the stage
times, the powers of the RK4 velocity factor), computed once per plant.

A run computes a long call on numpy arrays and a short one (at most
:data:`FLOAT_RUN_STEPS` steps, as the SITL's 10 ms frames) on plain floats, where numpy's
cost per call would outweigh the arithmetic; the two paths do the same operations in the
same order on IEEE doubles and give the same bits (``tests/sitl/test_dynamics.py``).
Patch :data:`FLOAT_RUN_STEPS` here, not its re-export in :mod:`sitl.dynamics`, to force
one path.

Why apart from the plant: the runs are about 300 lines of their own mathematics, and a reader
of the plant's step needs only what a run promises (the states of its steps, stopped
before the floor). A run is still the plant's integrator: it reads the plant's state
and writes the state reached straight into the plant's fields (``plant._p`` ...), as it
did inside the plant's module, rather than through accessors or copies that a plant
step, thousands of times a flight, would pay for.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sitl import quaternion as quat
from sitl.profiles import VehicleProfile
from sitl.quaternion import Vector3

if TYPE_CHECKING:
    from sitl.dynamics import Plant

__all__ = [
    "FLOAT_RUN_STEPS",
    "MAX_RUN_STEPS",
    "LagRun",
    "Rows",
    "RunTables",
    "max_run_steps",
    "rk4_linear_coefficients",
]

MAX_RUN_STEPS = 4096
"""Most internal steps integrated at once (bounds a run's arrays)."""

FLOAT_RUN_STEPS = 12
"""Most steps of a call that a run computes on floats rather than arrays (below about
this many, numpy's cost per call outweighs the arithmetic; ``benchmarks/plant_step.py``).
The SITL advances a frame (5 steps) at a time, ``gs eval`` a control period."""

Rows = list[Sequence[float]]
"""Positions or attitudes along a run, one row (tuple or list) of floats per step."""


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


def max_run_steps(drag_per_s: float, h: float) -> int:
    """The most steps of one run: :data:`MAX_RUN_STEPS`, fewer under drag, so that a
    run's ``a^-m`` (``a ~ exp(-drag h)``) stays at most ``e`` and the recurrence keeps its
    precision."""
    drag_h = drag_per_s * h
    return MAX_RUN_STEPS if drag_h == 0.0 else max(1, min(MAX_RUN_STEPS, int(1.0 / drag_h)))


@dataclass(frozen=True, eq=False)
class RunTables:
    """A plant's runs' values at the stage times ``k h / 2`` of a run (its index ``k``)
    and at its steps ``j`` (``powers``): computed once, sliced by every run. The lists
    are the same values as floats, for the short runs (:data:`FLOAT_RUN_STEPS`)."""

    attitude: np.ndarray | None  # s = 1 - exp(-t / tau_att), the share of the way
    thrust_decay: np.ndarray | None  # exp(-t / tau_thrust)
    powers: np.ndarray  # a^j, a the RK4 step's velocity factor (rk4_linear_coefficients)
    powers_column: np.ndarray  # the same, shape (n, 1)
    thrust_decay_list: list[float] | None
    powers_list: list[float]

    @classmethod
    def for_profile(
        cls, profile: VehicleProfile, h: float, max_run: int, velocity_factor: float
    ) -> RunTables:
        """The tables of a plant of ``profile`` at internal step ``h``, for runs of up to
        ``max_run`` steps; ``velocity_factor`` is the RK4 step's ``a``."""
        stage_s = np.arange(2 * max_run + 1) * (0.5 * h)  # multiples of h / 2 from a start
        thrust_decay = (
            np.exp(stage_s * (-1.0 / profile.thrust_time_constant_s))
            if profile.thrust_time_constant_s > 0.0
            else None
        )
        powers = velocity_factor ** np.arange(max_run + 1, dtype=float)
        return cls(
            attitude=-np.expm1(stage_s * (-1.0 / profile.attitude_time_constant_s))
            if profile.attitude_time_constant_s > 0.0
            else None,
            thrust_decay=thrust_decay,
            powers=powers,
            powers_column=powers[:, None],
            thrust_decay_list=None if thrust_decay is None else thrust_decay.tolist(),
            powers_list=powers.tolist(),
        )


class LagRun:
    """Steps of a :class:`sitl.dynamics.Plant` under one held command, airborne and without
    gusts, computed in closed form from the run's first state (:mod:`sitl.dynamics`: the attitude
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

    def advance(self, plant: Plant, m: int) -> tuple[Rows, Rows]:
        """Up to ``m`` more steps: the positions and attitudes reached (fewer if the floor
        would be reached: the plant stops before it); the plant's state follows."""
        if m <= FLOAT_RUN_STEPS:
            return self._advance_floats(plant, m)
        return self._advance_arrays(plant, m)

    def _advance_arrays(self, plant: Plant, m: int) -> tuple[Rows, Rows]:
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

    def _advance_floats(self, plant: Plant, m: int) -> tuple[Rows, Rows]:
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
        positions: Rows = []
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
