"""A fleet flown in real time: vehicles against control rate, tick lateness and misses.

For each configuration (vehicles N, rate Hz) the station flies N vehicles of the fleet
SITL (``python -m sitl --vehicles N``, real time, its mocap at the control rate, at
least 50 Hz) in this one process (:func:`groundstation.fleet.session.open_fleet`), every
vehicle its own FB-MPC on Ref. 3 with an offset (a grid 1.2 m apart), take-offs 0.25 s
apart, for ``--duration`` seconds of wall time after the first tick; then the run is
cut (the SITL and the vehicles stop with it). The FB-MPC runs at the rate by
``[controller].rate_hz`` with the preset's Np (Table III's Q, R and Np, ``ts = 1/rate``).

Measured per configuration, over the whole run:

* ``late`` p50/p99/max: how late the fleet tick started against its deadline, ms (the
  pacer's);
* ``done`` p99/max: how late the *last* vehicle's tick ended against the deadline, ms:
  the setpoint of the last vehicle in the sequence leaves this late;
* ``miss``: missed deadlines (a whole period late: the tick skipped);
* ``over``: ticks whose last vehicle finished more than one period after its deadline;
* ``step`` p50/p99: one vehicle's controller step, ms;
* the vehicles' failsafes (when the loop or the links could not keep up), if any: when
  every flight ended early, ``ticks`` is short of ``duration * rate``.

Each configuration is flown twice side by side, ``seq`` (every session ticked in turn on
the loop's thread, the station's way) and ``threads`` (the live sessions ticked by a
thread pool, one worker per vehicle, the loop waiting for all), so the two are compared
on the same machine at the same time; ``seq-sync`` is ``seq`` with the flight logs' and
``.tlog``'s writes on the calling thread, as before their writer threads, and ``seq-rt``
is ``seq`` under ``SCHED_FIFO`` (``gs run --rt-priority``, ``--rt-priority``, default
10; the SITL child inherits it). The machine is shared: numbers under load are
upper bounds; re-run on a quiet one. Not part of the test suite::

    python benchmarks/fleet.py [--duration 30] [--configs 8@50,16@10]
        [--modes seq,threads,seq-sync,seq-rt]

``--capacity 1,2,4,8`` measures instead what the loop costs, independent of deadlines:
each fleet size flown in lockstep at each ``--configs`` rate, the process's CPU time
(all its threads) per fleet tick and per vehicle, and the vehicles one core could tick
at that rate at that cost (an upper bound: the SITL and the operating system need the
rest of the machine).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

# the sibling script's variants (benchmarks/ is on the path of a script run from there)
from loop import RT_PRIORITY, log_writes_inline, realtime_priority

from groundstation.config.fleet_file import load_fleet
from groundstation.fleet.runtime import FleetRuntime, Member
from groundstation.fleet.scripts import auto_flights
from groundstation.fleet.session import open_fleet
from groundstation.flight.session import FlightError, SitlRequest
from groundstation.flight.sitl_process import SitlError
from groundstation.flight.snapshot import Outcome

OUT = Path(__file__).parent / "results" / "fleet.json"
CONFIGS = ((8, 50.0), (16, 10.0))
SPACING_M = 1.2


def fleet_text(n: int, rate_hz: float, log_dir: Path) -> str:
    """N vehicles on Ref. 3 in a square grid ``SPACING_M`` apart, at ``rate_hz``."""
    side = math.ceil(math.sqrt(n))
    half = SPACING_M * (side - 1) / 2 + 1.5
    lines = [
        f'[log]\ndir = "{log_dir}"',
        f'[reference]\nname = "ref3"\n[controller]\nrate_hz = {rate_hz:g}',
        "[flight]\nhover_s = 1.0",
        "[fleet]\ntakeoff_stagger_s = 0.25",
        f"[safety]\ngeofence_min_m = [{-half}, {-half}, -0.2]\n"
        f"geofence_max_m = [{half}, {half}, 2.5]",
    ]
    for k in range(n):
        x = SPACING_M * (k % side) - SPACING_M * (side - 1) / 2
        y = SPACING_M * (k // side) - SPACING_M * (side - 1) / 2
        lines.append(f'[[vehicle]]\nname = "v{k + 1}"\noffset_m = [{x:.3f}, {y:.3f}, 0.0]')
    return "\n".join(lines) + "\n"


class Timed(FleetRuntime):
    """The fleet runtime, its ticks timed; ``threads``: the sessions ticked by a pool."""

    def __init__(self, base: FleetRuntime, threads: bool) -> None:
        super().__init__(base.members, base.pacer, base.supervisor, base.log)
        self.threads = threads
        self.pool = ThreadPoolExecutor(len(base.members)) if threads else None
        self.done_late_s: list[float] = []
        self.start_late_s: list[float] = []
        self.step_s: list[float] = []

    def tick_members(self, live: list[Member], now: float, late: float) -> None:
        deadline = now - late
        if self.pool is not None:
            list(self.pool.map(lambda m: self._tick(m, now, late), live))
        else:
            for m in live:
                self._tick(m, now, late)
        self.start_late_s.append(late)
        self.done_late_s.append(self.pacer.clock.now() - deadline)
        for m in live:
            r = m.last.last_result if m.last is not None else None
            if r is not None and m.last.t_s == now:
                self.step_s.append(r.step_time_s)


MODES = ("seq", "threads", "seq-sync", "seq-rt")


def fly(n: int, rate_hz: float, duration_s: float, mode: str, rt_priority: int) -> dict:
    """One configuration, one mode; its numbers (module docstring)."""
    with contextlib.ExitStack() as stack:
        if mode.endswith("-sync"):
            stack.enter_context(log_writes_inline())
        if mode.endswith("-rt"):
            stack.enter_context(realtime_priority(rt_priority))
        row = _fly(n, rate_hz, duration_s, mode == "threads")
    return {**row, "mode": mode}


def _fly(n: int, rate_hz: float, duration_s: float, threads: bool) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fleet.toml"
        path.write_text(fleet_text(n, rate_hz, Path(tmp) / "flights"))
        fleet = load_fleet(path)
        scripts = auto_flights(list(fleet.vehicles))
        mocap_hz = max(50.0, rate_hz)
        request = SitlRequest(extra_options=(f"--mocap-rate={mocap_hz:g}",))
        with open_fleet(fleet, lambda v, _k: scripts[v.name], request) as flight:
            runtime = Timed(flight.runtime, threads)
            start = time.monotonic()

            def until(_rt: FleetRuntime, _now: float) -> Outcome | None:
                if time.monotonic() - start > duration_s:
                    return Outcome(True, "benchmark duration")
                return None

            try:
                runtime.run(until)
            finally:
                if runtime.pool is not None:
                    runtime.pool.shutdown()
            phases = [m.last.phase.value if m.last else "-" for m in runtime.members]
            failed = [m.name for m in runtime.members if not m.live]
            ended = sorted({f"{m.name}: {m.failsafe}" for m in runtime.members if m.failsafe})
    period = 1.0 / rate_hz
    late = np.asarray(runtime.start_late_s)
    done = np.asarray(runtime.done_late_s)
    step = np.asarray(runtime.step_s)
    return {
        "vehicles": n,
        "rate_hz": rate_hz,
        "mode": "threads" if threads else "seq",
        "duration_s": duration_s,
        "ticks": int(late.size),
        "late_p50_ms": 1e3 * float(np.percentile(late, 50)),
        "late_p99_ms": 1e3 * float(np.percentile(late, 99)),
        "late_max_ms": 1e3 * float(late.max()),
        "done_p99_ms": 1e3 * float(np.percentile(done, 99)),
        "done_max_ms": 1e3 * float(done.max()),
        "misses": int(runtime.pacer.deadline_misses),
        "over_period": int(np.sum(done > period)),
        "step_p50_ms": 1e3 * float(np.percentile(step, 50)) if step.size else math.nan,
        "step_p99_ms": 1e3 * float(np.percentile(step, 99)) if step.size else math.nan,
        "phases_at_end": sorted(set(phases)),
        "failed_sessions": failed,
        "ended_early": ended,
        "wall_s": time.monotonic() - start,
    }


def capacity(n: int, rate_hz: float, sim_s: float) -> dict:
    """The station's CPU per fleet tick, flown in lockstep (no waiting on a deadline):
    the process's CPU time (every thread: sessions, links' and mocap's receivers) over the
    ticks from ``sim_s / 3`` to ``sim_s`` of simulation time, per tick and per vehicle,
    and the vehicles one core could tick at ``rate_hz`` at that cost."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fleet.toml"
        path.write_text(fleet_text(n, rate_hz, Path(tmp) / "flights"))
        fleet = load_fleet(path)
        scripts = auto_flights(list(fleet.vehicles))
        request = SitlRequest(
            lockstep=True, extra_options=(f"--mocap-rate={max(50.0, rate_hz):g}",)
        )
        marks: list[tuple[float, float, int]] = []

        def until(runtime: FleetRuntime, now: float) -> Outcome | None:
            if now >= sim_s / 3 and not marks:
                marks.append((time.process_time(), time.monotonic(), runtime.ticks))
            if now >= sim_s:
                marks.append((time.process_time(), time.monotonic(), runtime.ticks))
                return Outcome(True, "benchmark duration")
            return None

        with open_fleet(fleet, lambda v, _k: scripts[v.name], request) as flight:
            flight.runtime.run(until)
    (c0, w0, k0), (c1, w1, k1) = marks
    per_tick = (c1 - c0) / (k1 - k0)
    return {
        "vehicles": n,
        "rate_hz": rate_hz,
        "cpu_ms_per_tick": 1e3 * per_tick,
        "cpu_ms_per_vehicle": 1e3 * per_tick / n,
        "cpu_share": (c1 - c0) / (w1 - w0),
        "vehicles_per_core": (1.0 / rate_hz) / (per_tick / n),
    }


