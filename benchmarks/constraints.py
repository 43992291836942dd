"""Wall time of Algorithm 1 (S_v) for N0 = 2, 10, 25, cold and cached, side by side.

Cold: a fresh cache directory, so the sets are computed. Cached: the same call again,
which hashes the inputs and the set code and reads the stored entry. Every timing is the
median of several repetitions; the table also shows the cold/cached ratio.

    python benchmarks/constraints.py [--repeat N]

Writes benchmarks/results/constraints.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from controllers.constraint_sets import SetOptions
from controllers.limits import InputLimits
from groundstation.set_cache import cached_constraint_set


def measure(n0: int, repeat: int) -> dict:
    cold, cached = [], []
    volume = float("nan")
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            result = cached_constraint_set("sv", InputLimits(), SetOptions(n0=n0), Path(tmp))
            cold.append(time.perf_counter() - start)
            volume = result.polytope.volume
            start = time.perf_counter()
            again = cached_constraint_set("sv", InputLimits(), SetOptions(n0=n0), Path(tmp))
            cached.append(time.perf_counter() - start)
            assert again.cached
    return {
        "n0": n0,
        "volume": volume,
        "cold_s": statistics.median(cold),
        "cached_s": statistics.median(cached),
        "ratio": statistics.median(cold) / statistics.median(cached),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    rows = [measure(n0, args.repeat) for n0 in (2, 10, 25)]
    print(f"{'N0':>4} {'volume':>8} {'cold (s)':>9} {'cached (ms)':>12} {'cold/cached':>12}")
    for r in rows:
        print(
            f"{r['n0']:>4} {r['volume']:>8.2f} {r['cold_s']:>9.3f} "
            f"{1e3 * r['cached_s']:>12.2f} {r['ratio']:>12.0f}"
        )
    out = Path(__file__).parent / "results" / "constraints.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(rows, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
