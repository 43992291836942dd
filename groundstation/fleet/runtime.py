"""The fleet's loop: every vehicle session ticked in turn on one thread, one clock.

Per fleet tick: the pacer (:mod:`groundstation.fleet.pacing`) says when; each live
session ticks (its own supervisor, MPC step, setpoint, record) in the fleet file's
order; the fleet supervisor (:mod:`groundstation.fleet.supervisor`) sees them all and
answers with commands (handed to the sessions, taken on their next tick, which is the
fleet's next tick) and the references to pause; an e-stop is decided before the sessions
tick, so every vehicle is killed in the first tick after it was asked. Each vehicle's
flight script runs unless the fleet flies that vehicle now.

Why one thread and not a pool: the ticks run in the fleet file's order in every tick,
so a lockstep flight repeats with its events in one order, and a session's work is
mostly Python under the GIL. Under heavy foreign load on 2 cores (load 9 to 13),
``benchmarks/fleet.py`` measured a thread pool missing fewer deadlines than the
sequence in most paired runs (the links' ``sendto`` and the recorders' writes overlap),
but not in all; :meth:`FleetRuntime.tick_members` is the one place to change if a quiet
machine confirms it.

A vehicle's failure is contained: an exception in its tick stops its session, is
recorded in the fleet's events, asks the vehicle to land itself (its own LAND mode, off
the loop's thread) and counts as that vehicle's failsafe for the fleet supervisor; in
lockstep its frames are still answered (level hover thrust, which a vehicle in LAND
ignores) so the world keeps moving for the others.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from groundstation.fleet.log import FleetLog
from groundstation.fleet.separation import planned_positions
from groundstation.fleet.supervisor import FleetDecision, FleetSupervisor, VehicleView
from groundstation.flight.pacing import LoopStalled
from groundstation.flight.runtime import setup_frozen
from groundstation.flight.scripts import ManualFlight
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.flight.supervisor import Command, Phase
from groundstation.flight.vehicle_session import VehicleSession
from links.modes import LandedState
from links.vehicle import LinkError, echo_time_boot_ms

Script = Callable[[Snapshot], Command | Outcome | None]
"""A vehicle's flight script, as for one vehicle (:mod:`groundstation.flight.runtime`)."""

FleetObserver = Callable[["FleetRuntime", float], Outcome | None]
"""Called after every fleet tick with the tick's time; an :class:`Outcome` ends the run."""


@dataclass
class Member:
    """One vehicle of the running fleet."""

    name: str
    session: VehicleSession
    script: Script
    outcome: Outcome | None = None
    failed: str | None = None
    """Why its session stopped (an exception in its tick), or ``None``."""
    last: Snapshot | None = None
    killed_s: float | None = None
    """When the fleet's first snapshot of it killed was (its outcome waits till it is down)."""
    failsafe: str | None = None
    """The first failsafe its snapshots showed (or its session's failure)."""
    _seen_events: set = field(default_factory=set)

    @property
    def live(self) -> bool:
        """Whether its session still ticks."""
        return self.failed is None


