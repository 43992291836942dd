"""Speed of one in-process ``gs eval`` run, this tree against a baseline, side by side.

The baseline is another revision of the project (default: ``main``), exported with
``git archive`` into a temporary directory. Each round runs one child process per tree
(the baseline's first in odd rounds, this tree's first in even ones, so that both see
the same machine load); each child flies the run once to warm up (imports, the disk
cache of the constraint sets, the reference's spline) and then ``--repeats`` times,
and reports the fastest. A run is :func:`groundstation.evaluation.closed_loop.run_closed_loop`
of ``RunSpec(reference, profile=...)``: the settling period (5 s) and the reference,
all simulated. Prints, per tree, the simulated seconds per wall-clock second (the
median over the rounds; also per CPU second of the child, less sensitive to a
loaded machine) and their ratio, and the runs' RMS tracking errors with the
largest difference between the trees (mm): the speed-up must not move the results.
Writes ``benchmarks/results/eval.json``. Not part of the test suite; under a minute with
the defaults::

    python benchmarks/eval.py [--baseline main] [--ref ref1] [--profile crazyflie]
        [--rounds 3] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np
from trees import child_report, export_tree  # benchmarks/trees.py, beside this script

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "eval.json"
PACKAGES = ("controllers", "groundstation", "links", "sitl")

CHILD = """
import json, sys, time
from groundstation.evaluation.closed_loop import SETTLE_S, RunSpec, run_closed_loop
spec = RunSpec(reference=sys.argv[1], profile=sys.argv[2])
repeats = int(sys.argv[3])
result = run_closed_loop(spec)  # warm-up: imports, the set cache, the reference
walls, cpus = [], []
for _ in range(repeats):
    start, cpu = time.perf_counter(), time.process_time()
    result = run_closed_loop(spec)
    walls.append(time.perf_counter() - start)
    cpus.append(time.process_time() - cpu)
sim_s = SETTLE_S + float(result.trace.t[-1]) + result.sample_time_s
print(json.dumps({
    "package": __import__("groundstation").__file__,
    "sim_s": sim_s,
    "wall_s": min(walls),
    "cpu_s": min(cpus),
    "rms_mm": [1e3 * c for c in result.metrics.rms_m],
    "rms_total_mm": 1e3 * result.metrics.rms_total_m,
    "max_error_mm": 1e3 * result.metrics.max_error_m,
}))
"""


def export_baseline(revision: str, into: Path) -> None:
    """The baseline's packages (``git archive`` of ``revision``) under ``into``."""
    export_tree(revision, into, PACKAGES)


def run_child(tree: Path, ref: str, profile: str, repeats: int) -> dict:
    """One child process flying the run from the packages under ``tree``."""
    return child_report(tree, CHILD, ref, profile, str(repeats))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="main", help="git revision to compare against")
    parser.add_argument("--ref", default="ref1", help="the reference flown (default ref1)")
    parser.add_argument("--profile", default="crazyflie", help="plant profile (default crazyflie)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds of both trees (default 3)")
    parser.add_argument("--repeats", type=int, default=2, help="timed runs per child (default 2)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="gs-eval-baseline-") as tmp:
        baseline = Path(tmp)
        export_baseline(args.baseline, baseline)
        trees = {"baseline": baseline, "this tree": ROOT}
        reports: dict[str, list[dict]] = {name: [] for name in trees}
        for r in range(args.rounds):
            order = list(trees) if r % 2 == 0 else list(trees)[::-1]
            for name in order:
                reports[name].append(run_child(trees[name], args.ref, args.profile, args.repeats))
    rows = {}
    for name, runs in reports.items():
        speed = [run["sim_s"] / run["wall_s"] for run in runs]
        cpu_speed = [run["sim_s"] / run["cpu_s"] for run in runs]
        rows[name] = {
            "sim_s": runs[0]["sim_s"],
            "wall_s": [run["wall_s"] for run in runs],
            "cpu_s": [run["cpu_s"] for run in runs],
            "sim_s_per_wall_s": float(np.median(speed)),
            "sim_s_per_cpu_s": float(np.median(cpu_speed)),
            "rms_mm": runs[0]["rms_mm"],
            "rms_total_mm": runs[0]["rms_total_mm"],
            "max_error_mm": runs[0]["max_error_mm"],
        }
    base, new = rows["baseline"], rows["this tree"]
    rms_gap = max(abs(a - b) for a, b in zip(base["rms_mm"], new["rms_mm"], strict=True))
    max_gap = abs(base["max_error_mm"] - new["max_error_mm"])
    print(
        f"gs eval --ref {args.ref} --profile {args.profile}: {base['sim_s']:.1f} simulated s "
        f"(5 s settling + the reference); {args.rounds} rounds, fastest of {args.repeats} runs"
    )
    print(
        f"{'tree':<12} {'sim s / wall s':>15} {'sim s / CPU s':>14} {'wall s (rounds)':>24} "
        f"{'RMS x, y, z mm':>26}"
    )
    for name, row in rows.items():
        walls = ", ".join(f"{w:.3f}" for w in row["wall_s"])
        rms = ", ".join(f"{c:.4f}" for c in row["rms_mm"])
        print(
            f"{name:<12} {row['sim_s_per_wall_s']:>15.1f} {row['sim_s_per_cpu_s']:>14.1f} "
            f"{walls:>24} {rms:>26}"
        )
    ratio = new["sim_s_per_wall_s"] / base["sim_s_per_wall_s"]
    cpu_ratio = new["sim_s_per_cpu_s"] / base["sim_s_per_cpu_s"]
    print(f"speed-up (this tree / {args.baseline}): {ratio:.2f}x wall, {cpu_ratio:.2f}x CPU")
    print(f"largest RMS difference {rms_gap:.2e} mm, max-error difference {max_gap:.2e} mm")
    report = {
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "baseline": args.baseline,
        "ref": args.ref,
        "profile": args.profile,
        "trees": rows,
        "speedup": ratio,
        "speedup_cpu": cpu_ratio,
        "rms_gap_mm": rms_gap,
        "max_error_gap_mm": max_gap,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=2))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
