"""A wait bounded on two clocks: the station's and the wall's, whichever ends first.

The link's waits for the vehicle (a command's answer, the estimator converging, the
motors stopping) are bounded on the station's clock, which in lockstep is the
simulation's and moves only as frames are answered, and on the wall clock, so that a
simulation that stands still cannot hold a command for ever. Why a module of its own:
the supervisor port's requests (:mod:`links.crazyflie.supervisor_port`), the vehicle's
set-up (:mod:`links.crazyflie.vehicle_setup`) and the link's disarm all wait this way.
"""

from __future__ import annotations

import time

from links.clock import Clock

POLL_S = 0.005
"""How often a wait looks again (s, wall clock)."""


class Deadline:
    """``timeout_s`` from now on the station's ``clock``, ``wall_timeout_s`` (default
    the same) on the wall's monotonic clock."""

    def __init__(self, clock: Clock, timeout_s: float, wall_timeout_s: float | None = None) -> None:
        wall = timeout_s if wall_timeout_s is None else wall_timeout_s
        self._clock = clock
        self._wall = time.monotonic() + wall
        self._station = clock.now() + timeout_s

    def expired(self) -> bool:
        """True once either clock reached its end."""
        return time.monotonic() >= self._wall or self._clock.now() >= self._station
