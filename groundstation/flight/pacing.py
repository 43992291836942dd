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
  it reads every frame in order and ticks on the first frame it sees, at ``t_0``, and
  then on the first frame at or after each control instant ``t_0 + round(k * 1e6 /
  rate_hz)`` µs (:func:`control_instant_us`; instants a gap in the frames hid are
  skipped and counted as missed deadlines). What it answers depends on what the SITL waits for: told
  ``--lockstep-control-hz`` (``gs run --sitl`` tells it), only the control frames wait
  and the tick's setpoint answers them; without it every frame waits and the frames
  between ticks are answered with the held setpoint.
"""

from __future__ import annotations

import math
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
    """Whether the vehicle steps with the station (it waits for the answers to its
    frames; the session then reads every frame in order)."""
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


def control_instant_us(k: int, rate_hz: float) -> int:
    """The ``k``-th control instant at ``rate_hz`` after the first frame, µs:
    ``round(k * 1e6 / rate_hz)``.

    The SITL waits at the frames of these instants (``sitl.clock``, rule 3 of its
    lockstep contract); the two are written apart and a test holds them equal."""
    return round(k * 1e6 / rate_hz)


def instants_through(t_us: int, rate_hz: float) -> int:
    """How many control instants lie at or before ``t_us`` (after the first frame, µs):
    the index of the first one after it."""
    k = int(t_us * rate_hz // 1e6)  # within one of the answer; made exact below
    while control_instant_us(k + 1, rate_hz) <= t_us:
        k += 1
    while k >= 0 and control_instant_us(k, rate_hz) > t_us:
        k -= 1
    return k + 1


class LockstepPacer:
    """Ticks on the SITL's mocap frames at the control instants (module docstring).

    Parameters
    ----------
    clock
        The station's clock, set from each frame's time.
    ts
        The control period (s); the instants are at ``rate_hz = 1 / ts``.
    every_frame
        The SITL waits at every frame (its default): answer the frames between ticks
        with the held setpoint. ``False`` when it was told ``--lockstep-control-hz``
        with :attr:`rate_hz`: only the ticks answer.
    """

    lockstep = True

    def __init__(self, clock: SettableClock, ts: float, every_frame: bool = True) -> None:
        if not isinstance(clock, SettableClock):
            raise ValueError("lockstep needs a SettableClock shared with the link and mocap")
        if not (math.isfinite(ts) and ts > 0.0):
            raise ValueError(f"lockstep control period ts = {ts!r} s must be > 0")
        self.clock, self.ts = clock, ts
        self.rate_hz = 1.0 / ts
        """The control rate, the one to give the SITL (``--lockstep-control-hz``)."""
        self.every_frame = every_frame
        self.deadline_misses = 0
        self._next: int | None = None  # the index of the next control instant
        self._origin_us = 0  # the first frame's time, where the instants count from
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
        t_us = round(pose.t_s * 1e6)  # the SITL's integer µs (QTM timestamps are µs)
        if self._next is None:  # the first frame: the control instants count from it
            self._origin_us = t_us
        due = None
        if self._next is not None:
            due = self._origin_us + control_instant_us(self._next, self.rate_hz)
        if due is not None and due > t_us:
            if self.every_frame:
                session.answer_frame(now)
            return None
        after = instants_through(t_us - self._origin_us, self.rate_hz)
        late = 0.0
        if due is not None:  # instants a gap in the frames hid are skipped, as counted
            late = (t_us - due) * 1e-6
            self.deadline_misses += after - self._next - 1
        self._next = after
        return Tick(now, late)
