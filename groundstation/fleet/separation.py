"""Where the vehicles are and where their MPCs mean to go: distances between them.

Pure functions of plain values, no I/O. The FB-MPC's :class:`ControlResult` carries its
planned flat inputs ``v_0 .. v_{Np-1}`` (``plan``, ``plan_space == "v"``, m/s^2, world
frame); in flat space each axis is a double integrator (``sigma'' = v``, the paper's
``eq:flat_dyn``), so the plan's positions follow from the estimated state by exact
zero-order-hold integration::

    p_{k+1} = p_k + ts * w_k + ts^2 / 2 * v_k,    w_{k+1} = w_k + ts * v_k

(``p`` position, ``w`` velocity). A lag-aware FB-MPC plans through a lag the vehicle
has; its ``v`` are still the accelerations it asks for, so the same integration is the
plan's intent, if not its model's exact prediction. PWA-MPC plans in ``u`` and the
geometric baseline plans nothing: their vehicles have a position but no plan.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from controllers.interface import ControlResult


def planned_positions(
    position_m: NDArray[np.float64],
    velocity_m_s: NDArray[np.float64],
    result: ControlResult | None,
    ts: float,
) -> NDArray[np.float64] | None:
    """``(Np + 1, 3)`` positions at ``t, t + ts, ..., t + Np ts`` of the MPC's plan from
    the estimated state (module docstring), or ``None`` when there is no flat plan."""
    if result is None or result.plan_space != "v" or result.plan is None:
        return None
    v = np.asarray(result.plan, dtype=float).reshape(-1, 3)
    p = np.asarray(position_m, dtype=float).copy()
    w = np.asarray(velocity_m_s, dtype=float).copy()
    out = np.empty((len(v) + 1, 3))
    out[0] = p
    for k, vk in enumerate(v):
        p = p + ts * w + 0.5 * ts * ts * vk
        w = w + ts * vk
        out[k + 1] = p
    return out


def plan_distance_m(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """The least distance between two plans at the same instants (their common length)."""
    n = min(len(a), len(b))
    if n == 0:
        return math.inf
    return float(np.min(np.linalg.norm(a[:n] - b[:n], axis=1)))


def closest_pair(
    positions: dict[str, NDArray[np.float64]],
) -> tuple[float, tuple[str, str] | None]:
    """The least pairwise distance (m) between the named positions and the pair's names;
    ``(inf, None)`` for fewer than two."""
    names = list(positions)
    best, pair = math.inf, None
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            d = float(np.linalg.norm(positions[a] - positions[b]))
            if d < best:
                best, pair = d, (a, b)
    return best, pair


def pairs_closer_than(
    positions: dict[str, NDArray[np.float64]], distance_m: float
) -> list[tuple[str, str, float]]:
    """Every pair of named positions closer than ``distance_m``, with the distance."""
    names = list(positions)
    out = []
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            d = float(np.linalg.norm(positions[a] - positions[b]))
            if d < distance_m:
                out.append((a, b, d))
    return out