class FleetRuntime:
    """Ticks the fleet's sessions until every vehicle's flight has ended (module docstring).

    Parameters
    ----------
    members
        The vehicles, in priority order (the fleet file's).
    pacer
        The fleet pacer; every session's ``pacer`` is this one.
    supervisor
        The fleet supervisor.
    log
        The fleet's events log (or ``None``).
    """

    def __init__(
        self,
        members: list[Member],
        pacer,
        supervisor: FleetSupervisor,
        log: FleetLog | None = None,
    ) -> None:
        self.members = members
        self.pacer = pacer
        self.supervisor = supervisor
        self.log = log
        self.ticks = 0
        self.min_distance_m = float("inf")
        self.last_decision: FleetDecision | None = None
        self._estop_lock = threading.Lock()

    def estop(self, reason: str = "operator") -> None:
        """Kill every vehicle on the next tick (thread-safe)."""
        with self._estop_lock:
            self.supervisor.estop(reason)

    def run(self, observer: FleetObserver | None = None) -> Outcome:
        """Fly until every member has an outcome (or the loop stalls, or ``observer``
        ends it); returns the fleet's outcome: completed when every vehicle's is. The
        set-up's objects are frozen out of the garbage collector's walks meanwhile
        (:func:`~groundstation.flight.runtime.setup_frozen`)."""
        with setup_frozen():
            return self._loop(observer)

    def _loop(self, observer: FleetObserver | None) -> Outcome:
        while not all(m.outcome is not None for m in self.members):
            live = [m for m in self.members if m.live]
            idle = [self._idle_answer(m) for m in self.members if not m.live]
            try:
                tick = self.pacer.next_tick([m.session for m in live], idle)
            except LoopStalled as exc:
                return self._end(Outcome(False, str(exc)))
            if tick is None:
                continue
            self.ticks += 1
            if self.supervisor.estop_pending(len(self.members)):
                self._supervise(tick.now_s)  # its kills taken in this very tick
            self.tick_members(live, tick.now_s, tick.late_s)
            decision = self._supervise(tick.now_s)
            for m in self.members:
                if m.outcome is None:
                    self._script(m, decision)
            if observer is not None:
                verdict = observer(self, tick.now_s)
                if verdict is not None:
                    return self._end(verdict)
        failed = [f"{m.name}: {m.outcome.reason}" for m in self.members if not m.outcome.completed]
        return self._end(Outcome(not failed, "; ".join(failed) or "every vehicle completed"))

    # --- one tick ----------------------------------------------------------------------

    def tick_members(self, live: list[Member], now: float, late: float) -> None:
        """Tick every live member in priority order, on this thread (module docstring;
        ``benchmarks/fleet.py`` overrides it to compare with threads). Each is told its
        own lateness: the ones before it in the tick made it later (in real time)."""
        deadline = now - late
        for m in live:
            self._tick(m, now, max(late, self.pacer.clock.now() - deadline))

    def _tick(self, m: Member, now: float, late: float) -> None:
        try:
            m.last = m.session.tick(now, late)
        except Exception as exc:  # contained: the others fly on (module docstring)
            self._fail(m, now, f"{type(exc).__name__}: {exc}", traceback.format_exc())
            return
        if m.session.stop_reason is not None and m.failed is None:
            self._fail(m, now, m.session.stop_reason, "")
            return
        if m.failsafe is None:
            m.failsafe = _failsafe_of(m.last)

    def _fail(self, m: Member, now: float, reason: str, trace: str) -> None:
        m.failed = reason
        m.failsafe = m.failsafe or f"session failed: {reason}"
        m.outcome = Outcome(False, f"session failed: {reason}")
        self._event(now, "session_failed", (m.name,), reason, trace=trace)
        link = m.session.link
        threading.Thread(target=_land_quietly, args=(link,), daemon=True).start()

    def _idle_answer(self, m: Member):
        limits = m.session.limits

        def answer(now: float) -> None:
            try:
                m.session.link.send_setpoint(limits.g, 0.0, 0.0, 0.0, echo_time_boot_ms(now))
            except (LinkError, OSError):
                pass  # its link is gone too: the SITL's lockstep timeout releases it

        return answer

    def _supervise(self, now: float) -> FleetDecision:
        views = [self._view(m) for m in self.members]
        decision = self.supervisor.update(now, views)
        self.last_decision = decision
        self.min_distance_m = min(self.min_distance_m, decision.min_distance_m)
        for e in decision.events:
            self._event(e.t_s, e.kind, e.vehicles, e.reason, distance_m=e.distance_m)
        by_name = {m.name: m for m in self.members}
        for name, command in decision.commands.items():
            m = by_name[name]
            if m.live:
                m.session.submit(command)
        for name in decision.paused:
            by_name[name].session.delay_reference(self.pacer.ts)
        return decision

    def _view(self, m: Member) -> VehicleView:
        snap = m.last
        if snap is None:
            return VehicleView(m.name, Phase.DISCONNECTED, failsafe=m.failsafe)
        est = snap.estimate
        position = plan = None
        if est is not None and est.initialised:
            position = np.asarray(est.position, dtype=float)
            plan = planned_positions(est.position, est.velocity, snap.last_result, self.pacer.ts)
        phase = snap.phase if m.live else _failed_phase(m)
        return VehicleView(m.name, phase, position, plan, m.failsafe)

    def _script(self, m: Member, decision: FleetDecision) -> None:
        snap = m.last
        if snap is None:
            return
        if m.name in decision.overridden or not m.live:
            _withdraw(m.script)
        if m.name in decision.overridden:
            # The fleet flies it: it ends when down and disarmed, killed or not (a
            # killed one once its vehicle says so, as one vehicle's, or KILL_SETTLE_S on).
            reason = self.supervisor.override_reason(m.name) or "fleet"
            if snap.phase is Phase.KILLED:
                m.killed_s = snap.t_s if m.killed_s is None else m.killed_s
                tel = snap.telemetry
                down = not tel.armed and tel.landed_state is LandedState.ON_GROUND
                if down or snap.t_s - m.killed_s > ManualFlight.KILL_SETTLE_S:
                    m.outcome = Outcome(False, f"killed: {reason}")
            elif snap.phase is Phase.LANDED and not snap.telemetry.armed:
                m.outcome = Outcome(False, f"landed by the fleet: {reason}")
            return
        if not m.live:
            return
        verdict = m.script(snap)
        if isinstance(verdict, Outcome):
            m.outcome = verdict
            _withdraw(m.script)
            self._event(snap.t_s, "outcome", (m.name,), verdict.reason, completed=verdict.completed)
        elif isinstance(verdict, Command):
            m.session.submit_script(verdict)

    def _event(self, t: float, kind: str, vehicles, reason: str, **fields) -> None:
        if self.log is not None:
            self.log.event(t, kind, vehicles=list(vehicles), reason=reason, **fields)

    def _end(self, outcome: Outcome) -> Outcome:
        now = self.pacer.clock.now()
        for m in self.members:
            if m.outcome is None:
                m.outcome = Outcome(False, f"the fleet's run ended: {outcome.reason}")
        self._event(
            now,
            "fleet_outcome",
            [m.name for m in self.members],
            outcome.reason,
            completed=outcome.completed,
            min_distance_m=self.min_distance_m,
            ticks=self.ticks,
        )
        return outcome


