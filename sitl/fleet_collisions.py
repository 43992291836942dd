"""Collisions between the vehicles of a fleet: spheres, a pure class, time and positions in.

Each vehicle is a sphere of radius ``radius_m`` about its centre (its true position).
Two vehicles *collide* when their centres come closer than the sum of the radii,
``d < 2 r``, while at least one of them is airborne: two vehicles parked touching on
the floor do not collide, but one taking off from there does. A contact is recorded
once, when it starts; the pair can collide again only after it has been apart
(``d >= 2 r``). :class:`CollisionMonitor` also keeps the smallest distance seen between
the centres of two airborne vehicles (the separation a fleet supervisor must keep).

Like :class:`sitl.px4_modes.Commander`, the monitor holds no clock and no sockets: the
fleet (:mod:`sitl.fleet`) calls :meth:`CollisionMonitor.update` at every event of its
loop (at least every autopilot tick, 10 ms, so at 1 m/s of closing speed a contact is
seen within 1 cm of its start).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Collision:
    """One recorded collision: when, between which bodies, how close their centres were."""

    t_s: float
    """Simulation time of the first instant of contact seen, s."""
    bodies: tuple[str, str]
    """The two bodies, in fleet order."""
    distance_m: float
    """Distance between the two centres then, m (below the sum of the radii)."""

    def as_dict(self) -> dict[str, object]:
        """The JSON form of the fleet report (``t_s``, ``bodies``, ``distance_m``)."""
        return {"t_s": self.t_s, "bodies": list(self.bodies), "distance_m": self.distance_m}


class CollisionMonitor:
    """Sphere contacts between the vehicles of a fleet (module docstring).

    Parameters
    ----------
    names : sequence of str
        The bodies, in fleet order (at least one; each once).
    radius_m : float
        Every vehicle's sphere radius, m (> 0).
    """

    def __init__(self, names: Sequence[str], radius_m: float) -> None:
        if not (math.isfinite(radius_m) and radius_m > 0.0):
            raise ValueError(f"collision radius_m = {radius_m!r} must be finite and > 0")
        if not names or len(set(names)) != len(names):
            raise ValueError(f"collision bodies {tuple(names)!r}: need at least one, each once")
        self.names = tuple(names)
        self.radius_m = float(radius_m)
        self.collisions: list[Collision] = []
        self._touching: set[tuple[int, int]] = set()
        self._min_separation_m: float | None = None

    @property
    def min_separation_m(self) -> float | None:
        """The smallest distance seen between two airborne centres, m; None if never two."""
        return self._min_separation_m

    def update(
        self, t_s: float, positions: Sequence[np.ndarray], airborne: Sequence[bool]
    ) -> list[Collision]:
        """The collisions that start at ``t_s`` (also appended to :attr:`collisions`).

        Parameters
        ----------
        t_s : float
            Simulation time, s.
        positions : sequence of numpy.ndarray
            Each vehicle's centre, shape (3,), m (any one frame for all).
        airborne : sequence of bool
            Whether each vehicle is off the floor.
        """
        n = len(self.names)
        if len(positions) != n or len(airborne) != n:
            raise ValueError(
                f"{len(positions)} positions and {len(airborne)} airborne flags for {n} bodies"
            )
        contact_m = 2.0 * self.radius_m
        new = []
        for i in range(n):
            for j in range(i + 1, n):
                d = float(np.linalg.norm(np.asarray(positions[i]) - np.asarray(positions[j])))
                if airborne[i] and airborne[j]:
                    low = self._min_separation_m
                    self._min_separation_m = d if low is None else min(low, d)
                pair = (i, j)
                if d >= contact_m:
                    self._touching.discard(pair)
                elif pair not in self._touching and (airborne[i] or airborne[j]):
                    self._touching.add(pair)
                    new.append(Collision(t_s, (self.names[i], self.names[j]), d))
        self.collisions.extend(new)
        return new

    def report(self) -> dict[str, object]:
        """``{"collisions": [...], "min_separation_m": ..., "vehicles": N}`` (JSON-ready)."""
        return {
            "collisions": [c.as_dict() for c in self.collisions],
            "min_separation_m": self._min_separation_m,
            "vehicles": len(self.names),
        }
