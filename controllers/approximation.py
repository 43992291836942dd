r"""Algorithm 1: the inner approximation ``S_v`` of ``V-tilde`` by a hull of zonotopes.

For each interior point :math:`v^{int}_k` of ``eq:N0`` the largest zonotope of the family
:math:`Z(G\Delta, c)` inside ``V-tilde`` that contains :math:`v^{int}_k` is found
(``eq:opt_new_drone``); ``S_v`` is the convex hull of all of them (``eq:convH``).

How ``eq:opt_new_drone`` is solved
----------------------------------
The condition :math:`v^{int} \in Z(G\Delta, c)` is written with
:math:`\gamma = \Delta\beta`: :math:`v^{int} = c + G\gamma`, :math:`|\gamma_i| \le \delta_i`,
which is linear. Each vertex candidate :math:`c + G\,\mathrm{diag}(\alpha)\,\delta` must lie
in the ball and the cone of ``V-tilde``: convex constraints in :math:`(\delta, c)`. The
volume (``eq:vol``) is not concave, so the problem is solved in two stages with SLSQP and
analytic gradients: first :math:`\max \sum_i \log\delta_i` (a convex program, so its local
optimum is global), then, from there, :math:`\max \log \mathcal{C}(\delta)` (the true
volume) as a polish. The result is verified, not trusted: every vertex candidate must lie
in ``V-tilde`` (geometric distance <= 0). Where rounding leaves a vertex outside by a
hair, the zonotope is shrunk about :math:`v^{int}` by the least factor that puts every
vertex inside (it still contains :math:`v^{int}`); a shrink above ``1e-6`` is an error.

The degenerate ends of ``eq:N0``
--------------------------------
:math:`v^{int}_0 = (0, 0, T_{max} - g)` lies on the sphere and
:math:`v^{int}_{N_0} = (0, 0, -g)` is the apex of the cone. A zonotope that contains a
boundary point has it as a vertex with every edge pointing inward, which forces the
horizontal generators to zero: the maximal volume there is 0 and a solver returns an
arbitrary degenerate set. Two handlings are offered (``ends``):

* ``"points"`` (default): the two end points enter the hull as points, the limit of the
  zero-volume optimum. They lie in ``V-tilde`` (on its boundary), so ``S_v`` stays sound,
  and the hull reaches the top of the ball and the apex of the cone exactly.
* ``"margin"``: the two points are moved inward along the axis by ``margin`` (a fraction
  of ``T_max``) and ``eq:opt_new_drone`` is solved there like at every other point.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import ApproximationError, ParameterError
from controllers.input_sets import in_v_tilde
from controllers.limits import InputLimits
from controllers.polytope import Polytope
from controllers.zonotope import Zonotope, sign_patterns, subset_determinants

PAPER_GENERATORS = np.array(
    [
        [1.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 1.0, -1.0],
        [0.0, 0.0, 1.0, 2.0, 2.0],
    ]
)
"""The generator matrix ``G`` of Table I."""

EndHandling = Literal["points", "margin"]

_RHO_SMOOTHING = 1e-18
"""Added under the square root of the horizontal radius: the cone has a gradient on the axis."""

MAX_REPAIR_SHRINK = 1e-6
"""Largest shrink factor that the verification may apply to a solver's zonotope."""


@dataclass(frozen=True, eq=False)
class ZonotopeFit:
    """One solution of ``eq:opt_new_drone``: the zonotope ``S_v^k`` for ``v_int``.

    Attributes
    ----------
    v_int
        ``(3,)`` the point the zonotope must contain.
    zonotope
        ``Z(G diag(delta), c)``; ``None`` for an end point taken as a point.
    delta
        ``(n_g,)`` generator scales (zeros for an end point).
    volume
        Volume by ``eq:vol``.
    iterations
        SLSQP iterations of both stages together.
    repair_shrink
        Shrink factor the verification applied (0 when the solution was inside as is).
    """

    v_int: NDArray[np.float64]
    zonotope: Zonotope | None
    delta: NDArray[np.float64]
    volume: float
    iterations: int
    repair_shrink: float

    @property
    def points(self) -> NDArray[np.float64]:
        """The points this fit contributes to the hull ``eq:convH``."""
        if self.zonotope is None:
            return self.v_int[None, :]
        return self.zonotope.vertex_candidates


@dataclass(frozen=True, eq=False)
class Approximation:
    """The output of Algorithm 1: every ``S_v^k`` and their hull ``S_v``."""

    fits: tuple[ZonotopeFit, ...]
    polytope: Polytope
    ends: EndHandling


