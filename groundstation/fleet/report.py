"""A fleet flight's report: one report per vehicle and the fleet's summary.

The summary's minimum separation is computed from the vehicles' logs alone: the fleet
ticks every vehicle at the same instants of one clock, so rows of equal ``t`` are one
fleet tick; at each, every pair of vehicles that are both airborne (take-off to
landing) has the distance of their mocap positions (``pose_*``; the estimate where a
pose is missing). The per-vehicle RMS is :mod:`groundstation.logs.report`'s, over each
vehicle's tracking phase.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groundstation.fleet.log import read_fleet_events, read_fleet_meta
from groundstation.logs.reader import FlightLog, read_flight_log
from groundstation.logs.report import FlightReport, compute_report, format_report

FLOWN_PHASES = ("takeoff", "hover", "tracking", "landing")


@dataclass(frozen=True)
class FleetSummary:
    """The fleet's numbers over the whole flight.

    Attributes
    ----------
    min_separation_m
        Least distance between two airborne vehicles (m); inf: never two airborne.
    closest
        The two vehicles and the time (s) of that distance, or ``None``.
    rms_m
        Each vehicle's total RMS tracking error (m; NaN: it did not track).
    outcome
        The fleet's outcome event (``completed``, ``reason``), or ``None``.
    sitl
        The fleet SITL's own report (``collisions``, ``min_separation_m``), or ``None``.
    """

    min_separation_m: float
    closest: tuple[str, str, float] | None
    rms_m: dict[str, float]
    outcome: dict | None
    sitl: dict | None = None


@dataclass(frozen=True)
class FleetReport:
    """The reports of every vehicle and the summary."""

    directory: Path
    vehicles: dict[str, FlightReport]
    summary: FleetSummary
    events: list[dict]


def _positions(log: FlightLog) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``t``, ``(n, 3)`` positions (pose, else estimate) and whether airborne."""
    t = np.asarray(log.ticks["t"], dtype=float)
    pose = np.stack([log.ticks[f"pose_{a}"] for a in "xyz"], axis=1).astype(float)
    est = np.stack([log.ticks[f"est_{a}"] for a in "xyz"], axis=1).astype(float)
    p = np.where(np.isfinite(pose), pose, est)
    flying = np.isin(np.asarray(log.ticks["phase"]), FLOWN_PHASES) & np.all(np.isfinite(p), 1)
    return t, p, flying


def min_separation(logs: dict[str, FlightLog]) -> tuple[float, tuple[str, str, float] | None]:
    """The least distance between two airborne vehicles at a common tick (module
    docstring), with the pair and the time."""
    tracks = {name: _positions(log) for name, log in logs.items()}
    names = list(tracks)
    best, where = math.inf, None
    for i, a in enumerate(names):
        ta, pa, fa = tracks[a]
        for b in names[i + 1 :]:
            tb, pb, fb = tracks[b]
            common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
            both = fa[ia] & fb[ib]
            if not np.any(both):
                continue
            d = np.linalg.norm(pa[ia][both] - pb[ib][both], axis=1)
            k = int(np.argmin(d))
            if d[k] < best:
                best, where = float(d[k]), (a, b, float(common[both][k]))
    return best, where


def compute_fleet_report(directory: str | Path) -> FleetReport:
    """Read a fleet directory (:mod:`groundstation.fleet.log`) and report it."""
    directory = Path(directory)
    meta = read_fleet_meta(directory)
    names = [v["name"] for v in meta["vehicles"]]
    logs = {name: read_flight_log(directory / name) for name in names}
    reports = {name: compute_report(log) for name, log in logs.items()}
    events = read_fleet_events(directory)
    best, where = min_separation(logs)
    rms = {
        name: (r.tracking.rms_total_m if r.tracking is not None else math.nan)
        for name, r in reports.items()
    }
    outcome = next((e for e in reversed(events) if e["kind"] == "fleet_outcome"), None)
    sitl = next((e["report"] for e in reversed(events) if e["kind"] == "sitl_report"), None)
    summary = FleetSummary(best, where, rms, outcome, sitl)
    return FleetReport(directory, reports, summary, events)


def format_fleet_report(report: FleetReport) -> str:
    """Every vehicle's report, then the fleet's events and summary."""
    parts = []
    for name, r in report.vehicles.items():
        parts += [f"=== vehicle {name} ===", format_report(r), ""]
    parts.append(f"=== fleet {report.directory} ===")
    for e in report.events:
        if e["kind"] in ("fleet_outcome", "sitl_report"):
            continue
        who = ",".join(e.get("vehicles", []))
        parts.append(f"  t {e['t']:8.3f}  {e['kind']:<14} {who:<12} {e.get('reason', '')}")
    s = report.summary
    if s.closest is None:
        parts.append("minimum separation: never two vehicles airborne")
    else:
        a, b, t = s.closest
        parts.append(f"minimum separation: {s.min_separation_m:.3f} m ({a}, {b} at t = {t:.2f} s)")
    rms = "  ".join(f"{n} {'-' if math.isnan(v) else f'{1e3 * v:.1f}'}" for n, v in s.rms_m.items())
    parts.append(f"RMS tracking error (mm): {rms}")
    if s.sitl is not None:
        hits = s.sitl.get("collisions", [])
        shown = "; ".join(
            f"{'-'.join(c['bodies'])} at t = {c['t_s']:.2f} s ({c['distance_m']:.3f} m)"
            for c in hits
        )
        parts.append(f"SITL: {len(hits)} collisions{': ' + shown if hits else ''}")
    if s.outcome is not None:
        verdict = "completed" if s.outcome.get("completed") else "NOT completed"
        parts.append(f"fleet flight {verdict}: {s.outcome.get('reason', '')}")
    return "\n".join(parts)
