"""Cost of one internal plant step: our plant, rotorpy through our RK4, rotorpy's own step.

Each plant flies the same 2 s of commands (hover, then roll, pitch and thrust steps) at
its 2 ms internal step, high above the floor, after a 1 s spin-up that is not timed;
the wall-clock time per internal step is the median of ``--repeats`` runs. Also prints
the largest difference between the two rotorpy integrators over those 2 s (position,
attitude), and the cost of ``import rotorpy``'s modules (in a fresh interpreter).
Prints a table, writes ``benchmarks/results/plant_step.json``. Not part of the test
suite; needs the optional rotorpy::

    python benchmarks/plant_step.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sitl import quaternion as quat  # noqa: E402 -- after the sys.path set-up
from sitl.dynamics import PROFILES, AttitudeTarget, Plant  # noqa: E402 -- after the sys.path set-up
from sitl.plant_response import hover_thrust_norm  # noqa: E402 -- after the sys.path set-up
from sitl.rotorpy_plant import RotorpyPlant  # noqa: E402 -- after the sys.path set-up

SCRIPT_S = 2.0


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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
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
