"""A fleet flight's directory: one flight log per vehicle and the fleet's own events.

::

    flights/fleet-YYYYmmdd-HHMMSS[-N]/
        fleet.json      the fleet: its vehicles in order, [fleet], the SITL's endpoints
        events.jsonl    the fleet's events (separation, pauses, failsafes, e-stop, outcomes)
        v1/             vehicle v1's flight log (groundstation.logs.recorder), as for one
        v2/ ...

Each vehicle's directory is an ordinary flight log, so ``gs report DIR/v1`` reads it
alone; ``gs report DIR`` reads them all (:mod:`groundstation.fleet.report`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path
from typing import IO, Any

from groundstation.logs.recorder import FlightLogError, jsonable, make_new_directory

FLEET_FILE = "fleet.json"
EVENTS_FILE = "events.jsonl"


class FleetLog:
    """The fleet's directory and its events file; use as a context manager.

    A failed write (a full disk) ends ``events.jsonl`` there, never the fleet's loop (the
    vehicles must stay under control; each one's own flight log has the same rule and
    its supervisor the failsafe): :attr:`failure` says why, the events after it are
    counted in :attr:`lost`, and :meth:`close` raises so the caller reports it.
    """

    def __init__(self, directory: Path, events: IO[str]) -> None:
        self.directory = directory
        self._events = events
        self.failure: str | None = None
        """Why ``events.jsonl`` ended early (the failed write), or None."""
        self.lost = 0
        """Events not written because the file had ended."""

    @classmethod
    def open(
        cls, log_dir: str | Path, meta: Mapping[str, Any], now: datetime | None = None
    ) -> FleetLog:
        """Create ``log_dir/fleet-YYYYmmdd-HHMMSS[-N]/`` with ``fleet.json`` (``meta``)."""
        now = datetime.now().astimezone() if now is None else now
        base = Path(log_dir) / f"fleet-{now:%Y%m%d-%H%M%S}"
        try:
            directory = make_new_directory(base, "fleet flights")
            full = {"format": "fbmpc-fleet-log/1", "created": now.isoformat(), **dict(meta)}
            (directory / FLEET_FILE).write_text(json.dumps(jsonable(full), indent=2) + "\n")
            return cls(directory, open(directory / EVENTS_FILE, "w"))
        except OSError as exc:
            raise FlightLogError(f"cannot create a fleet log under {log_dir!s}: {exc}") from exc

    def __enter__(self) -> FleetLog:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def event(self, t: float, kind: str, **fields: Any) -> None:
        """Append ``{"t": t, "kind": kind, **fields}`` to ``events.jsonl``, written at once."""
        if self._events.closed:
            raise FlightLogError(f"{self.directory}: the fleet log is closed")
        if self.failure is not None:
            self.lost += 1
            return
        line = json.dumps(jsonable({"t": float(t), "kind": kind, **fields})) + "\n"
        try:
            self._events.write(line)
            self._events.flush()
        except OSError as exc:
            self.failure = f"writing {self.directory / EVENTS_FILE} failed: {exc}"

    def close(self) -> None:
        """Close the events file (idempotent).

        Raises
        ------
        FlightLogError
            A write failed (:attr:`failure`): the file ends there.
        """
        if self._events.closed:
            return
        try:
            self._events.close()
        except OSError as exc:  # what its buffer still held
            self.failure = self.failure or f"writing {self.directory / EVENTS_FILE} failed: {exc}"
        if self.failure is not None:
            lost = f" ({self.lost} events after it dropped)" if self.lost else ""
            raise FlightLogError(f"{self.failure}; the fleet's events end there{lost}")


def is_fleet_directory(path: str | Path) -> bool:
    """Whether ``path`` is a fleet flight's directory (it has ``fleet.json``)."""
    return (Path(path) / FLEET_FILE).is_file()


def read_fleet_meta(directory: str | Path) -> dict[str, Any]:
    """``fleet.json`` of a fleet directory; :class:`FlightLogError` names what is wrong."""
    path = Path(directory) / FLEET_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise FlightLogError(f"{path}: cannot read the fleet's description: {exc}") from exc


def read_fleet_events(directory: str | Path) -> list[dict[str, Any]]:
    """The fleet's events in file order (an unreadable last line, cut by a crash, dropped)."""
    path = Path(directory) / EVENTS_FILE
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise FlightLogError(f"{path}: cannot read the fleet's events: {exc}") from exc
    events = []
    for k, line in enumerate(lines):
        try:
            events.append(json.loads(line))
        except json.JSONDecodeError:
            if k != len(lines) - 1:
                raise FlightLogError(f"{path}: line {k + 1} is not JSON") from None
    return events
