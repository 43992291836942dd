"""The station runtime: the loop that ticks a vehicle session on its pacer's schedule.

One loop, one thread (the link and the mocap adapter receive in their own threads). The
pacer (:mod:`groundstation.flight.pacing`) says when a tick is due, real time or
lockstep; the session (:mod:`groundstation.flight.vehicle_session`) does the tick; the
flight script sees each tick's snapshot and may answer with a command or end the run.
"""

from __future__ import annotations

from collections.abc import Callable

from groundstation.flight.pacing import LoopStalled
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.flight.supervisor import Command
from groundstation.flight.vehicle_session import VehicleSession

Script = Callable[[Snapshot], Command | Outcome | None]
"""A flight script: each tick's snapshot in; a command, the run's end, or nothing out."""


class Runtime:
    """Ticks ``session`` until its script ends the run (or the loop stalls or is stopped)."""

    def __init__(self, session: VehicleSession) -> None:
        self.session = session

    def run(self, script: Script) -> Outcome:
        """Fly until ``script`` returns an :class:`Outcome` (it may also return commands)."""
        session, pacer = self.session, self.session.pacer
        while session.stop_reason is None:
            try:
                tick = pacer.next_tick(session)
            except LoopStalled as exc:
                return Outcome(False, str(exc))
            if tick is None:
                continue
            verdict = script(session.tick(tick.now_s, tick.late_s))
            if isinstance(verdict, Outcome):
                return verdict
            if isinstance(verdict, Command):
                session.submit_script(verdict)
        return Outcome(False, session.stop_reason)
