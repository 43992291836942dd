"""The seam between the MPCs and the QP solvers: set up once, then solve per step.

A backend is built from a :class:`~controllers.qp.problem.HorizonQP` and keeps its
solver workspace for its whole life. Per step only the measured state and the
reference window change; each backend updates only the data they touch
(DAQP: the linear term ``f``; OSQP: ``q``, ``l`` and ``u``).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from controllers.qp.problem import HorizonQP
from controllers.qp.result import QPResult


@runtime_checkable
class QPBackend(Protocol):
    """One solver workspace for one :class:`HorizonQP`.

    Attributes
    ----------
    name
        Backend name (``"daqp"``, ``"osqp"``).
    problem
        The problem it was set up for.
    """

    name: str
    problem: HorizonQP

    def solve(
        self,
        xi0: NDArray[np.float64],
        xi_ref: NDArray[np.float64],
        w_ref: NDArray[np.float64],
    ) -> QPResult:
        """Solve for the state ``xi0`` ``(nx,)``, state references ``xi_ref``
        ``(Np, nx)`` for ``xi_1..xi_Np`` and input references ``w_ref`` ``(Np, nu)``.

        Never raises on a solver failure: the status says what happened.
        """
        ...

    def reset(self) -> None:
        """Forget the warm/hot start (the next solve starts cold)."""
        ...
