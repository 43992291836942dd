r"""The baseline users would fly instead: a cascaded geometric position controller.

The position loop of the Crazyflie firmware's Mellinger controller
(bitcraze/crazyflie-firmware, ``src/modules/src/controller/controller_mellinger.c``,
after D. Mellinger and V. Kumar, "Minimum snap trajectory generation and control for
quadrotors", ICRA 2011; T. Lee, M. Leok and N. H. McClamroch, "Geometric tracking
control of a quadrotor UAV on SE(3)", CDC 2010) and, with a velocity loop in between,
of PX4's multicopter position controller: a PID on the position error gives the
desired acceleration, which sets the collective thrust and the attitude,

.. math::
    a_{des} = \ddot\sigma^{ref} + K_p e_p + K_d e_v + K_i \int e_p\,dt - d,\qquad
    e_p = \sigma^{ref} - \sigma,\ e_v = \dot\sigma^{ref} - \dot\sigma,

per axis, with the integral clamped to ``i_range`` (as the firmware does) and frozen
while the output saturates (anti-windup). ``d`` is the estimator's disturbance
acceleration when the loop is offset-free (zero otherwise; the integral then removes
the offset, as on the vehicle). The thrust direction is :math:`a_{des} + g e_3` and its
attitude at the commanded yaw is :math:`u = \varphi_\psi(v)` (``eq:linearization``):
for a thrust vector the geometric controller's desired attitude and the flat map agree.

Saturation "the same way as ours": ``a_des`` is projected onto the same sound polytope
``S`` of flat inputs that FB-MPC uses (in its frame), weighting the vertical error
``z_priority`` times more than the horizontal one, so that thrust for height wins over
tilt as in PX4 (``PositionControl``: the vertical thrust is kept, the horizontal
thrust gets what is left within the tilt limit). The projection is a 3-variable QP,
solved by DAQP and hot-started. Every point of ``S`` maps into ``U``, and the result
passes the same :class:`~controllers.input_guard.InputGuard` as the MPCs.

Gains (:data:`MELLINGER_CRAZYFLIE`): the firmware's defaults, which are forces per
metre on its mass of 0.032 kg, divided by that mass to act on accelerations.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.errors import ParameterError, SolverError
from controllers.fbmpc_qp import FRAMES, rotation_z
from controllers.flatness import phi_psi_scalar
from controllers.input_guard import InputGuard
from controllers.interface import ControllerCounts, ControlResult, FallbackKind, VehicleState
from controllers.limits import InputLimits
from controllers.polytope import Polytope
from controllers.qp import SolveStatus
from controllers.references.base import Reference

try:
    import daqp
except ImportError:  # pragma: no cover - daqp is a dependency
    daqp = None

GEOMETRIC_RATE_HZ = 50.0
"""Default loop rate (Hz): a position loop is flown fast (PX4 runs it at the estimator's
rate, the Crazyflie at 500 Hz on board); 5 to 12 times Table III's MPC rates."""

_FIRMWARE_MASS_KG = 0.032
"""``g_self.mass`` of ``controller_mellinger.c`` (kg): its gains are N/m on this mass."""


