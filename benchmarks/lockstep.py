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
whole command's. Prints a table and writes ``benchmarks/results/lockstep.json``::

    python benchmarks/lockstep.py [--rounds 2] [--ref ref1]

Under a minute on a loaded 2-core machine with the defaults.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).parent / "results" / "lockstep.json"
MODES = {"every-frame": ["--lockstep-every-frame"], "control": []}
"""The two contracts, by the ``gs run`` options that choose them."""


def child(argv: list[str]) -> None:
    """Run ``gs`` with ``argv`` in this process, timing its phases; print them as JSON."""
    from groundstation.cli.main import main
    from groundstation.flight import runtime, sitl_process

    marks = {"main": time.time()}

    start, run = sitl_process.SitlProcess.start, runtime.Runtime.run

    def timed_start(self):
        marks["sitl_start"] = time.time()
        try:
            return start(self)
        finally:
            marks["sitl_ready"] = time.time()

    def timed_run(self, script):
        marks["flight_start"] = time.time()
        try:
            return run(self, script)
        finally:
            marks["flight_end"] = time.time()

    sitl_process.SitlProcess.start = timed_start
    runtime.Runtime.run = timed_run
    code = main(argv)
    print("LOCKSTEP-BENCH " + json.dumps(marks), flush=True)
    sys.exit(code)


def fly(mode: str, ref: str, log_dir: Path) -> dict[str, float]:
    """One ``gs run`` of ``mode`` in a child; its phases (s) and the simulated length."""
    argv = ["run", "--sitl", "--lockstep", "--quiet", "--ref", ref, "--control-socket", "off"]
    argv += ["--log-dir", str(log_dir), *MODES[mode]]
    t0 = time.time()
    proc = subprocess.run(
        [sys.executable, __file__, "--child", *argv], capture_output=True, text=True, timeout=300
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
        "sim": sim_s,
    }


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=2, help="runs of each mode (default 2)")
    parser.add_argument("--ref", default="ref1", help="the reference flown (default ref1)")
    parser.add_argument("--out", type=Path, default=OUT, help="where the JSON goes")
    args = parser.parse_args()
    runs: dict[str, list[dict[str, float]]] = {mode: [] for mode in MODES}
    with tempfile.TemporaryDirectory(prefix="lockstep-bench-") as tmp:
        for i in range(args.rounds):
            for mode in MODES:
                runs[mode].append(fly(mode, args.ref, Path(tmp) / f"{mode}-{i}"))
    phases = ("import", "sitl", "connect", "flight", "after", "total")
    median = {
        mode: {k: statistics.median(r[k] for r in rs) for k in (*phases, "sim")}
        for mode, rs in runs.items()
    }
    print(f"gs run --sitl --lockstep --ref {args.ref}: median of {args.rounds} runs each, wall s")
    print(
        f"{'mode':<12}" + "".join(f"{p:>9}" for p in phases) + f"{'sim s':>8}{'RTF':>7}"
        f"{'RTF tot':>9}"
    )
    for mode, m in median.items():
        rtf, rtf_total = m["sim"] / m["flight"], m["sim"] / m["total"]
        print(
            f"{mode:<12}"
            + "".join(f"{m[p]:>9.2f}" for p in phases)
            + f"{m['sim']:>8.1f}{rtf:>7.1f}{rtf_total:>9.1f}"
        )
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