def interior_points(
    limits: InputLimits, n0: int, ends: EndHandling = "points", margin: float = 1e-3
) -> NDArray[np.float64]:
    """The ``N0 + 1`` points of ``eq:N0``, ``v_k = (0, 0, (1 - k/N0) T_max - g)``.

    With ``ends="margin"`` the first and last are moved inward by ``margin * T_max``.
    """
    if isinstance(n0, bool) or not isinstance(n0, int | np.integer) or n0 < 1:
        raise ParameterError(f"n0 = {n0!r} must be an integer >= 1")
    if not 0.0 < margin < 0.5:
        raise ParameterError(f"margin = {margin!r} must lie in (0, 0.5)")
    heights = (1.0 - np.arange(n0 + 1) / n0) * limits.thrust_max - limits.g
    if ends == "margin":
        heights[0] -= margin * limits.thrust_max
        heights[-1] += margin * limits.thrust_max
    elif ends != "points":
        raise ParameterError(f"ends = {ends!r} must be 'points' or 'margin'")
    return np.stack([np.zeros_like(heights), np.zeros_like(heights), heights], axis=1)


def check_generators(G: ArrayLike) -> NDArray[np.float64]:
    """``G`` as a ``(3, n_g)`` float array of full rank, or a :class:`ParameterError`."""
    G = np.asarray(G, dtype=float)
    if G.ndim != 2 or G.shape[0] != 3 or G.shape[1] < 3:
        raise ParameterError(f"generator matrix G must be 3 x n_g with n_g >= 3, got {G.shape}")
    if not np.all(np.isfinite(G)):
        raise ParameterError("generator matrix G has non-finite entries")
    if G.shape[1] > 12:
        raise ParameterError(f"G has {G.shape[1]} generators: 2^n_g vertex constraints, keep <= 12")
    rank = np.linalg.matrix_rank(G)
    if rank < 3:
        raise ParameterError(f"generator matrix G has rank {rank} < 3: its zonotopes are flat")
    return G


def distance_outside_v_tilde(points: ArrayLike, limits: InputLimits) -> NDArray[np.float64]:
    """Largest geometric distance (m/s^2) by which each point violates ``V-tilde``.

    Negative inside. Uses the distances to the sphere, to the cone's surface and to the
    plane ``v3 = -g``, each exact for its own constraint.
    """
    p = np.asarray(points, dtype=float)
    w = p[..., 2] + limits.g
    rho = np.hypot(p[..., 0], p[..., 1])
    eps = limits.tilt_max_rad
    ball = np.sqrt(rho**2 + w**2) - limits.thrust_max
    cone = rho * math.cos(eps) - w * math.sin(eps)
    return np.maximum(np.maximum(ball, cone), -w)


def fit_zonotope(
    G: ArrayLike,
    v_int: ArrayLike,
    limits: InputLimits,
    center: ArrayLike | None = None,
) -> ZonotopeFit:
    """Solve ``eq:opt_new_drone`` for one ``v_int``: the largest ``Z(G Delta, c)`` in V-tilde.

    Parameters
    ----------
    G
        ``(3, n_g)`` generator matrix of full rank.
    v_int
        A point in the interior of ``V-tilde`` that the zonotope must contain.
    limits
        The input limits that define ``V-tilde``.
    center
        If given, the centre ``c`` is fixed there instead of optimised (the paper's
        origin-centred box ``B_v`` is ``G = I``, ``v_int = c = 0``).
    """
    G = check_generators(G)
    v_int = np.asarray(v_int, dtype=float).reshape(3)
    if distance_outside_v_tilde(v_int, limits) >= 0.0:
        raise ParameterError(
            f"v_int = {v_int.tolist()} is not in the interior of V-tilde "
            f"(distance outside {float(distance_outside_v_tilde(v_int, limits)):.3g})"
        )
    problem = _ZonotopeProblem(G, v_int, limits, center)
    x, iterations = problem.solve()
    delta, c = problem.unpack(x)
    delta, c, shrink = _verify_and_repair(G, delta, c, v_int, limits)
    zonotope = Zonotope(G * delta[None, :], c)
    return ZonotopeFit(v_int, zonotope, delta, zonotope.volume, iterations, shrink)


