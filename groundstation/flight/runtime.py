"""The station runtime: the loop that ticks a vehicle session on its pacer's schedule.

One loop, one thread (the link and the mocap adapter receive in their own threads). The
pacer (:mod:`groundstation.flight.pacing`) says when a tick is due, real time or
lockstep; the session (:mod:`groundstation.flight.vehicle_session`) does the tick; the
flight script sees each tick's snapshot and may answer with a command or end the run.

The garbage collector: CPython's collections stop every thread, and a full one walks
every object the flight's set-up made (the dialects, numpy, scipy, the constraint sets,
the controllers: about 0.1 s for a full collection, twenty control periods at 200 Hz).
:func:`setup_frozen` collects once before the first tick and freezes what is left
(``gc.freeze``), so the loop's collections walk only what the flight allocates; the
objects are given back to the collector when the loop ends.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Callable, Iterator

from groundstation.flight.pacing import LoopStalled
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.flight.supervisor import Command
from groundstation.flight.vehicle_session import VehicleSession

Script = Callable[[Snapshot], Command | Outcome | None]
"""A flight script: each tick's snapshot in; a command, the run's end, or nothing out."""


@contextlib.contextmanager
def setup_frozen() -> Iterator[None]:
    """Collect, then freeze the surviving objects out of the collector's walks until the
    block ends (module docstring); nested or side-by-side loops unfreeze at the first end."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


class Runtime:
    """Ticks ``session`` until its script ends the run (or the loop stalls or is stopped)."""

    def __init__(self, session: VehicleSession) -> None:
        self.session = session

    def run(self, script: Script) -> Outcome:
        """Fly until ``script`` returns an :class:`Outcome` (it may also return commands)."""
        with setup_frozen():
            return self._loop(script)

    def _loop(self, script: Script) -> Outcome:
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
