"""When a vehicle session ticks: two pacers, real time and lockstep.

A pacer owns the loop's schedule. Between ticks it waits for mocap poses and has the
session fuse each as it arrives (so no pose is lost and a tick never waits on the
mocap); when a tick is due it returns it, with how late it started. The loop
(:class:`~groundstation.flight.runtime.Runtime`) asks the pacer and ticks the session:
it has no branch on the time base. ``docs/architecture.md`` (Timing) draws both.

* :class:`RealTimePacer`: a deadline scheduler at ``1 / ts`` on the monotonic clock.
  Missed deadlines are counted and skipped (the next tick is the next deadline in the
  future), never caught up in a burst.
* :class:`LockstepPacer`: driven by the SITL's mocap frames (its ``--lockstep``
  contract, ``sitl/__init__.py``). The station's clock is the frame's simulation time;
  every frame is answered with a setpoint that echoes its time, the held one between
  control ticks, so the simulation advances one frame per answer.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from links.clock import Clock, SettableClock

if TYPE_CHECKING:
    from groundstation.flight.vehicle_session import VehicleSession

LOCKSTEP_STALL_S = 5.0
"""Wall-clock seconds without a mocap frame after which a lockstep flight has stalled."""

LOCKSTEP_POSE_WAIT_S = 0.2
"""Longest single wait for the next frame in lockstep (wall s)."""

REALTIME_POSE_WAIT_S = 0.05
"""Longest single wait for a pose between deadlines in real time (s)."""


class LoopStalled(RuntimeError):
    """The pacer can no longer tick: the message says why (e.g. the SITL died)."""


@dataclass(frozen=True)
class Tick:
    """A due tick: its time on the station's clock and its lateness (s)."""

    now_s: float
    late_s: float


class Pacer(Protocol):
    """What the loop needs of a time base."""

    clock: Clock
    lockstep: bool
    """Whether the vehicle steps with the station (every mocap frame is answered)."""
    deadline_misses: int

    def next_tick(self, session: VehicleSession) -> Tick | None:
        """Wait a little (fusing poses); the tick when one is due, else ``None``."""
        ...


class RealTimePacer:
    """Ticks at ``1 / ts`` from a deadline schedule on a monotonic clock."""

    lockstep = False

    def __init__(self, clock: Clock, ts: float) -> None:
        self.clock, self.ts = clock, ts
        self.deadline_misses = 0
        self._next: float | None = None

    def next_tick(self, session: VehicleSession) -> Tick | None:
        now = self.clock.now()
        if self._next is None:
            self._next = now
        wait = self._next - now
        if wait > 0.0:
            pose = session.next_pose(min(wait, REALTIME_POSE_WAIT_S))
            if pose is not None:
                session.fuse(pose)
            return None
        late = -wait
        missed = int(late // self.ts)
        self.deadline_misses += missed
        self._next += (missed + 1) * self.ts
        return Tick(now, late)


class LockstepPacer:
    """Ticks on the SITL's mocap frames; answers the frames between ticks."""

    lockstep = True

    def __init__(self, clock: SettableClock, ts: float) -> None:
        if not isinstance(clock, SettableClock):
            raise ValueError("lockstep needs a SettableClock shared with the link and mocap")
        self.clock, self.ts = clock, ts
        self.deadline_misses = 0
        self._next: float | None = None
        self._frame_wall_s: float | None = None  # the stall timer starts with the loop

    def next_tick(self, session: VehicleSession) -> Tick | None:
        if self._frame_wall_s is None:
            self._frame_wall_s = time.monotonic()
        pose = session.next_pose(LOCKSTEP_POSE_WAIT_S)
        if pose is None:
            if time.monotonic() - self._frame_wall_s > LOCKSTEP_STALL_S:
                raise LoopStalled(
                    f"no mocap frame for {LOCKSTEP_STALL_S} s of wall clock: "
                    "the SITL stalled or died"
                )
            return None
        self._frame_wall_s = time.monotonic()
        self.clock.set(max(pose.t_s, self.clock.now()))
        session.fuse(pose)
        now = self.clock.now()
        if self._next is None:
            self._next = now
        if now + 1e-9 < self._next:
            session.answer_frame(now)
            return None
        late = now - self._next
        self._next += self.ts
        return Tick(now, late)
