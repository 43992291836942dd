r"""The FB-MPC QP's linear term, precomputed for every sample of the reference's grid.

Of the condensed QP (:mod:`controllers.qp.problem`) only the linear term
:math:`f = M p + f_c` changes from step to step, and on the grid ``k ts`` most of it is
known before the flight: :math:`p` stacks the measured state, the state references and
the input references, and the references at each grid sample are fixed. So ``f`` is
split into the parts it is made of,

.. math::
    f = M_{\xi_0}\,\xi_0 + f_{ref}[k] + M_d\,d,

:math:`M_{\xi_0}` on the measured state, :math:`f_{ref}[k]` the part of the references
at the grid sample ``k`` (with ``f_c``), and :math:`M_d` the response to the disturbance
``d`` (``f`` is linear in it, :mod:`controllers.fbmpc`, "Disturbance"). A step on the
grid then costs one ``(n, nx)`` product and two additions before the solve.

Why apart from :mod:`controllers.fbmpc`: it is computed once per controller, from the
reference and the QP, and is a pure function of them; the controller only adds the
parts up (its fast path inlines that, ``benchmarks/mpc_step.py``). The same step inputs
as solving from the references, to round-off (``tests/controllers/test_fbmpc.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from controllers.discrete import shift_for_disturbance
from controllers.qp import HorizonQP, condense
from controllers.reference_window import ReferenceWindow

BLAS_SINGLE_THREAD = 200_000
"""Multiply-adds below which OpenBLAS runs a matrix product on the calling thread (its
threshold is 4 x 65536): the block size of :func:`precompute_linear_term`."""


@dataclass(frozen=True, eq=False)
class LinearTerm:
    """The parts of the QP's linear term (:func:`precompute_linear_term`)."""

    M_x0: NDArray[np.float64]  # (n, nx) on the measured state
    f_ref: NDArray[np.float64]  # (K, n) of the references at each grid sample, d = 0
    M_d: NDArray[np.float64]  # (n, 3) on the disturbance
    f: NDArray[np.float64]  # (n,) the step's buffer


def precompute_linear_term(
    problem: HorizonQP,
    window: ReferenceWindow,
    disturbance_response: NDArray[np.float64],
    lag_references: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
) -> LinearTerm:
    """The parts of ``f`` (module docstring) for every grid sample of ``window``.

    Parameters
    ----------
    problem
        The controller's horizon QP (:func:`controllers.fbmpc_qp.fbmpc_horizon_qp`).
    window
        The reference on the grid.
    disturbance_response
        ``(Np, 6)`` the predicted states' response to a unit disturbance
        (:func:`controllers.discrete.disturbance_response`, or the drag model's).
    lag_references
        With the lag: ``(lead, a_point)``, the input reference led by the lag and the
        achieved-acceleration reference on the grid
        (:class:`controllers.fbmpc_lag.LagReference`); None for the paper's model.
    """
    condensed = condense(problem)
    M, Np = condensed.M, problem.horizon
    nx = problem.nx
    M_x0, M_xref, M_wref = M[:, :nx], M[:, nx : nx + Np * nx], M[:, nx + Np * nx :]
    n_grid = window.times.size - Np

    def windows(rows: NDArray[np.float64], first: int) -> NDArray[np.float64]:
        """``(n_grid, Np, :)``: ``rows[first + k : first + k + Np]`` for every grid
        sample ``k``: the state references from ``first = 1`` (``t + ts`` on), the
        input references from ``first = 0``, as :meth:`ReferenceWindow.window` and
        :meth:`controllers.fbmpc_lag.LagReference.window` slice them, for ``d = 0``."""
        view = sliding_window_view(rows[first : first + n_grid + Np - 1], Np, axis=0)
        return view.transpose(0, 2, 1)

    xi_refs = windows(window.xi, 1)
    if lag_references is not None:
        lead, a_point = lag_references
        xi_refs = np.concatenate([xi_refs, windows(a_point, 1)], axis=2)
        w_refs = windows(lead, 0)
    else:
        w_refs = windows(window.acceleration, 0)
    refs = np.concatenate([xi_refs.reshape(n_grid, -1), w_refs.reshape(n_grid, -1)], axis=1)
    M_refs = np.ascontiguousarray(M[:, nx:].T)
    # in blocks small enough for OpenBLAS to stay on this thread: one product of this
    # size is threaded, and on a loaded machine waiting for the threads took 20 to
    # 30 ms (a whole gs eval run is 200 ms) instead of 0.1
    f_ref = np.empty((n_grid, M.shape[0]))
    rows = max(1, BLAS_SINGLE_THREAD // M_refs.size)
    for k in range(0, n_grid, rows):
        np.matmul(refs[k : k + rows], M_refs, out=f_ref[k : k + rows])
    f_ref += condensed.f_const
    M_d = np.empty((M.shape[0], 3))
    zeros = (np.zeros((Np, 6)), np.zeros((Np, 3)), np.zeros((Np, 3)))
    for j in range(3):
        # the references of d = e_j alone (as FBMPC._shifted shifts them): the state
        # reference shifted by the response, the input references minus d
        d = np.eye(3)[j]
        xi_ref = shift_for_disturbance(zeros[0], disturbance_response, d)
        v_ref, a_ref = zeros[1] - d, zeros[2] - d
        if lag_references is not None:
            xi_ref = np.hstack([xi_ref, a_ref])
        M_d[:, j] = M_xref @ xi_ref.reshape(-1) + M_wref @ v_ref.reshape(-1)
    return LinearTerm(M_x0=np.ascontiguousarray(M_x0), f_ref=f_ref, M_d=M_d, f=np.empty(M.shape[0]))
