"""FB-MPC on the same runs against several plant profiles, side by side.

For each reference (default: the paper's Ref. 1-4 and the fast figure-eight of
``benchmarks/references/figure8_fast.csv``) flies ``gs eval``'s closed loop
(:func:`groundstation.evaluation.closed_loop.run_closed_loop`: FB-MPC with S_v, Table III's preset,
the runtime's estimator, offset-free, seed 0) on each profile and prints the RMS and
maximum tracking error (mm) and each profile's RMS over the last profile's. The
``rotorpy`` profile needs the optional extra. Usage::

    .venv/bin/python scripts/compare_plants.py [--profiles crazyflie rotorpy] [--ref REF ...]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.evaluation.closed_loop import RunSpec, run_closed_loop  # noqa: E402 -- after the sys.path set-up

REFERENCES = ("ref1", "ref2", "ref3", "ref4", str(ROOT / "benchmarks/references/figure8_fast.csv"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profiles", nargs="+", default=["crazyflie", "rotorpy"])
    parser.add_argument("--ref", nargs="+", default=list(REFERENCES))
    parser.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = parser.parse_args()
    rows = []
    for ref in args.ref:
        row = {"reference": Path(ref).stem}
        for profile in args.profiles:
            m = run_closed_loop(RunSpec(ref, "fbmpc", "sv", profile)).metrics
            row[profile] = {"rms_mm": 1e3 * m.rms_total_m, "max_mm": 1e3 * m.max_error_m}
        rows.append(row)
    last = args.profiles[-1]
    head = f"{'reference':<14}" + "".join(f"{p + ' rms/max':>22}" for p in args.profiles)
    head += "".join(f"{p + '/' + last:>20}" for p in args.profiles[:-1])
    print(head)
    print("-" * len(head))
    for row in rows:
        line = f"{row['reference']:<14}"
        line += "".join(f"{row[p]['rms_mm']:>13.2f}{row[p]['max_mm']:>9.2f}" for p in args.profiles)
        line += "".join(
            f"{row[p]['rms_mm'] / row[last]['rms_mm']:>20.3f}" for p in args.profiles[:-1]
        )
        print(line)
    print("FB-MPC (S_v), estimator, offset-free, seed 0; errors in mm, t >= 0")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
