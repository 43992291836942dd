r"""Inscribed polytopes chosen for volume under a facet budget (beyond the paper).

``V-tilde`` is convex, so the convex hull of any points of ``V-tilde`` is a sound inner
approximation: no zonotope is needed. ``V-tilde`` is a spherical sector (apex
:math:`(0,0,-g)`, radius :math:`T_{max}`, half-angle :math:`\epsilon_{max}`), and almost
all its volume is the cone under the rim circle (the cap above the rim holds about 2 %
for Table I). The candidates are therefore built from the apex, ``m`` points on the rim
circle (where the cone meets the sphere) and optionally points on the cap; every
candidate's hull is computed, its merged facets counted, and the largest one within the
facet budget is returned. For Table I and 20 inequalities the winner is the pyramid
over a regular 19-gon on the rim with a flat top: volume 230.6, 96 % of ``V-tilde``
(the paper's ``S_v`` reaches 51 % with its 20 inequalities).

The yaw-frame set (:func:`inscribed_yaw_set`) is built the same way for the set that
the yaw-frame MPC uses: in coordinates rotated by the yaw,
:math:`|a_1| \le w \tan\theta_{max}`, :math:`|a_2| \le w \tan\phi_{max}` with
:math:`w = a_3 + g`, inside the thrust ball. Its side faces are the four planes of that
pyramid, so sampling each face's arc on the sphere keeps the sides to four facets and
leaves the budget to the cap.

All points lie on the boundary of the target set; they are pulled towards an interior
point by a relative ``1e-9`` so that every vertex is strictly inside despite rounding.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

from controllers.errors import ParameterError
from controllers.limits import InputLimits
from controllers.polytope import Polytope

_PULL_IN = 1e-9


def _on_sphere(directions: NDArray, limits: InputLimits) -> NDArray:
    """Points at distance ``T_max`` from the apex ``(0, 0, -g)`` along the directions."""
    d = directions / np.linalg.norm(directions, axis=-1, keepdims=True)
    return d * limits.thrust_max + np.array([0.0, 0.0, -limits.g])


def _apex(limits: InputLimits) -> NDArray:
    return np.array([[0.0, 0.0, -limits.g]])


def _ring(polar_rad: float, count: int, phase_rad: float) -> NDArray:
    """``count`` unit directions at a polar angle from +z, evenly spaced in azimuth."""
    az = phase_rad + 2.0 * math.pi * np.arange(count) / count
    s = math.sin(polar_rad)
    return np.stack([s * np.cos(az), s * np.sin(az), np.full(count, math.cos(polar_rad))], axis=1)


def _v_tilde_candidates(limits: InputLimits, max_facets: int) -> Iterator[NDArray]:
    eps = limits.tilt_max_rad
    for m in range(3, max_facets + 1):
        rim = _on_sphere(_ring(eps, m, 0.0), limits)
        yield np.vstack([_apex(limits), rim])  # pyramid, flat top: m + 1 facets
        pole = _on_sphere(np.array([[0.0, 0.0, 1.0]]), limits)
        yield np.vstack([_apex(limits), rim, pole])  # fan to the pole: 2 m facets
        for k in (3, 4, 6, 8, 12, 16, 24):
            if k > min(m, max_facets - m - 1):  # a cap ring adds more than k facets
                break
            for frac in (0.4, 0.7):
                cap = _on_sphere(_ring(frac * eps, k, math.pi / k), limits)
                yield np.vstack([_apex(limits), rim, cap])


def _yaw_candidates(limits: InputLimits, max_facets: int) -> Iterator[NDArray]:
    t1, t2 = math.tan(limits.pitch_max_rad), math.tan(limits.roll_max_rad)
    for per_face in range(0, 6):
        # per_face points strictly inside each face's arc, plus the four corners
        s = np.linspace(-1.0, 1.0, per_face + 2)
        faces = []
        for sign in (-1.0, 1.0):
            faces.append(np.stack([np.full_like(s, sign * t1), s * t2, np.ones_like(s)], axis=1))
            faces.append(np.stack([s * t1, np.full_like(s, sign * t2), np.ones_like(s)], axis=1))
        rim = _on_sphere(np.vstack(faces), limits)
        yield np.vstack([_apex(limits), rim])
        for scale in (0.3, 0.5, 0.7):
            for k in (1, 4, 8):
                if k == 1:
                    cap_dirs = np.array([[0.0, 0.0, 1.0]])
                else:
                    az = math.pi / k + 2 * math.pi * np.arange(k) / k
                    cap_dirs = np.stack(
                        [scale * t1 * np.cos(az), scale * t2 * np.sin(az), np.ones(k)], axis=1
                    )
                yield np.vstack([_apex(limits), rim, _on_sphere(cap_dirs, limits)])


def _best_within_budget(candidates: Iterator[NDArray], max_facets: int) -> Polytope:
    if max_facets < 4:
        raise ParameterError(f"max_facets = {max_facets!r}: a 3-D polytope needs at least 4")
    best: Polytope | None = None
    for points in candidates:
        interior = points.mean(axis=0)
        points = points + _PULL_IN * (interior - points)
        poly = Polytope.from_vertices(np.unique(np.round(points, 12), axis=0))
        if poly.n_inequalities <= max_facets and (best is None or poly.volume > best.volume):
            best = poly
    if best is None:
        raise ParameterError(f"no candidate polytope has at most {max_facets} facets")
    return best


def inscribed_v_tilde(limits: InputLimits, max_facets: int = 20) -> Polytope:
    """The largest candidate polytope inside ``V-tilde`` with at most ``max_facets`` facets."""
    return _best_within_budget(_v_tilde_candidates(limits, max_facets), max_facets)


def in_yaw_set(a: NDArray, limits: InputLimits, tol: float = 1e-9) -> NDArray[np.bool_]:
    """Whether yaw-frame flat inputs ``a`` (``(..., 3)``) satisfy the exact yaw-frame set."""
    a = np.asarray(a, dtype=float)
    w = a[..., 2] + limits.g
    return (
        (w >= -tol)
        & (np.abs(a[..., 0]) <= w * math.tan(limits.pitch_max_rad) + tol)
        & (np.abs(a[..., 1]) <= w * math.tan(limits.roll_max_rad) + tol)
        & (a[..., 0] ** 2 + a[..., 1] ** 2 + w**2 <= limits.thrust_max**2 + tol)
    )


def yaw_set_volume(limits: InputLimits, samples: int = 400_000, seed: int = 0) -> float:
    """Monte Carlo volume of the exact yaw-frame set (for reports; about 0.1 % precise)."""
    rng = np.random.default_rng(seed)
    t1, t2 = math.tan(limits.pitch_max_rad), math.tan(limits.roll_max_rad)
    T = limits.thrust_max
    lo = np.array([-T * t1, -T * t2, -limits.g])
    hi = np.array([T * t1, T * t2, T - limits.g])
    points = rng.uniform(lo, hi, size=(samples, 3))
    return float(np.mean(in_yaw_set(points, limits)) * np.prod(hi - lo))


def inscribed_yaw_set(limits: InputLimits, max_facets: int = 20) -> Polytope:
    """The largest candidate polytope inside the yaw-frame set within the facet budget.

    Coordinates are the yaw frame: ``a1`` forward, ``a2`` left, ``a3 = v3``.
    """
    return _best_within_budget(_yaw_candidates(limits, max_facets), max_facets)
