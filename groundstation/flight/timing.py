"""Time bases and timing statistics of the control loop.

* :class:`SourceTime` maps the station's clock onto the mocap source's clock (QTM and the
  SITL stamp frames with their own time). The offset is the smallest
  ``receive - stamp`` seen in a sliding window: transport delay only makes a sample
  later, never earlier, so the minimum is the best estimate of the clocks' offset.
  In lockstep both clocks are the simulation's and the offset is 0.
* :class:`RollingStats` keeps the last samples of a quantity for its median and p99.
"""

from __future__ import annotations

import collections
import math

import numpy as np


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