def parse_configs(text: str) -> list[tuple[int, float]]:
    """``8@50,16@10`` -> ``[(8, 50.0), (16, 10.0)]``."""
    out = []
    for item in text.split(","):
        try:
            n, rate = item.split("@")
            out.append((int(n), float(rate)))
        except ValueError:
            raise SystemExit(f"--configs: {item!r} is not N@HZ (e.g. 8@50)") from None
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--duration", type=float, default=30.0, help="wall seconds per run (default 30)"
    )
    parser.add_argument(
        "--configs",
        default=",".join(f"{n}@{r:g}" for n, r in CONFIGS),
        help="vehicles@rate_hz, comma-separated (default 8@50,16@10)",
    )
    parser.add_argument(
        "--modes",
        default="seq,threads",
        help="comma list of seq (one thread, the station's way), threads (a pool), "
        "seq-sync (seq with the log writes inline, as before), seq-rt (seq under "
        "SCHED_FIFO) (default seq,threads)",
    )
    parser.add_argument(
        "--rt-priority",
        type=int,
        default=RT_PRIORITY,
        help=f"seq-rt's SCHED_FIFO priority (default {RT_PRIORITY})",
    )
    parser.add_argument(
        "--capacity",
        metavar="N,N,...",
        help="instead: the station's CPU per tick in lockstep for these fleet sizes, at "
        "each --configs rate, and the vehicles one core could tick at that cost",
    )
    parser.add_argument(
        "--sim",
        type=float,
        default=15.0,
        help="with --capacity: simulated seconds per run (default 15)",
    )
    parser.add_argument("--out", type=Path, default=OUT, help=f"JSON results (default {OUT})")
    args = parser.parse_args()
    if args.capacity:
        return capacity_table(args)
    modes = [m.strip() for m in args.modes.split(",")]
    if not set(modes) <= set(MODES):
        raise SystemExit(f"--modes: {args.modes!r}: choose from {', '.join(MODES)}")
    rows = []
    header = (
        f"{'N':>3} {'Hz':>4} {'mode':<8} {'ticks':>6} {'late p50':>9} {'p99':>7} {'max':>7} "
        f"{'done p99':>9} {'max':>7} {'miss':>5} {'over':>5} {'step p50':>9} {'p99':>6}"
    )
    print(header)
    for n, rate in parse_configs(args.configs):
        for mode in modes:
            try:
                r = fly(n, rate, args.duration, mode, args.rt_priority)
            except (FlightError, SitlError) as exc:  # e.g. a pose source that never streamed
                print(f"{n:>3} {rate:>4g} {mode:<8} could not start: {exc}", flush=True)
                rows.append({"vehicles": n, "rate_hz": rate, "mode": mode, "error": str(exc)})
                continue
            rows.append(r)
            print(
                f"{n:>3} {rate:>4g} {r['mode']:<8} {r['ticks']:>6} {r['late_p50_ms']:>9.3f} "
                f"{r['late_p99_ms']:>7.3f} {r['late_max_ms']:>7.2f} {r['done_p99_ms']:>9.3f} "
                f"{r['done_max_ms']:>7.2f} {r['misses']:>5} {r['over_period']:>5} "
                f"{r['step_p50_ms']:>9.3f} {r['step_p99_ms']:>6.3f}  "
                + ",".join(r["phases_at_end"])
                + (
                    f"  failsafes: {len(r['ended_early'])}, {r['ended_early'][0]}"
                    if r["ended_early"]
                    else ""
                ),
                flush=True,
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()
    args.out.write_text(
        json.dumps(
            {
                "machine": {
                    "python": sys.version.split()[0],
                    "platform": platform.platform(),
                    "cpus": os.cpu_count(),
                    "loadavg_at_end": load,
                },
                "runs": rows,
            },
            indent=2,
        )
        + "\n"
    )
    print(f"load average at the end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"wrote {args.out}")
    return 0


def capacity_table(args: argparse.Namespace) -> int:
    """``--capacity``: one lockstep run per fleet size and rate; a table and its JSON."""
    sizes = [int(x) for x in args.capacity.split(",")]
    rates = sorted({rate for _, rate in parse_configs(args.configs)}, reverse=True)
    print(f"{'N':>3} {'Hz':>4} {'cpu/tick ms':>12} {'cpu/vehicle ms':>15} {'vehicles/core':>14}")
    rows = []
    for rate in rates:
        for n in sizes:
            r = capacity(n, rate, args.sim)
            rows.append(r)
            print(
                f"{n:>3} {rate:>4g} {r['cpu_ms_per_tick']:>12.3f} "
                f"{r['cpu_ms_per_vehicle']:>15.3f} {r['vehicles_per_core']:>14.1f}",
                flush=True,
            )
    out = args.out.with_name(args.out.stem + "_capacity.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()
    out.write_text(json.dumps({"loadavg_at_end": load, "runs": rows}, indent=2) + "\n")
    print(f"load average at the end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
