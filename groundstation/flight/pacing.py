"""When a vehicle session ticks: three pacers, two in real time and one in lockstep.

A pacer owns the loop's schedule. Between ticks it waits for mocap poses and has the
session fuse each as it arrives (so no pose is lost); when a tick is due it returns it,
with how late it started. The loop (:class:`~groundstation.flight.runtime.Runtime`)
asks the pacer and ticks the session: it has no branch on the time base.
``docs/architecture.md`` (Timing) draws them.

* :class:`RealTimePacer`: a deadline scheduler at ``1 / ts`` on the monotonic clock.
  Missed deadlines are counted and skipped (the next tick is the next deadline in the
  future), never caught up in a burst. A pose that arrives just after a deadline waits
  a whole period for its tick.
* :class:`PoseTriggeredPacer` (real time, the default: ``[mocap].tick_on_pose``): the
  tick runs as soon as the pose that completes the control period is fused, so no pose
  waits for a deadline; the deadline stays as a watchdog, so a tick still runs on time
  when no pose comes (and the supervisor's mocap failsafe sees the pose age).
* :class:`LockstepPacer`: driven by the SITL's mocap frames (its ``--lockstep``
  contract, ``sitl/__init__.py``). The station's clock is the frame's simulation time;
  it reads every frame in order and ticks on the first frame it sees, at ``t_0``, and
  then on the first frame at or after each control instant ``t_0 + round(k * 1e6 /
  rate_hz)`` µs (:func:`control_instant_us`; instants a gap in the frames hid are
  skipped and counted as missed deadlines). What it answers depends on what the SITL waits for: told
  ``--lockstep-control-hz`` (``gs run --sitl`` tells it), only the control frames wait
  and the tick's setpoint answers them; without it every frame waits and the frames
  between ticks are answered with the held setpoint. Until the station knows the
  vehicle (its supervisor still DISCONNECTED: a station that attached to a running
  simulation, whose first tick's link age counts from before the clock started) a
  tick answers nothing, so every frame ticks until one does: the SITL, past that
  frame's timeout, waits at every frame until one is answered (its rule 4), and a tick
  only at the next control instant would leave each frame between to its timeout.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from groundstation.flight.timing import SourceTime
from links.clock import Clock, SettableClock

if TYPE_CHECKING:
    from groundstation.flight.vehicle_session import VehicleSession

LOCKSTEP_STALL_S = 5.0
"""Wall-clock seconds without a mocap frame after which a lockstep flight has stalled."""

LOCKSTEP_POSE_WAIT_S = 0.2
"""Longest single wait for the next frame in lockstep (wall s)."""

REALTIME_POSE_WAIT_S = 0.05
"""Longest single wait for a pose between deadlines in real time (s)."""

STAMP_TOLERANCE_S = 1e-4
"""How far before a control instant a pose's stamp may lie and still complete its period
(s): QTM and the SITL stamp frames on a regular grid in whole microseconds, and the
schedule is anchored on a stamp, so this covers rounding, not jitter."""

WATCHDOG_FRACTION = 0.5
"""The default watchdog margin of :class:`PoseTriggeredPacer`, in control periods."""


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


def deadline_tick(next_s: float, now: float, ts: float) -> tuple[Tick, float, int]:
    """The tick of a deadline ``next_s`` that has come (``now >= next_s``): the tick, the
    next deadline and the deadlines missed. Missed deadlines are skipped (the next one
    is the first in the future), never caught up in a burst."""
    late = now - next_s
    missed = int(late // ts)
    return Tick(now, late), next_s + (missed + 1) * ts, missed


class FrameStallWatch:
    """A lockstep loop's stall bound: :data:`LOCKSTEP_STALL_S` of wall clock without a
    mocap frame, counted from the loop's first wait."""

    def __init__(self) -> None:
        self._last_s: float | None = None

    def waiting(self) -> None:
        """Before a wait for a frame: starts the count at the first."""
        if self._last_s is None:
            self._last_s = time.monotonic()

    def frame(self) -> None:
        """A frame came."""
        self._last_s = time.monotonic()

    def check(self) -> None:
        """No frame came in this wait: raises :class:`LoopStalled` past the bound."""
        assert self._last_s is not None, "waiting() starts the count"
        if time.monotonic() - self._last_s > LOCKSTEP_STALL_S:
            raise LoopStalled(
                f"no mocap frame for {LOCKSTEP_STALL_S} s of wall clock: the SITL stalled or died"
            )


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
        tick, self._next, missed = deadline_tick(self._next, now, self.ts)
        self.deadline_misses += missed
        return tick


