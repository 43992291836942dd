"""``gs sweep``: many in-process runs on Dask, resumable; ``gs sweep report``: statistics.

This module is the parser only; the work is in :mod:`groundstation.cli.sweep_commands`,
imported when the command runs: Dask and the statistics cost about 0.4 s of import,
which every other ``gs`` command (a ``gs run`` child in particular) would pay otherwise.
"""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``gs sweep`` to the subcommands."""
    parser = sub.add_parser(
        "sweep",
        help="fly a sweep of in-process runs (grid or random draws) on Dask; report on it",
        description=(
            "gs sweep SPEC: fly every run of the sweep file SPEC (TOML: [sweep], [fixed], "
            "[axes]) that RESULTS does not hold yet, on a local Dask cluster (one worker "
            "per core) or on --scheduler; each finished batch is written at once, so an "
            "interrupted sweep resumes where it stopped. gs sweep report RESULTS: per "
            "group mean, std, median, 95 %% bootstrap CI, CVaR, failure rate, and paired "
            "comparisons of runs flown on the same seeds."
        ),
    )
    parser.add_argument("spec", metavar="SPEC|report", help="a sweep file, or 'report'")
    parser.add_argument("results", nargs="?", metavar="RESULTS", help="(report) results folder")
    parser.add_argument(
        "--out",
        metavar="DIR",
        help="results folder (default: results/<name> beside the sweep file)",
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="print the number of runs and a time estimate from a short calibration",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, e.g. tcp://HOST:8786 (default: a local cluster)",
    )
    parser.add_argument("--workers", type=int, metavar="N", help="local workers (default: cores)")
    parser.add_argument("--batch", type=int, metavar="N", help="runs per task (default: planned)")
    parser.add_argument("--retries", type=int, default=1, help="Dask retries of a failed task")
    parser.add_argument(
        "--retry-errors", action="store_true", help="fly the runs recorded as errors again"
    )
    parser.add_argument(
        "--by", metavar="A,B", help="(report) group by these settings (default: the spec's)"
    )
    parser.add_argument(
        "--compare",
        metavar="A",
        help="(report) pair groups differing in A (default: first of --by)",
    )
    parser.add_argument(
        "--baseline",
        metavar="V1,V2",
        help="(report) pair every group with the group of these --by values instead",
    )
    parser.add_argument("--metric", default="rms_m", help="(report) the metric (default rms_m)")
    parser.add_argument("--plot", metavar="DIR", help="(report) write box plots (and heat maps)")
    parser.add_argument(
        "--heatmap", metavar="X,Y", help="(report) heat map of the metric over settings X and Y"
    )
    parser.add_argument("--json", action="store_true", help="(report) print JSON, not Markdown")
    parser.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from groundstation.cli.sweep_commands import run

    return run(args)
