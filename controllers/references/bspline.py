r"""B-splines in numpy: values and derivatives on the spline's span, for the references.

Why not :class:`scipy.interpolate.BSpline`: importing :mod:`scipy.interpolate` imports
:mod:`scipy.optimize`, :mod:`scipy.special` and :mod:`scipy.sparse` with their docstring
processing, about 0.35 s of CPU (0.7 s on a loaded machine) in every process that builds
a reference (each ``gs run``): most of the station's start-up. The references need
only what is here, and it is checked against scipy's in the tests.

Conventions are scipy's ``BSpline(t, c, k, extrapolate=False)``: knots ``t`` of shape
``(m + k + 1,)`` non-decreasing, coefficients ``c`` of shape ``(m,)`` or ``(m, d)``,
degree ``k``; the spline is defined on its base interval :math:`[t_k, t_m]` (both ends
included) and NaN outside it; at an interior knot it is continuous from the right.

A spline is put into its piecewise polynomial form once, when it is built: on every
knot span :math:`[t_i, t_{i+1})`, in the span's own variable
:math:`s = (x - t_i) / (t_{i+1} - t_i) \in [0, 1]`,

.. math:: S(x) = \sum_{j=0}^{k} a_{ij} s^j, \qquad
          a_{ij} = \frac{(t_{i+1} - t_i)^j}{j!} S^{(j)}(t_i^+),

the derivatives at the span's left end from de Boor's algorithm on the derivative
splines (de Boor, *A Practical Guide to Splines*, X (12)):

.. math:: S' = \sum_i k \frac{c_{i+1} - c_i}{t_{i+k+1} - t_{i+1}} B_{i,k-1}.

A value is then one search and one product of the powers of :math:`s` with the span's
coefficients, well conditioned since :math:`0 \le s \le 1`.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import ParameterError


class BSpline:
    """A spline of degree ``k`` with knots ``t`` and coefficients ``c`` (module docstring).

    Attributes
    ----------
    t
        ``(m + k + 1,)`` knots.
    c
        ``(m,)`` or ``(m, d)`` coefficients.
    k
        The degree.
    """

    def __init__(self, t: ArrayLike, c: ArrayLike, k: int) -> None:
        t = np.asarray(t, dtype=float)
        c = np.asarray(c, dtype=float)
        if not (isinstance(k, int | np.integer) and k >= 0):
            raise ParameterError(f"B-spline degree k = {k!r} must be an integer >= 0")
        if t.ndim != 1 or np.any(np.diff(t) < 0.0) or not np.all(np.isfinite(t)):
            raise ParameterError("B-spline knots must be a finite non-decreasing 1-d array")
        m = t.size - k - 1
        if c.ndim not in (1, 2) or c.shape[0] != m or m < k + 1:
            raise ParameterError(
                f"{t.size} knots of a degree-{k} spline need {m} >= {k + 1} coefficients, "
                f"got coefficients of shape {c.shape}"
            )
        if not t[k] < t[m]:
            raise ParameterError(f"the base interval [{t[k]!r}, {t[m]!r}] is empty")
        self.t, self.c, self.k = t, c, int(k)
        columns = c.reshape(m, -1)
        spans = np.flatnonzero(t[k:m] < t[k + 1 : m + 1]) + k  # the non-empty knot spans
        self._left = t[spans]
        self._width = t[spans + 1] - t[spans]
        # a_ij of the module docstring, (span, j, column)
        coef = np.empty((spans.size, self.k + 1, columns.shape[1]))
        knots, values = t, columns
        for j in range(self.k + 1):
            coef[:, j] = _de_boor(knots, values, self.k - j, spans - j, self._left)
            coef[:, j] *= (self._width**j / math.factorial(j))[:, None]
            if j < self.k:
                knots, values = _derivative_coefficients(knots, values, self.k - j)
        self._coef = coef
        self._powers = np.arange(self.k + 1, dtype=float)
        self._left_list = self._left.tolist()
        self._lo, self._hi = float(t[k]), float(t[m])

    def __call__(self, x: ArrayLike) -> NDArray[np.float64]:
        """The spline at ``x`` (any shape): ``x.shape + c.shape[1:]``, NaN off the span."""
        x = np.asarray(x, dtype=float)
        shape = x.shape + self.c.shape[1:]
        if x.size == 1:  # one tick's time, the common call: one span, one small product
            value = float(x.reshape(-1)[0])
            if not self._lo <= value <= self._hi:  # NaN too
                return np.full(shape, np.nan)
            i = min(
                max(bisect.bisect_right(self._left_list, value) - 1, 0), len(self._left_list) - 1
            )
            s = (value - self._left_list[i]) / self._width[i]
            return (s**self._powers @ self._coef[i]).reshape(shape)
        flat = x.reshape(-1)
        span = np.searchsorted(self._left, flat, side="right") - 1
        np.clip(span, 0, self._left.size - 1, out=span)
        s = (flat - self._left[span]) / self._width[span]
        out = (s[:, None] ** self._powers)[:, None, :] @ self._coef[span]
        out = out[:, 0, :]
        out[~((flat >= self._lo) & (flat <= self._hi))] = np.nan  # NaN too
        return out.reshape(shape)

    def derivative(self, nu: int = 1) -> BSpline:
        """The ``nu``-th derivative, a spline of degree ``k - nu`` on the same span."""
        if not 0 <= nu <= self.k:
            raise ParameterError(f"derivative order {nu!r} must lie in 0..k={self.k}")
        knots, values = self.t, self.c.reshape(self.c.shape[0], -1)
        for j in range(nu):
            knots, values = _derivative_coefficients(knots, values, self.k - j)
        return BSpline(knots, values.reshape((values.shape[0], *self.c.shape[1:])), self.k - nu)


def _derivative_coefficients(
    t: NDArray[np.float64], c: NDArray[np.float64], k: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Knots and ``(m - 1, d)`` coefficients of the derivative of the degree-``k`` spline
    ``(t, c)`` (module docstring); a basis function on a span of zero length adds 0."""
    gap = t[k + 1 : -1] - t[1 : -k - 1]
    scale = np.divide(k, gap, out=np.zeros_like(gap), where=gap > 0.0)
    return t[1:-1], (c[1:] - c[:-1]) * scale[:, None]


def _de_boor(
    t: NDArray[np.float64],
    c: NDArray[np.float64],
    k: int,
    span: NDArray[np.intp],
    x: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The degree-``k`` spline ``(t, c)`` at each ``x[n]`` in the knot span ``span[n]``
    (``t[span] <= x < t[span + 1]``): de Boor's algorithm, ``(len(x), d)``."""
    d = c[span[:, None] + np.arange(-k, 1)[None, :]]  # (n, k + 1, d)
    for r in range(1, k + 1):
        for j in range(k, r - 1, -1):
            lo = t[span + j - k]
            hi = t[span + j + 1 - r]
            alpha = ((x - lo) / (hi - lo))[:, None]
            d[:, j] = (1.0 - alpha) * d[:, j - 1] + alpha * d[:, j]
    return d[:, k]
