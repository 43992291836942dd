r"""OSQP backend: the sparse (non-condensed) horizon QP, warm-started.

Variables :math:`z = (\xi_1, \dots, \xi_{N_p}, w_0, \dots, w_{N_p-1})`; the dynamics are
equality rows :math:`\xi_{i+1} - A\xi_i - B w_i = r` (for ``i = 0`` the right-hand side
is :math:`A\xi_0 + r`), then the polytope rows and the box rows on the inputs. ``P``
and the constraint matrix are set up and factorised once; per step only ``q`` (the
references) and the first ``nx`` entries of ``l`` and ``u`` (the measured state) change,
through ``update``. ``adaptive_rho`` is off by default, so no step ever refactorises
the KKT matrix; ``polish`` is off for the same reason.

Tolerances: ``eps_abs = eps_rel = 1e-7`` by default. With 1e-4, 1e-5 and 1e-6 the
first input ended up to 1e-3, 2e-4 and 3e-4 away from the optimum (checked against
DAQP and Clarabel) on problems with the constraint active, outside the 1e-4 the
backends must agree to; 1e-7 costs about 15 % more iterations than 1e-6.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.errors import SolverError
from controllers.qp.problem import HorizonQP, stacked_constraints
from controllers.qp.result import QPResult, SolveStatus

DEFAULT_SETTINGS: dict[str, Any] = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "rho": 1.0,
    "adaptive_rho": False,
    "polishing": False,
    "max_iter": 10000,
    "check_termination": 5,
    "warm_starting": True,
    "verbose": False,
}
"""OSQP settings of the backend (tuned on the Np = 20 benchmark problem, see module doc)."""

_STATUS = {
    1: SolveStatus.SOLVED,
    2: SolveStatus.INACCURATE,
    3: SolveStatus.INFEASIBLE,
    4: SolveStatus.INFEASIBLE,
    5: SolveStatus.INFEASIBLE,
    6: SolveStatus.INFEASIBLE,
    7: SolveStatus.MAX_ITER,
    8: SolveStatus.MAX_ITER,
}


class OSQPBackend:
    """Sparse, warm-started OSQP for a :class:`HorizonQP`.

    Parameters
    ----------
    problem
        The horizon QP.
    settings
        OSQP settings overriding :data:`DEFAULT_SETTINGS`.
    """

    name = "osqp"

    def __init__(self, problem: HorizonQP, settings: dict[str, Any] | None = None) -> None:
        # osqp (which imports jinja2 for its code generation) and scipy.sparse are
        # imported here, by the backend's user: the default backend is DAQP, and every
        # process that imports controllers.qp (each gs run) would pay them otherwise.
        import scipy.sparse as sp

        try:
            import osqp
        except ImportError:  # pragma: no cover - osqp is a dependency; the error says how
            raise SolverError(
                "the OSQP backend needs the 'osqp' package: pip install osqp"
            ) from None
        self._osqp = osqp
        self.problem = problem
        self.settings = {**DEFAULT_SETTINGS, **(settings or {})}
        nx, nu, Np = problem.nx, problem.nu, problem.horizon
        n_x, n_w = Np * nx, Np * nu
        eye = sp.identity(Np, format="csc")
        self._P = sp.triu(
            sp.block_diag([sp.kron(eye, problem.Q), sp.kron(eye, problem.R)]), format="csc"
        )
        dynamics = sp.hstack(
            [
                sp.identity(n_x) - sp.kron(sp.eye(Np, k=-1), problem.A),
                -sp.kron(eye, problem.B),
            ]
        )
        rows = [dynamics]
        lower = [np.tile(problem.r, Np)]
        upper = [np.tile(problem.r, Np)]
        G, h = stacked_constraints(problem)
        if G.shape[0]:
            rows.append(sp.hstack([sp.csc_matrix((G.shape[0], n_x)), sp.csc_matrix(G)]))
            lower.append(np.full(h.size, -np.inf))
            upper.append(h)
        if problem.lower is not None:
            rows.append(sp.hstack([sp.csc_matrix((n_w, n_x)), sp.identity(n_w)]))
            lower.append(np.tile(problem.lower, Np))
            upper.append(np.tile(problem.upper, Np))
        self._Acons = sp.vstack(rows, format="csc")
        self._l0 = np.concatenate(lower)
        self._u0 = np.concatenate(upper)
        self._l = self._l0.copy()
        self._u = self._u0.copy()
        self._q = np.zeros(n_x + n_w)
        self._n_x = n_x
        self._nx = nx
        self._shape = (Np, nu)
        self._solver: Any = None
        self.reset()

    def reset(self) -> None:
        """Set the solver up afresh (cold start); not meant for the control loop."""
        self._q[:] = 0.0  # OSQP's cost scaling depends on q: start from the same data
        self._l[:] = self._l0
        self._u[:] = self._u0
        solver = self._osqp.OSQP()
        solver.setup(self._P, self._q, self._Acons, self._l, self._u, **self.settings)
        self._solver = solver

    def solve(
        self,
        xi0: NDArray[np.float64],
        xi_ref: NDArray[np.float64],
        w_ref: NDArray[np.float64],
    ) -> QPResult:
        """One warm-started solve (see :class:`~controllers.qp.backend.QPBackend`)."""
        start = time.perf_counter()
        problem = self.problem
        q = self._q
        q[: self._n_x] = (xi_ref @ problem.Q).reshape(-1)
        q[self._n_x :] = (w_ref @ problem.R).reshape(-1)
        np.negative(q, out=q)
        rhs = problem.A @ xi0 + problem.r
        self._l[: self._nx] = rhs
        self._u[: self._nx] = rhs
        self._solver.update(q=q, l=self._l, u=self._u)
        result = self._solver.solve(raise_error=False)
        elapsed = time.perf_counter() - start
        status_val = int(result.info.status_val)
        status = _STATUS.get(status_val, SolveStatus.FAILED)
        x = result.x
        if x is None or np.size(x) != self._q.size:
            w = np.full(self._shape, np.nan)
        else:
            w = np.array(x[self._n_x :]).reshape(self._shape)
        return QPResult(
            status=status,
            x=w,
            iterations=int(result.info.iter),
            solve_time_s=elapsed,
            raw_status=status_val,
        )