def _failsafe_of(snap: Snapshot) -> str | None:
    """The reason of a failsafe in ``snap``: a warning transition out of the flown
    phases (a failsafe landing, hover or kill), or the vehicle flying itself."""
    for e in snap.events:
        if e.warning and e.phase_to in (Phase.LANDING, Phase.LANDED, Phase.KILLED):
            return e.reason
    if snap.vehicle_in_control:
        return next((e.reason for e in reversed(snap.events) if e.warning), "vehicle failsafe")
    return None


def _land_quietly(link) -> None:
    try:
        link.land()
    except (LinkError, OSError):
        pass  # the link itself failed: the vehicle's offboard-loss failsafe lands it


def _withdraw(script: Script) -> None:
    """Tell a fleet script (:mod:`groundstation.fleet.scripts`) that the others must
    not wait for it; a plain script has nothing to withdraw."""
    withdraw = getattr(script, "withdraw", None)
    if withdraw is not None:
        withdraw()


def _failed_phase(m: Member) -> Phase:
    """A failed session's vehicle, landing itself: landed once its link, if it still
    hears it, says it is disarmed or on the ground."""
    try:
        tel = m.session.link.telemetry()
    except (LinkError, OSError):
        return Phase.LANDING
    down = tel.connected and (not tel.armed or tel.landed_state is LandedState.ON_GROUND)
    return Phase.LANDED if down else Phase.LANDING
