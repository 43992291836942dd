"""``gs constraints``: Table II of the paper for the flat input constraint sets we build."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from controllers.approximation import PAPER_GENERATORS
from controllers.constraint_sets import (
    DEFAULT_ENDS,
    DEFAULT_MARGIN,
    SET_NAMES,
    YAW_FRAME_SETS,
    SetOptions,
)
from controllers.errors import ControllersError
from controllers.flatness import GRAVITY
from controllers.input_sets import v_tilde_volume
from controllers.limits import InputLimits
from groundstation.cli.progress import ProgressBar
from groundstation.errors import UsageError
from groundstation.set_cache import CachedSet, cached_constraint_set

PAPER_TABLE_II = {
    ("sv", 2): (122.57, 28, 20),
    ("sv", 25): (125.27, 226, 216),
    ("pv", None): (10.29, 8, 6),
    ("bv", None): (17.39, 8, 6),
}
"""Table II of the paper: (volume, vertices, inequalities), valid for Table I's inputs."""


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "constraints",
        help="compute the flat input constraint sets and print Table II",
        description=(
            "Compute the inner approximations of V-tilde (the paper's S_v by Algorithm 1, "
            "the boxes P_v and B_v, our inscribed polytope, and the yaw-frame set) and "
            "print the paper's Table II with the paper's values beside ours. Results are "
            "cached on disk, keyed by every input."
        ),
    )
    parser.add_argument(
        "--set",
        dest="set_name",
        choices=(*SET_NAMES, "all"),
        default="all",
        help="which set to compute (default: all)",
    )
    parser.add_argument("--n0", type=int, default=2, help="N0 of eq:N0 for S_v (default: 2)")
    parser.add_argument(
        "--ends",
        choices=("points", "margin"),
        default=DEFAULT_ENDS,
        help="handling of the degenerate end points of eq:N0 (default: %(default)s)",
    )
    parser.add_argument(
        "--margin",
        type=float,
        default=DEFAULT_MARGIN,
        help="with --ends margin, how far the end points move inward, as a fraction of "
        "T_max (default: %(default)s)",
    )
    parser.add_argument(
        "--generators",
        metavar="ROWS",
        help="generator matrix G as three ';'-separated rows of ','-separated numbers "
        "(default: Table I's)",
    )
    parser.add_argument(
        "--v-int",
        action="append",
        metavar="X,Y,Z",
        help="an interior point of your own for S_v instead of eq:N0 (repeatable)",
    )
    parser.add_argument(
        "--max-facets",
        type=int,
        default=20,
        help="facet budget of the inscribed and yaw sets (default: 20)",
    )
    parser.add_argument("--thrust-max", type=float, default=2 * GRAVITY, help="T_max in m/s^2")
    parser.add_argument("--roll-max-deg", type=float, default=10.0, help="phi_max in degrees")
    parser.add_argument("--pitch-max-deg", type=float, default=10.0, help="theta_max in degrees")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--plot", type=Path, metavar="FILE.png", help="write a 3-D figure")
    parser.add_argument("--cache-dir", type=Path, help="cache directory (default: user cache)")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    limits, options = _parse_inputs(args)
    names = SET_NAMES if args.set_name == "all" else (args.set_name,)
    results: dict[str, CachedSet] = {}
    for name in names:
        bar = ProgressBar(f"Algorithm 1, N0 = {options.n0}") if name == "sv" else None
        try:
            results[name] = cached_constraint_set(name, limits, options, args.cache_dir, bar)
        except ControllersError as exc:
            raise UsageError(str(exc)) from exc
        finally:
            if bar is not None:
                bar.close()
        if results[name].note:
            print(f"gs constraints: {results[name].note}", file=sys.stderr)
    rows = [_row(name, results[name], limits, options) for name in names]
    if args.json:
        print(json.dumps({"v_tilde_volume": v_tilde_volume(limits), "sets": rows}, indent=2))
    else:
        print(_table(rows, limits))
    if args.plot is not None:
        from groundstation.figures.constraint_sets import plot_constraint_sets

        plot_constraint_sets({n: r.polytope for n, r in results.items()}, limits, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


def _parse_inputs(args: argparse.Namespace) -> tuple[InputLimits, SetOptions]:
    try:
        limits = InputLimits(
            thrust_max=args.thrust_max,
            roll_max_rad=math.radians(args.roll_max_deg),
            pitch_max_rad=math.radians(args.pitch_max_deg),
        )
    except ControllersError as exc:
        raise UsageError(str(exc)) from exc
    generators = PAPER_GENERATORS
    if args.generators is not None:
        try:
            generators = np.array(
                [[float(x) for x in row.split(",")] for row in args.generators.split(";")]
            )
        except ValueError as exc:
            raise UsageError(f"--generators {args.generators!r}: {exc}") from exc
        if generators.ndim != 2:
            raise UsageError(f"--generators {args.generators!r}: rows of unequal length")
    interior = None
    if args.v_int:
        try:
            interior = tuple(tuple(float(x) for x in p.split(",")) for p in args.v_int)
        except ValueError as exc:
            raise UsageError(f"--v-int: {exc}") from exc
        bad = [p for p in interior if len(p) != 3]
        if bad:
            raise UsageError(f"--v-int {bad[0]!r}: a point needs three coordinates")
    if args.n0 < 1:
        raise UsageError(f"--n0 {args.n0}: must be an integer >= 1")
    if not 0.0 < args.margin < 0.5:
        raise UsageError(f"--margin {args.margin}: must lie in (0, 0.5)")
    if not 4 <= args.max_facets <= 100:
        raise UsageError(f"--max-facets {args.max_facets}: must lie in 4..100")
    options = SetOptions(
        n0=args.n0,
        generators=tuple(map(tuple, generators.tolist())),
        ends=args.ends,
        margin=args.margin,
        max_facets=args.max_facets,
        interior=interior,
    )
    return limits, options


def _paper_values(name: str, limits: InputLimits, options: SetOptions) -> tuple | None:
    paper_inputs = (
        limits == InputLimits()
        and np.array_equal(np.array(options.generators), PAPER_GENERATORS)
        and options.interior is None
    )
    if not paper_inputs:
        return None
    return PAPER_TABLE_II.get((name, options.n0 if name == "sv" else None))


def _row(name: str, result: CachedSet, limits: InputLimits, options: SetOptions) -> dict:
    poly = result.polytope
    paper = _paper_values(name, limits, options)
    return {
        "set": name,
        "frame": "yaw" if name in YAW_FRAME_SETS else "world",
        "volume": poly.volume,
        "vertices": poly.n_vertices,
        "inequalities": poly.n_inequalities,
        "share_of_v_tilde": poly.volume / v_tilde_volume(limits),
        "compute_time_s": result.compute_time_s,
        "cached": result.cached,
        "paper_volume": None if paper is None else paper[0],
        "paper_vertices": None if paper is None else paper[1],
        "paper_inequalities": None if paper is None else paper[2],
    }


def _table(rows: list[dict], limits: InputLimits) -> str:
    def paper(value: object, fmt: str) -> str:
        return "-" if value is None else format(value, fmt)

    header = (
        f"{'set':<10} {'volume':>8} {'paper':>8} {'vertices':>8} {'paper':>6} "
        f"{'ineq.':>6} {'paper':>6} {'of V~':>7} {'time':>9}"
    )
    lines = [header, "-" * len(header)]
    for r in rows:
        source = "cached" if r["cached"] else "computed"
        lines.append(
            f"{r['set']:<10} {r['volume']:>8.2f} {paper(r['paper_volume'], '.2f'):>8} "
            f"{r['vertices']:>8d} {paper(r['paper_vertices'], 'd'):>6} "
            f"{r['inequalities']:>6d} {paper(r['paper_inequalities'], 'd'):>6} "
            f"{100 * r['share_of_v_tilde']:>6.1f}% {r['compute_time_s']:>8.3f}s  ({source})"
        )
    lines.append(
        f"vol(V-tilde) = {v_tilde_volume(limits):.2f}; 'yaw' is in the yaw frame and "
        "bounded by its own, larger set, not by V-tilde."
    )
    return "\n".join(lines)
