"""QP backends for the horizon QP of the MPCs, one solver per module (as qpsolvers).

``make_backend(name, problem)`` builds one; :data:`DEFAULT_BACKEND` is the faster as
measured by ``benchmarks/mpc_step.py`` (DAQP: about 20x faster than OSQP at Np = 20).
"""

from __future__ import annotations

from typing import Any

from controllers.errors import ParameterError
from controllers.qp.backend import QPBackend
from controllers.qp.daqp_ import DAQPBackend
from controllers.qp.osqp_ import OSQPBackend
from controllers.qp.problem import CondensedQP, HorizonQP, condense
from controllers.qp.result import QPResult, SolveStatus

BACKENDS = ("daqp", "osqp")
"""Names accepted by :func:`make_backend`."""

DEFAULT_BACKEND = "daqp"
"""The faster backend on the benchmark (``benchmarks/mpc_step.py``)."""


def make_backend(
    name: str, problem: HorizonQP, settings: dict[str, Any] | None = None
) -> QPBackend:
    """Set up the backend ``name`` (one of :data:`BACKENDS`) for ``problem``."""
    if name == "daqp":
        return DAQPBackend(problem, settings)
    if name == "osqp":
        return OSQPBackend(problem, settings)
    raise ParameterError(f"unknown QP backend {name!r}; choose one of {', '.join(BACKENDS)}")


__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "CondensedQP",
    "DAQPBackend",
    "HorizonQP",
    "OSQPBackend",
    "QPBackend",
    "QPResult",
    "SolveStatus",
    "condense",
    "make_backend",
]
