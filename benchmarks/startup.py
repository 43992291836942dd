"""Start-up and shut-down of ``gs run --sitl --lockstep --ref ref1``: this tree against a
baseline checkout of another revision, side by side.

Each run is the real command line in a child process (``gs run`` starting its SITL),
the two trees flown in alternation (baseline, this, baseline, ...) so that both see the
same machine load; the child imports the tree's packages through ``PYTHONPATH`` (its
SITL child inherits it). The child times its own phases on the wall clock, patching
the SITL's start and the loop's run only once their modules are imported (so the
timing does not move any import):

- ``python``: the process's start to the first line of this script (the interpreter);
- ``to_sitl``: from there to the SITL child's start (the station's imports, the
  configuration, the constraint set);
- ``sitl``: the SITL child's start to its READY line (the station importing its link
  and mocap modules meanwhile, where the tree does);
- ``connect``: the READY line to the loop's start (the rest of the imports, the log,
  the link's and the mocap's first contact);
- ``flight``: the loop;
- ``after``: the loop's end to the process's exit (the landing's report, closing, the
  SITL's stop, the interpreter's exit);
- ``start``: the process's start to the loop's start (all of the above before the flight).

``cpu`` is the CPU time (user + system) of the ``gs run`` child and its SITL (both
waited for, exits included); ``gs_cpu`` that of the ``gs run`` process alone up to the
end of its entry point, of which ``gs_start_cpu`` before the loop and
``gs_flight_cpu`` in it. Prints medians and the
ratios this / baseline, and writes ``benchmarks/results/startup.json``::

    git -C /path/to/repo worktree add /tmp/base main     # or: git archive REV | tar -x
    python benchmarks/startup.py --baseline /tmp/base [--rounds 3]

Without ``--baseline`` only this tree is flown. Under a minute with the defaults on a
loaded 2-core machine.
"""

from __future__ import annotations

import argparse
import importlib.abc
import importlib.machinery
import json
import math
import os
import platform
import resource
import runpy
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "startup.json"
ARGV = ["run", "--sitl", "--lockstep", "--quiet", "--control-socket", "off"]
PHASES = ("python", "to_sitl", "sitl", "connect", "flight", "after", "start", "total")


class _PatchOnImport(importlib.abc.MetaPathFinder):
    """Run a patch on a module right after it is first executed (wherever it is imported)."""

    def __init__(self, patches: dict[str, Callable[[object], None]]) -> None:
        self.patches = patches

    def find_spec(self, name, path, target=None):
        patch = self.patches.pop(name, None)
        if patch is None:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        execute = spec.loader.exec_module

        def exec_module(module) -> None:
            execute(module)
            patch(module)

        spec.loader.exec_module = exec_module
        return spec


