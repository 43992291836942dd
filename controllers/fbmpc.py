r"""Flatness-based MPC, ``eq:opti_prob_FB``: a linear MPC in the flat output space.

Per step, with the measured :math:`\xi_k` and yaw :math:`\psi`:

.. math::
    \min_{v_0..v_{N_p-1}} \sum_{i=1}^{N_p} \|\xi_{k+i} - \xi^{ref}_{k+i}\|_Q^2
        + \sum_{i=0}^{N_p-1} \|v_{k+i} - v^{ref}_{k+i}\|_R^2
    \quad\text{s.t.}\quad \xi_{k+i+1} = A\xi_{k+i} + B v_{k+i},\ v_{k+i} \in S

(``eq:discrete`` with ``h_psi(u) = v``), then :math:`u_k = \varphi_\psi(v_k)`
(``eq:linearization``) with the measured yaw.

Indexing. The paper sums the state error over ``i = 0 .. Np-1``. Its ``i = 0`` term is
the measured state, a constant, and ``xi_{k+Np}`` is then never weighted, so the last
input only pays ``R``. We weight the predicted states ``i = 1 .. Np`` instead (the
states the inputs ``v_0 .. v_{Np-1}`` produce); ``xi_ref_{k+i}`` is the reference at
``t + i ts`` and ``v_ref_{k+i}`` the reference acceleration at ``t + i ts``.

Disturbance. With an estimated constant acceleration ``d`` on top of the command
(``state.disturbance``: thrust mismatch, drag, wind), the true model is
:math:`\xi_{k+1} = A\xi_k + B(v_k + d)`. Its effect on the predictions is known in
closed form (:func:`~controllers.discrete.disturbance_response`), so the step solves the
same QP with the state reference shifted by it and the input reference ``v_ref - d``:
only the linear term changes, the constraint still holds the commanded ``v`` in ``S``.
This makes the tracking offset-free; with ``d = 0`` it is the paper's problem.

Frames. ``frame="world"``: ``S`` is a polytope in world-frame flat inputs (S_v, P_v,
B_v, the inscribed set); it must be sound for every yaw. ``frame="yaw"``: ``S`` is a
polytope in yaw-frame coordinates :math:`a = R_z(-\psi) v` (the lead's ``"yaw"`` set,
sound for the measured yaw only). State and reference are rotated by
:math:`R_z(-\psi)`, the QP is solved there and :math:`v_0 = R_z(\psi) a_0`. This is
exact because ``A``, ``B`` act per axis and ``Q``, ``R`` are invariant under rotations
about z (equal weights in x and y); the constructor checks that and refuses otherwise.
The yaw is taken as constant over the horizon, as the paper does.

Lag (``lag_s``, beyond the paper). The vehicle reaches a commanded acceleration through
its attitude and motor loops, not at once. With ``lag_s > 0`` the prediction model is
:func:`controllers.lag.lagged_double_integrator`: a first-order lag per axis from the
commanded ``v`` to the achieved acceleration ``a``, state
:math:`(\sigma, \dot\sigma, a) \in \mathbb{R}^9`, still one QP per step on the same
``Np`` commanded inputs, the same constraint set on each of them and the same backend
(its Hessian is set up once, as before). The cost weighs position and velocity with
``Q`` and the achieved acceleration with ``lag_weight`` (default 0); the input
reference leads the reference's acceleration by the lag,
:math:`v^{ref} = \ddot\sigma^{ref} + \tau\,\dddot\sigma^{ref}` (the command under
which the lag delivers the reference's acceleration), from central differences of the
interval means. The achieved acceleration at the step is the controller's own lag
filter, propagated on the inputs it returned, over the time that really passed between
steps: no sensor measures it (mocap gives position and attitude, not thrust; twice
differentiated positions are noise), the commands are known exactly, and what the
filter gets wrong is a slow acceleration error that the estimator's disturbance ``d``
absorbs. The first step after a reset assumes a steady hover (``a = -d``). Each
result's :attr:`~controllers.interface.ControlResult.predicted_acceleration` is the
filter's mean over the next sample, the known input an estimator should use. With
``lag_s = 0`` the model, the QP and every input are the paper's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

from controllers.discrete import DiscreteModel, disturbance_response, shift_for_disturbance
from controllers.errors import ParameterError
from controllers.flatness import phi_psi_scalar
from controllers.input_guard import InputGuard
from controllers.interface import ControllerCounts, ControlResult, VehicleState
from controllers.lag import (
    drag_disturbance_response,
    lag_drag_model,
    mean_lagged,
    propagate_lag,
    validate_lag,
)
from controllers.limits import InputLimits
from controllers.polytope import Polytope
from controllers.presets import MPCPreset
from controllers.qp import (
    DEFAULT_BACKEND,
    HorizonQP,
    QPBackend,
    QPResult,
    SolveStatus,
    condense,
    make_backend,
)
from controllers.reference_window import ReferenceWindow
from controllers.references.base import Reference

LEAD_MAX_M_S2 = 1.5
"""Cap (m/s^2, per axis) of the lag-aware input reference's lead ``tau * jerk``. On a
smooth reference the lead is what the lag needs (of the aggressive suite, the fastest
figure-eight asks for 0.57 m/s^2 at 0.177 s, the bounce for 1.27 m/s^2 at 0.073 s in
z); where the reference's velocity jumps (Ref. 3 and 4 start moving at ``t = 0``) the
central difference spikes and an uncapped lead kicks the vehicle. On ``crazyflie`` at
25 Hz: Ref. 4 5.4 mm RMS uncapped, 3.6 mm capped at 0.75 or 1.5; the bounce 18.9 mm
capped at 0.75, 13.0 mm at 1.5; the figure-eight 20.2 mm without any lead, 3.7 mm
with it."""

_BLAS_SINGLE_THREAD = 200_000
"""Multiply-adds below which OpenBLAS runs a matrix product on the calling thread (its
threshold is 4 x 65536): the block size of :meth:`FBMPC._precompute_linear_term`."""

FRAMES = ("world", "yaw")
"""Coordinates the input set is given in."""

BackendFactory = Callable[[HorizonQP], QPBackend]
"""Builds a backend for a problem (to inject a backend of one's own, e.g. in tests)."""


def weight_matrix(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    """``value`` as an ``(n, n)`` weight: a matrix, or its diagonal ``(n,)``."""
    array = np.asarray(value, dtype=float)
    if array.shape == (n,):
        return np.diag(array)
    if array.shape == (n, n):
        return array.copy()
    raise ParameterError(f"{name} has shape {array.shape}, expected ({n},) or ({n}, {n})")


def rotation_z(yaw_rad: float) -> NDArray[np.float64]:
    r""":math:`R_z(\psi)`, ``(3, 3)``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def check_yaw_invariant(Q: NDArray[np.float64], R: NDArray[np.float64]) -> None:
    """Raise unless ``Q`` (6x6) and ``R`` (3x3) are invariant under rotations about z.

    Invariance under one rotation by an irrational multiple of pi implies it for
    every angle (the powers are dense in SO(2)); two such angles are checked.
    """
    for angle in (1.0, 2.5):
        Rz = rotation_z(angle)
        T = np.kron(np.eye(2), Rz)
        for name, W, rot in (("Q", Q, T), ("R", R, Rz)):
            scale = max(1.0, float(np.max(np.abs(W))))
            if not np.allclose(rot.T @ W @ rot, W, atol=1e-12 * scale, rtol=0.0):
                raise ParameterError(
                    f"the yaw frame needs {name} invariant under rotations about z "
                    f"(equal x and y weights, no x-y coupling); got {name} = {W.tolist()}"
                )


class FBMPC:
    """Flatness-based MPC (module docstring), a :class:`~controllers.interface.Controller`.

    Parameters
    ----------
    reference
        The flat-output reference.
    input_set
        Polytope ``S`` of admissible flat inputs (world or yaw frame, see ``frame``).
    Q, R
        State ``(6,)``/``(6, 6)`` and flat-input ``(3,)``/``(3, 3)`` weights.
    ts
        Sample time (s).
    horizon
        ``Np``.
    limits
        The box ``U`` that every returned ``u`` is checked against.
    backend
        ``"daqp"`` (default, the faster), ``"osqp"``, or a factory ``problem -> backend``.
    backend_settings
        Solver settings passed to a named backend.
    frame
        ``"world"`` or ``"yaw"`` (module docstring).
    lag_s
        First-order time constant (s) from commanded to achieved acceleration, one value
        or ``(x, y, z)``; 0 (default) is the paper's model (module docstring). The yaw
        frame needs equal x and y values.
    lag_weight
        Weight of the achieved acceleration's error in the cost ((m/s^2)^-2); 0 default.
    drag_per_s
        Linear drag ``k`` (1/s) of the lag-aware model, ``sigma'' = a - k sigma'``
        (:func:`controllers.lag.lag_drag_model`); 0 default. Only with ``lag_s``.
    lead_max_m_s2
        Cap (m/s^2, per axis) of the input reference's lead ``tau * jerk``
        (:data:`LEAD_MAX_M_S2`).
    name
        Name for logs.
    """

    def __init__(
        self,
        reference: Reference,
        input_set: Polytope,
        Q: ArrayLike,
        R: ArrayLike,
        ts: float,
        horizon: int,
        *,
        limits: InputLimits | None = None,
        backend: str | BackendFactory = DEFAULT_BACKEND,
        backend_settings: dict[str, Any] | None = None,
        frame: str = "world",
        lag_s: float | ArrayLike = 0.0,
        lag_weight: float = 0.0,
        drag_per_s: float = 0.0,
        lead_max_m_s2: float = LEAD_MAX_M_S2,
        precompute: bool = True,
        name: str = "fbmpc",
    ) -> None:
        if frame not in FRAMES:
            raise ParameterError(f"frame = {frame!r}; choose one of {', '.join(FRAMES)}")
        if not isinstance(input_set, Polytope) or input_set.dim != 3:
            raise ParameterError(f"input_set must be a 3-D Polytope, got {input_set!r}")
        if not input_set.contains(np.zeros(3), tol=1e-9):
            raise ParameterError(
                f"input_set does not contain v = 0 (hover); margin {input_set.margin(np.zeros(3))}"
            )
        if not (math.isfinite(lead_max_m_s2) and lead_max_m_s2 >= 0.0):
            raise ParameterError(f"lead_max_m_s2 = {lead_max_m_s2!r} must be >= 0")
        self.limits = limits if limits is not None else InputLimits()
        self.model = DiscreteModel(ts)
        self.input_set = input_set
        self.frame = frame
        self.name = name
        self.sample_time_s = self.model.ts
        self.lag_s = validate_lag(lag_s)
        self.lagged = bool(np.any(self.lag_s > 0.0))
        self.drag_per_s = float(drag_per_s) if self.lagged else 0.0
        self.lead_max_m_s2 = float(lead_max_m_s2)
        self.problem = self._horizon_qp(Q, R, horizon, lag_weight)
        self.horizon = self.problem.horizon
        if isinstance(backend, str):
            self.backend = make_backend(backend, self.problem, backend_settings)
        else:
            self.backend = backend(self.problem)
        self.window = ReferenceWindow(reference, self.sample_time_s, self.horizon)
        self._disturbance_response = disturbance_response(self.sample_time_s, self.horizon)
        if self.lagged:  # input reference led by the lag; achieved-acceleration reference
            self._disturbance_response = drag_disturbance_response(
                self.sample_time_s, self.horizon, self.drag_per_s
            )
            acc = self.window.acceleration  # interval means; + k * the interval's mean speed
            mean_v = np.diff(self.window.xi[:, :3], axis=0, append=self.window.xi[-1:, :3])
            acc = acc + self.drag_per_s * mean_v / self.sample_time_s
            self._lead = acc + self._lead_term(acc)
            self._a_point = np.vstack([acc[:1], 0.5 * (acc[1:] + acc[:-1])])
        self._lag_t: float | None = None
        self._lag_a = np.zeros(3)
        self._lag_v = np.zeros(3)
        g = self.limits.g
        self._guard = InputGuard(
            self.limits,
            self.sample_time_s,
            self.horizon,
            lambda w, yaw: phi_psi_scalar(w[0], w[1], w[2], yaw, g),
            np.zeros(3),
        )
        self._ones = np.ones(self.problem.n_variables)  # the plan's finiteness check
        self._linear: _LinearTerm | None = None
        if precompute and callable(getattr(self.backend, "solve_linear", None)):
            self._linear = self._precompute_linear_term()
        # the grid step's fast path (_step_on_grid): the paper's model (either frame), a
        # backend that hands the plan back without a result object
        self._fast = (
            self._linear is not None
            and not self.lagged
            and callable(getattr(self.backend, "solve_linear_flat", None))
        )
        self._yaw_frame = frame == "yaw"
        self._Rz = np.eye(3)  # the fast path's R_z(psi), rewritten each step (rotation_z)

    def _horizon_qp(self, Q: ArrayLike, R: ArrayLike, horizon: int, lag_weight: float) -> HorizonQP:
        """The horizon QP of the prediction model (the paper's, or the lag-aware one)."""
        Qm, Rm = weight_matrix("Q", Q, 6), weight_matrix("R", R, 3)
        if self.frame == "yaw":
            check_yaw_invariant(Qm, Rm)
        A, B = self.model.A, self.model.B
        if self.lagged:
            if self.frame == "yaw" and self.lag_s[0] != self.lag_s[1]:
                raise ParameterError(
                    f"the yaw frame needs equal x and y lags; got lag_s = {self.lag_s.tolist()}"
                )
            if not (math.isfinite(lag_weight) and lag_weight >= 0.0):
                raise ParameterError(f"lag_weight = {lag_weight!r} must be >= 0")
            A, B = lag_drag_model(self.model.ts, self.lag_s, self.drag_per_s)
            Qm = np.block([[Qm, np.zeros((6, 3))], [np.zeros((3, 6)), lag_weight * np.eye(3)]])
        return HorizonQP(
            A=A,
            B=B,
            r=np.zeros(A.shape[0]),
            Q=Qm,
            R=Rm,
            horizon=horizon,
            G=self.input_set.A,
            h=self.input_set.b,
        )

    def _precompute_linear_term(self) -> _LinearTerm:
        r"""The QP's linear term :math:`f = M p + f_c` (:mod:`controllers.qp.problem`) in
        the parts it is made of: :math:`M_{\xi_0}` on the measured state, the part of the
        references at each grid sample (the state-independent bulk of ``M p``, computed
        here once for the whole reference) and the response to the disturbance ``d``
        (``f`` is linear in it); per step ``f = M_xi0 xi_0 + f_ref[k] + M_d d``. The
        same step inputs as from the references, to round-off (``tests/controllers``)."""
        condensed = condense(self.problem)
        M, Np = condensed.M, self.horizon
        nx = self.problem.nx
        M_x0, M_xref, M_wref = M[:, :nx], M[:, nx : nx + Np * nx], M[:, nx + Np * nx :]
        n_grid = self.window.times.size - Np

        def windows(rows: NDArray[np.float64], first: int) -> NDArray[np.float64]:
            """``(n_grid, Np, :)``: ``rows[first + k : first + k + Np]`` for every grid
            sample ``k``: the state references from ``first = 1`` (``t + ts`` on), the
            input references from ``first = 0``, as :meth:`ReferenceWindow.window` and
            :meth:`_lag_window` slice them, for ``d = 0``."""
            view = sliding_window_view(rows[first : first + n_grid + Np - 1], Np, axis=0)
            return view.transpose(0, 2, 1)

        xi_refs = windows(self.window.xi, 1)
        if self.lagged:
            xi_refs = np.concatenate([xi_refs, windows(self._a_point, 1)], axis=2)
            w_refs = windows(self._lead, 0)
        else:
            w_refs = windows(self.window.acceleration, 0)
        refs = np.concatenate([xi_refs.reshape(n_grid, -1), w_refs.reshape(n_grid, -1)], axis=1)
        M_refs = np.ascontiguousarray(M[:, nx:].T)
        # in blocks small enough for OpenBLAS to stay on this thread: one product of this
        # size is threaded, and on a loaded machine waiting for the threads took 20 to
        # 30 ms (a whole gs eval run is 200 ms) instead of 0.1
        f_ref = np.empty((n_grid, M.shape[0]))
        rows = max(1, _BLAS_SINGLE_THREAD // M_refs.size)
        for k in range(0, n_grid, rows):
            np.matmul(refs[k : k + rows], M_refs, out=f_ref[k : k + rows])
        f_ref += condensed.f_const
        M_d = np.empty((M.shape[0], 3))
        zeros = (np.zeros((Np, 6)), np.zeros((Np, 3)), np.zeros((Np, 3)))
        for j in range(3):
            xi_ref, v_ref, a_ref = self._shifted(*zeros, np.eye(3)[j])
            if self.lagged:
                xi_ref = np.hstack([xi_ref, a_ref])
            M_d[:, j] = M_xref @ xi_ref.reshape(-1) + M_wref @ v_ref.reshape(-1)
        return _LinearTerm(
            M_x0=np.ascontiguousarray(M_x0), f_ref=f_ref, M_d=M_d, f=np.empty(M.shape[0])
        )

    @classmethod
    def from_preset(
        cls, preset: MPCPreset, reference: Reference, input_set: Polytope, **kwargs: Any
    ) -> FBMPC:
        """FB-MPC with a Table III preset's ``Q``, ``R``, ``ts`` and ``Np``."""
        if preset.controller != "fbmpc":
            raise ParameterError(f"preset {preset.name!r} is not an FB-MPC preset")
        return cls(reference, input_set, preset.Q, preset.R, preset.ts, preset.horizon, **kwargs)

    @property
    def stats(self) -> ControllerCounts:
        """Counters since the last reset."""
        return self._guard.stats

    def reset(self) -> None:
        """Forget the plan, the solver's hot start, the lag filter and the counters."""
        self._guard.reset()
        self.backend.reset()
        self._lag_t = None

    def _achieved_acceleration(self, t: float, d: NDArray[np.float64]) -> NDArray[np.float64]:
        """The lag filter's achieved acceleration at ``t`` (module docstring)."""
        if self._lag_t is None or t < self._lag_t or t - self._lag_t > 1.0:
            return -d  # first step (or a clock that jumped): assume a steady hover
        return propagate_lag(self._lag_a, self._lag_v, t - self._lag_t, self.lag_s)

    def _lag_window(
        self, t: float, v_ref: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(input reference led by the lag, achieved-acceleration reference)``."""
        k = self.window.index(t)
        Np = self.horizon
        if k is not None:
            return self._lead[k : k + Np], self._a_point[k + 1 : k + 1 + Np]
        if self.drag_per_s:
            sample = self.window.reference.sample(t + self.sample_time_s * np.arange(Np))
            v_ref = v_ref + self.drag_per_s * np.asarray(sample.velocity)
        return v_ref + (self._lead_term(v_ref) if Np > 1 else 0.0), v_ref

    def _lead_term(self, acc: NDArray[np.float64]) -> NDArray[np.float64]:
        """``tau * d/dt acc`` from central differences, capped at ``lead_max_m_s2``."""
        lead = self.lag_s * np.gradient(acc, self.sample_time_s, axis=0)
        return np.clip(lead, -self.lead_max_m_s2, self.lead_max_m_s2)

    def _remember_command(self, t: float, a: NDArray[np.float64], v: NDArray[np.float64]) -> None:
        self._lag_t, self._lag_a, self._lag_v = float(t), a, np.array(v, dtype=float)

    def step(self, state: VehicleState, t: float) -> ControlResult:
        """One MPC step at time ``t`` (s) from the measured ``state``."""
        start = time.perf_counter()
        self._guard.count("steps")
        if self._fast:
            k = self.window.index(t)
            if k is not None:
                return self._step_on_grid(state, t, k, start)
        a_now = self._achieved_acceleration(t, state.disturbance) if self.lagged else None
        Rz = rotation_z(state.yaw_rad) if self.frame == "yaw" else None
        k = None if self._linear is None else self.window.index(t)
        if k is not None:
            qp = self._solve_precomputed(self._linear, k, state, a_now, Rz)
        else:
            qp = self._solve_from_references(state, t, a_now, Rz)
        return self._result(state, t, qp, a_now, Rz, start)

    def _step_on_grid(self, state: VehicleState, t: float, k: int, start: float) -> ControlResult:
        """:meth:`step` at the grid sample ``k`` without the lag: the same QP as
        :meth:`_solve_precomputed` and, when its plan is used, the same result as
        :meth:`_result` (in the yaw frame the same rotations of ``f`` and of the plan),
        with fewer objects and calls on the way (the step is timed against the bare
        solve, ``benchmarks/mpc_step.py``). Any other outcome (a failed or non-finite
        solve, ``u`` outside ``U``) goes to :meth:`_result` with the :class:`QPResult`,
        which decides and counts it as for every other step."""
        linear: _LinearTerm = self._linear  # type: ignore[assignment]  # set when _fast
        f = linear.f
        linear.M_x0.dot(state.xi, out=f)  # the method: no __array_function__ dispatch
        f += linear.f_ref[k]
        d = state.disturbance
        dx, dy, dz = d.tolist()
        if dx or dy or dz:
            f += linear.M_d @ d
        Rz = None
        if self._yaw_frame:  # as _solve_precomputed: rotate f itself
            Rz = self._Rz  # rotation_z(yaw) in place: the same values, no new matrix
            c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
            Rz[0, 0], Rz[0, 1], Rz[1, 0], Rz[1, 1] = c, -s, s, c
            f = (f.reshape(-1, 3) @ Rz).reshape(-1)
        backend = self.backend
        solve_start = time.perf_counter()
        x, exitflag, iterations = backend.solve_linear_flat(f)  # type: ignore[attr-defined]
        solve_time_s = time.perf_counter() - solve_start
        if exitflag > 0 and math.isfinite(x.dot(self._ones)):  # NaN/inf propagate
            if Rz is None:
                plan = x.reshape(self.horizon, 3)
                v = x[:3].copy()
            else:
                plan = x.reshape(self.horizon, 3) @ Rz.T  # v = Rz(psi) a
                v = plan[0].copy()
            v1, v2, v3 = v.tolist()
            guard = self._guard
            admitted = guard.admit(phi_psi_scalar(v1, v2, v3, state.yaw_rad, self.limits.g))
            if admitted is not None:
                u, clipped = admitted
                if clipped:
                    guard.count("clipped")
                guard.remember(t, plan)
                return ControlResult.solved(
                    v=v,
                    u=u,
                    status=SolveStatus.SOLVED,
                    iterations=iterations,
                    solve_time_s=solve_time_s,
                    step_time_s=time.perf_counter() - start,
                    plan=plan,
                    clipped=clipped,
                    predicted_acceleration=None,
                )
        qp = QPResult.of(
            status=backend.status_of(exitflag),  # type: ignore[attr-defined]
            x=x.reshape(self.horizon, 3),
            iterations=iterations,
            solve_time_s=solve_time_s,
            raw_status=exitflag,
        )
        return self._result(state, t, qp, None, Rz, start)

    def _shifted(
        self,
        xi_ref: NDArray[np.float64],
        v_ref: NDArray[np.float64],
        a_ref: NDArray[np.float64] | None,
        d: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
        """The references under the disturbance ``d`` (module docstring): ``sigma'' = v +
        d``, so command ``v_ref - d`` and predict the shift of ``d``."""
        xi_ref = shift_for_disturbance(xi_ref, self._disturbance_response, d)
        return xi_ref, v_ref - d, None if a_ref is None else a_ref - d

    def _solve_from_references(
        self,
        state: VehicleState,
        t: float,
        a_now: NDArray[np.float64] | None,
        Rz: NDArray[np.float64] | None,
    ) -> QPResult:
        """The QP from the reference window at ``t``: any time, any backend."""
        xi_ref, v_ref = self.window.window(t)
        a_ref = None
        if a_now is not None:
            v_ref, a_ref = self._lag_window(t, v_ref)
        d = state.disturbance
        if d.any():
            xi_ref, v_ref, a_ref = self._shifted(xi_ref, v_ref, a_ref, d)
        xi0 = state.xi
        if a_now is not None:  # (sigma, sigma', a): the lag-aware state
            xi0 = np.concatenate([xi0, a_now])
            xi_ref = np.hstack([xi_ref, a_ref])
        if Rz is not None:  # a = Rz(-psi) v, i.e. rows a = v @ Rz(psi)
            nx = xi0.shape[0]
            xi0 = (xi0.reshape(-1, 3) @ Rz).reshape(nx)
            xi_ref = (xi_ref.reshape(-1, 3) @ Rz).reshape(self.horizon, nx)
            v_ref = v_ref @ Rz
        return self.backend.solve(xi0, xi_ref, v_ref)

    def _solve_precomputed(
        self,
        linear: _LinearTerm,
        k: int,
        state: VehicleState,
        a_now: NDArray[np.float64] | None,
        Rz: NDArray[np.float64] | None,
    ) -> QPResult:
        """The QP of the grid sample ``k`` from the precomputed parts of its linear term
        (:meth:`_precompute_linear_term`). The yaw frame rotates ``f`` itself: ``A``,
        ``B``, ``Q``, ``R`` commute with the rotation of every 3-block (the constructor's
        check), so rotating the state and the references rotates ``f`` alike."""
        xi0 = state.xi if a_now is None else np.concatenate([state.xi, a_now])
        f = linear.f
        np.dot(linear.M_x0, xi0, out=f)
        f += linear.f_ref[k]
        d = state.disturbance
        dx, dy, dz = d.tolist()  # floats: cheaper to test than d.any()
        if dx or dy or dz:
            f += linear.M_d @ d
        if Rz is not None:
            f = (f.reshape(-1, 3) @ Rz).reshape(-1)
        return self.backend.solve_linear(f)  # type: ignore[attr-defined]

    def _result(
        self,
        state: VehicleState,
        t: float,
        qp: QPResult,
        a_now: NDArray[np.float64] | None,
        Rz: NDArray[np.float64] | None,
        start: float,
    ) -> ControlResult:
        """The step's result from the solve: ``u = phi_psi(v_0)`` if it is usable and in
        ``U``, else the guard's fallback."""
        guard = self._guard
        yaw = state.yaw_rad
        status = qp.status
        if status is SolveStatus.SOLVED:
            plan = qp.x
            if not math.isfinite(plan.ravel().dot(self._ones)):  # NaN/inf propagate
                status, reason = SolveStatus.NON_FINITE, "solver returned a non-finite plan"
                guard.count("non_finite")
            else:
                if Rz is not None:
                    plan = plan @ Rz.T  # v = Rz(psi) a
                v1, v2, v3 = plan[0].tolist()  # floats: phi_psi on numpy scalars is slower
                admitted = guard.admit(phi_psi_scalar(v1, v2, v3, yaw, self.limits.g))
                if admitted is not None:
                    u, clipped = admitted
                    if clipped:
                        guard.count("clipped")
                    guard.remember(t, plan)
                    return ControlResult.solved(
                        v=plan[0].copy(),
                        u=u,
                        status=status,
                        iterations=qp.iterations,
                        solve_time_s=qp.solve_time_s,
                        step_time_s=time.perf_counter() - start,
                        plan=plan,
                        clipped=clipped,
                        predicted_acceleration=None
                        if a_now is None
                        else self._predicted(state, t, a_now, plan[0]),
                    )
                status = SolveStatus.OUTSIDE_U
                reason = f"phi_psi(v0 = {plan[0].tolist()}) is outside U"
                guard.count("outside_u")
        else:
            reason = f"solver status {status.value} ({self.backend.name} flag {qp.raw_status})"
        v, u, kind, fallback_plan = guard.fallback(t, yaw)
        return ControlResult(
            v=v,
            u=u,
            status=status,
            iterations=qp.iterations,
            solve_time_s=qp.solve_time_s,
            step_time_s=time.perf_counter() - start,
            fallback=True,
            fallback_kind=kind,
            reason=reason,
            plan=fallback_plan,
            plan_space="v",
            predicted_acceleration=self._predicted(state, t, a_now, v),
        )

    def _predicted(
        self,
        state: VehicleState,
        t: float,
        a_now: NDArray[np.float64] | None,
        v: NDArray[np.float64],
    ) -> NDArray[np.float64] | None:
        """With the lag: remember the command ``v`` and return the filter's mean
        acceleration over the next sample (module docstring); else ``None``."""
        if a_now is None:
            return None
        self._remember_command(t, a_now, v)
        predicted = mean_lagged(a_now, v, self.sample_time_s, self.lag_s)
        return predicted - self.drag_per_s * state.velocity


@dataclass(frozen=True, eq=False)
class _LinearTerm:
    """The parts of the QP's linear term (:meth:`FBMPC._precompute_linear_term`)."""

    M_x0: NDArray[np.float64]  # (n, nx) on the measured state
    f_ref: NDArray[np.float64]  # (K, n) of the references at each grid sample, d = 0
    M_d: NDArray[np.float64]  # (n, 3) on the disturbance
    f: NDArray[np.float64]  # (n,) the step's buffer
