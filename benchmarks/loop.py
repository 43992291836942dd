"""Timing of the real-time control loop against the SITL: deadline ticks against
pose-triggered ticks, flown side by side in one run.

For each rate (200 Hz by default) the station flies the bundled SITL in real time (no
lockstep), in this process through :func:`groundstation.flight.session.open_flight`: arm, take
off, hover, track Ref. 1, land. Its FB-MPC runs at the rate by a benchmark-only preset:
Table III's Q, R and Np of the reference with ``ts = 1 / rate`` (``[controller].rate_hz``).
The SITL's mocap streams at the loop's rate (at least 100 Hz). Each rate is flown once
per variant (``--variants``), the variants one after another and, with ``--repeat``,
in turn again, so a load that comes and goes on the machine falls on all of them:

* ``deadline``: :class:`~groundstation.flight.pacing.RealTimePacer`, the tick on a
  deadline schedule (``[mocap].tick_on_pose = false``): the baseline;
* ``pose``: :class:`~groundstation.flight.pacing.PoseTriggeredPacer`, the tick on the
  pose that completes the period, the deadline as a watchdog (the default);
* ``pose-si``: the same with ``sys.setswitchinterval(--switch-interval)`` in this
  process (CPython's GIL hand-over bound, 5 ms by default), restored afterwards;
* ``deadline-si``: the baseline with that switch interval;
* ``pose-sync``: ``pose`` with the flight log's and the ``.tlog``'s writes on the calling
  thread (the loop's, for the rows and the setpoints), as before they moved to a writer
  thread (:mod:`links.background_writer`): the same writes and flushes, inline;
* ``pose-rt``, ``deadline-rt``: with ``gs run --rt-priority`` (``SCHED_FIFO`` at
  ``--rt-priority``, default 10) for this process's threads started for the flight and
  the SITL child, restored afterwards; where the OS refuses, the run stops with the
  reason.

``--client`` adds a control-socket client to every flight: a separate process
(``python -m groundstation.operator.client --quiet``) reading every snapshot, as the
TUI would. Over the airborne ticks of the first ``--duration`` seconds after take-off,
from the flight log's ``ticks.csv``:

* ``late`` p50/p99/max: tick lateness against its control instant, ms (deadline: the
  deadline; pose-triggered: the instant on the station's clock, the earliest its pose
  could arrive; see the pacers' docstrings);
* ``pose-tick p99``: the late p99 of the ticks run on a pose alone (whole flight):
  without the watchdog's ticks, whose lateness is at least the margin;
* ``miss``: missed deadlines (the runtime's count, whole flight);
* ``wdog``: pose-triggered ticks that ran on the watchdog, whole flight;
* ``latency`` p50/p99: pose-to-setpoint latency, from the moment the mocap receiver
  handed the pose over (``Pose.received_s``) to the setpoint's send, ms;
* ``pose age`` p50/p99: the age of the newest pose at the control instant, ms;
* ``step`` p50/p99: the controller's step, ms.

Then the ratios of each variant's late p99 and latency p99 to the baseline's of the
same round. Prints tables, writes ``benchmarks/results/loop.json``. Not part of the test
suite; 60 s per flight by default (each flight takes about 20 s more), ``--quick``
(15 s per flight) for a run of the default two variants under a minute and a half::

    python benchmarks/loop.py [--duration 60 | --quick] [--rates 200]
        [--variants deadline,pose,pose-sync,pose-rt]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gc
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from controllers.constraint_sets import SetOptions
from groundstation.config import load_config
from groundstation.controller_factory import input_limits
from groundstation.estimation.estimator import StateEstimator
from groundstation.flight.pacing import PoseTriggeredPacer
from groundstation.flight.realtime import set_realtime_priority
from groundstation.flight.segments import SegmentFactory
from groundstation.flight.session import SitlRequest, open_flight
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.flight.supervisor import AIRBORNE, Command, Phase
from groundstation.logs import recorder as recorder_module
from groundstation.logs.reader import read_flight_log
from groundstation.set_cache import cached_constraint_set
from links import tlog as tlog_module

OUT = Path(__file__).parent / "results" / "loop.json"
RATES_HZ = (200,)
VARIANTS = ("deadline", "pose", "pose-si", "deadline-si", "pose-sync", "pose-rt", "deadline-rt")
SWITCH_INTERVAL_S = 0.0005
RT_PRIORITY = 10
QUICK_DURATION_S = 15.0
MEASURED = ("takeoff", "hover", "tracking")
PROFILED = ("tick", "_control", "_record", "_publish", "_send", "fuse", "_enter", "_take_actions")
"""Vehicle-session methods timed per call (instance attributes wrap them)."""


def instrument(runtime: Any) -> dict[str, list[float]]:
    """Time every call of :data:`PROFILED` on ``runtime``; durations in s, per method.
    Under ``"handover"``: from the mocap receiver's hand-over of each pose
    (``Pose.received_s``) to the start of its ``fuse`` on the loop's thread."""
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
    fuse, handover = runtime.fuse, durations.setdefault("handover", [])

    def fuse_on_arrival(pose: Any) -> None:
        handover.append(time.perf_counter() - pose.received_s)
        fuse(pose)

    runtime.fuse = fuse_on_arrival
    return durations


