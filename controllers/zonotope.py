r"""Zonotopes, ``eq:zono_def``: :math:`Z(G, c) = \{c + \sum_i \beta_i g_i : |\beta_i| \le 1\}`.

The parameterised family ``eq:zono_parameterized`` scales each generator by
:math:`\delta_i`; :meth:`Zonotope.scaled` builds :math:`Z(G \Delta, c)`.

Volume, ``eq:vol``: for generators scaled by :math:`|\beta_i| \le 1` every
parallelotope spanned by ``d`` generators has volume :math:`2^d |\det G^{k_1..k_d}|`, so

.. math:: \mathrm{vol}\, Z(G\Delta, c) = 2^d \sum_{k_1 < \dots < k_d}
          |\det G^{k_1 \dots k_d}| \prod_{k \in \{k_1..k_d\}} \delta_k .

The paper's ``eq:vol`` omits the factor :math:`2^d` (it is the volume for
:math:`0 \le \beta_i \le 1`); only with it do Table II's boxes come out (17.39, 10.29).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import GeometryError
from controllers.polytope import Polytope


def sign_patterns(n_generators: int) -> NDArray[np.float64]:
    """All ``2^n`` vectors ``alpha`` in ``{-1, +1}^n`` of ``eq:list_ver``, shape ``(2^n, n)``."""
    return np.array(list(itertools.product((-1.0, 1.0), repeat=n_generators)))


def subset_determinants(G: NDArray[np.float64]) -> tuple[list[tuple[int, ...]], NDArray]:
    """Every ``d``-subset of the columns of ``G`` and ``|det G^{k_1..k_d}|`` for each."""
    d, n = G.shape
    subsets = list(itertools.combinations(range(n), d))
    dets = np.array([abs(np.linalg.det(G[:, list(s)])) for s in subsets])
    return subsets, dets


def zonotope_volume(G: ArrayLike, delta: ArrayLike | None = None) -> float:
    """Volume of ``Z(G diag(delta), c)`` by ``eq:vol`` with the factor ``2^d``."""
    G = np.asarray(G, dtype=float)
    d, n = G.shape
    delta = np.ones(n) if delta is None else np.asarray(delta, dtype=float)
    subsets, dets = subset_determinants(G)
    products = np.array([np.prod(delta[list(s)]) for s in subsets])
    return float(2.0**d * np.dot(dets, products))


@dataclass(frozen=True, eq=False)
class Zonotope:
    """A zonotope with centre ``c`` (``(d,)``) and generator matrix ``G`` (``(d, n_g)``)."""

    G: NDArray[np.float64]
    c: NDArray[np.float64]

    def __post_init__(self) -> None:
        G = np.atleast_2d(np.asarray(self.G, dtype=float))
        c = np.asarray(self.c, dtype=float).reshape(-1)
        if G.shape[0] != c.shape[0]:
            raise GeometryError(f"generators of dimension {G.shape[0]} and centre {c.shape}")
        object.__setattr__(self, "G", G)
        object.__setattr__(self, "c", c)

    @property
    def dim(self) -> int:
        """Dimension ``d`` of the space."""
        return int(self.G.shape[0])

    def scaled(self, delta: ArrayLike) -> Zonotope:
        """``Z(G diag(delta), c)`` of ``eq:zono_parameterized``."""
        return Zonotope(self.G * np.asarray(delta, dtype=float)[None, :], self.c)

    @cached_property
    def vertex_candidates(self) -> NDArray[np.float64]:
        """``E(Z)`` of ``eq:list_ver``: ``c + G alpha`` for every sign pattern, ``(2^n_g, d)``.

        A finite subset of ``Z`` that contains all its vertices, so ``Z`` lies in a convex
        set exactly when these points do.
        """
        return self.c[None, :] + sign_patterns(self.G.shape[1]) @ self.G.T

    @property
    def volume(self) -> float:
        """Volume by ``eq:vol`` (with the factor ``2^d``, see the module docstring)."""
        return zonotope_volume(self.G)

    def contains(self, v: ArrayLike, tol: float = 1e-9) -> bool:
        """Whether ``v`` is ``c + G beta`` for some ``|beta| <= 1`` (an LP feasibility test)."""
        from scipy.optimize import linprog  # here: see controllers.polytope's imports

        n = self.G.shape[1]
        result = linprog(
            np.zeros(n),
            A_eq=self.G,
            b_eq=np.asarray(v, dtype=float) - self.c,
            bounds=[(-1.0 - tol, 1.0 + tol)] * n,
            method="highs",
        )
        return result.status == 0

    def to_polytope(self) -> Polytope:
        """The zonotope as a :class:`Polytope` (hull of its vertex candidates)."""
        return Polytope.from_vertices(self.vertex_candidates)