class PoseTriggeredPacer:
    """Ticks on the pose that completes each control period; the deadline is a watchdog.

    The schedule: control instants ``c_k`` a period ``ts`` apart on the *mocap's* clock,
    anchored on the stamp of the first pose that completes a period. Pose ``p``
    completes period ``k`` when ``p.t_s >= c_k`` (by its stamp, not its arrival, within
    :data:`STAMP_TOLERANCE_S`), so one pose, the first at or after the instant, ticks
    each period; a pose of a period that already ticked (late, or after the watchdog)
    is fused and ticks nothing. When the mocap streams at a multiple of the control
    rate (QTM and the SITL at 100 Hz or more, the loop at 4 to 200 Hz), the instants
    fall on frames and the tick follows its pose by the receive path alone.

    The watchdog: when no pose has completed period ``k`` by ``c_k + margin`` (mapped to
    the station's clock, ``margin = watchdog_fraction * ts``), the tick runs then, on
    the latest pose, as :class:`RealTimePacer` would run it; watchdog deadlines missed by
    whole periods are counted in :attr:`deadline_misses` and skipped. The watchdog
    deadlines keep to a period apart on the station's clock whatever the mocap's stamps
    do (a source clock that jumps cannot silence the loop, see :meth:`_advance`), and
    before the first pose the watchdog alone ticks, at ``ts`` on the station's clock.

    ``late`` is measured against the tick's control instant ``c_k`` on the station's
    clock: the instant plus the smallest ``receive - stamp`` seen
    (:class:`~groundstation.flight.timing.SourceTime`), that is, the earliest the
    period's pose could have been fused. For a pose tick it is the receive path's delay
    above its best (the mocap thread, the hand-over of the GIL, the loop's wake-up, the
    pose's fusion), plus the wait for the pose when none falls on the instant; for a
    watchdog tick it is at least the margin. :attr:`pose_ticks` and
    :attr:`watchdog_ticks` count both. After the source's clock jumps back, its poses
    complete no period until their stamps reach the schedule: the watchdog ticks.

    Parameters
    ----------
    clock
        The station's clock (the one the session and the mocap read).
    ts
        The control period, s.
    watchdog_fraction
        The watchdog margin in periods, in (0, 1): below a period, so a late pose
        cannot tick a period twice, and above the receive path's jitter.
    """

    lockstep = False

    def __init__(self, clock: Clock, ts: float, watchdog_fraction: float = WATCHDOG_FRACTION):
        if not 0.0 < watchdog_fraction < 1.0:
            raise ValueError(f"watchdog_fraction = {watchdog_fraction!r} is not in (0, 1)")
        self.clock, self.ts = clock, ts
        self.margin_s = watchdog_fraction * ts
        self.deadline_misses = 0
        self.pose_ticks = 0
        self.watchdog_ticks = 0
        self._source = SourceTime()
        self._instant_src: float | None = None  # c_k on the mocap's clock, once anchored
        self._instant: float | None = None  # c_k on the station's clock before that
        self._watchdog = 0.0

    def next_tick(self, session: VehicleSession) -> Tick | None:
        now = self.clock.now()
        if self._instant is None:
            self._instant = now
            self._watchdog = now + self.margin_s
        # past the watchdog, a pose already there is taken first: it may complete a period
        wait = max(0.0, min(self._watchdog - now, REALTIME_POSE_WAIT_S))
        pose = session.next_pose(wait)
        if pose is not None:
            session.fuse(pose)
            now = self.clock.now()
            self._source.observe(pose.t_s, now)
            if self._completes_period(pose.t_s):
                return self._pose_tick(pose.t_s, now)
        else:
            now = self.clock.now()
        if now < self._watchdog:
            return None
        return self._watchdog_tick(now)

    def _completes_period(self, stamp_s: float) -> bool:
        if self._instant_src is None:  # not anchored: the station's schedule
            return self._source.to_station(stamp_s) >= self._instant - STAMP_TOLERANCE_S
        return stamp_s >= self._instant_src - STAMP_TOLERANCE_S

    def _pose_tick(self, stamp_s: float, now: float) -> Tick:
        instant = self._instant_src
        if instant is None:
            instant, skipped = stamp_s, 0  # the anchor
        else:  # a stamp periods ahead: the period it completes (see _missed)
            skipped = math.floor((stamp_s - instant + STAMP_TOLERANCE_S) / self.ts)
            instant += skipped * self.ts
        self.deadline_misses += min(skipped, self._missed(now))
        self.pose_ticks += 1
        late = now - self._source.to_station(instant)
        self._advance(instant, now + self.ts + self.margin_s, now)
        return Tick(now, late)

    def _missed(self, now: float) -> int:
        """Periods whose watchdog deadline passed with no tick, as of ``now``: the bound
        on the periods a pose may skip (frames lost in a stall; a source clock that
        jumps ahead skips without counting)."""
        return 0 if now < self._watchdog else int((now - self._watchdog) // self.ts) + 1

    def _watchdog_tick(self, now: float) -> Tick:
        missed = int((now - self._watchdog) // self.ts)
        self.deadline_misses += missed
        self.watchdog_ticks += 1
        if self._instant_src is None:
            late = now - self._instant
            self._instant += (missed + 1) * self.ts
            self._watchdog += (missed + 1) * self.ts
            return Tick(now, late)
        late = now - self._source.to_station(self._instant_src)
        self._advance(
            self._instant_src + missed * self.ts, self._watchdog + (missed + 1) * self.ts, now
        )
        return Tick(now, late)

    def _advance(self, instant_src: float, latest_s: float, now: float) -> None:
        """From the period of the tick just run (its instant on the mocap's clock) to
        the next, whose watchdog deadline is no later than ``latest_s``.

        That deadline is the next instant mapped to the station's clock plus the margin,
        but never later than ``latest_s``: a period and the margin after a pose tick,
        the old deadline moved on by whole periods after a watchdog tick. So after the
        source's clock jumps back, when the mapping puts instants in the future (once
        the old offsets leave its window), the station's own schedule keeps the loop
        ticking at its rate. Instants that passed already (a tick that ran periods
        late) are skipped and counted as missed, never caught up in a burst.
        """
        instant_src += self.ts
        watchdog = min(self._source.to_station(instant_src) + self.margin_s, latest_s)
        if watchdog <= now:
            behind = int((now - watchdog) // self.ts) + 1
            self.deadline_misses += behind
            instant_src += behind * self.ts
            watchdog += behind * self.ts
        self._instant_src, self._watchdog = instant_src, watchdog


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
        self._stall = FrameStallWatch()
        self._period_starts = True  # the next frame is the first of a control period

    def next_tick(self, session: VehicleSession) -> Tick | None:
        self._stall.waiting()
        pose = session.next_pose(LOCKSTEP_POSE_WAIT_S)
        if pose is None:
            self._stall.check()
            return None
        self._stall.frame()
        if self._period_starts or self.every_frame:
            # What came before the frame is stamped with the old time. The SITL sends a
            # period's MAVLink before the period's frames (rule 3), so one settle at its
            # first frame handles it all; when every frame waits, each frame is a period.
            session.settle_link()
            self._period_starts = False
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
            if session.meets_vehicle:  # the last tick did not answer: this frame ticks
                self._period_starts = True  # and the SITL waits at each frame: settle each
                return Tick(now, 0.0)
            if self.every_frame:
                session.answer_frame(now)
            return None
        after = instants_through(t_us - self._origin_us, self.rate_hz)
        late = 0.0
        if due is not None:  # instants a gap in the frames hid are skipped, as counted
            late = (t_us - due) * 1e-6
            self.deadline_misses += after - self._next - 1
        self._next = after
        self._period_starts = True
        return Tick(now, late)