class InlineWriter:
    """:class:`~links.background_writer.BackgroundWriter`'s face, writing on the caller's
    thread: each submission written and flushed at once, as the recorder and the
    ``.tlog`` wrote before the writer thread (the ``pose-sync`` variant)."""

    def __init__(self, name: str, *_: Any, **__: Any) -> None:
        self.name, self.full_waits, self.items_written = name, 0, 0

    def submit(self, file: Any, data: Any) -> None:
        file.write(data)
        file.flush()
        self.items_written += 1

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


@contextlib.contextmanager
def log_writes_inline() -> Iterator[None]:
    """The recorder's and the ``.tlog``'s writes on the calling thread, for a flight."""
    patched = (recorder_module, tlog_module)
    saved = [m.BackgroundWriter for m in patched]
    for m in patched:
        m.BackgroundWriter = InlineWriter  # type: ignore[misc, assignment]
    try:
        yield
    finally:
        for m, writer in zip(patched, saved, strict=True):
            m.BackgroundWriter = writer  # type: ignore[misc]


@contextlib.contextmanager
def realtime_priority(priority: int) -> Iterator[None]:
    """``SCHED_FIFO`` at ``priority`` for this thread and what it starts (``gs run
    --rt-priority``), the ordinary policy again afterwards."""
    set_realtime_priority(priority)
    try:
        yield
    finally:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