def approximate_v_tilde(
    limits: InputLimits,
    G: ArrayLike = PAPER_GENERATORS,
    n0: int = 2,
    ends: EndHandling = "points",
    margin: float = 1e-3,
    progress: Callable[[int, int], None] | None = None,
    interior: ArrayLike | None = None,
) -> Approximation:
    """Algorithm 1: ``S_v = Conv{S_v^0, ..., S_v^N0}`` (``eq:convH``).

    ``interior`` replaces the points of ``eq:N0`` by the user's own ``(k, 3)`` points
    (each must lie in the interior of V-tilde); then ``n0``, ``ends`` and ``margin`` are
    not used. ``progress(done, total)`` is called after each problem.
    """
    G = check_generators(G)
    if interior is None:
        points = interior_points(limits, n0, ends, margin)
    else:
        points = np.atleast_2d(np.asarray(interior, dtype=float))
        if points.shape[1] != 3 or points.shape[0] < 1:
            raise ParameterError(f"interior points must be (k, 3), got shape {points.shape}")
    last = len(points) - 1
    fits = []
    for k, v_int in enumerate(points):
        if interior is None and ends == "points" and k in (0, last):
            fits.append(ZonotopeFit(v_int, None, np.zeros(G.shape[1]), 0.0, 0, 0.0))
        else:
            fits.append(fit_zonotope(G, v_int, limits))
        if progress is not None:
            progress(k + 1, last + 1)
    hull_points = np.vstack([fit.points for fit in fits])
    if not np.all(in_v_tilde(hull_points, limits, tol=1e-9)):
        raise ApproximationError("a hull point of S_v lies outside V-tilde")
    return Approximation(tuple(fits), Polytope.from_vertices(hull_points), ends)


