"""What a QP backend returns: a status and the solution, as qpsolvers' ``Solution`` does."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray


class SolveStatus(StrEnum):
    """Outcome of one solve; only :attr:`SOLVED` means the solution may be used.

    ``NON_FINITE`` and ``OUTSIDE_U`` are set by the controllers when a solution that the
    solver called optimal fails their own checks.
    """

    SOLVED = "solved"
    INACCURATE = "inaccurate"
    MAX_ITER = "max_iter"
    INFEASIBLE = "infeasible"
    FAILED = "failed"
    NON_FINITE = "non_finite"
    OUTSIDE_U = "outside_U"


@dataclass(frozen=True, eq=False)
class QPResult:
    """One solve of a horizon QP.

    Attributes
    ----------
    status
        :class:`SolveStatus`.
    x
        ``(Np, nu)`` input sequence (the decision variables), or NaN when nothing came out.
    iterations
        Solver iterations (active-set changes for DAQP, ADMM iterations for OSQP).
    solve_time_s
        Wall time (s) of the backend's per-step work: data update plus solve.
    raw_status
        The solver's own exit flag, for logs.
    """

    status: SolveStatus
    x: NDArray[np.float64]
    iterations: int
    solve_time_s: float
    raw_status: int | str

    @classmethod
    def of(
        cls,
        status: SolveStatus,
        x: NDArray[np.float64],
        iterations: int,
        solve_time_s: float,
        raw_status: int | str,
    ) -> QPResult:
        """The object the constructor builds, its fields set at once rather than one
        frozen ``__setattr__`` each (for the backends' per-step path)."""
        result = object.__new__(cls)
        result.__dict__.update(
            status=status,
            x=x,
            iterations=iterations,
            solve_time_s=solve_time_s,
            raw_status=raw_status,
        )
        return result

    @property
    def found(self) -> bool:
        """Whether the status is :attr:`SolveStatus.SOLVED`."""
        return self.status is SolveStatus.SOLVED
