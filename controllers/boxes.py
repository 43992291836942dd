r"""The comparison boxes of §III-C: ``P_v`` (Nguyen 2020) and ``B_v`` (Mueller 2013, Greeff 2018).

* ``P_v = {|v_i| <= p}``, a cube: the largest ``p`` with :math:`p < g`,
  :math:`2p^2 \le (g - p)^2 \tan^2\epsilon_{max}` (bottom corners in the cone) and
  :math:`2p^2 + (p + g)^2 \le T_{max}^2` (top corners in the ball). For Table I the cone
  binds: :math:`\sqrt2 p = (g - p)\tan\epsilon`, ``p = 1.0875``, volume 10.29.
* ``B_v = {|v_i| <= b_i}``: ``eq:opt_new_drone`` with ``G = I`` and ``v_int = 0``. The
  paper calls it origin-centred, so the centre is held at 0 (with a free centre the
  optimiser would slide the box upwards and it would no longer be ``B_v``). For Table I
  the cone binds at the bottom corners, and the optimum is
  :math:`b_3 = g/3 = 3.270`, :math:`b_1 = b_2 = (2g/3)\tan\epsilon/\sqrt2 = 0.815`,
  volume 17.39.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.approximation import fit_zonotope
from controllers.errors import ApproximationError
from controllers.input_sets import in_v_tilde
from controllers.limits import InputLimits
from controllers.polytope import Polytope


def pv_half_width(limits: InputLimits) -> float:
    """The half-width ``p`` of ``P_v`` (m/s^2): the least of the three conditions' roots."""
    g, t = limits.g, math.tan(limits.tilt_max_rad)
    cone = g * t / (math.sqrt(2.0) + t)  # sqrt(2) p = (g - p) tan(eps)
    # 3 p^2 + 2 g p + g^2 - T_max^2 = 0, the top corners on the sphere
    ball = (-2.0 * g + math.sqrt(4.0 * g**2 - 12.0 * (g**2 - limits.thrust_max**2))) / 6.0
    return min(cone, ball, g)


def pv_box(limits: InputLimits) -> Polytope:
    """``P_v`` as a polytope (8 vertices, 6 inequalities)."""
    p = pv_half_width(limits)
    box = Polytope.box([-p, -p, -p], [p, p, p])
    _require_inside(box, limits, "P_v")
    return box


def bv_half_widths(limits: InputLimits) -> np.ndarray:
    """The half-widths ``(b1, b2, b3)`` of ``B_v`` (m/s^2), by ``eq:opt_new_drone``."""
    fit = fit_zonotope(np.eye(3), np.zeros(3), limits, center=np.zeros(3))
    return fit.delta.copy()


def bv_box(limits: InputLimits) -> Polytope:
    """``B_v`` as a polytope (8 vertices, 6 inequalities)."""
    b = bv_half_widths(limits)
    box = Polytope.box(-b, b)
    _require_inside(box, limits, "B_v")
    return box


def _require_inside(box: Polytope, limits: InputLimits, name: str) -> None:
    if not np.all(in_v_tilde(box.vertices, limits, tol=1e-9)):
        raise ApproximationError(f"{name} has a vertex outside V-tilde")
