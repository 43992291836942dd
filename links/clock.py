"""The clock a link or pose source measures ages on: ``now() -> float`` seconds.

The station owns the clock (docs/architecture.md, Timing): wall-clock monotonic in real time,
simulation time in lockstep, where it derives time from mocap frames. The links only
read it; :class:`SettableClock` is the lockstep kind, set from each pose's timestamp.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """Anything with ``now() -> float`` (seconds, non-decreasing, any epoch)."""

    def now(self) -> float:
        """The current time, s."""
        ...


class MonotonicClock:
    """Wall-clock monotonic time (``time.monotonic``): the real-time clock.

    Parameters
    ----------
    epoch_s
        The ``time.monotonic()`` reading that is time 0 (a flight's start, so that its
        log and screen read seconds into the flight); 0 by default.
    """

    def __init__(self, epoch_s: float = 0.0) -> None:
        if not math.isfinite(epoch_s):
            raise ValueError(f"clock epoch_s = {epoch_s!r} is not finite")
        self._epoch_s = float(epoch_s)

    def now(self) -> float:
        """``time.monotonic()`` less the epoch, s."""
        return time.monotonic() - self._epoch_s


class SettableClock:
    """A clock that moves only when told to: simulation time in lockstep.

    Parameters
    ----------
    start_s
        The initial time, s.

    Notes
    -----
    Thread-safe: one thread sets it (the control loop, from each mocap frame's
    timestamp), any thread reads it.
    """

    def __init__(self, start_s: float = 0.0) -> None:
        if not math.isfinite(start_s):
            raise ValueError(f"clock start_s = {start_s!r} is not finite")
        self._now_s = float(start_s)
        self._lock = threading.Lock()

    def now(self) -> float:
        """The last time set, s."""
        return self._now_s

    def set(self, now_s: float) -> None:
        """Move to ``now_s``; raises ``ValueError`` if it is not finite or goes backwards."""
        with self._lock:
            if not math.isfinite(now_s) or now_s < self._now_s:
                raise ValueError(
                    f"clock time {now_s!r} s is not finite or before the current {self._now_s!r} s"
                )
            self._now_s = float(now_s)
