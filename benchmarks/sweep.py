"""What ``gs sweep``'s engine costs: the same runs in a plain loop and on 1 and 2 workers.

One set of runs (``--runs`` of FB-MPC and PWA-MPC on Ref. 1, ``--duration`` seconds each,
seeds 0, 1, ...) is flown three ways, side by side in one process:

* ``loop``: :func:`groundstation.sweep.runs.fly_batch` over every run here, one process,
  each constraint set built once (what a batch does);
* ``sweep 1w`` and ``sweep 2w``: :func:`groundstation.sweep.engine.run_sweep` on a fresh
  ``LocalCluster`` of 1 and 2 worker processes into an empty results folder: batching,
  scheduling, moving the rows back, one Parquet part per batch, and the calibration run
  flown here first.

Each way is timed ``--repeat`` times, the ways interleaved, and the fastest kept (the
machine is shared: the least disturbed repetition is the closest to the cost itself);
the loop is warmed up by one run first. Per way: wall time, runs per second, the
speed-up over the loop; for the sweeps also the fixed cost of a sweep (a cluster started,
its workers warmed up: imports and first calls, and closed; timed alone) and the
overhead per run
``(wall - start/stop - loop wall / workers) / runs``, as a share of the loop's time per
run; and the engine's gap per run ``(wall - start/stop - sum of the rows' own run
times / workers) / runs``: what the engine adds around the runs, whatever the runs
themselves cost (on a shared machine a run's own time varies by tens of per cent from one
process to another, which the first overhead cannot tell from the engine's). The load
average at the start is printed: other processes take cores from the sweep.

Prints a table, writes ``benchmarks/results/sweep.json``. Not part of the test suite::

    python benchmarks/sweep.py [--runs 40] [--duration 4]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import platform
import tempfile
import textwrap
import time
from pathlib import Path

import dask
from distributed import Client, LocalCluster

from groundstation.sweep.engine import keyed_runs, run_sweep, warm_up
from groundstation.sweep.runs import fly_batch, process_code_version
from groundstation.sweep.spec import load_spec
from groundstation.sweep.store import ResultsStore

OUT = Path(__file__).parent / "results" / "sweep.json"


def cluster_start_stop_s(workers: int) -> float:
    """Wall time to start a local cluster as the engine starts it, warm its workers
    (:func:`~groundstation.sweep.engine.warm_up`: imports, first calls) and close it."""
    tic = time.perf_counter()
    with (
        dask.config.set({"distributed.worker.profile.enabled": False}),
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            scheduler_port=0,
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        version = process_code_version()
        client.gather(
            [
                client.submit(warm_up, version, pure=False, workers=[a])
                for a in client.scheduler_info(n_workers=-1)["workers"]
            ]
        )
    return time.perf_counter() - tic


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40, help="runs (half FB-MPC, half PWA-MPC)")
    parser.add_argument("--duration", type=float, default=4.0, help="seconds of Ref. 1 per run")
    parser.add_argument("--repeat", type=int, default=2, help="timings per way (fastest kept)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.toml"
        path.write_text(
            textwrap.dedent(f"""
            [fixed]
            duration_s = {args.duration}
            [axes]
            controller = ["fbmpc", "pwampc"]
            seed = {{ range = [0, {args.runs // 2}] }}
            """)
        )
        spec = load_spec(path)
        n = len(spec.runs)
        load = os.getloadavg()
        version = process_code_version()
        runs = keyed_runs(spec, version)
        fly_batch(runs[:1], version)  # warm-up: first-call costs of the libraries
        best: dict[str, float] = {}
        starts: dict[int, float] = {}
        tasks: dict[int, int] = {}
        run_s: dict[int, float] = {}
        for attempt in range(args.repeat):
            tic = time.perf_counter()
            fly_batch(runs, version)
            best["loop"] = min(best.get("loop", math.inf), time.perf_counter() - tic)
            for workers in (1, 2):
                starts[workers] = min(starts.get(workers, math.inf), cluster_start_stop_s(workers))
                tic = time.perf_counter()
                out = Path(tmp) / f"results-{workers}-{attempt}"
                outcome = run_sweep(spec, out, workers=workers)
                wall = time.perf_counter() - tic
                assert outcome.flown == n and outcome.errors == 0, outcome
                if wall < best.get(f"sweep {workers}w", math.inf):
                    best[f"sweep {workers}w"] = wall
                    busy = sum(r["wall_time_s"] for r in ResultsStore(out).read_rows())
                    run_s[workers] = busy
                tasks[workers] = outcome.batches
        loop_s = best["loop"]
        ways = {"loop": {"workers": 1, "wall_s": loop_s}}
        for workers in (1, 2):
            wall, startup = best[f"sweep {workers}w"], starts[workers]
            per_run = (wall - startup - loop_s / workers) / n
            gap = (wall - startup - run_s[workers] / workers) / n
            ways[f"sweep {workers}w"] = {
                "workers": workers,
                "wall_s": wall,
                "cluster_start_stop_s": startup,
                "tasks": tasks[workers],
                "overhead_per_run_s": per_run,
                "overhead_share": per_run / (loop_s / n),
                "runs_wall_s": run_s[workers],
                "engine_gap_per_run_s": gap,
                "engine_gap_share": gap / (run_s[workers] / n),
            }
    for way in ways.values():
        way["runs_per_s"] = n / way["wall_s"]
        way["speedup"] = loop_s / way["wall_s"]
        if "cluster_start_stop_s" in way:
            way["speedup_without_start"] = loop_s / (way["wall_s"] - way["cluster_start_stop_s"])
    report = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cores": os.cpu_count(),
        "load_average_at_start": load,
        "runs": n,
        "duration_s": args.duration,
        "repeat": args.repeat,
        "loop_s_per_run": loop_s / n,
        "ways": ways,
    }
    print(
        f"{n} runs of {args.duration:g} s (Ref. 1, FB-MPC and PWA-MPC), {os.cpu_count()} cores,"
        f" load average {load[0]:.1f} at the start"
    )
    header = (
        f"{'way':<10} {'wall s':>7} {'runs/s':>7} {'speed-up':>8} {'w/o start':>9} "
        f"{'start s':>7} {'tasks':>5} {'ovh/run ms':>10} {'ovh %':>6} {'gap ms':>6} "
        f"{'gap %':>5}"
    )
    print(header)
    print("-" * len(header))
    for name, w in ways.items():
        start = w.get("cluster_start_stop_s")
        print(
            f"{name:<10} {w['wall_s']:>7.1f} {w['runs_per_s']:>7.2f} {w['speedup']:>8.2f} "
            + (
                f"{w['speedup_without_start']:>9.2f} {start:>7.1f} {w['tasks']:>5d} "
                f"{1e3 * w['overhead_per_run_s']:>10.1f} {100 * w['overhead_share']:>6.1f} "
                f"{1e3 * w['engine_gap_per_run_s']:>6.1f} {100 * w['engine_gap_share']:>5.1f}"
                if start is not None
                else f"{'':>9} {'':>7} {'':>5} {'':>10} {'':>6}"
            )
        )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=2) + "\n")
    print(f"\nwrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
