"""A sweep's report: its statistics as Markdown tables and as JSON.

:func:`build_report` computes the groups and the paired comparisons of
:mod:`groundstation.sweep.statistics`; :func:`format_markdown` prints them (errors in mm,
step times in µs), :func:`report_json` gives them as plain data (``summary.json``).
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from groundstation.sweep.runs import SETTING_NAMES
from groundstation.sweep.statistics import (
    CONFIDENCE,
    FAILURE_KINDS,
    METRIC_UNITS,
    GroupStats,
    PairedComparison,
    compare_pairs,
    compare_to_baseline,
    group_stats,
)


class ReportError(ValueError):
    """A report that cannot be made (no rows, an unknown column); the message names it."""


@dataclass(frozen=True)
class Report:
    """Statistics of a results folder (module docstring)."""

    name: str
    by: tuple[str, ...]
    compare: str
    metric: str
    error_bound_m: float
    rows: int
    errors: int
    groups: list[GroupStats]
    pairs: list[PairedComparison]
    baseline: tuple[Any, ...] | None = None
    code_versions: Mapping[str, int] = dataclasses.field(default_factory=dict)


def build_report(
    rows: Sequence[Mapping[str, Any]],
    *,
    name: str,
    by: Sequence[str],
    compare: str | None = None,
    metric: str = "rms_m",
    error_bound_m: float,
    baseline: Sequence[Any] | None = None,
) -> Report:
    """The :class:`Report` of ``rows`` grouped by ``by``; pairs differ in ``compare``
    (default: the last of ``by``, e.g. the controller in ``by = reference, controller``);
    with ``baseline`` (values of ``by``), every group is paired with that group instead.

    Raises
    ------
    ReportError
        No rows, or a column that is not a setting or a metric of the rows.
    """
    if not rows:
        raise ReportError("no rows in the results: nothing to report")
    for column in by:
        if column not in SETTING_NAMES:
            raise ReportError(f"--by {column!r}: not a setting ({', '.join(SETTING_NAMES)})")
    compare = by[-1] if compare is None else compare
    if compare not in by:
        raise ReportError(f"--compare {compare!r}: must be one of the --by settings")
    if metric not in rows[0]:
        raise ReportError(f"--metric {metric!r}: not a column of the results")
    if all(r.get(metric) is None for r in rows):
        raise ReportError(f"--metric {metric!r}: not kept in these results")
    ordered = sorted(rows, key=lambda r: tuple(_sortable(r[c]) for c in by))
    return Report(
        name=name,
        by=tuple(by),
        compare=compare,
        metric=metric,
        error_bound_m=error_bound_m,
        rows=len(rows),
        errors=sum(r["status"] != "ok" for r in rows),
        groups=group_stats(ordered, by, metric, error_bound_m),
        pairs=(
            compare_pairs(ordered, by, compare, metric, SETTING_NAMES)
            if baseline is None
            else compare_to_baseline(ordered, by, tuple(baseline), metric, SETTING_NAMES)
        ),
        baseline=None if baseline is None else tuple(baseline),
        code_versions=dict(Counter(r["code_version"] for r in rows).most_common()),
    )


def _sortable(value: Any) -> tuple[int, Any]:
    if value is None:
        return (0, 0)
    if isinstance(value, int | float):
        return (1, value)
    return (2, str(value))


def show(value: Any) -> str:
    """A setting's value for a table: a way-point file by its stem."""
    if isinstance(value, str) and value.endswith((".csv", ".toml")):
        return Path(value).stem
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def format_markdown(report: Report) -> str:
    """The report as Markdown: a table per group, then the paired comparisons."""
    unit, factor = METRIC_UNITS.get(report.metric, ("", 1.0))
    pct = int(round(100 * CONFIDENCE))

    def num(x: float) -> str:
        return "n/a" if not math.isfinite(x) else f"{factor * x:.2f}"

    lines = [
        f"### {report.name}: {report.metric} ({unit or 'as stored'})",
        "",
        f"{report.rows} runs, {report.errors} errors; failed = error, u outside U, "
        f"fallback, crash (height < 2 cm) or largest error > {1e3 * report.error_bound_m:g} mm; "
        f"CI: {pct} % bootstrap (BCa) of the mean; CVaR: mean of the worst 10 %. Code "
        "version"
        + ("s" if len(report.code_versions) > 1 else "")
        + ": "
        + ", ".join(f"{v} ({n} runs)" for v, n in report.code_versions.items())
        + ".",
        "",
        "| " + " | ".join(report.by) + f" | n | mean | {pct} % CI | std | median | CVaR 10 % "
        "| failed | why |",
        "|" + "---|" * (len(report.by) + 8),
    ]
    for g in report.groups:
        s = g.metric
        why = ", ".join(f"{k} {v}" for k, v in g.reasons.items() if v) or "-"
        lines.append(
            "| "
            + " | ".join(show(v) for v in g.group)
            + f" | {s.n} | {num(s.mean)} | [{num(s.ci_low)}, {num(s.ci_high)}] | {num(s.std)} "
            f"| {num(s.median)} | {num(s.cvar)} | {100 * g.failure_rate:.1f} % | {why} |"
        )
    if report.pairs and report.baseline is not None:
        base = ", ".join(
            f"{c} = {show(v)}" for c, v in zip(report.by, report.baseline, strict=True)
        )
        lines += [
            "",
            f"Paired differences group - baseline ({base}) of {report.metric} ({unit}), runs "
            "matched on every other setting; better: share of pairs with the group lower.",
            "",
            "| " + " | ".join(report.by) + f" | pairs | mean diff | {pct} % CI | median | better |",
            "|" + "---|" * (len(report.by) + 5),
        ]
        for p in sorted(report.pairs, key=lambda p: p.difference.mean):
            d = p.difference
            lines.append(
                "| "
                + " | ".join(show(v) for v in p.b)
                + f" | {d.n} | {num(d.mean)} | [{num(d.ci_low)}, {num(d.ci_high)}] "
                f"| {num(d.median)} | {100 * p.b_better:.0f} % |"
            )
    elif report.pairs:
        others = [c for c in report.by if c != report.compare]
        lines += [
            "",
            f"Paired differences b - a of {report.metric} ({unit}), runs matched on every "
            f"other setting (seed, perturbations); b better: share of pairs with b lower.",
            "",
            "| " + " | ".join([*others, "a", "b"]) + f" | pairs | mean b - a | {pct} % CI "
            "| median | b better |",
            "|" + "---|" * (len(others) + 7),
        ]
        for p in report.pairs:
            d = p.difference
            lines.append(
                "| "
                + " | ".join([*(show(v) for v in p.context), show(p.a), show(p.b)])
                + f" | {d.n} | {num(d.mean)} | [{num(d.ci_low)}, {num(d.ci_high)}] "
                f"| {num(d.median)} | {100 * p.b_better:.0f} % |"
            )
    return "\n".join(lines) + "\n"


