"""DAQP backend: condensed QP, hot-started through a persistent ``daqp.Model``.

The Python binding of DAQP 0.11 has a persistent workspace (``daqp.Model``:
``setup`` once, ``update(f=...)`` and ``solve`` per step, no heap allocation while
solving). ``H`` and the constraint matrix are factorised in ``setup`` only; per step
we write ``f = M p + f_c`` into a preallocated buffer and call ``update(f=f)``. The
model keeps the working set of the previous solve, so a step whose active set did
not change takes one or two iterations (hot start).

Box bounds on the inputs, if any, are DAQP's simple bounds (the first ``n`` rows of
``bupper``/``blower``); the polytope rows are the general constraints.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.errors import SolverError
from controllers.qp.problem import HorizonQP, condense, stacked_constraints
from controllers.qp.result import QPResult, SolveStatus

try:
    import daqp
except ImportError:  # pragma: no cover - daqp is a dependency; the error says how to fix it
    daqp = None

INFINITY = 1e30
"""DAQP's infinite bound."""

_STATUS = {
    -1: SolveStatus.INFEASIBLE,
    -2: SolveStatus.FAILED,  # cycling
    -3: SolveStatus.INFEASIBLE,  # unbounded
    -4: SolveStatus.MAX_ITER,
    -5: SolveStatus.FAILED,  # non-convex
    -6: SolveStatus.FAILED,  # overdetermined initial working set
    -7: SolveStatus.FAILED,  # time limit
}


class DAQPBackend:
    """Condensed, hot-started DAQP for a :class:`HorizonQP`.

    Parameters
    ----------
    problem
        The horizon QP.
    settings
        DAQP settings to override (``daqp.Model().settings`` keys, e.g. ``iter_limit``).
    """

    name = "daqp"

    def __init__(self, problem: HorizonQP, settings: dict[str, Any] | None = None) -> None:
        if daqp is None:
            raise SolverError("the DAQP backend needs the 'daqp' package: pip install daqp")
        self.problem = problem
        self._settings = dict(settings or {})
        self.condensed = condense(problem)
        n = problem.n_variables
        A_poly, b_poly = stacked_constraints(problem)
        if problem.lower is not None:
            upper = np.concatenate([np.tile(problem.upper, problem.horizon), b_poly])
            lower = np.concatenate(
                [np.tile(problem.lower, problem.horizon), np.full(b_poly.size, -INFINITY)]
            )
        else:
            upper, lower = b_poly, np.full(b_poly.size, -INFINITY)
        self._A = np.ascontiguousarray(A_poly)
        self._bupper = np.ascontiguousarray(upper)
        self._blower = np.ascontiguousarray(lower)
        self._H = np.ascontiguousarray(self.condensed.H)
        self._M = self.condensed.M
        self._f_const = self.condensed.f_const
        self._has_affine = bool(np.any(problem.r != 0.0))
        self._p = np.zeros(problem.n_parameters)
        self._f = np.zeros(n)
        nx, nu, Np = problem.nx, problem.nu, problem.horizon
        self._slice_x = slice(nx, nx + Np * nx)
        self._slice_w = slice(nx + Np * nx, nx + Np * (nx + nu))
        self._shape = (Np, nu)
        self._model: Any = None
        self.reset()

    def reset(self) -> None:
        """Set the model up afresh (cold start); not meant for the control loop."""
        model = daqp.Model()
        if self._settings:
            model.settings = self._settings
        exitflag, _ = model.setup(self._H, self._f, self._A, self._bupper, self._blower)
        if exitflag < 0:
            raise SolverError(f"DAQP setup failed with exit flag {exitflag}")
        self._model = model

    def solve(
        self,
        xi0: NDArray[np.float64],
        xi_ref: NDArray[np.float64],
        w_ref: NDArray[np.float64],
    ) -> QPResult:
        """One hot-started solve (see :class:`~controllers.qp.backend.QPBackend`)."""
        start = time.perf_counter()
        p = self._p
        p[: xi0.shape[0]] = xi0
        p[self._slice_x] = xi_ref.reshape(-1)
        p[self._slice_w] = w_ref.reshape(-1)
        np.dot(self._M, p, out=self._f)
        if self._has_affine:
            self._f += self._f_const
        return self._solve(self._f, start)

    def solve_linear(self, f: NDArray[np.float64]) -> QPResult:
        """One hot-started solve for the linear term ``f = M p + f_c`` ``(Np nu,)``
        computed by the caller (:class:`~controllers.fbmpc.FBMPC` adds up its parts, most
        of them precomputed per reference sample); the same solve as :meth:`solve` with
        the ``p`` that gives this ``f``."""
        return self._solve(f, time.perf_counter())

    def solve_linear_flat(self, f: NDArray[np.float64]) -> tuple[NDArray[np.float64], int, int]:
        """:meth:`solve_linear` without the :class:`QPResult`: ``(x, exitflag,
        iterations)``, ``x`` ``(Np nu,)`` as DAQP returns it (a fresh array, the inputs in
        order), ``exitflag > 0`` when solved (:meth:`status_of` maps it). For the FB-MPC
        step on the grid, which builds the result object only when the solve failed."""
        model = self._model
        model.update(f=f)
        x, _, exitflag, info = model.solve()
        return x, exitflag, info["iterations"]

    @staticmethod
    def status_of(exitflag: int) -> SolveStatus:
        """The :class:`SolveStatus` of a DAQP exit flag."""
        return SolveStatus.SOLVED if exitflag > 0 else _STATUS.get(exitflag, SolveStatus.FAILED)

    def _solve(self, f: NDArray[np.float64], start: float) -> QPResult:
        self._model.update(f=f)
        x, _, exitflag, info = self._model.solve()
        elapsed = time.perf_counter() - start
        return QPResult.of(
            status=self.status_of(exitflag),
            x=np.asarray(x).reshape(self._shape),
            iterations=int(info["iterations"]),
            solve_time_s=elapsed,
            raw_status=int(exitflag),
        )
