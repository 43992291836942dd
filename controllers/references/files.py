"""A user's own way-points with times, from a CSV or a TOML file.

The way-points are smoothed the same way as Ref. 1 (:func:`spline_reference`: the
minimum-snap degree-7 B-spline with a hover at both ends). Units are SI: seconds and
metres, in the station's z-up world frame (x forward, y left).

CSV (``.csv``): one way-point per line, four comma-separated numbers ``t, x, y, z``.
Blank lines and lines starting with ``#`` are skipped; the first other line may be the
header ``t,x,y,z`` (any case, spaces allowed)::

    # my figure of eight
    t, x, y, z
    0.0, 0.0, 0.0, 0.5
    4.0, 0.5, 0.3, 0.6

TOML (``.toml``): an array of tables ``[[waypoint]]``, each with ``t`` and
``position = [x, y, z]``::

    [[waypoint]]
    t = 0.0
    position = [0.0, 0.0, 0.5]

Times start at 0 or later and increase strictly; at least 2 way-points. A bad file
raises :class:`WaypointFileError` naming the file, the line and the problem.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from controllers.errors import ParameterError
from controllers.references.spline import SplineReference, spline_reference

MIN_WAYPOINTS = 2
"""Fewest way-points a file may hold."""

_HEADER = ("t", "x", "y", "z")
_TOML_TABLE = re.compile(r"^\s*\[\[\s*waypoint\s*\]\]")


class WaypointFileError(ParameterError):
    """A way-point file that cannot be read; the message names the file and the line.

    Attributes
    ----------
    path
        The file.
    line
        1-based line number of the problem, or ``None`` when it concerns the whole file.
    """

    def __init__(self, path: Path, line: int | None, problem: str) -> None:
        where = f"{path}:{line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {problem}")
        self.path = path
        self.line = line


@dataclass(frozen=True)
class Waypoints:
    """Timed way-points read from a file.

    Attributes
    ----------
    times_s
        ``(n,)`` strictly increasing times (s).
    points_m
        ``(n, 3)`` positions (m).
    """

    times_s: NDArray[np.float64]
    points_m: NDArray[np.float64]


def load_waypoints(path: str | Path) -> Waypoints:
    """Read and check a way-point file (``.csv`` or ``.toml``, chosen by the suffix).

    Raises
    ------
    WaypointFileError
        Unreadable file, unknown suffix, wrong column count, non-numeric or non-finite
        value, negative or non-increasing time, too few points.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise WaypointFileError(path, None, f"cannot read the file: {exc}") from exc
    suffix = path.suffix.lower()
    if suffix == ".csv":
        rows = _parse_csv(path, text)
    elif suffix == ".toml":
        rows = _parse_toml(path, text)
    else:
        raise WaypointFileError(path, None, f"unknown suffix {path.suffix!r}: use .csv or .toml")
    return _check_rows(path, rows)


def waypoint_reference(path: str | Path) -> SplineReference:
    """The reference through a file's way-points, named by the file's stem."""
    path = Path(path)
    waypoints = load_waypoints(path)
    return spline_reference(path.stem, waypoints.times_s, waypoints.points_m)


def _parse_csv(path: Path, text: str) -> list[tuple[int, tuple[float, ...]]]:
    rows: list[tuple[int, tuple[float, ...]]] = []
    seen_data = False
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [field.strip() for field in line.split(",")]
        if not seen_data and tuple(f.lower() for f in fields) == _HEADER:
            seen_data = True
            continue
        seen_data = True
        if len(fields) != 4:
            raise WaypointFileError(
                path, number, f"expected 4 columns t, x, y, z, found {len(fields)}: {line!r}"
            )
        values = []
        for name, field in zip(_HEADER, fields, strict=True):
            try:
                values.append(float(field))
            except ValueError:
                raise WaypointFileError(
                    path, number, f"{name} = {field!r} is not a number"
                ) from None
        rows.append((number, tuple(values)))
    return rows


def _parse_toml(path: Path, text: str) -> list[tuple[int, tuple[float, ...]]]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # Python < 3.14 has no ``lineno`` attribute; the message says "(at line N, ...)".
        line = getattr(exc, "lineno", None)
        if line is None:
            found = re.search(r"at line (\d+)", str(exc))
            line = int(found.group(1)) if found else None
        raise WaypointFileError(path, line, f"not valid TOML: {exc}") from exc
    unknown = set(data) - {"waypoint"}
    if unknown:
        raise WaypointFileError(
            path, None, f"unknown keys {sorted(unknown)}: expected [[waypoint]]"
        )
    tables = data.get("waypoint", [])
    if not isinstance(tables, list):
        raise WaypointFileError(path, None, "'waypoint' must be an array of tables [[waypoint]]")
    lines = [n for n, raw in enumerate(text.splitlines(), start=1) if _TOML_TABLE.match(raw)]
    rows: list[tuple[int, tuple[float, ...]]] = []
    for index, table in enumerate(tables):
        number = lines[index] if index < len(lines) else None
        where = f"waypoint {index + 1}"
        if not isinstance(table, dict):
            raise WaypointFileError(path, number, f"{where} is not a table")
        extra = set(table) - {"t", "position"}
        if extra or "t" not in table or "position" not in table:
            raise WaypointFileError(
                path,
                number,
                f"{where} needs exactly the keys 't' and 'position', has {sorted(table)}",
            )
        position = table["position"]
        if not isinstance(position, list) or len(position) != 3:
            raise WaypointFileError(
                path, number, f"{where}: position = {position!r} must be a list [x, y, z]"
            )
        values = []
        for name, value in zip(_HEADER, [table["t"], *position], strict=True):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise WaypointFileError(
                    path, number, f"{where}: {name} = {value!r} is not a number"
                )
            values.append(float(value))
        rows.append((number if number is not None else 0, tuple(values)))
    return rows


def _check_rows(path: Path, rows: list[tuple[int, tuple[float, ...]]]) -> Waypoints:
    previous: tuple[int, float] | None = None
    for number, values in rows:
        line = number or None
        for name, value in zip(_HEADER, values, strict=True):
            if not math.isfinite(value):
                raise WaypointFileError(path, line, f"{name} = {value!r} is not finite")
        t = values[0]
        if t < 0.0:
            raise WaypointFileError(path, line, f"time t = {t!r} s is negative")
        if previous is not None and t <= previous[1]:
            raise WaypointFileError(
                path,
                line,
                f"time t = {t!r} s does not increase (the way-point before, line "
                f"{previous[0]}, has t = {previous[1]!r} s)",
            )
        previous = (number, t)
    if len(rows) < MIN_WAYPOINTS:
        raise WaypointFileError(
            path, None, f"too few way-points: {len(rows)}, need at least {MIN_WAYPOINTS}"
        )
    table = np.array([values for _, values in rows], dtype=float)
    return Waypoints(times_s=table[:, 0], points_m=table[:, 1:])
