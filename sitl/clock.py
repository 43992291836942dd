"""Wall-clock pacing of simulation time: ``sim = sim0 + speed * (wall - wall0)``.

Only the real-time modes use it (``--speed X``, and lockstep while no mocap client
streams). Simulation time is kept in integer microseconds everywhere.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable


class PacedClock:
    """Maps the monotonic wall clock onto simulation time at ``speed`` x real time."""

    def __init__(self, speed: float = 1.0, wall: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"speed = {speed!r} must be a positive number")
        self.speed = speed
        self._wall = wall
        self._wall0 = wall()
        self._sim0_us = 0

    def rebase(self, sim_us: int) -> None:
        """Make ``sim_us`` the simulation time of the wall-clock instant now."""
        self._wall0, self._sim0_us = self._wall(), sim_us

    def now_us(self) -> int:
        """The simulation time of the wall-clock instant now, µs."""
        return self._sim0_us + int((self._wall() - self._wall0) * self.speed * 1e6)

    def wall_seconds_until(self, sim_us: int) -> float:
        """Wall-clock seconds until simulation time ``sim_us`` (negative if past)."""
        return (sim_us - self.now_us()) / (self.speed * 1e6)
