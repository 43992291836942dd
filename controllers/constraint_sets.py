"""The flat input constraint sets the MPC can use, by name.

======== =========================================================== ===============
name     what                                                        frame
======== =========================================================== ===============
``sv``   the paper's ``S_v``: Algorithm 1 with Table I's ``G``       world
``pv``   the cube ``P_v`` (Nguyen 2020)                              world
``bv``   the box ``B_v`` (Mueller 2013, Greeff 2018)                 world
``inscribed`` the largest inscribed polytope of ``V-tilde`` within   world
         a facet budget (:mod:`controllers.inscribed`)
``yaw``  inscribed polytope of the yaw-frame set (roll and pitch     yaw frame
         limits used separately)
======== =========================================================== ===============

World-frame sets lie in ``V-tilde``, which does not depend on the yaw, so ``phi_psi(v)``
is in ``U`` for every yaw. The ``yaw`` set is in coordinates rotated by the measured yaw
(``a = Rz(-psi) v``); the MPC must rotate into that frame to use it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controllers.approximation import PAPER_GENERATORS, EndHandling, approximate_v_tilde
from controllers.boxes import bv_box, pv_box
from controllers.errors import ParameterError
from controllers.inscribed import inscribed_v_tilde, inscribed_yaw_set
from controllers.limits import InputLimits
from controllers.polytope import Polytope

SET_NAMES = ("sv", "pv", "bv", "inscribed", "yaw")
YAW_FRAME_SETS = frozenset({"yaw"})

DEFAULT_SET = "yaw"
"""The set flown when none is named: the yaw-frame set, the largest sound one and the
best tracking on the aggressive suite (README, "Aggressive references"); the paper's
``S_v`` is ``"sv"``."""

DEFAULT_ENDS: EndHandling = "margin"
DEFAULT_MARGIN = 0.01
"""The end points of ``eq:N0`` are moved inward by 1 % of ``T_max`` (0.196 m/s^2 for
Table I); see :mod:`controllers.approximation` for why and the README for the effect."""


@dataclass(frozen=True)
class SetOptions:
    """Every input that shapes a constraint set besides the limits (the cache key's other half).

    Attributes
    ----------
    n0
        ``N0`` of ``eq:N0`` for ``sv``.
    generators
        Rows of ``G`` for ``sv``, as a tuple of tuples (hashable).
    ends, margin
        The handling of the degenerate end points of ``eq:N0``.
    max_facets
        Facet budget of ``inscribed`` and ``yaw``.
    interior
        The user's own interior points for ``sv`` instead of ``eq:N0`` (or ``None``).
    """

    n0: int = 2
    generators: tuple[tuple[float, ...], ...] = tuple(map(tuple, PAPER_GENERATORS.tolist()))
    ends: EndHandling = DEFAULT_ENDS
    margin: float = DEFAULT_MARGIN
    max_facets: int = 20
    interior: tuple[tuple[float, float, float], ...] | None = None


def build_constraint_set(
    name: str,
    limits: InputLimits | None = None,
    n0: int | None = None,
    options: SetOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Polytope:
    """The constraint set ``name`` (one of :data:`SET_NAMES`) for the limits.

    ``n0`` overrides ``options.n0``. ``progress(done, total)`` reports Algorithm 1's steps.
    """
    limits = InputLimits() if limits is None else limits
    options = SetOptions() if options is None else options
    if n0 is not None:
        options = dataclasses.replace(options, n0=n0)
    if name == "sv":
        return approximate_v_tilde(
            limits,
            np.array(options.generators),
            options.n0,
            options.ends,
            options.margin,
            progress,
            options.interior,
        ).polytope
    if name == "pv":
        return pv_box(limits)
    if name == "bv":
        return bv_box(limits)
    if name == "inscribed":
        return inscribed_v_tilde(limits, options.max_facets)
    if name == "yaw":
        return inscribed_yaw_set(limits, options.max_facets)
    raise ParameterError(f"unknown constraint set {name!r}; choose one of {', '.join(SET_NAMES)}")