def report_json(report: Report) -> dict[str, Any]:
    """The report as plain data (NaN as ``None``)."""

    def clean(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [clean(v) for v in x]
        return x

    return clean(
        {
            "name": report.name,
            "by": list(report.by),
            "compare": report.compare,
            "metric": report.metric,
            "error_bound_m": report.error_bound_m,
            "rows": report.rows,
            "errors": report.errors,
            "code_versions": dict(report.code_versions),
            "failure_kinds": list(FAILURE_KINDS),
            "groups": [
                {
                    "group": dict(zip(report.by, g.group, strict=True)),
                    "runs": g.runs,
                    "failures": g.failures,
                    "failure_rate": g.failure_rate,
                    "reasons": dict(g.reasons),
                    **dataclasses.asdict(g.metric),
                }
                for g in report.groups
            ],
            "pairs": [
                {
                    "context": dict(
                        zip([c for c in report.by if c != report.compare], p.context, strict=True)
                    ),
                    "a": p.a,
                    "b": p.b,
                    "b_better": p.b_better,
                    **{f"diff_{k}": v for k, v in dataclasses.asdict(p.difference).items()},
                }
                for p in report.pairs
            ],
        }
    )


__all__ = ["Report", "ReportError", "build_report", "format_markdown", "report_json", "show"]