class _ZonotopeProblem:
    """``eq:opt_new_drone`` in the variables ``x = (delta, c, gamma)`` for SLSQP."""

    def __init__(
        self, G: NDArray, v_int: NDArray, limits: InputLimits, center: ArrayLike | None
    ) -> None:
        self.G = G
        self.n = G.shape[1]
        self.v_int = v_int
        self.limits = limits
        self.fixed_center = None if center is None else np.asarray(center, dtype=float)
        self.M = G[None, :, :] * sign_patterns(self.n)[:, None, :]  # (2^n, 3, n): dp/ddelta
        self.subsets, self.dets = subset_determinants(G)
        self.sin_eps = math.sin(limits.tilt_max_rad)
        self.cos_eps = math.cos(limits.tilt_max_rad)

    def unpack(self, x: NDArray) -> tuple[NDArray, NDArray]:
        delta = x[: self.n]
        c = self.fixed_center if self.fixed_center is not None else x[self.n : self.n + 3]
        return delta, c

    def _gamma(self, x: NDArray) -> NDArray:
        return x[-self.n :]

    def solve(self) -> tuple[NDArray, int]:
        n = self.n
        clearance = -float(distance_outside_v_tilde(self.v_int, self.limits))
        start_scale = 0.2 * clearance / np.sum(np.linalg.norm(self.G, axis=0))
        parts = [np.full(n, start_scale)]
        if self.fixed_center is None:
            parts.append(self.v_int.copy())
        parts.append(np.zeros(n))
        x0 = np.concatenate(parts)
        n_c = 0 if self.fixed_center is not None else 3
        bounds = [(1e-12, None)] * n + [(None, None)] * (n_c + n)
        constraints = [
            {"type": "ineq", "fun": self._inequalities, "jac": self._inequality_jacobian},
            {"type": "eq", "fun": self._equalities, "jac": self._equality_jacobian},
        ]
        from scipy.optimize import minimize  # here: see controllers.polytope's imports

        iterations = 0
        for objective in (self._neg_sum_log, self._neg_log_volume):
            result = minimize(
                objective,
                x0,
                jac=True,
                bounds=bounds,
                constraints=constraints,
                method="SLSQP",
                options={"maxiter": 500, "ftol": 1e-12},
            )
            iterations += int(result.nit)
            if not np.all(np.isfinite(result.x)):
                raise ApproximationError(f"SLSQP returned non-finite values for v_int={self.v_int}")
            x0 = result.x
        if result.status not in (0, 8, 9):  # 8, 9: SLSQP's stalls; verification decides
            raise ApproximationError(
                f"SLSQP failed for v_int = {self.v_int.tolist()}: {result.message}"
            )
        return x0, iterations

    def _neg_sum_log(self, x: NDArray) -> tuple[float, NDArray]:
        delta = x[: self.n]
        grad = np.zeros_like(x)
        grad[: self.n] = -1.0 / delta
        return -float(np.sum(np.log(delta))), grad

    def _neg_log_volume(self, x: NDArray) -> tuple[float, NDArray]:
        delta = x[: self.n]
        volume = 0.0
        dvol = np.zeros(self.n)
        for subset, det in zip(self.subsets, self.dets, strict=True):
            idx = list(subset)
            prod = float(np.prod(delta[idx]))
            volume += det * prod
            for k in idx:
                dvol[k] += det * prod / delta[k]
        grad = np.zeros_like(x)
        grad[: self.n] = -dvol / volume
        return -math.log(volume), grad

    def _vertices(self, x: NDArray) -> NDArray:
        delta, c = self.unpack(x)
        return c[None, :] + self.M @ delta

    def _inequalities(self, x: NDArray) -> NDArray:
        # Distances (m/s^2) inside the sphere and inside the cone: concave in the vertex,
        # so the feasible set is convex, and well scaled even next to the apex.
        P = self._vertices(x)
        w = P[:, 2] + self.limits.g
        rho = np.sqrt(P[:, 0] ** 2 + P[:, 1] ** 2 + _RHO_SMOOTHING)
        delta, gamma = x[: self.n], self._gamma(x)
        return np.concatenate(
            [
                self.limits.thrust_max - np.sqrt(rho**2 + w**2),
                w * self.sin_eps - rho * self.cos_eps,
                w,
                delta - gamma,
                delta + gamma,
            ]
        )

    def _inequality_jacobian(self, x: NDArray) -> NDArray:
        P = self._vertices(x)
        w = P[:, 2] + self.limits.g
        rho = np.sqrt(P[:, 0] ** 2 + P[:, 1] ** 2 + _RHO_SMOOTHING)
        radius = np.sqrt(rho**2 + w**2)
        m, n = P.shape[0], self.n
        zeros = np.zeros(m)
        grad_ball = -np.stack([P[:, 0], P[:, 1], w], axis=1) / radius[:, None]
        grad_cone = np.stack(
            [
                -P[:, 0] / rho * self.cos_eps,
                -P[:, 1] / rho * self.cos_eps,
                np.full(m, self.sin_eps),
            ],
            axis=1,
        )
        grad_lin = np.stack([zeros, zeros, np.ones(m)], axis=1)
        rows = []
        for grad_p in (grad_ball, grad_cone, grad_lin):
            blocks = [np.einsum("md,mdn->mn", grad_p, self.M)]
            if self.fixed_center is None:
                blocks.append(grad_p)
            blocks.append(np.zeros((m, n)))
            rows.append(np.hstack(blocks))
        n_c = 0 if self.fixed_center is not None else 3
        eye = np.eye(n)
        rows.append(np.hstack([eye, np.zeros((n, n_c)), -eye]))
        rows.append(np.hstack([eye, np.zeros((n, n_c)), eye]))
        return np.vstack(rows)

    def _equalities(self, x: NDArray) -> NDArray:
        _, c = self.unpack(x)
        return c + self.G @ self._gamma(x) - self.v_int

    def _equality_jacobian(self, x: NDArray) -> NDArray:
        blocks = [np.zeros((3, self.n))]
        if self.fixed_center is None:
            blocks.append(np.eye(3))
        blocks.append(self.G)
        return np.hstack(blocks)


def _verify_and_repair(
    G: NDArray, delta: NDArray, c: NDArray, v_int: NDArray, limits: InputLimits
) -> tuple[NDArray, NDArray, float]:
    """Shrink ``Z(G delta, c)`` about ``v_int`` until every vertex lies in V-tilde."""

    def worst(shrink: float) -> float:
        zonotope = Zonotope(
            G * ((1.0 - shrink) * delta)[None, :], v_int + (1.0 - shrink) * (c - v_int)
        )
        return float(np.max(distance_outside_v_tilde(zonotope.vertex_candidates, limits)))

    if worst(0.0) <= 0.0:
        return delta, c, 0.0
    shrink = 1e-15
    while worst(shrink) > 0.0:
        shrink *= 4.0
        if shrink > MAX_REPAIR_SHRINK:
            raise ApproximationError(
                f"zonotope for v_int = {v_int.tolist()} lies outside V-tilde by "
                f"{worst(0.0):.3g}: more than a rounding error"
            )
    return (1.0 - shrink) * delta, v_int + (1.0 - shrink) * (c - v_int), shrink
