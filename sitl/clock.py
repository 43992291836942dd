"""Wall-clock pacing of simulation time (``sim = sim0 + speed * (wall - wall0)``), and the
lockstep station's control instants.

Only the real-time modes use the paced clock (``--speed X``, and lockstep while no mocap
client streams). The control instants say at which frames a lockstep simulation waits
with ``--lockstep-control-hz`` (rule 3 of the package docstring). Simulation time is kept
in integer microseconds everywhere.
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


def control_instant_us(k: int, rate_hz: float) -> int:
    """The ``k``-th control instant of a lockstep station at ``rate_hz``, µs after the
    stream's first frame: ``round(k * 1e6 / rate_hz)``, in integer µs as the frames'
    times (frame ``i`` is at ``round(i * 1e6 / mocap_rate_hz)``), so a rate that does not
    divide the mocap rate drifts by nothing."""
    return round(k * 1e6 / rate_hz)


def instants_through(t_us: int, rate_hz: float) -> int:
    """How many control instants at ``rate_hz`` lie at or before ``t_us`` (µs after the
    stream's first frame, ``>= 0``): the index of the first instant after ``t_us``."""
    k = int(t_us * rate_hz // 1e6)  # a guess within one of the answer, made exact below
    while control_instant_us(k + 1, rate_hz) <= t_us:
        k += 1
    while k >= 0 and control_instant_us(k, rate_hz) > t_us:
        k -= 1
    return k + 1
