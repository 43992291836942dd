"""Cost of one internal plant step: our plant, rotorpy through our RK4, rotorpy's own step.

Each plant flies the same 2 s of commands (hover, then roll, pitch and thrust steps) at
its 2 ms internal step, high above the floor, after a 1 s spin-up that is not timed;
the wall-clock time per internal step is the median of ``--repeats`` runs. Also prints
the largest difference between the two rotorpy integrators over those 2 s (position,
attitude), and the cost of ``import rotorpy``'s modules (in a fresh interpreter).
Prints a table, writes ``benchmarks/results/plant_step.json``. Not part of the test
suite; needs the optional rotorpy::

    python benchmarks/plant_step.py [--repeats 3]

``--baseline REV`` instead times our plant (``crazyflie``, airborne, commands changing
every 20 ms) at its two callers' cadences, this tree against another revision exported
with ``git archive``, side by side: one child process per tree and round, in alternating
order, each reporting its fastest CPU time of ``--repeats``:

* the SITL's mocap frame: ``step_to`` the next 10 ms frame (5 internal steps),
  ``measure_pose`` and ``state`` three times (the loop's and telemetry's reads);
* ``gs eval``'s control period: ``step_to_measuring`` over 100 ms with its 10 poses.

Prints µs per frame and per period, the ratio of the trees, and whether they flew the
same states and poses bit for bit (a digest of every value); writes
``benchmarks/results/plant_cadence.json``. Needs no rotorpy; under a minute::

    python benchmarks/plant_step.py --baseline 94ef127 [--rounds 5] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from trees import child_report, export_tree  # noqa: E402 -- benchmarks/trees.py, beside this script

from sitl import quaternion as quat  # noqa: E402 -- after the sys.path set-up
from sitl.dynamics import PROFILES, AttitudeTarget, Plant  # noqa: E402 -- after the sys.path set-up
from sitl.plant_response import hover_thrust_norm  # noqa: E402 -- after the sys.path set-up

SCRIPT_S = 2.0
CADENCE_OUT = ROOT / "benchmarks/results/plant_cadence.json"

CADENCE_CHILD = """
import hashlib, json, math, sys, time
from sitl.dynamics import PROFILES, AttitudeTarget, Plant
from sitl.plant_response import hover_thrust_norm
prof = PROFILES["crazyflie"]
hover = hover_thrust_norm(prof)
repeats = int(sys.argv[1])

def target(k):
    return AttitudeTarget.from_euler(
        0.05 * math.sin(0.3 * k), 0.05 * math.cos(0.2 * k), 0.0,
        hover * (1.0 + 0.01 * math.sin(0.1 * k)))

