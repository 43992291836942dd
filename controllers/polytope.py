r"""Bounded convex polytopes in both forms: H-form :math:`\{v : A v \le b\}` and V-form.

A :class:`Polytope` carries both forms, computed once: the MPC wants ``A`` and ``b``,
membership and plots want the vertices, and Table II counts both. Facets are merged:
Qhull triangulates every facet, so coplanar triangles are folded into one inequality
before anything is counted or handed to a solver. Rows of ``A`` have unit norm, so
``b - A v`` is the distance of ``v`` to each facet's plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import GeometryError

# scipy.optimize and scipy.spatial are imported where a hull or an LP is computed: they
# cost about 0.4 s of import, which a user of the constants and of the cached sets (every
# gs command's parser) does not need.

COPLANAR_TOL = 1e-7
"""Two facets whose unit normals and offsets differ by less than this are merged."""


@dataclass(frozen=True, eq=False)
class Polytope:
    r"""A full-dimensional bounded polytope :math:`P = \{v : A v \le b\} = \mathrm{Conv}(V)`.

    Build it with :meth:`from_vertices`, :meth:`from_halfspaces` or :meth:`box`.

    Attributes
    ----------
    A
        ``(m, d)`` facet normals, unit rows, one per merged facet.
    b
        ``(m,)`` facet offsets.
    vertices
        ``(n, d)`` the polytope's vertices (points on ``d`` independent facets).
    volume
        Its ``d``-dimensional volume.
    """

    A: NDArray[np.float64]
    b: NDArray[np.float64]
    vertices: NDArray[np.float64]
    volume: float

    @property
    def dim(self) -> int:
        """The dimension ``d`` of the space."""
        return int(self.A.shape[1])

    @property
    def n_inequalities(self) -> int:
        """Number of (merged) facets, the rows of ``A``."""
        return int(self.A.shape[0])

    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return int(self.vertices.shape[0])

    @classmethod
    def from_vertices(cls, points: ArrayLike) -> Polytope:
        """The convex hull of ``points`` (``(n, d)``), redundant points dropped."""
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[0] <= points.shape[1]:
            raise GeometryError(
                f"need more than d points of dimension d for a hull, got shape {points.shape}"
            )
        if not np.all(np.isfinite(points)):
            raise GeometryError("hull points are not all finite")
        from scipy.spatial import ConvexHull, QhullError

        try:
            hull = ConvexHull(points)
        except QhullError as exc:
            raise GeometryError(f"points do not span a full-dimensional hull: {exc}") from exc
        A, b = _merge_facets(hull.equations)
        candidates = points[hull.vertices]
        return cls(A=A, b=b, vertices=_true_vertices(candidates, A, b), volume=float(hull.volume))

    @classmethod
    def from_halfspaces(cls, A: ArrayLike, b: ArrayLike) -> Polytope:
        r"""The polytope :math:`\{v : A v \le b\}`; it must be bounded and full-dimensional."""
        A = np.asarray(A, dtype=float)
        b = np.asarray(b, dtype=float).reshape(-1)
        if A.ndim != 2 or A.shape[0] != b.shape[0]:
            raise GeometryError(f"A {A.shape} and b {b.shape} do not match")
        from scipy.optimize import linprog
        from scipy.spatial import HalfspaceIntersection, QhullError

        center, radius = chebyshev_center(A, b)
        for direction in np.vstack([np.eye(A.shape[1]), -np.eye(A.shape[1])]):
            extent = linprog(-direction, A_ub=A, b_ub=b, bounds=(None, None), method="highs")
            if extent.status == 3:
                raise GeometryError(
                    f"halfspaces do not bound a polytope: unbounded along {direction.tolist()}"
                )
        if radius <= 1e-12:
            raise GeometryError(f"halfspaces have no interior (Chebyshev radius {radius:.3g})")
        try:
            hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), center)
        except QhullError as exc:
            raise GeometryError(f"halfspace intersection failed: {exc}") from exc
        return cls.from_vertices(hs.intersections)

    @classmethod
    def box(cls, lower: ArrayLike, upper: ArrayLike) -> Polytope:
        """The axis-aligned box ``lower <= v <= upper``."""
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        if lower.shape != upper.shape or lower.ndim != 1:
            raise GeometryError(f"box bounds of shapes {lower.shape} and {upper.shape}")
        if np.any(upper <= lower):
            raise GeometryError(f"empty box: lower {lower.tolist()} upper {upper.tolist()}")
        d = lower.size
        corners = np.array(np.meshgrid(*zip(lower, upper, strict=True), indexing="ij"))
        return cls.from_vertices(corners.reshape(d, -1).T)

    def contains(self, v: ArrayLike, tol: float = 1e-9) -> NDArray[np.bool_] | bool:
        r"""Whether :math:`A v \le b + \mathrm{tol}`, for one point ``(d,)`` or many ``(n, d)``."""
        v = np.asarray(v, dtype=float)
        inside = np.all(v @ self.A.T <= self.b + tol, axis=-1)
        return bool(inside) if inside.ndim == 0 else inside

    def margin(self, v: ArrayLike) -> NDArray[np.float64] | float:
        """Signed distance to the nearest facet plane: positive inside, negative outside."""
        v = np.asarray(v, dtype=float)
        m = np.min(self.b - v @ self.A.T, axis=-1)
        return float(m) if np.ndim(m) == 0 else m


def chebyshev_center(A: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[np.ndarray, float]:
    r"""Centre and radius of the largest ball in :math:`\{v : A v \le b\}` (an LP)."""
    from scipy.optimize import linprog

    norms = np.linalg.norm(A, axis=1)
    d = A.shape[1]
    cost = np.zeros(d + 1)
    cost[-1] = -1.0
    result = linprog(
        cost,
        A_ub=np.hstack([A, norms[:, None]]),
        b_ub=b,
        bounds=[(None, None)] * d + [(0.0, None)],
        method="highs",
    )
    if result.status == 2:
        raise GeometryError("halfspaces have no interior: their intersection is empty")
    if result.status == 3:
        raise GeometryError("halfspaces do not bound a polytope (the largest ball is unbounded)")
    if result.status != 0:
        raise GeometryError(f"Chebyshev centre LP failed: {result.message}")
    return result.x[:d], float(result.x[-1])


def _merge_facets(equations: NDArray[np.float64]) -> tuple[np.ndarray, np.ndarray]:
    """Unique facet planes from Qhull's ``normal . x + offset <= 0`` rows (unit normals)."""
    A_all = equations[:, :-1]
    b_all = -equations[:, -1]
    scale = np.linalg.norm(A_all, axis=1)
    A_all = A_all / scale[:, None]
    b_all = b_all / scale
    keep_A: list[np.ndarray] = []
    keep_b: list[float] = []
    for a, beta in zip(A_all, b_all, strict=True):
        duplicate = any(
            np.max(np.abs(a - ka)) < COPLANAR_TOL
            and abs(beta - kb) < COPLANAR_TOL * max(1, abs(kb))
            for ka, kb in zip(keep_A, keep_b, strict=True)
        )
        if not duplicate:
            keep_A.append(a)
            keep_b.append(float(beta))
    return np.array(keep_A), np.array(keep_b)


def _true_vertices(
    candidates: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Candidates that lie on ``d`` linearly independent facets (not inside a facet or edge)."""
    d = A.shape[1]
    scale = max(1.0, float(np.max(np.abs(candidates))))
    keep = []
    for p in candidates:
        active = np.abs(A @ p - b) <= 1e-7 * scale
        if np.linalg.matrix_rank(A[active], tol=1e-6) == d:
            keep.append(p)
    return np.array(keep)
