"""Flight logs read back: :func:`read_flight_log` turns a flight's directory into a
:class:`FlightLog` (the format is :mod:`groundstation.logs.recorder`'s).

A log cut short by a crash reads too: a torn last row or event line is dropped with a
warning (``FlightLog.warnings``), never an exception.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from groundstation.logs.recorder import (
    BOOL_COLUMNS,
    EVENTS_FILE,
    INT_COLUMNS,
    META_FILE,
    TEXT_COLUMNS,
    TICKS_FILE,
    TLOG_FILE,
    FlightLogError,
)


@dataclass(frozen=True, eq=False)
class FlightLog:
    """A flight log read back by :func:`read_flight_log`.

    Attributes
    ----------
    directory
        The flight's directory.
    ticks
        Column name -> ``(n,)`` array: floats for numbers, ``str`` for ``phase`` and
        ``status``, ``bool`` for ``fallback``, ``sent``, ``refused``, ``int`` for
        ``iterations``.
    events
        The events in file order, each a dict with ``t`` and ``kind``.
    meta
        ``meta.json`` (empty if missing).
    warnings
        What was wrong but readable: a dropped truncated line, a missing ``meta.json``,
        an unclosed log.
    """

    directory: Path
    ticks: dict[str, NDArray[Any]]
    events: list[dict[str, Any]]
    meta: dict[str, Any]
    warnings: tuple[str, ...] = field(default=())

    @property
    def n_ticks(self) -> int:
        """Rows in ``ticks.csv``."""
        return len(self.ticks["t"]) if "t" in self.ticks else 0

    @property
    def tlog_path(self) -> Path | None:
        """The ``.tlog`` of the flight, or None if the link wrote none."""
        path = self.directory / TLOG_FILE
        return path if path.exists() else None

    def __getitem__(self, column: str) -> NDArray[Any]:
        return self.ticks[column]


def read_flight_log(path: str | Path) -> FlightLog:
    """Read a flight log: its directory, or its ``ticks.csv``.

    A last line cut short by a crash (no newline, or fewer cells than the header) is
    dropped and reported in :attr:`FlightLog.warnings`; so is an unreadable last line of
    ``events.jsonl``.

    Raises
    ------
    FlightLogError
        No such log, or a file that is not a flight log (the message names it).
    """
    path = Path(path)
    directory = path.parent if path.name == TICKS_FILE else path
    ticks_path = directory / TICKS_FILE
    if not ticks_path.is_file():
        raise FlightLogError(f"{path}: not a flight log (no {TICKS_FILE})")
    warnings: list[str] = []
    try:
        text = ticks_path.read_text()
        meta = _read_meta(directory, warnings)
        events = _read_events(directory, warnings)
    except (OSError, UnicodeDecodeError) as exc:
        raise FlightLogError(f"{path}: cannot read the flight log: {exc}") from exc
    return FlightLog(
        directory, _parse_ticks(ticks_path, text, warnings), events, meta, tuple(warnings)
    )


def _parse_ticks(path: Path, text: str, warnings: list[str]) -> dict[str, NDArray[Any]]:
    lines = text.split("\n")
    complete = text.endswith("\n")
    if not complete and lines[-1]:
        warnings.append(f"{path}: dropped a truncated last line {lines[-1][:40]!r}")
    lines = lines[:-1]  # after the last newline: empty or truncated
    rows = list(csv.reader(io.StringIO("\n".join(lines))))
    if not rows:
        raise FlightLogError(f"{path}: empty file, no header")
    header = rows[0]
    if "t" not in header:
        raise FlightLogError(f"{path}: header {header[:5]!r}... has no column 't'")
    body = rows[1:]
    if body and len(body[-1]) != len(header):
        warnings.append(f"{path}: dropped a truncated last line ({len(body[-1])} cells)")
        body = body[:-1]
    for number, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise FlightLogError(f"{path}:{number}: {len(row)} cells, the header has {len(header)}")
    columns = list(zip(*body, strict=True)) if body else [() for _ in header]
    out: dict[str, NDArray[Any]] = {}
    for number, (name, cells) in enumerate(zip(header, columns, strict=True)):
        try:
            if name in TEXT_COLUMNS:
                out[name] = np.array(cells, dtype=str)
            elif name in BOOL_COLUMNS:
                out[name] = np.array([int(c) for c in cells], dtype=int).astype(bool)
            elif name in INT_COLUMNS:
                out[name] = np.array([int(c) for c in cells], dtype=int)
            else:
                out[name] = np.array([float(c) for c in cells], dtype=float)
        except ValueError as exc:
            raise FlightLogError(f"{path}: column {number + 1} {name!r}: {exc}") from exc
    return out


def _read_meta(directory: Path, warnings: list[str]) -> dict[str, Any]:
    path = directory / META_FILE
    if not path.exists():
        warnings.append(f"{path}: missing")
        return {}
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise FlightLogError(f"{path}: not JSON: {exc}") from exc
    if not isinstance(meta, dict):
        raise FlightLogError(f"{path}: not a JSON object")
    if "log_failure" in meta:  # the recorder ended on a failed write
        warnings.append(f"{directory}: the log ends early: {meta['log_failure']}")
    elif "closed" not in meta:
        warnings.append(f"{directory}: the log was not closed (the station stopped early)")
    return meta


def _read_events(directory: Path, warnings: list[str]) -> list[dict[str, Any]]:
    path = directory / EVENTS_FILE
    if not path.exists():
        return []
    lines = path.read_text().split("\n")
    events = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            event = json.loads(line)
        except json.JSONDecodeError as exc:
            if number >= len(lines) - 1:  # the last line, cut short by a crash
                warnings.append(f"{path}: dropped a truncated last line")
                break
            raise FlightLogError(f"{path}:{number}: not JSON: {exc}") from exc
        events.append(event)
    return events


__all__ = ["FlightLog", "read_flight_log"]
