"""When a fleet ticks: one clock and one schedule for every vehicle session.

The fleet's counterparts of :mod:`groundstation.flight.pacing`'s pacers, over a list of
sessions instead of one. Each session is handed the fleet pacer as its own ``pacer``
(it reads only ``clock``, ``lockstep`` and ``deadline_misses`` from it), so all share
the one clock; only the fleet's loop (:class:`~groundstation.fleet.runtime.FleetRuntime`)
calls :meth:`next_tick`.

* :class:`FleetLockstepPacer`: the fleet SITL publishes one mocap frame with every body
  and holds the world until every vehicle answered it (``sitl/__init__.py``). Each
  session's pose source receives its copy of the frame; the pacer takes each session's
  copy, sets the clock to the frame's time, fuses it, and either answers every session
  with its held setpoint or returns a tick for all.
* :class:`FleetRealTimePacer`: a deadline schedule at ``1 / ts`` on the monotonic clock;
  between deadlines it polls every session's pose source (fusing what arrived) and
  sleeps in short slices, the last one up to the deadline.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from groundstation.flight.pacing import (
    LOCKSTEP_POSE_WAIT_S,
    FrameStallWatch,
    LoopStalled,
    Tick,
    deadline_tick,
)
from links.clock import Clock, SettableClock

if TYPE_CHECKING:
    from groundstation.flight.vehicle_session import VehicleSession

REALTIME_SLICE_S = 0.001
"""Longest sleep between two polls of the pose sources in real time (s): a pose waits at
most this long to be fused, and the tick's start is the sleep's overshoot late."""

Answer = Callable[[float], None]
"""Answers a frame at a time (s) for a vehicle whose session no longer ticks."""


class FleetLockstepPacer:
    """Ticks every session on the fleet SITL's mocap frames (module docstring)."""

    lockstep = True

    def __init__(self, clock: SettableClock, ts: float) -> None:
        if not isinstance(clock, SettableClock):
            raise ValueError("lockstep needs a SettableClock shared with the links and mocap")
        self.clock, self.ts = clock, ts
        self.deadline_misses = 0
        self._next: float | None = None
        self._stall = FrameStallWatch()

    def next_tick(
        self, sessions: Sequence[VehicleSession], idle: Sequence[Answer] = ()
    ) -> Tick | None:
        """Wait for the next frame (every session's copy); the tick when one is due,
        else answer the frame (``idle`` answers the vehicles no session ticks) and
        return ``None``."""
        self._stall.waiting()
        if not sessions:
            raise LoopStalled("no vehicle session is left to tick")
        poses = []
        for k, session in enumerate(sessions):
            # The first waits for the frame; the others' copies are sent with it.
            pose = session.next_pose(LOCKSTEP_POSE_WAIT_S)
            if pose is None and k == 0 and not poses:
                self._stall.check()
                return None
            if pose is not None:
                poses.append((session, pose))
        self._stall.frame()
        for session in sessions:  # what came before the frame is stamped with the old time
            session.settle_link()
        self.clock.set(max([self.clock.now()] + [p.t_s for _, p in poses]))
        for session, pose in poses:
            session.fuse(pose)
        now = self.clock.now()
        if self._next is None:
            self._next = now
        if now + 1e-9 < self._next:
            for session in sessions:
                session.answer_frame(now)
            for answer in idle:
                answer(now)
            return None
        for answer in idle:
            answer(now)
        late = now - self._next
        self._next += self.ts
        return Tick(now, late)


class FleetRealTimePacer:
    """Ticks every session at ``1 / ts`` from one deadline schedule (module docstring)."""

    lockstep = False

    def __init__(self, clock: Clock, ts: float) -> None:
        self.clock, self.ts = clock, ts
        self.deadline_misses = 0
        self._next: float | None = None

    def next_tick(
        self, sessions: Sequence[VehicleSession], idle: Sequence[Answer] = ()
    ) -> Tick | None:
        """Fuse the poses that arrived; the tick when its deadline has come, else None
        after a short sleep. ``idle`` is unused: in real time a vehicle no session
        ticks gets no setpoints (its own offboard-loss failsafe takes it)."""
        del idle
        now = self.clock.now()
        if self._next is None:
            self._next = now
        wait = self._next - now
        if wait > 0.0:
            for session in sessions:
                pose = session.next_pose(0.0)
                if pose is not None:
                    session.fuse(pose)
            wait = self._next - self.clock.now()
            if wait > 0.0:
                time.sleep(min(wait, REALTIME_SLICE_S))
            return None
        tick, self._next, missed = deadline_tick(self._next, now, self.ts)
        self.deadline_misses += missed
        return tick
