"""The flight scripts of ``gs run``: the operator's commands in order, or none at all.

:class:`AutoFlight` (the default) flies the whole sequence headless; :class:`ManualFlight`
(``gs run --manual``, what ``gs tui`` starts) sends nothing and only ends the run when the
operator's flight is over.

:class:`AutoFlight` sends the same commands as the operator UI (through
:meth:`Runtime.submit`), one at a time, each when the flight is ready for it::

    idle -> arm -> take off -> hover (hover_s) -> track -> (reference done) stop ->
    hover (hover_s) -> land -> landed: completed

It ends the run with an :class:`~groundstation.flight.runtime.Outcome`: completed when the
vehicle is down and disarmed after tracking the whole reference with no failsafe; not
completed (with the reason) on a kill, a failsafe landing, a refused command or a phase
that does not progress within its time limit. A command refused in the air (tracking
refused while the flight log is broken) lands the vehicle first.
:meth:`AutoFlight.abort` (Ctrl-C) lands first and then ends the run.

A failsafe that stopped the tracking (the link lost, the flight log failed) leaves the
vehicle hovering under the station, and the supervisor resumes only when told. A
headless run does not tell it: once the vehicle is known to be still flown by the
station (a heartbeat newer than the stop, mode ``OFFBOARD``: after a link loss, once
the link is back) it lands it with its own landing and ends, not completed, with the
reason. A vehicle that took over itself meanwhile is left to its own failsafe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.flight.supervisor import AIRBORNE, Command, Event, Phase
from links.modes import FlightMode, LandedState


@dataclass
class AutoFlight:
    """The script; call it once per tick with the runtime's snapshot."""

    hover_s: float = 2.0
    connect_timeout_s: float = 15.0
    phase_timeout_s: float = 30.0
    tracked: bool = False
    aborted: str | None = None
    _phase: Phase | None = None
    _since: float = 0.0
    _asked: set[tuple[Phase, Command]] = field(default_factory=set)
    _failsafe: str | None = None
    _stopped: tuple[float, str] | None = None
    _stops: list[str] = field(default_factory=list)
    _seen: set[Event] = field(default_factory=set)

    def abort(self, reason: str) -> None:
        """Land now and end the run (Ctrl-C, SIGTERM)."""
        self.aborted = reason

    def _observe(self, snap: Snapshot) -> Phase | None:
        """Note the phase (and since when) and the first vehicle failsafe's reason;
        returns the phase before this snapshot."""
        previous = self._phase
        if snap.phase is not previous:
            self._phase, self._since = snap.phase, snap.t_s
        if snap.vehicle_in_control and self._failsafe is None:
            self._failsafe = next(
                (e.reason for e in reversed(snap.events) if e.warning), "vehicle failsafe"
            )
        for e in snap.events:  # the recent events: each is seen on several ticks
            stopped = e.phase_from is Phase.TRACKING and e.phase_to is Phase.HOVER
            downed = e.phase_to is Phase.LANDED and e.phase_from in AIRBORNE
            if e.warning and (stopped or downed) and e not in self._seen:
                self._seen.add(e)
                self._stops.append(e.reason)
                if self._stopped is None:
                    self._stopped = (e.time_s, e.reason)
        return previous

    def _station_flies_again(self, snap: Snapshot) -> bool:
        """After a failsafe stopped the tracking: the vehicle is still flown by the
        station (a heartbeat newer than the stop says ``OFFBOARD``)."""
        tel = snap.telemetry
        if self._stopped is None or snap.vehicle_in_control or not tel.connected:
            return False
        fresh = tel.heartbeat_age_s is not None and (
            snap.t_s - tel.heartbeat_age_s > self._stopped[0]
        )
        return fresh and tel.mode is FlightMode.OFFBOARD

    def _wind_down(self, phase: Phase, ended: str) -> Command | Outcome | None:
        """After :meth:`abort`: end before take-off, disarm when armed, else land."""
        if phase in (Phase.DISCONNECTED, Phase.IDLE):
            return Outcome(False, f"{ended} before take-off: {self.aborted}")
        if phase is Phase.ARMED:
            return self._once(phase, Command.DISARM)
        if phase in AIRBORNE and phase is not Phase.LANDING:
            return self._once(phase, Command.LAND)
        return None

    def __call__(self, snap: Snapshot) -> Command | Outcome | None:
        previous = self._observe(snap)
        adopted = snap.phase in AIRBORNE or snap.phase is Phase.LANDED
        if previous in (None, Phase.DISCONNECTED) and snap.phase is not previous and adopted:
            # an armed vehicle adopted on connecting (a restarted station): a headless
            # run does not fly a reference from wherever it is; it lands it
            self.abort(f"the vehicle was armed ({snap.phase.value}) when the station came")
        in_phase = snap.t_s - self._since
        phase = snap.phase
        if phase is Phase.KILLED:
            return Outcome(False, "killed")
        if phase is Phase.LANDED and not snap.telemetry.armed:
            if self.aborted:
                return Outcome(False, f"landed after abort: {self.aborted}")
            if self._failsafe:
                return Outcome(False, f"failsafe landing: {self._failsafe}")
            if self._stops:
                return Outcome(False, f"ended by a failsafe: {'; '.join(self._stops)}")
            if not self.tracked:
                return Outcome(False, "landed before tracking the reference")
            return Outcome(True, "flight completed")
        stopped = self._stopped
        if (
            stopped
            and not self.aborted
            and phase is Phase.HOVER
            and self._station_flies_again(snap)
        ):
            self.abort(f"{stopped[1]}; still flown by the station: landing")
        command: Command | None = None  # the next command of the sequence, if any
        if self.aborted:
            step = self._wind_down(phase, "aborted")
            if step is not None:
                return step
        elif phase is Phase.DISCONNECTED and snap.t_s - self._since > self.connect_timeout_s:
            return Outcome(False, f"no vehicle heartbeat within {self.connect_timeout_s} s")
        elif phase is Phase.IDLE and not self.tracked:
            if snap.pose_age_s is not None:
                command = self._once(phase, Command.ARM)
        elif phase is Phase.ARMED and snap.telemetry.armed:
            command = self._once(phase, Command.TAKEOFF)
        elif phase is Phase.HOVER and in_phase >= self.hover_s:
            command = self._once(phase, Command.LAND if self.tracked else Command.TRACK)
        elif phase is Phase.TRACKING and snap.segment_finished:
            self.tracked = True
            command = self._once(phase, Command.STOP)
        if command is not None:
            return command
        # A command already asked in this phase falls through to the phase's time limit:
        # a flight stuck there (e.g. offboard refused, then the vehicle disarmed itself)
        # ends with the reason instead of waiting for ever.
        if snap.script_reply is not None and not snap.script_reply[1]:
            command, _, reason = snap.script_reply  # only our own commands' answers
            refused = f"{command.value} refused: {reason}"
            if phase in AIRBORNE and phase is not Phase.LANDING and not self.aborted:
                # a run never ends with the vehicle in the air (a Crazyflie's watchdog
                # would stop its motors): land it, then end with the reason
                self.abort(refused)
                return self._once(phase, Command.LAND)
            if not (self.aborted and phase in AIRBORNE):
                return Outcome(False, refused)
        limit = math.inf if phase is Phase.TRACKING else self.phase_timeout_s
        if phase is not Phase.DISCONNECTED and in_phase > limit:
            if phase in AIRBORNE and phase is not Phase.LANDING:
                self.abort(f"phase {phase.value} did not progress in {limit:.0f} s")
                return self._once(phase, Command.LAND)
            return Outcome(False, f"phase {phase.value} did not progress in {limit:.0f} s")
        return None

    def _once(self, phase: Phase, command: Command) -> Command | None:
        """Each command once per visit of a phase (the supervisor answers it)."""
        key = (phase, command)
        if key in self._asked:
            return None
        self._asked.add(key)
        return command


class ManualFlight(AutoFlight):
    """``--manual``: no commands of its own; ends the run when the operator's flight is over.

    Over once the vehicle is down and disarmed after flying (completed unless a failsafe
    landed it or the run was aborted), or killed and on the floor disarmed (or
    ``KILL_SETTLE_S`` after the kill); :meth:`abort` (Ctrl-C, SIGTERM) lands first, as
    for :class:`AutoFlight`.
    """

    KILL_SETTLE_S = 10.0

    def __call__(self, snap: Snapshot) -> Command | Outcome | None:
        phase, tel = snap.phase, snap.telemetry
        self._observe(snap)
        self.tracked = self.tracked or phase in AIRBORNE
        if phase is Phase.KILLED:
            down = not tel.armed and tel.landed_state is LandedState.ON_GROUND
            if down or snap.t_s - self._since > self.KILL_SETTLE_S:
                return Outcome(False, "killed")
        elif phase is Phase.LANDED and not tel.armed and (self.tracked or self.aborted):
            why = self.aborted or (self._failsafe and f"failsafe: {self._failsafe}")
            return Outcome(not why, f"landed and disarmed{f' after {why}' if why else ''}")
        elif self.aborted:
            return self._wind_down(phase, "quit")
        return None
