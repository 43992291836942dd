"""Lockstep speed: ``gs run --sitl --lockstep --ref ref1``, the SITL waiting at every mocap
frame (``--lockstep-every-frame``, the contract before ``--lockstep-control-hz``) against
it waiting only at the control frames (the default), side by side.

Each run is the real command line in a child process (``gs run`` starting its SITL),
flown in alternation (every-frame, control, every-frame, ...) so that both see the same
machine load. The child times its own phases on the wall clock: ``import`` (process
start to ``gs``'s main: Python and the station's imports), ``sitl`` (the SITL child's
start to its READY line), ``connect`` (the rest until the loop runs: the constraint
set, the log, the link's and the mocap's first contact), ``flight`` (the loop, the
first mocap frame to the script's end) and ``after`` (landing's report, closing, the
SITL's stop, the process's exit). The flight's simulated length is the log's last tick.
The real-time factors are simulated seconds over the flight's wall time and over the
whole command's. The CPU columns are the flight phase's CPU seconds (user + system) of
the station (every thread) and of its SITL child (``/proc/PID/stat``): under the test
suite both cores are busy, so CPU per flight is what a flight costs there; the station's
is also given by thread (``/proc/self/task/TID/stat``, 10 ms ticks). Prints a
table and writes ``benchmarks/results/lockstep.json``::

    python benchmarks/lockstep.py [--rounds 2] [--ref ref1] [--modes control]
    python benchmarks/lockstep.py --rounds 1 --modes control --profile DIR

``--profile DIR`` runs every flight under cProfile: the SITL as a whole
(``DIR/MODE-I-sitl.prof``), the station's main thread and each of its other threads
(``DIR/MODE-I-station-THREAD.prof``), for ``python -m pstats``. The profiles count CPU
time (each thread's own, the SITL's process time), not wall time: in lockstep each side
mostly waits for the other, and a wall-clock profile shows the other process's work as
time spent in ``sendto`` and ``acquire``. The times include the profiler's overhead.

``--baseline DIR`` flies a checkout of another revision too, in alternation with this
tree (baseline, this, baseline, ...; each child imports its tree's packages through
``PYTHONPATH``, which its SITL child inherits), and prints this / baseline for each mode::

    git archive main | tar -x -C /tmp/base
    python benchmarks/lockstep.py --baseline /tmp/base --rounds 3 --modes control

Under a minute on a loaded 2-core machine with the defaults.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

OUT = Path(__file__).parent / "results" / "lockstep.json"
MODES = {"every-frame": ["--lockstep-every-frame"], "control": []}
"""The two contracts, by the ``gs run`` options that choose them."""


def process_cpu_s(pid: int | str) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux ``/proc/PID/stat``)."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    fields = stat[stat.rindex(")") + 2 :].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def thread_cpu_s() -> dict[str, float]:
    """User + system CPU seconds of each live thread of this process so far, by its name
    without the ports and timestamps in it (``/proc/self/task/TID/stat``)."""
    out: dict[str, float] = {}
    for thread in threading.enumerate():
        try:
            cpu = process_cpu_s(f"self/task/{thread.native_id}")
        except OSError:  # it ended meanwhile
            continue
        name = re.sub(r"[-:]?[0-9][0-9.:_-]*", "", thread.name)
        out[name] = out.get(name, 0.0) + cpu
    return out


def profile_threads(prefix: str) -> None:
    """Run every thread started from now on under its own cProfile, dumped to
    ``PREFIX-THREAD.prof`` when the thread ends."""
    run = threading.Thread.run

    def profiled_run(self):
        profile = cProfile.Profile(time.thread_time)
        try:
            profile.runcall(run, self)
        finally:
            name = re.sub(r"[^A-Za-z0-9_.-]", "_", self.name)
            profile.dump_stats(f"{prefix}-{name}.prof")

    threading.Thread.run = profiled_run


def child(argv: list[str], profile_prefix: str | None) -> None:
    """Run ``gs`` with ``argv`` in this process, timing its phases; print them as JSON."""
    from groundstation.cli.main import main
    from groundstation.flight import runtime, sitl_process

    marks = {"main": time.time()}
    sitl: list[int] = []

    start, run = sitl_process.SitlProcess.start, runtime.Runtime.run
    if profile_prefix is not None:
        command = sitl_process.sitl_command
        sitl_process.sitl_command = lambda options: [
            sys.executable,
            __file__,
            "--sitl-profile",
            f"{profile_prefix}-sitl.prof",
            *command(options)[3:],
        ]
        profile_threads(f"{profile_prefix}-station")

    def timed_start(self):
        marks["sitl_start"] = time.time()
        try:
            return start(self)
        finally:
            marks["sitl_ready"] = time.time()
            sitl.append(self.process.pid)

    def timed_run(self, script):
        marks["flight_start"] = time.time()
        cpu = time.process_time(), process_cpu_s(sitl[0])
        threads = thread_cpu_s()
        profile = None if profile_prefix is None else cProfile.Profile(time.thread_time)
        try:
            if profile is None:
                return run(self, script)
            return profile.runcall(run, self, script)
        finally:
            marks["flight_end"] = time.time()
            marks["station_cpu"] = time.process_time() - cpu[0]
            marks["sitl_cpu"] = process_cpu_s(sitl[0]) - cpu[1]
            marks["thread_cpu"] = {
                name: cpu_s - threads.get(name, 0.0) for name, cpu_s in thread_cpu_s().items()
            }
            if profile is not None:
                profile.dump_stats(f"{profile_prefix}-station-main.prof")

    sitl_process.SitlProcess.start = timed_start
    runtime.Runtime.run = timed_run
    code = main(argv)
    print("LOCKSTEP-BENCH " + json.dumps(marks), flush=True)
    sys.exit(code)


def profiled_sitl(path: str, argv: list[str]) -> None:
    """Run ``python -m sitl`` with ``argv`` in this process under a CPU-time cProfile,
    dumped to ``path`` when it returns."""
    from sitl.cli import main

    sys.argv = ["sitl", *argv]
    profile = cProfile.Profile(time.process_time)
    try:
        code = profile.runcall(main)
    finally:
        profile.dump_stats(path)
    sys.exit(code)


def fly(
    mode: str, ref: str, log_dir: Path, profile_prefix: str | None, tree: Path | None = None
) -> dict[str, float]:
    """One ``gs run`` of ``mode`` in a child (importing from ``tree``, None: this one's
    installed packages); its phases (s), CPU and the simulated length."""
    argv = ["run", "--sitl", "--lockstep", "--quiet", "--ref", ref, "--control-socket", "off"]
    argv += ["--log-dir", str(log_dir), *MODES[mode]]
    t0 = time.time()
    proc = subprocess.run(
        [sys.executable, __file__, "--child", profile_prefix or "-", *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env=os.environ if tree is None else {**os.environ, "PYTHONPATH": str(tree)},
        cwd=tree,
    )
    t1 = time.time()
    if proc.returncode != 0:
        raise SystemExit(f"gs run ({mode}) failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    line = next(x for x in proc.stdout.splitlines() if x.startswith("LOCKSTEP-BENCH "))
    m = json.loads(line.removeprefix("LOCKSTEP-BENCH "))
    [ticks] = log_dir.glob("flight-*/ticks.csv")
    last = ticks.read_text().strip().rsplit("\n", 1)[1]
    sim_s = float(last.split(",", 1)[0])
    return {
        "import": m["main"] - t0,
        "sitl": m["sitl_ready"] - m["sitl_start"],
        "connect": m["flight_start"] - m["main"] - (m["sitl_ready"] - m["sitl_start"]),
        "flight": m["flight_end"] - m["flight_start"],
        "after": t1 - m["flight_end"],
        "total": t1 - t0,
        "station_cpu": m["station_cpu"],
        "sitl_cpu": m["sitl_cpu"],
        "sim": sim_s,
        "thread_cpu": m["thread_cpu"],
    }


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--sitl-profile":
        profiled_sitl(sys.argv[2], sys.argv[3:])
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        child(sys.argv[3:], None if sys.argv[2] == "-" else sys.argv[2])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=2, help="runs of each mode (default 2)")
    parser.add_argument("--ref", default="ref1", help="the reference flown (default ref1)")
    parser.add_argument("--out", type=Path, default=OUT, help="where the JSON goes")
    parser.add_argument(
        "--modes",
        nargs="+",
        choices=list(MODES),
        default=list(MODES),
        help="the contracts flown, in this order each round (default: both)",
    )
    parser.add_argument(
        "--profile",
        type=Path,
        metavar="DIR",
        help="profile every flight's SITL and station threads (CPU time) with cProfile into DIR",
    )
    parser.add_argument(
        "--baseline",
        type=Path,
        metavar="DIR",
        help="a checkout of the revision to compare with (its root), flown in alternation",
    )
    args = parser.parse_args()
    if args.profile is not None:
        args.profile.mkdir(parents=True, exist_ok=True)
    trees: dict[str, Path | None] = {"": None}
    if args.baseline is not None:
        if not (args.baseline / "groundstation" / "cli" / "main.py").is_file():
            raise SystemExit(f"--baseline {args.baseline}: not a checkout of this project")
        trees = {"baseline ": args.baseline.resolve(), "this ": None}
    runs: dict[str, list[dict[str, float]]] = {
        f"{name}{mode}": [] for mode in args.modes for name in trees
    }
    with tempfile.TemporaryDirectory(prefix="lockstep-bench-") as tmp:
        for i in range(args.rounds):
            for mode in args.modes:
                for name, tree in trees.items():
                    label = f"{name}{mode}"
                    prefix = None
                    if args.profile is not None:
                        prefix = str(args.profile / f"{label.replace(' ', '-')}-{i}")
                    log_dir = Path(tmp) / f"{label.replace(' ', '-')}-{i}"
                    runs[label].append(fly(mode, args.ref, log_dir, prefix, tree))
    phases = ("import", "sitl", "connect", "flight", "after", "total")
    cpus = ("station_cpu", "sitl_cpu")
    median = {
        mode: {k: statistics.median(r[k] for r in rs) for k in (*phases, *cpus, "sim")}
        for mode, rs in runs.items()
    }
    print(f"gs run --sitl --lockstep --ref {args.ref}: median of {args.rounds} runs each, wall s")
    print(
        f"{'mode':<21}" + "".join(f"{p:>9}" for p in phases) + f"{'sim s':>8}{'RTF':>7}"
        f"{'RTF tot':>9}{'cpu gs':>8}{'cpu sitl':>9}"
    )
    for mode, m in median.items():
        rtf, rtf_total = m["sim"] / m["flight"], m["sim"] / m["total"]
        print(
            f"{mode:<21}"
            + "".join(f"{m[p]:>9.2f}" for p in phases)
            + f"{m['sim']:>8.1f}{rtf:>7.1f}{rtf_total:>9.1f}"
            + f"{m['station_cpu']:>8.2f}{m['sitl_cpu']:>9.2f}"
        )
    print("cpu gs, cpu sitl: CPU s of the flight phase (user + system); the station's by thread:")
    for mode, rs in runs.items():
        names = sorted({name for r in rs for name in r["thread_cpu"]})
        by_thread = {n: statistics.median(r["thread_cpu"].get(n, 0.0) for r in rs) for n in names}
        print(f"  {mode:<19}" + ", ".join(f"{n} {c:.2f}" for n, c in by_thread.items()))
    if args.baseline is not None:
        for mode in args.modes:
            old, new = median[f"baseline {mode}"], median[f"this {mode}"]
            print(
                f"this / baseline, {mode}: flight {new['flight'] / old['flight']:.3f}, "
                f"cpu gs {new['station_cpu'] / old['station_cpu']:.3f}, "
                f"cpu sitl {new['sitl_cpu'] / old['sitl_cpu']:.3f}, "
                f"total {new['total'] / old['total']:.3f}"
            )
    elif len(median) == len(MODES):
        old, new = median["every-frame"], median["control"]
        print(
            f"control / every-frame: flight {new['flight'] / old['flight']:.3f}, "
            f"total {new['total'] / old['total']:.3f}"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "ref": args.ref,
                "rounds": args.rounds,
                "baseline": None if args.baseline is None else str(args.baseline),
                "machine": platform.platform(),
                "runs": runs,
                "median": median,
            },
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    main()
