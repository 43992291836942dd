"""Timing of the control loop in real time against the SITL, with and without a client.

For each rate (50, 100, 200 Hz) the station flies the bundled SITL in real time (no
lockstep), in this process through :func:`groundstation.flight.session.open_flight`: arm, take
off, hover, track Ref. 1, land. Its FB-MPC runs at the rate by a benchmark-only preset:
Table III's Q, R and Np of the reference with ``ts = 1 / rate`` (``[controller].rate_hz``).
The SITL's mocap streams at the loop's rate (at least 100 Hz). Every rate is flown
twice, without and with a control-socket client attached: a separate process
(``python -m groundstation.operator.client --quiet``) reading every snapshot, as the TUI
would. Over the airborne ticks of the first ``--duration`` seconds after take-off, from
the flight log's ``ticks.csv``:

* ``late`` p50/p99: tick lateness against its deadline (period jitter), ms;
* ``miss``: missed deadlines (the runtime's count, whole flight);
* ``latency`` p50/p99: the runtime's pose-to-setpoint latency (the last pose's arrival
  to the setpoint's send; it includes the wait for the tick, up to one mocap period), ms;
* ``pose age`` p50/p99: the age of the newest pose at the control instant, ms;
* ``step`` p50/p99: the controller's step, ms.

Prints a table, writes ``benchmarks/results/loop.json``. Not part of the test suite::

    python benchmarks/loop.py [--duration 30] [--rates 50,100,200]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from controllers.constraint_sets import SetOptions
from groundstation.config import load_config
from groundstation.controller_factory import input_limits
from groundstation.estimation.estimator import StateEstimator
from groundstation.flight.segments import SegmentFactory
from groundstation.flight.session import SitlRequest, open_flight
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.flight.supervisor import AIRBORNE, Command, Phase
from groundstation.logs.reader import read_flight_log
from groundstation.set_cache import cached_constraint_set

OUT = Path(__file__).parent / "results" / "loop.json"
RATES_HZ = (50, 100, 200)
MEASURED = ("takeoff", "hover", "tracking")
PROFILED = ("tick", "_control", "_record", "_publish", "_send", "fuse")
"""Vehicle-session methods timed per call (instance attributes wrap them)."""


def instrument(runtime: object) -> dict[str, list[float]]:
    """Time every call of :data:`PROFILED` on ``runtime``; durations in s, per method."""
    durations: dict[str, list[float]] = {name: [] for name in PROFILED}
    for name in PROFILED:
        method = getattr(runtime, name)
        sink = durations[name]

        def timed(*a: Any, _m: Any = method, _s: list[float] = sink, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return _m(*a, **k)
            finally:
                _s.append(time.perf_counter() - t0)

        setattr(runtime, name, timed)
    return durations


@dataclasses.dataclass
class BenchFlight:
    """Arm, take off, track; land ``duration_s`` after take-off; done when disarmed."""

    duration_s: float
    takeoff_t: float | None = None
    asked: set[Command] = dataclasses.field(default_factory=set)

    def __call__(self, snap: Snapshot) -> Command | Outcome | None:
        phase = snap.phase
        if phase is Phase.KILLED:
            return Outcome(False, "killed")
        if phase is Phase.TAKEOFF and self.takeoff_t is None:
            self.takeoff_t = snap.t_s
        if phase is Phase.LANDED and not snap.telemetry.armed:
            return Outcome(self.takeoff_t is not None, "landed")
        if snap.vehicle_in_control:
            return None
        if phase is Phase.IDLE and snap.pose_age_s is not None:
            return self._once(Command.ARM)
        if phase is Phase.ARMED and snap.telemetry.armed:
            return self._once(Command.TAKEOFF)
        if self.takeoff_t is not None and snap.t_s - self.takeoff_t >= self.duration_s:
            if phase in AIRBORNE and phase is not Phase.LANDING:
                return self._once(Command.LAND)
        if phase is Phase.HOVER:
            return self._once(Command.TRACK)
        if phase is Phase.TRACKING and snap.segment_finished:
            return self._once(Command.STOP)
        return None

    def _once(self, command: Command) -> Command | None:
        if command in self.asked:
            return None
        self.asked.add(command)
        return command


def fly(rate_hz: float, duration_s: float, client: bool, log_dir: Path) -> dict[str, Any]:
    """One real-time flight at ``rate_hz``; its timing statistics."""
    config = load_config(None).replace("log", dir=str(log_dir))
    config = config.replace("controller", rate_hz=rate_hz)
    limits = input_limits(config)
    input_set = cached_constraint_set(
        config.controller.set, limits, SetOptions(n0=config.controller.n0)
    ).polytope
    factory = SegmentFactory(config, limits, input_set)
    mocap_hz = max(100.0, rate_hz)
    sitl = SitlRequest(extra_options=(f"--mocap-rate={mocap_hz:g}",))
    control_socket = str(log_dir / "c.sock") if client else "off"
    script = BenchFlight(duration_s)
    watcher = None
    with open_flight(
        config, factory, StateEstimator(config.estimator), sitl, control_socket=control_socket
    ) as flight:
        if flight.control is not None:
            watcher = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "groundstation.operator.client",
                    "--quiet",
                    str(flight.control.path),
                ],
                stderr=subprocess.PIPE,
                text=True,
            )
        step = script if flight.control is None else flight.control.wrap(script)
        durations = instrument(flight.session)
        outcome = flight.runtime.run(step)
        flight.finish(outcome)
        summary = flight.session.timing_summary()
        directory = flight.recorder.directory
    snapshots = None
    if watcher is not None:
        _, err = watcher.communicate(timeout=30.0)
        snapshots = int(err.split()[0]) if err.split() else 0
    ticks = read_flight_log(directory).ticks
    t = ticks["t"]
    t0 = script.takeoff_t if script.takeoff_t is not None else math.inf
    window = np.isin(ticks["phase"], MEASURED) & (t >= t0) & (t < t0 + duration_s)
    late = ticks["tick_late_s"][window]
    ts = 1.0 / rate_hz

    def pct(name: str, q: float) -> float:
        x = ticks[name][window].astype(float)
        x = x[np.isfinite(x)]
        return float(np.percentile(x, q) * 1e3) if x.size else math.nan

    return {
        "rate_hz": rate_hz,
        "client": client,
        "completed": outcome.completed,
        "outcome": outcome.reason,
        "ticks": int(window.sum()),
        "mocap_rate_hz": mocap_hz,
        "late_p50_ms": pct("tick_late_s", 50),
        "late_p99_ms": pct("tick_late_s", 99),
        "late_max_ms": pct("tick_late_s", 100),
        "deadline_misses": int(summary["deadline_misses"]),
        "window_misses": int(np.sum(late // ts)),
        "latency_p50_ms": pct("latency_s", 50),
        "latency_p99_ms": pct("latency_s", 99),
        "pose_age_p50_ms": pct("pose_age", 50),
        "pose_age_p99_ms": pct("pose_age", 99),
        "step_p50_ms": pct("step_time_s", 50),
        "step_p99_ms": pct("step_time_s", 99),
        "snapshots_read": snapshots,
        "profile_ms": {
            name: {
                "calls": len(d),
                "p50": float(np.percentile(d, 50) * 1e3),
                "p99": float(np.percentile(d, 99) * 1e3),
                "max": float(np.max(d) * 1e3),
            }
            for name, d in durations.items()
            if d
        },  # whole flight, per call; _tick includes the others but _fuse
    }


COLUMNS = (
    ("rate", "rate_hz", "{:>4.0f}"),
    ("client", "client", "{!s:>6}"),
    ("ticks", "ticks", "{:>5d}"),
    ("late p50", "late_p50_ms", "{:>8.3f}"),
    ("p99", "late_p99_ms", "{:>6.3f}"),
    ("max", "late_max_ms", "{:>6.2f}"),
    ("miss", "deadline_misses", "{:>4d}"),
    ("lat p50", "latency_p50_ms", "{:>7.3f}"),
    ("p99", "latency_p99_ms", "{:>6.3f}"),
    ("age p50", "pose_age_p50_ms", "{:>7.3f}"),
    ("p99", "pose_age_p99_ms", "{:>6.3f}"),
    ("step p50", "step_p50_ms", "{:>8.3f}"),
    ("p99", "step_p99_ms", "{:>6.3f}"),
    ("snaps", "snapshots_read", "{!s:>5}"),
)


def format_table(rows: list[dict[str, Any]]) -> str:
    """The results as a text table (times in ms)."""
    head = " ".join(f"{h:>{len(f.format(rows[0][k]))}}" for h, k, f in COLUMNS)
    lines = [head]
    for row in rows:
        lines.append(" ".join(f.format(row[k]) for _, k, f in COLUMNS))
        if not row["completed"]:
            lines.append(f"     (flight not completed: {row['outcome']})")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=30.0, help="s per flight")
    parser.add_argument("--rates", default=",".join(map(str, RATES_HZ)), help="Hz, comma list")
    parser.add_argument("--out", type=Path, default=OUT, help="the JSON result")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="gs-loop-", dir="/tmp") as tmp:
        for rate in (float(r) for r in args.rates.split(",")):
            for client in (False, True):
                started = time.monotonic()
                rows.append(fly(rate, args.duration, client, Path(tmp) / f"{rate:g}-{client}"))
                print(
                    f"  {rate:g} Hz, client {client}: {time.monotonic() - started:.0f} s",
                    file=sys.stderr,
                )
    print(format_table(rows))
    print("\nper call, whole flight (ms): p50 / p99 / max")
    for row in rows:
        cells = "  ".join(
            f"{n.strip('_')} {v['p50']:.3f}/{v['p99']:.3f}/{v['max']:.2f}"
            for n, v in row["profile_ms"].items()
        )
        print(f"{row['rate_hz']:>4.0f} {row['client']!s:>5}  {cells}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "benchmark": "loop",
                "duration_s": args.duration,
                "machine": {
                    "python": platform.python_version(),
                    "platform": platform.platform(),
                    "processor": platform.processor() or platform.machine(),
                },
                "results": rows,
            },
            indent=2,
        )
        + "\n"
    )
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