def sitl_frames(digest, frames=1000):
    plant = Plant(prof, seed=1, position_ned=(0.0, 0.0, -1000.0))  # airborne throughout
    for i in range(frames):
        if i % 2 == 0:
            command = target(i // 2)
        plant.step_to(command, 0.01 * (i + 1))
        pose = plant.measure_pose()
        for _ in range(3):
            s = plant.state
        digest.update(repr((pose.position_ned.tolist(), pose.q_ned_frd,
                            s.position_ned.tolist(), s.velocity_ned.tolist(), s.q_ned_frd,
                            s.thrust_norm)).encode())
    return frames

def eval_periods(digest, periods=200):
    plant = Plant(prof, seed=1, position_ned=(0.0, 0.0, -1000.0))
    for k in range(periods):
        t = 0.1 * k
        poses = plant.step_to_measuring(target(k), t + 0.1, [t + 0.01 * (i + 1) for i in range(10)])
        s = plant.state
        digest.update(repr(([(p.time_s, p.position_ned.tolist(), p.q_ned_frd) for p in poses],
                            s.position_ned.tolist(), s.velocity_ned.tolist())).encode())
    return periods

out = {"package": __import__("sitl").__file__}
for fn in (sitl_frames, eval_periods):
    best = math.inf
    for _ in range(repeats + 1):  # the first warms up
        digest = hashlib.sha256()
        cpu = time.process_time()
        n = fn(digest)
        best = min(best, (time.process_time() - cpu) / n)
    out[fn.__name__] = {"cpu_s": best, "digest": digest.hexdigest()}
print(json.dumps(out))
"""


def commands(hover: float) -> list[tuple[float, AttitudeTarget]]:
    """(hold time s, target): 2 s in all."""
    e = AttitudeTarget.from_euler
    return [
        (0.5, e(0.0, 0.0, 0.0, hover)),
        (0.5, e(0.3, 0.0, 0.0, hover * 1.2)),
        (0.5, e(-0.2, 0.25, 0.0, hover * 1.3)),
        (0.5, e(0.0, -0.3, 0.5, 0.3)),
    ]


def fly(make) -> tuple[float, list]:
    plant = make()
    hover = hover_thrust_norm(plant.profile)
    plant.step(AttitudeTarget.from_euler(0.0, 0.0, 0.0, hover), 1.0)
    states = []
    tic = time.perf_counter()
    for hold, target in commands(hover):
        for _ in range(int(round(hold / 0.05))):
            states.append(plant.step(target, 0.05))
    elapsed = time.perf_counter() - tic
    return elapsed / round(SCRIPT_S / plant.profile.internal_step_s), states


def cadence_child(tree: Path, repeats: int) -> dict:
    """One child process timing the two cadences with the ``sitl`` under ``tree``."""
    return child_report(tree, CADENCE_CHILD, str(repeats))


def compare_cadences(baseline_rev: str, rounds: int, repeats: int) -> int:
    """``--baseline``: the two cadences, this tree against ``baseline_rev`` (docstring)."""
    with tempfile.TemporaryDirectory(prefix="gs-plant-baseline-") as tmp:
        baseline = Path(tmp)
        export_tree(baseline_rev, baseline, ("sitl",))
        trees = {"baseline": baseline, "this tree": ROOT}
        reports: dict[str, list[dict]] = {name: [] for name in trees}
        for r in range(rounds):
            for name in list(trees) if r % 2 == 0 else list(trees)[::-1]:
                reports[name].append(cadence_child(trees[name], repeats))
    cadences = {"sitl_frames": "SITL frame (10 ms)", "eval_periods": "gs eval period (100 ms)"}
    result: dict = {"baseline": baseline_rev, "rounds": rounds, "repeats": repeats}
    print(f"our plant (crazyflie), CPU µs, median of {rounds} rounds (fastest of {repeats})")
    print(f"{'cadence':<26}{baseline_rev:>12}{'this tree':>12}{'ratio':>8}  same bits")
    for key, label in cadences.items():
        us = {
            name: 1e6 * float(np.median([run[key]["cpu_s"] for run in runs]))
            for name, runs in reports.items()
        }
        same = len({run[key]["digest"] for runs in reports.values() for run in runs}) == 1
        ratio = us["this tree"] / us["baseline"]
        print(f"{label:<26}{us['baseline']:>12.1f}{us['this tree']:>12.1f}{ratio:>8.2f}  {same}")
        result[key] = {"baseline_us": us["baseline"], "this_tree_us": us["this tree"]}
        result[key] |= {"ratio": ratio, "same_bits": same}
    CADENCE_OUT.parent.mkdir(parents=True, exist_ok=True)
    CADENCE_OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {CADENCE_OUT.relative_to(ROOT)}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--baseline",
        metavar="REV",
        help="time the SITL's and gs eval's cadences against this git revision instead",
    )
    parser.add_argument(
        "--rounds", type=int, default=5, help="with --baseline: rounds of both trees"
    )
    args = parser.parse_args()
    if args.baseline:
        return compare_cadences(args.baseline, args.rounds, args.repeats)
    from sitl.rotorpy_plant import RotorpyPlant  # the optional rotorpy, only here

    start = (0.0, 0.0, -50.0)
    plants = {
        "ours (crazyflie)": lambda: Plant(PROFILES["crazyflie"], position_ned=start),
        "rotorpy, our RK4": lambda: RotorpyPlant(PROFILES["rotorpy"], position_ned=start),
        "rotorpy, its step()": lambda: RotorpyPlant(
            PROFILES["rotorpy"], position_ned=start, integrator="rotorpy"
        ),
    }
    results, states = {}, {}
    for name, make in plants.items():
        times = []
        for _ in range(args.repeats):
            per_step, states[name] = fly(make)
            times.append(per_step)
        results[name] = float(np.median(times))
    a, b = states["rotorpy, our RK4"], states["rotorpy, its step()"]
    dp = max(
        float(np.max(np.abs(x.position_ned - y.position_ned))) for x, y in zip(a, b, strict=True)
    )
    da = max(
        math.degrees(
            math.sqrt(
                sum(
                    c * c
                    for c in quat.to_rotation_vector(
                        quat.multiply(quat.conjugate(x.q_ned_frd), y.q_ned_frd)
                    )
                )
            )
        )
        for x, y in zip(a, b, strict=True)
    )
    code = (
        "import time; t = time.perf_counter(); import rotorpy.vehicles.multirotor; "
        "print(time.perf_counter() - t)"
    )
    import_s = float(
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        ).stdout
    )
    print(f"{'plant':<22}{'µs / 2 ms step':>16}{'x real time':>14}")
    for name, per_step in results.items():
        print(f"{name:<22}{1e6 * per_step:>16.0f}{per_step / 0.002:>14.3f}")
    ratio = results["rotorpy, its step()"] / results["rotorpy, our RK4"]
    print(
        f"rotorpy's step() / our RK4: {ratio:.1f}x; largest difference over the 2 s: "
        f"position {dp:.1e} m, attitude {da:.1e} deg"
    )
    print(f"import rotorpy.vehicles.multirotor: {import_s:.2f} s")
    out = ROOT / "benchmarks/results/plant_step.json"
    out.write_text(
        json.dumps(
            {
                "machine": platform.platform(),
                "python": platform.python_version(),
                "step_s": results,
                "step_ratio_rotorpy_over_rk4": ratio,
                "max_position_difference_m": dp,
                "max_attitude_difference_deg": da,
                "rotorpy_import_s": import_s,
            },
            indent=1,
        )
        + "\n"
    )
    print(f"wrote {out.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