def _cpu_s() -> float:
    """This process's CPU time so far, user and system (s)."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _timed(marks: dict[str, float], cls: type, method: str, before: str, after: str) -> None:
    original = getattr(cls, method)

    def timed(self, *args, **kwargs):
        marks[before], marks[before + "_cpu"] = time.time(), _cpu_s()
        try:
            return original(self, *args, **kwargs)
        finally:
            marks[after], marks[after + "_cpu"] = time.time(), _cpu_s()

    setattr(cls, method, timed)


def _time_sitl(marks: dict[str, float], cls: type) -> None:
    """``sitl_start`` at the child's start (``launch``, where the tree has it: the station
    then works while the SITL starts), ``sitl_ready`` once ``start`` has its READY line."""
    for method in ("launch", "start"):
        original = getattr(cls, method, None)
        if original is None:
            continue

        def timed(self, *args, _original=original, _method=method, **kwargs):
            marks.setdefault("sitl_start", time.time())
            try:
                return _original(self, *args, **kwargs)
            finally:
                if _method == "start":
                    marks["sitl_ready"] = time.time()

        setattr(cls, method, timed)


def child(argv: list[str]) -> None:
    """Run ``gs`` with ``argv`` in this process, timing its phases; print them as JSON
    (``gs cpu`` up to the end of the tree's entry point, before the interpreter exits)."""
    marks = {"script": time.time()}
    sys.meta_path.insert(
        0,
        _PatchOnImport(
            {
                "groundstation.flight.sitl_process": lambda m: _time_sitl(marks, m.SitlProcess),
                "groundstation.flight.runtime": lambda m: _timed(
                    marks, m.Runtime, "run", "flight_start", "flight_end"
                ),
            }
        ),
    )
    sys.argv = ["gs", *argv]
    try:  # the tree's own process entry (python -m groundstation), its exit included
        runpy.run_module("groundstation", run_name="__main__", alter_sys=True)
    finally:
        marks["gs_cpu"] = _cpu_s()
        package = sys.modules["groundstation"].__file__
        print("STARTUP-BENCH " + json.dumps({**marks, "package": package}), flush=True)


def fly(tree: Path, ref: str, log_dir: Path) -> dict[str, float]:
    """One ``gs run`` of ``tree``'s code in a child; its phases (s) and CPU (s)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    argv = [*ARGV, "--ref", ref, "--log-dir", str(log_dir)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.time()
    proc = subprocess.run(
        [sys.executable, __file__, "--child", *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=tree,
    )
    t1 = time.time()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"gs run ({tree}) failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    line = next(x for x in proc.stdout.splitlines() if x.startswith("STARTUP-BENCH "))
    m = json.loads(line.removeprefix("STARTUP-BENCH "))
    if not Path(m["package"]).is_relative_to(tree):
        raise SystemExit(f"the child flew {m['package']}, not {tree}'s code")
    return {
        "python": m["script"] - t0,
        "to_sitl": m["sitl_start"] - m["script"],
        "sitl": m["sitl_ready"] - m["sitl_start"],
        "connect": m["flight_start"] - m["sitl_ready"],
        "flight": m["flight_end"] - m["flight_start"],
        "after": t1 - m["flight_end"],
        "start": m["flight_start"] - t0,
        "total": t1 - t0,
        "cpu": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
        "gs_cpu": m["gs_cpu"],
        "gs_start_cpu": m["flight_start_cpu"],
        "gs_flight_cpu": m["flight_end_cpu"] - m["flight_start_cpu"],
    }


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3, help="runs of each tree (default 3)")
    parser.add_argument("--ref", default="ref1", help="the reference flown (default ref1)")
    parser.add_argument(
        "--baseline", type=Path, help="a checkout of the revision to compare with (its root)"
    )
    parser.add_argument("--out", type=Path, default=OUT, help="where the JSON goes")
    args = parser.parse_args()
    trees = {"this": HERE.parent}
    if args.baseline is not None:
        if not (args.baseline / "groundstation" / "cli" / "main.py").is_file():
            raise SystemExit(f"--baseline {args.baseline}: not a checkout of this project")
        trees = {"baseline": args.baseline.resolve(), **trees}
    runs: dict[str, list[dict[str, float]]] = {name: [] for name in trees}
    with tempfile.TemporaryDirectory(prefix="startup-bench-") as tmp:
        for i in range(args.rounds):
            for name, tree in trees.items():
                runs[name].append(fly(tree, args.ref, Path(tmp) / f"{name}-{i}"))
    cpu_keys = ("cpu", "gs_cpu", "gs_start_cpu", "gs_flight_cpu")
    median = {
        name: {k: statistics.median(r[k] for r in rs) for k in (*PHASES, *cpu_keys)}
        for name, rs in runs.items()
    }
    print(f"gs run --sitl --lockstep --ref {args.ref}: median of {args.rounds} runs each")
    for title, keys, width in (("wall s", PHASES, 9), ("CPU s", cpu_keys, 15)):
        print(f"{title:<10}" + "".join(f"{k:>{width}}" for k in keys))
        for name, m in median.items():
            print(f"{name:<10}" + "".join(f"{m[k]:>{width}.3f}" for k in keys))
        if "baseline" in median:
            old, new = median["baseline"], median["this"]
            ratios = (new[k] / old[k] if old[k] else math.nan for k in keys)
            print(f"{'ratio':<10}" + "".join(f"{r:>{width}.2f}" for r in ratios))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "ref": args.ref,
                "rounds": args.rounds,
                "trees": {k: str(v) for k, v in trees.items()},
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
