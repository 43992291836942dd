"""Fly a fleet file against the fleet SITL in lockstep, in this process (the fleet tests).

:func:`fly_fleet` opens the fleet (:func:`groundstation.fleet.session.open_fleet`, which
starts ``python -m sitl --vehicles N --lockstep`` and stops it on the way out), flies
every vehicle's headless script and returns what the tests look at: the fleet's
outcome, its directory, every vehicle's log, the fleet's events and the SITL's own
report (collisions, minimum separation).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from groundstation.config.fleet_file import FleetFile, load_fleet
from groundstation.fleet.log import read_fleet_events
from groundstation.fleet.runtime import FleetRuntime
from groundstation.fleet.scripts import auto_flights
from groundstation.fleet.session import open_fleet
from groundstation.flight.session import SitlRequest
from groundstation.flight.snapshot import Outcome
from groundstation.logs.reader import FlightLog, read_flight_log

WALL_LIMIT_S = 240.0

Observer = Callable[[FleetRuntime, float], Outcome | None]


@dataclass
class FleetRun:
    """What a fleet flight left."""

    outcome: Outcome
    directory: Path
    logs: dict[str, FlightLog]
    events: list[dict]
    sitl_report: dict
    outcomes: dict[str, Outcome]

    def kinds(self, kind: str) -> list[dict]:
        """The fleet's events of one kind."""
        return [e for e in self.events if e["kind"] == kind]

    def phases(self, name: str) -> list[str]:
        """The phases vehicle ``name``'s supervisor entered, in order."""
        return [e["phase_to"] for e in self.logs[name].events if e["kind"] == "supervisor"]


def write_fleet(directory: Path, text: str) -> FleetFile:
    """A fleet file whose log directory is ``directory / "flights"``."""
    path = directory / "fleet.toml"
    path.write_text(f'[log]\ndir = "{directory / "flights"}"\n{text}')
    return load_fleet(path)


def fly_fleet(
    fleet: FleetFile,
    sitl_options: tuple[str, ...] = (),
    observer: Observer | None = None,
    seed: int = 0,
) -> FleetRun:
    """Fly ``fleet`` headless on the fleet SITL in lockstep (module docstring)."""
    scripts = auto_flights(list(fleet.vehicles))
    deadline = time.monotonic() + WALL_LIMIT_S

    def observe(runtime: FleetRuntime, now: float) -> Outcome | None:
        if time.monotonic() > deadline:
            return Outcome(False, "test: no end in time")
        return observer(runtime, now) if observer is not None else None

    request = SitlRequest(seed=seed, lockstep=True, extra_options=sitl_options)
    with open_fleet(fleet, lambda v, _k: scripts[v.name], request) as flight:
        outcome = flight.runtime.run(observe)
        outcomes = {m.name: m.outcome for m in flight.runtime.members}
        directory = flight.log.directory
    assert flight.sitl_report is not None, "the fleet SITL printed no report"
    logs = {name: read_flight_log(directory / name) for name in fleet.names}
    return FleetRun(
        outcome, directory, logs, read_fleet_events(directory), flight.sitl_report, outcomes
    )