@dataclass(frozen=True)
class GeometricGains:
    """Gains of the position PID, per axis ``(x, y, z)``, acting on accelerations.

    Attributes
    ----------
    kp
        ``(3,)`` position gain (1/s^2).
    kd
        ``(3,)`` velocity gain (1/s).
    ki
        ``(3,)`` integral gain (1/s^3).
    i_range
        ``(3,)`` clamp of the position error's integral (m s).
    z_priority
        Weight of the vertical error in the projection onto ``S`` (1: Euclidean).
    source
        Where the numbers come from.
    """

    kp: tuple[float, float, float]
    kd: tuple[float, float, float]
    ki: tuple[float, float, float]
    i_range: tuple[float, float, float]
    z_priority: float = 100.0
    source: str = ""

    def __post_init__(self) -> None:
        for name in ("kp", "kd", "ki", "i_range"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (3,) or not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ParameterError(f"gains.{name} = {getattr(self, name)!r}: 3 values >= 0")
        if not (math.isfinite(self.z_priority) and self.z_priority > 0.0):
            raise ParameterError(f"gains.z_priority = {self.z_priority!r} must be positive")


def _per_mass(newtons: float) -> float:
    return newtons / _FIRMWARE_MASS_KG


MELLINGER_CRAZYFLIE = GeometricGains(
    # controller_mellinger.c defaults: kp_xy 0.4 N/m, kd_xy 0.2 N s/m, ki_xy 0.05 N/(m s),
    # i_range_xy 2.0 m s; kp_z 1.25, kd_z 0.4, ki_z 0.05, i_range_z 0.4; mass 0.032 kg
    kp=(_per_mass(0.4), _per_mass(0.4), _per_mass(1.25)),  # 12.5, 12.5, 39.1 1/s^2
    kd=(_per_mass(0.2), _per_mass(0.2), _per_mass(0.4)),  # 6.25, 6.25, 12.5 1/s
    ki=(_per_mass(0.05), _per_mass(0.05), _per_mass(0.05)),  # 1.56 1/s^3
    i_range=(2.0, 2.0, 0.4),  # m s
    source="bitcraze/crazyflie-firmware controller_mellinger.c defaults over its 0.032 kg",
)
"""The Crazyflie firmware's Mellinger position gains (the paper's vehicle)."""


class GeometricController:
    """The cascaded geometric position controller (module docstring), a
    :class:`~controllers.interface.Controller`.

    Parameters
    ----------
    reference
        The flat-output reference.
    input_set
        Sound polytope ``S`` of flat inputs to saturate into (world or yaw frame).
    ts
        Sample time (s).
    gains
        :class:`GeometricGains` (default the Crazyflie firmware's).
    limits
        The box ``U``.
    frame
        ``"world"`` or ``"yaw"``: the frame ``input_set`` is given in.
    name
        Name for logs.
    """

    horizon = 1
    """A one-step "plan": the input held until the next step."""

    def __init__(
        self,
        reference: Reference,
        input_set: Polytope,
        ts: float,
        *,
        gains: GeometricGains = MELLINGER_CRAZYFLIE,
        limits: InputLimits | None = None,
        frame: str = "world",
        name: str = "geometric",
        **_ignored: Any,
    ) -> None:
        if daqp is None:
            raise SolverError("the geometric controller needs the 'daqp' package")
        if frame not in FRAMES:
            raise ParameterError(f"frame = {frame!r}; choose one of {', '.join(FRAMES)}")
        if not isinstance(input_set, Polytope) or input_set.dim != 3:
            raise ParameterError(f"input_set must be a 3-D Polytope, got {input_set!r}")
        if not input_set.contains(np.zeros(3), tol=1e-9):
            raise ParameterError("input_set does not contain v = 0 (hover)")
        ts = float(ts)
        if not (math.isfinite(ts) and 0.0 < ts <= 10.0):
            raise ParameterError(f"sample time ts = {ts!r} s must lie in (0, 10]")
        self.reference = reference
        self.input_set = input_set
        self.gains = gains
        self.limits = limits if limits is not None else InputLimits()
        self.frame = frame
        self.name = name
        self.sample_time_s = ts
        self._kp = np.array(gains.kp, dtype=float)
        self._kd = np.array(gains.kd, dtype=float)
        self._ki = np.array(gains.ki, dtype=float)
        self._i_range = np.array(gains.i_range, dtype=float)
        self._W = np.diag([1.0, 1.0, gains.z_priority])
        self._H = np.ascontiguousarray(2.0 * self._W)
        self._A = np.ascontiguousarray(input_set.A)
        self._bu = np.ascontiguousarray(input_set.b)
        self._bl = np.full(input_set.b.size, -1e30)
        self._f = np.zeros(3)
        g = self.limits.g
        self._guard = InputGuard(
            self.limits,
            ts,
            1,
            lambda w, yaw: phi_psi_scalar(w[0], w[1], w[2], yaw, g),
            np.zeros(3),
        )
        self.reset()

    @property
    def stats(self) -> ControllerCounts:
        """Counters since the last reset."""
        return self._guard.stats

    def reset(self) -> None:
        """Forget the integral, the solver's hot start and the counters."""
        self._guard.reset()
        self._integral = np.zeros(3)
        self._t_last: float | None = None
        self._saturated = False
        model = daqp.Model()
        exitflag, _ = model.setup(self._H, self._f, self._A, self._bu, self._bl)
        if exitflag < 0:
            raise SolverError(f"DAQP setup failed with exit flag {exitflag}")
        self._model = model

    def desired_acceleration(self, state: VehicleState, t: float) -> NDArray[np.float64]:
        """``a_des`` of the module docstring at ``t`` (s), before saturation; integrates."""
        sample = self.reference.sample(np.array([t]))  # (1, 3) rows, whatever the class
        e_p = np.reshape(sample.position, (-1, 3))[0] - state.position
        e_v = np.reshape(sample.velocity, (-1, 3))[0] - state.velocity
        a_ref = np.reshape(sample.acceleration, (-1, 3))[0]
        if self._t_last is not None and t > self._t_last and not self._saturated:
            dt = min(t - self._t_last, 1.0)
            self._integral = np.clip(self._integral + e_p * dt, -self._i_range, self._i_range)
        self._t_last = t
        return (
            a_ref + self._kp * e_p + self._kd * e_v + self._ki * self._integral - state.disturbance
        )

    def step(self, state: VehicleState, t: float) -> ControlResult:
        """One step at time ``t`` (s) from the measured ``state``."""
        start = time.perf_counter()
        guard = self._guard
        guard.count("steps")
        a_des = self.desired_acceleration(state, t)
        yaw = state.yaw_rad
        target = a_des
        if self.frame == "yaw":
            Rz = rotation_z(yaw)
            target = a_des @ Rz  # a = Rz(-psi) v
        tic = time.perf_counter()
        np.dot(self._H, -target, out=self._f)
        self._model.update(f=self._f)
        x, _, exitflag, info = self._model.solve()
        solve_time = time.perf_counter() - tic
        x = np.asarray(x, dtype=float)
        iterations = int(info["iterations"])
        if exitflag > 0 and np.all(np.isfinite(x)):
            v = x @ Rz.T if self.frame == "yaw" else x
            self._saturated = bool(np.max(np.abs(v - a_des)) > 1e-9)
            admitted = guard.admit(phi_psi_scalar(v[0], v[1], v[2], yaw, self.limits.g))
            if admitted is not None:
                u, clipped = admitted
                if clipped:
                    guard.count("clipped")
                plan = v[None, :].copy()
                guard.remember(t, plan)
                return ControlResult(
                    v=v.copy(),
                    u=u,
                    status=SolveStatus.SOLVED,
                    iterations=iterations,
                    solve_time_s=solve_time,
                    step_time_s=time.perf_counter() - start,
                    fallback=False,
                    fallback_kind=FallbackKind.NONE,
                    reason="",
                    plan=plan,
                    plan_space="v",
                    clipped=clipped,
                )
            status, reason = SolveStatus.OUTSIDE_U, f"phi_psi({v.tolist()}) is outside U"
            guard.count("outside_u")
        else:
            status = SolveStatus.FAILED if exitflag <= 0 else SolveStatus.NON_FINITE
            reason = f"projection onto S failed (DAQP flag {exitflag})"
        v, u, kind, plan = guard.fallback(t, yaw)
        return ControlResult(
            v=v,
            u=u,
            status=status,
            iterations=iterations,
            solve_time_s=solve_time,
            step_time_s=time.perf_counter() - start,
            fallback=True,
            fallback_kind=kind,
            reason=reason,
            plan=plan,
            plan_space="v",
        )
