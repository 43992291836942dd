r"""Minimum-energy B-splines through timed way-points: Ref. 1 and user way-points.

The paper's Ref. 1 is an "energetically optimal B-spline parameterized curve (order 8)".
Our reading, stated once here:

* *Order 8* is the B-spline order in de Boor's sense (order = degree + 1), so the
  curve is a piecewise polynomial of **degree 7**.
* *Energetically optimal* is the integral of the squared **snap** (fourth derivative),

  .. math::
      J(\sigma) = \int_{t_1}^{t_n} \lVert \sigma^{(4)}(t) \rVert^2 \, dt,

  minimised subject to the interpolation conditions :math:`\sigma(t_k) = w_k` and a
  hover at both ends, :math:`\dot\sigma = \ddot\sigma = 0` at :math:`t_1` and
  :math:`t_n` (so :math:`u_\mathrm{ref}` starts and ends at
  :math:`(g, 0, 0)` by ``eq:flat_rep``).

These two choices fit together: over all functions with a square-integrable fourth
derivative, the minimiser of :math:`J` under point constraints is a piecewise
polynomial of degree :math:`2 \cdot 4 - 1 = 7`, :math:`C^6` at the way-points. The
B-spline space of degree 7 with one simple knot at each interior way-point time
contains it, so the finite-dimensional problem below finds the exact optimum, not an
approximation of it.

The minimisation is an equality-constrained least-squares problem (a QP) over the
B-spline coefficients :math:`c` (one column per axis; the axes decouple):

.. math::
    \min_c \; c^\top H c \quad \text{s.t.} \quad A c = b,

with the Gram matrix :math:`H_{ij} = \int B_i^{(4)} B_j^{(4)} dt` (Gauss-Legendre,
exact for the polynomial degree) and :math:`A` the rows of basis values at the
way-point times and basis derivatives at the ends. It is solved through its KKT system.
With ``n`` way-points the space has ``n + 6`` coefficients per axis and the constraints
fix ``n + 4`` of them: two degrees of freedom per axis are left to the energy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import ParameterError
from controllers.references.base import ReferenceSample
from controllers.references.bspline import BSpline

SPLINE_DEGREE = 7
"""Degree of Ref. 1's B-spline: the paper's "order 8" read as order = degree + 1."""

ENERGY_ORDER = 4
"""The derivative whose squared integral is minimised: 4, the snap."""

END_ORDER = 2
"""Derivatives held at zero at both ends: velocity and acceleration (a hover)."""


def minimum_energy_spline(
    times_s: ArrayLike,
    points_m: ArrayLike,
    degree: int = SPLINE_DEGREE,
    energy_order: int = ENERGY_ORDER,
    end_order: int = END_ORDER,
) -> BSpline:
    r"""The B-spline through ``points_m`` at ``times_s`` that minimises the energy.

    Parameters
    ----------
    times_s
        ``(n,)`` strictly increasing way-point times (s), ``n >= 2``.
    points_m
        ``(n, d)`` way-points (m).
    degree
        Polynomial degree of the spline (7 for the paper's order 8).
    energy_order
        ``r`` in :math:`\int \lVert \sigma^{(r)} \rVert^2 dt` (4: snap).
    end_order
        Derivatives ``1..end_order`` are zero at both ends.

    Returns
    -------
    A vector-valued :class:`~controllers.references.bspline.BSpline` with ``(m, d)``
    coefficients.

    Raises
    ------
    ParameterError
        Times not strictly increasing, too few points, non-finite values, or degrees
        that leave the problem without a unique solution.
    """
    t = np.asarray(times_s, dtype=float).reshape(-1)
    w = np.asarray(points_m, dtype=float)
    if w.ndim == 1:
        w = w[:, None]
    if t.size < 2:
        raise ParameterError(f"need at least 2 way-points, got {t.size}")
    if w.shape[0] != t.size:
        raise ParameterError(f"{t.size} times but {w.shape[0]} way-points")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(w))):
        raise ParameterError("way-point times and positions must be finite")
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        k = int(np.argmax(steps <= 0.0))
        raise ParameterError(
            f"way-point times must increase strictly: t[{k + 1}] = {t[k + 1]!r} s "
            f"follows t[{k}] = {t[k]!r} s"
        )
    if not 1 <= energy_order <= degree:
        raise ParameterError(f"energy_order = {energy_order!r} must lie in 1..degree={degree}")
    if not 0 <= end_order < degree:
        raise ParameterError(f"end_order = {end_order!r} must lie in 0..degree-1={degree - 1}")
    if t.size + 2 * end_order < energy_order:
        # Polynomials of degree < energy_order have zero energy; the constraints must fix them.
        raise ParameterError(
            f"{t.size} way-points and {end_order} end derivatives cannot determine a "
            f"minimum of the order-{energy_order} energy"
        )

    knots = np.concatenate([np.full(degree + 1, t[0]), t[1:-1], np.full(degree + 1, t[-1])])
    n_coef = knots.size - degree - 1
    basis = BSpline(knots, np.eye(n_coef), degree)

    rows = [_basis_values(basis, t)]
    rhs = [w]
    for order in range(1, end_order + 1):
        rows.append(_basis_values(basis.derivative(order), t[[0, -1]]))
        rhs.append(np.zeros((2, w.shape[1])))
    A = np.vstack(rows)
    b = np.vstack(rhs)

    H = _energy_gram(basis, t, degree, energy_order)
    H = H / np.max(np.abs(H))  # the minimiser does not depend on the scale of J
    kkt = np.block([[2.0 * H, A.T], [A, np.zeros((A.shape[0], A.shape[0]))]])
    rhs_kkt = np.vstack([np.zeros((n_coef, w.shape[1])), b])
    solution, _, rank, _ = np.linalg.lstsq(kkt, rhs_kkt, rcond=None)
    if rank < kkt.shape[0]:
        raise ParameterError(
            f"the minimum-energy spline is not unique for {t.size} way-points "
            f"(KKT rank {rank} of {kkt.shape[0]})"
        )
    return BSpline(knots, solution[:n_coef], degree)


def spline_energy(spline: BSpline, order: int = ENERGY_ORDER) -> float:
    r""":math:`\int \lVert \sigma^{(r)}(t) \rVert^2 dt` of a (vector) spline, exactly."""
    knots = np.unique(spline.t)
    degree = spline.k
    nodes, weights = _gauss_nodes(knots, max(degree - order + 1, 1))
    values = np.asarray(spline.derivative(order)(nodes)).reshape(nodes.size, -1)
    return float(np.sum(weights[:, None] * values**2))


@dataclass(frozen=True, eq=False)
class SplineReference:
    """A reference given by a B-spline position and its derivatives.

    Build it with :func:`spline_reference`. Time ``t`` is measured from the first
    way-point time ``start_s`` of the spline; before it the reference holds the start
    point, after ``duration_s`` the end point, both with zero velocity and acceleration.

    Attributes
    ----------
    name
        Short name (``"ref1"``, a file's stem).
    duration_s
        Time of the last way-point (s).
    position, velocity, acceleration
        The spline ``sigma`` and its first two derivatives.
    """

    name: str
    duration_s: float
    position: BSpline
    velocity: BSpline
    acceleration: BSpline

    def sample(self, t: ArrayLike) -> ReferenceSample:
        """The reference at the times ``t`` (s); see the class docstring outside the span."""
        times = np.atleast_1d(np.asarray(t, dtype=float))
        start, end = float(self.position.t[0]), float(self.position.t[-1])
        clamped = np.clip(times, start, end)
        inside = ((times >= start) & (times <= end))[:, None]
        return ReferenceSample(
            t=times,
            position=np.asarray(self.position(clamped)),
            velocity=np.where(inside, self.velocity(clamped), 0.0),
            acceleration=np.where(inside, self.acceleration(clamped), 0.0),
        )


def spline_reference(name: str, times_s: ArrayLike, points_m: ArrayLike) -> SplineReference:
    """The minimum-snap degree-7 reference through ``points_m`` (``(n, 3)``, m) at ``times_s``."""
    points = np.asarray(points_m, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ParameterError(f"way-points must have shape (n, 3), got {points.shape}")
    spline = minimum_energy_spline(times_s, points)
    return SplineReference(
        name=name,
        duration_s=float(spline.t[-1]),
        position=spline,
        velocity=spline.derivative(1),
        acceleration=spline.derivative(2),
    )


def _basis_values(basis: BSpline, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(len(x), m)`` values of every basis function (or derivative) at ``x``."""
    values = np.asarray(basis(x))
    return np.nan_to_num(values, nan=0.0)


def _energy_gram(
    basis: BSpline, t: NDArray[np.float64], degree: int, order: int
) -> NDArray[np.float64]:
    r"""Gram matrix :math:`\int B_i^{(r)} B_j^{(r)} dt`, exact by Gauss-Legendre per span."""
    nodes, weights = _gauss_nodes(t, degree - order + 1)
    D = _basis_values(basis.derivative(order), nodes)
    return D.T @ (weights[:, None] * D)


def _gauss_nodes(
    breaks: NDArray[np.float64], n_points: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gauss-Legendre nodes and weights on every span of ``breaks`` (exact to 2n-1)."""
    x, w = np.polynomial.legendre.leggauss(n_points)
    lo, hi = breaks[:-1, None], breaks[1:, None]
    nodes = 0.5 * (hi - lo) * x[None, :] + 0.5 * (hi + lo)
    weights = 0.5 * (hi - lo) * w[None, :]
    return nodes.reshape(-1), weights.reshape(-1)
