"""Time bases and timing statistics of the control loop.

* :class:`SourceTime` maps the station's clock onto the mocap source's clock (QTM and the
  SITL stamp frames with their own time). The offset is the smallest
  ``receive - stamp`` seen in a sliding window: transport delay only makes a sample
  later, never earlier, so the minimum is the best estimate of the clocks' offset.
  In lockstep both clocks are the simulation's and the offset is 0.
* :class:`RollingStats` keeps the last samples of a quantity for its median and p99.
* :class:`LoopTiming`: a session's tick lateness, solve and step times, and the
  percentiles its snapshots show.
"""

from __future__ import annotations

import collections
import math

import numpy as np
import numpy.ma  # noqa: F401 -- np.percentile's first call imports it: not on the loop


class SourceTime:
    """Station time -> source time, from pairs (stamp, receive time)."""

    def __init__(self, window: int = 500) -> None:
        self._offsets: collections.deque[float] = collections.deque(maxlen=window)
        self._offset = math.nan

    def observe(self, stamp_s: float, receive_s: float) -> None:
        """One sample stamped ``stamp_s`` by the source, received at ``receive_s``."""
        evicted = self._offsets[0] if len(self._offsets) == self._offsets.maxlen else None
        value = receive_s - stamp_s
        self._offsets.append(value)
        if math.isnan(self._offset) or value < self._offset:
            self._offset = value
        elif evicted is not None and evicted <= self._offset:
            self._offset = min(self._offsets)

    @property
    def known(self) -> bool:
        """Whether a sample was observed."""
        return not math.isnan(self._offset)

    def to_source(self, station_s: float) -> float:
        """The source's time at station time ``station_s`` (NaN before any sample)."""
        return station_s - self._offset

    def to_station(self, source_s: float) -> float:
        """The station's time at source time ``source_s``: the earliest a sample stamped
        then can be received (NaN before any sample)."""
        return source_s + self._offset


class RollingStats:
    """The last ``window`` values of a quantity: median, p99, max, count."""

    def __init__(self, window: int = 2000) -> None:
        self._values: collections.deque[float] = collections.deque(maxlen=window)
        self.count = 0

    def add(self, value: float) -> None:
        """Record one value (non-finite values are ignored)."""
        if math.isfinite(value):
            self._values.append(value)
            self.count += 1

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile of the window (NaN when empty)."""
        if not self._values:
            return math.nan
        return float(np.percentile(np.fromiter(self._values, float), q))

    @property
    def median(self) -> float:
        """The median of the window."""
        return self.percentile(50.0)

    @property
    def p99(self) -> float:
        """The 99th percentile of the window."""
        return self.percentile(99.0)


STATS_PERIOD_S = 0.2
"""Wall seconds between recomputations of the snapshot's timing percentiles."""


class LoopTiming:
    """Tick lateness and the controller's solve and step times of one vehicle session."""

    def __init__(self) -> None:
        self.solve = RollingStats(500)
        self.step = RollingStats(500)
        self.late = RollingStats(2000)
        self._wall_s = -math.inf
        self._shown = (math.nan,) * 4

    def shown(self, wall_s: float) -> tuple[float, float, float, float]:
        """Solve median and p99, step p99, lateness p99: recomputed at most every
        :data:`STATS_PERIOD_S` of wall time (percentiles cost 0.1 ms each; a 200 Hz
        loop cannot pay that every tick for numbers read at a few Hz)."""
        if wall_s - self._wall_s >= STATS_PERIOD_S:
            self._wall_s = wall_s
            self._shown = (self.solve.median, self.solve.p99, self.step.p99, self.late.p99)
        return self._shown

    def summary(self) -> dict[str, float]:
        """Over the flight so far (s)."""
        return {
            "tick_late_p50_s": self.late.median,
            "tick_late_p99_s": self.late.p99,
            "solve_time_median_s": self.solve.median,
            "solve_time_p99_s": self.solve.p99,
            "step_time_median_s": self.step.median,
            "step_time_p99_s": self.step.p99,
        }
