"""The fleet's flight scripts: each vehicle's :class:`~groundstation.flight.scripts.AutoFlight`,
its start staggered by its place in the fleet, its tracking started with the others'.

Vehicle ``k`` (0, 1, ... in the fleet file's order) sends its first command
``k * [fleet].takeoff_stagger_s`` after the fleet's first tick, so the vehicles arm and
take off one after another, never two climbing side by side at once. A formation flies
one reference time: a vehicle's ``track`` is held back (:class:`TrackGate`) until every
vehicle still flying its script is hovering and ready to track, and then all start in the
same tick; had each started on its own, a staggered start would put the vehicles at
different points of the shared reference (Ref. 3's circle, flown 1 s apart, brings
members 1.2 m apart within 0.2 m of each other). With the same reference the landings
then come together, each straight down in its own column.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from groundstation.config.fleet_file import FleetVehicle
from groundstation.flight.scripts import AutoFlight
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.flight.supervisor import Command, Phase


@dataclass
class TrackGate:
    """Every member's ``track`` at once: released when each member not withdrawn (its
    flight ended, or the fleet flies it) has asked for it."""

    members: set[str]
    _ready: set[str] = field(default_factory=set)
    _withdrawn: set[str] = field(default_factory=set)
    _opened_s: float | None = None

    def ask(self, name: str) -> None:
        """``name`` wants to track."""
        self._ready.add(name)

    def withdraw(self, name: str) -> None:
        """``name`` will not ask: the others do not wait for it."""
        self._withdrawn.add(name)

    def due(self, t_s: float) -> bool:
        """Whether the members may send their ``track`` at ``t_s``: on the first tick
        after the one at which every member still waited for had asked, so that all
        send it in the same tick whatever their order in it."""
        waiting = self.members - self._withdrawn
        if self._opened_s is None and waiting and waiting <= self._ready:
            self._opened_s = t_s
        return self._opened_s is not None and t_s > self._opened_s


@dataclass
class FleetScript:
    """``script`` from ``delay_s`` after the first snapshot it sees, its ``track``
    through ``gate``."""

    name: str
    script: AutoFlight
    delay_s: float
    gate: TrackGate | None = None
    _first_s: float | None = None
    _track_pending: bool = False

    def __call__(self, snap: Snapshot) -> Command | Outcome | None:
        if self._first_s is None:
            self._first_s = snap.t_s
        if snap.t_s - self._first_s < self.delay_s:
            return None
        verdict = self.script(snap)
        if verdict is Command.TRACK:
            if self.gate is None:
                return verdict
            self.gate.ask(self.name)
            self._track_pending = True
        elif verdict is not None:  # an outcome, or another command: the wait is over
            self._cancel()
            return verdict
        if self._track_pending:
            if snap.phase is not Phase.HOVER:  # a failsafe or the fleet took it
                self._cancel()
            elif self.gate is not None and self.gate.due(snap.t_s):
                self._track_pending = False
                return Command.TRACK
        return None

    def _cancel(self) -> None:
        if self._track_pending:
            self._track_pending = False
            self.withdraw()

    def withdraw(self) -> None:
        """Its flight is over or the fleet flies it: no one waits for its ``track``."""
        if self.gate is not None:
            self.gate.withdraw(self.name)

    def abort(self, reason: str) -> None:
        """Land now and end the run (Ctrl-C)."""
        self._track_pending = False
        self.script.abort(reason)


def auto_flights(vehicles: list[FleetVehicle]) -> dict[str, FleetScript]:
    """The headless scripts of ``gs run --fleet``, by vehicle name, in fleet order."""
    gate = TrackGate({v.name for v in vehicles})
    return {
        v.name: FleetScript(
            v.name,
            AutoFlight(hover_s=v.config.flight.hover_s),
            k * v.config.fleet.takeoff_stagger_s,
            gate,
        )
        for k, v in enumerate(vehicles)
    }