@contextlib.contextmanager
def garbage_collections(durations: dict[str, list[float]]) -> Iterator[None]:
    """Time CPython's cyclic garbage collections (any thread's, they stop them all) into
    ``durations["gc0"]`` .. ``["gc2"]``, by generation."""
    started: list[float] = []

    def timed(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            started[:] = [time.perf_counter()]
        elif started:
            durations.setdefault(f"gc{info['generation']}", []).append(
                time.perf_counter() - started[0]
            )

    gc.callbacks.append(timed)
    try:
        yield
    finally:
        gc.callbacks.remove(timed)


def on_pose_ticks(pacer: Any) -> list[float]:
    """The lateness (s) of each tick a :class:`PoseTriggeredPacer` runs on a pose, whole
    flight (none for another pacer): the late column without the watchdog's ticks."""
    late: list[float] = []
    if isinstance(pacer, PoseTriggeredPacer):
        pose_tick = pacer._pose_tick

        def recorded(stamp_s: float, now: float) -> Any:
            tick = pose_tick(stamp_s, now)
            late.append(tick.late_s)
            return tick

        pacer._pose_tick = recorded
    return late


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


def fly(
    rate_hz: float,
    duration_s: float,
    client: bool,
    log_dir: Path,
    variant: str = "pose",
    switch_interval_s: float = SWITCH_INTERVAL_S,
    watchdog: float | None = None,
    rt_priority: int = RT_PRIORITY,
) -> dict[str, Any]:
    """One real-time flight at ``rate_hz`` flown as ``variant``; its timing statistics."""
    if variant not in VARIANTS:
        raise ValueError(f"variant {variant!r} is not one of {VARIANTS!r}")
    previous_interval = sys.getswitchinterval()
    if variant.endswith("-si"):
        sys.setswitchinterval(switch_interval_s)
    with contextlib.ExitStack() as stack:
        if variant.endswith("-sync"):
            stack.enter_context(log_writes_inline())
        if variant.endswith("-rt"):
            stack.enter_context(realtime_priority(rt_priority))
        try:
            row = _fly(rate_hz, duration_s, client, log_dir, variant, watchdog)
        finally:
            sys.setswitchinterval(previous_interval)
    row["rt_priority"] = rt_priority if variant.endswith("-rt") else None
    return row


def _fly(
    rate_hz: float,
    duration_s: float,
    client: bool,
    log_dir: Path,
    variant: str,
    watchdog: float | None,
) -> dict[str, Any]:
    config = load_config(None).replace("log", dir=str(log_dir))
    config = config.replace("controller", rate_hz=rate_hz)
    config = config.replace("mocap", tick_on_pose=variant.startswith("pose"))
    if watchdog is not None:
        config = config.replace("mocap", tick_watchdog=watchdog)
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
        pose_late = on_pose_ticks(flight.session.pacer)
        with garbage_collections(durations):
            outcome = flight.runtime.run(step)
        flight.finish(outcome)
        summary = flight.session.timing_summary()
        pacer = flight.session.pacer
        directory = flight.recorder.directory
    snapshots = None
    if watcher is not None:
        _, err = watcher.communicate(timeout=30.0)
        snapshots = int(err.split()[0]) if err.split() else 0
    log = read_flight_log(directory)
    ticks = log.ticks
    warnings = [e["reason"] for e in log.events if e["kind"] == "supervisor" and e.get("warning")]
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
        "variant": variant,
        "switch_interval_s": sys.getswitchinterval(),
        "tick_watchdog": config.mocap.tick_watchdog if config.mocap.tick_on_pose else None,
        "client": client,
        "completed": outcome.completed,
        "outcome": outcome.reason,
        "supervisor_warnings": warnings,
        "ticks": int(window.sum()),
        "mocap_rate_hz": mocap_hz,
        "late_p50_ms": pct("tick_late_s", 50),
        "late_p99_ms": pct("tick_late_s", 99),
        "late_max_ms": pct("tick_late_s", 100),
        "pose_tick_late_p99_ms": (
            float(np.percentile(pose_late, 99) * 1e3) if pose_late else math.nan
        ),
        "deadline_misses": int(summary["deadline_misses"]),
        "watchdog_ticks": int(getattr(pacer, "watchdog_ticks", 0)),
        "window_misses": int(np.nansum(np.maximum(late, 0.0) // ts)),
        "misses_by_phase": {  # whole flight, from the log: where the late ticks were
            str(phase): int(
                np.nansum(np.maximum(ticks["tick_late_s"][ticks["phase"] == phase], 0.0) // ts)
            )
            for phase in np.unique(ticks["phase"])
        },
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
    ("variant", "variant", "{:>11}"),
    ("rate", "rate_hz", "{:>4.0f}"),
    ("client", "client", "{!s:>6}"),
    ("ticks", "ticks", "{:>5d}"),
    ("late p50", "late_p50_ms", "{:>8.3f}"),
    ("p99", "late_p99_ms", "{:>6.3f}"),
    ("max", "late_max_ms", "{:>6.2f}"),
    ("pose-tick p99", "pose_tick_late_p99_ms", "{:>13.3f}"),
    ("miss", "deadline_misses", "{:>4d}"),
    ("wdog", "watchdog_ticks", "{:>4d}"),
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
        if row["supervisor_warnings"]:  # e.g. a failsafe landing cut the window short
            lines.append(f"     (supervisor warnings: {'; '.join(row['supervisor_warnings'])})")
    return "\n".join(lines)


def ratios(rows: list[dict[str, Any]], baseline: str) -> list[dict[str, Any]]:
    """Each flight's late p99 and latency p99 over the baseline variant's of the same
    round, rate and client (flown beside it)."""
    base = {(r["round"], r["rate_hz"], r["client"]): r for r in rows if r["variant"] == baseline}
    out = []
    for r in rows:
        b = base.get((r["round"], r["rate_hz"], r["client"]))
        if b is None or r is b:
            continue
        out.append(
            {
                "round": r["round"],
                "variant": r["variant"],
                "rate_hz": r["rate_hz"],
                "client": r["client"],
                "late_p99_ratio": r["late_p99_ms"] / b["late_p99_ms"],
                "latency_p99_ratio": r["latency_p99_ms"] / b["latency_p99_ms"],
                "misses": (r["deadline_misses"], b["deadline_misses"]),
            }
        )
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("\n", " "))
    parser.add_argument(
        "--duration", type=float, default=60.0, help="s measured per flight (default 60)"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK_DURATION_S:g} s measured per flight (instead of --duration)",
    )
    parser.add_argument(
        "--rt-priority",
        type=int,
        default=RT_PRIORITY,
        help=f"the -rt variants' SCHED_FIFO priority (default {RT_PRIORITY})",
    )
    parser.add_argument(
        "--rates", default=",".join(map(str, RATES_HZ)), help="Hz, comma list (default 200)"
    )
    parser.add_argument(
        "--variants",
        default="deadline,pose",
        help=f"comma list of {', '.join(VARIANTS)}; the first is the baseline of the "
        "ratios (default deadline,pose)",
    )
    parser.add_argument(
        "--switch-interval",
        type=float,
        default=SWITCH_INTERVAL_S,
        help=f"s, the -si variants' sys.setswitchinterval (default {SWITCH_INTERVAL_S:g})",
    )
    parser.add_argument(
        "--watchdog",
        type=float,
        help="periods, the pose variants' [mocap].tick_watchdog (default: the configuration's)",
    )
    parser.add_argument(
        "--repeat", type=int, default=1, help="rounds of all the variants (default 1)"
    )
    parser.add_argument(
        "--client", action="store_true", help="a control-socket client reads every snapshot"
    )
    parser.add_argument("--out", type=Path, default=OUT, help="the JSON result")
    args = parser.parse_args()
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown or not variants:
        parser.error(f"--variants {args.variants!r}: {unknown!r} not in {VARIANTS!r}")
    if not (0.0 < args.switch_interval <= 1.0):
        parser.error(f"--switch-interval {args.switch_interval!r} s is not in (0, 1]")
    if args.repeat < 1:
        parser.error(f"--repeat {args.repeat!r} is below 1")
    if args.quick:
        args.duration = QUICK_DURATION_S
    rows = []
    with tempfile.TemporaryDirectory(prefix="gs-loop-", dir="/tmp") as tmp:
        for round_ in range(args.repeat):
            for rate in (float(r) for r in args.rates.split(",")):
                for variant in variants:
                    started = time.monotonic()
                    directory = Path(tmp) / f"{round_}-{rate:g}-{variant}"
                    row = fly(
                        rate,
                        args.duration,
                        args.client,
                        directory,
                        variant,
                        args.switch_interval,
                        args.watchdog,
                        args.rt_priority,
                    )
                    rows.append({"round": round_, **row})
                    print(
                        f"  round {round_}, {rate:g} Hz, {variant}: "
                        f"{time.monotonic() - started:.0f} s",
                        file=sys.stderr,
                    )
    print(format_table(rows))
    compared = ratios(rows, variants[0])
    if compared:
        print(f"\nover {variants[0]} in the same round: late p99, latency p99 (misses)")
        for c in compared:
            print(
                f"  round {c['round']} {c['rate_hz']:>4.0f} Hz {c['variant']:>11}: "
                f"{c['late_p99_ratio']:.3f}, {c['latency_p99_ratio']:.3f} "
                f"({c['misses'][0]} vs {c['misses'][1]})"
            )
    print("\nper call, whole flight (ms): p50 / p99 / max")
    for row in rows:
        cells = "  ".join(
            f"{n.strip('_')} {v['p50']:.3f}/{v['p99']:.3f}/{v['max']:.2f}"
            for n, v in row["profile_ms"].items()
        )
        print(f"{row['variant']:>11} {row['rate_hz']:>4.0f}  {cells}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "benchmark": "loop",
                "duration_s": args.duration,
                "variants": variants,
                "load_average": os.getloadavg(),
                "machine": {
                    "python": platform.python_version(),
                    "platform": platform.platform(),
                    "processor": platform.processor() or platform.machine(),
                },
                "results": rows,
                "ratios": compared,
            },
            indent=2,
        )
        + "\n"
    )
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
