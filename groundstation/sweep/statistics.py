r"""Statistics of a sweep's rows: per group, and between groups flown on the same seeds.

Per group of rows (the settings named by ``by``, e.g. ``set, controller``), over the runs
that were flown (status ``"ok"``), of one metric (``rms_m`` by default):

* ``n``, mean, standard deviation (``ddof = 1``), median;
* a 95 % confidence interval of the mean by the bootstrap (``scipy.stats.bootstrap``,
  BCa, :data:`N_RESAMPLES` resamples, a fixed seed so a report is reproducible);
* the mean of the worst 10 % (CVaR at 90 %: the mean of the largest ``ceil(n / 10)``);
* the failure rate over every run of the group, errors included (:func:`failure_reasons`:
  an error, ``u`` outside ``U``, a fallback, a crash, an error bound exceeded).

Paired comparisons (:func:`compare_pairs`): two groups that differ only in the setting
``compare`` (``controller`` by default), with their runs matched on every other setting
(the seed, the perturbations, the reference...): the differences ``b - a`` of the metric,
their mean with a bootstrap CI, their median, and how often ``b`` was lower. A CI that
excludes 0 says the difference is not the seeds' noise; pairing removes the variation
that both runs of a pair share.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

N_RESAMPLES = 4999
"""Bootstrap resamples."""

CONFIDENCE = 0.95
"""Confidence level of the intervals."""

BOOTSTRAP_SEED = 20240
"""Seed of the bootstrap's resampling."""

CRASH_HEIGHT_M = 0.02
"""A run whose true height went below this (m) touched the floor: it crashed."""

WORST_SHARE = 0.10
"""The worst share of runs whose mean is the CVaR."""

FAILURE_KINDS = ("error", "left U", "fell back", "crashed", "error bound")
"""Why a run failed, in the order counted."""

METRIC_UNITS = {
    "rms_m": ("mm", 1e3),
    "rms_x_m": ("mm", 1e3),
    "rms_y_m": ("mm", 1e3),
    "rms_z_m": ("mm", 1e3),
    "max_error_m": ("mm", 1e3),
    "step_time_median_s": ("µs", 1e6),
    "step_time_p99_s": ("µs", 1e6),
    "saturation_share": ("%", 1e2),
}
"""How a metric is shown: unit and factor from SI."""


def failure_reasons(row: Mapping[str, Any], error_bound_m: float) -> tuple[str, ...]:
    """Why the run of ``row`` failed (:data:`FAILURE_KINDS`); empty when it did not."""
    if row.get("status") != "ok":
        return ("error",)
    reasons = []
    if (row.get("outside_u") or 0) > 0:
        reasons.append("left U")
    if (row.get("fallbacks") or 0) > 0:
        reasons.append("fell back")
    low = row.get("min_height_m")
    rms = row.get("rms_m")
    if (low is not None and low < CRASH_HEIGHT_M) or (rms is not None and not math.isfinite(rms)):
        reasons.append("crashed")
    worst = row.get("max_error_m")
    if worst is not None and not worst <= error_bound_m:
        reasons.append("error bound")
    return tuple(reasons)


@dataclass(frozen=True)
class Summary:
    """Location and spread of one sample (module docstring); NaN where undefined."""

    n: int
    mean: float
    std: float
    median: float
    ci_low: float
    ci_high: float
    cvar: float


def summarise(values: Iterable[float]) -> Summary:
    """The :class:`Summary` of ``values`` (non-finite ones left out)."""
    x = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    n = int(x.size)
    if n == 0:
        nan = math.nan
        return Summary(0, nan, nan, nan, nan, nan, nan)
    worst = np.sort(x)[::-1][: max(1, math.ceil(WORST_SHARE * n))]
    low, high = mean_ci(x)
    return Summary(
        n=n,
        mean=float(np.mean(x)),
        std=float(np.std(x, ddof=1)) if n > 1 else math.nan,
        median=float(np.median(x)),
        ci_low=low,
        ci_high=high,
        cvar=float(np.mean(worst)),
    )


def mean_ci(x: np.ndarray) -> tuple[float, float]:
    """The bootstrap CI of the mean of ``x`` (BCa; percentile where BCa is undefined)."""
    if x.size < 2:
        return math.nan, math.nan
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    for method in ("BCa", "percentile"):
        with np.errstate(all="ignore"):
            result = stats.bootstrap(
                (x,),
                np.mean,
                n_resamples=N_RESAMPLES,
                confidence_level=CONFIDENCE,
                method=method,
                rng=np.random.default_rng(BOOTSTRAP_SEED),
                vectorized=True,
            )
        low, high = result.confidence_interval
        if math.isfinite(low) and math.isfinite(high):
            return float(low), float(high)
    return math.nan, math.nan


@dataclass(frozen=True)
class GroupStats:
    """The statistics of one group (module docstring).

    Attributes
    ----------
    group
        The values of the ``by`` settings.
    runs
        Rows in the group (errors included).
    failures
        Rows that failed; ``reasons`` counts each kind (a run may have several).
    metric
        The :class:`Summary` of the metric over the flown runs.
    """

    group: tuple[Any, ...]
    runs: int
    failures: int
    reasons: Mapping[str, int]
    metric: Summary

    @property
    def failure_rate(self) -> float:
        """Share of the group's runs that failed."""
        return self.failures / self.runs if self.runs else math.nan


def group_rows(rows: Iterable[Mapping[str, Any]], by: Sequence[str]) -> dict[tuple, list]:
    """Rows by the values of the settings ``by``, groups in order of first appearance."""
    groups: dict[tuple, list] = {}
    for row in rows:
        groups.setdefault(tuple(row[c] for c in by), []).append(row)
    return groups


def group_stats(
    rows: Iterable[Mapping[str, Any]], by: Sequence[str], metric: str, error_bound_m: float
) -> list[GroupStats]:
    """A :class:`GroupStats` per group of ``rows`` by ``by``."""
    out = []
    for group, members in group_rows(rows, by).items():
        reasons = dict.fromkeys(FAILURE_KINDS, 0)
        failures = 0
        for row in members:
            why = failure_reasons(row, error_bound_m)
            failures += bool(why)
            for kind in why:
                reasons[kind] += 1
        flown = [r[metric] for r in members if r["status"] == "ok"]
        out.append(GroupStats(group, len(members), failures, reasons, summarise(flown)))
    return out


@dataclass(frozen=True)
class PairedComparison:
    """``b - a`` of a metric over runs matched on every setting but ``compare``.

    Attributes
    ----------
    context
        The values of the other ``by`` settings (shared by ``a`` and ``b``).
    a, b
        The values of ``compare`` of the two groups.
    difference
        :class:`Summary` of the paired differences ``b - a``.
    b_better
        Share of pairs where ``b`` was lower (better for an error).
    """

    context: tuple[Any, ...]
    a: Any
    b: Any
    difference: Summary
    b_better: float


def _match_columns(settings: Sequence[str], compared: Sequence[str]) -> list[str]:
    """The columns two runs of a pair share: every setting but the compared ones, and but
    the set when controllers are compared (PWA-MPC has none: its runs carry a placeholder,
    while FB-MPC's carry the set it flew)."""
    skip = set(compared) | ({"set"} if "controller" in compared else set())
    return [c for c in settings if c not in skip]


def compare_pairs(
    rows: Sequence[Mapping[str, Any]],
    by: Sequence[str],
    compare: str,
    metric: str,
    settings: Sequence[str],
) -> list[PairedComparison]:
    """Paired comparisons between groups (module docstring).

    ``settings`` are the columns that identify a run (a pair shares all of them but
    ``compare``).
    """
    others = [c for c in by if c != compare]
    match_on = _match_columns(settings, [compare])
    by_context = group_rows((r for r in rows if r["status"] == "ok"), others)
    out = []
    for context, members in by_context.items():
        sides = group_rows(members, [compare])
        values = list(sides)
        for (va,), (vb,) in itertools.combinations(values, 2):
            index_a = {tuple(r[c] for c in match_on): r[metric] for r in sides[(va,)]}
            diffs = []
            for r in sides[(vb,)]:
                other = index_a.get(tuple(r[c] for c in match_on))
                if other is not None and r[metric] is not None:
                    diffs.append(r[metric] - other)
            if len(diffs) < 2:
                continue
            d = np.array(diffs)
            out.append(PairedComparison(context, va, vb, summarise(d), float(np.mean(d < 0.0))))
    return out


def compare_to_baseline(
    rows: Sequence[Mapping[str, Any]],
    by: Sequence[str],
    baseline: tuple[Any, ...],
    metric: str,
    settings: Sequence[str],
) -> list[PairedComparison]:
    """Every group of ``rows`` by ``by`` against the group ``baseline`` (its values of
    ``by``), runs matched on every other setting (``b`` is the group, ``a`` the
    baseline; ``context`` is empty)."""
    match_on = _match_columns(settings, by)
    groups = group_rows((r for r in rows if r["status"] == "ok"), by)
    base = {tuple(r[c] for c in match_on): r[metric] for r in groups.get(tuple(baseline), [])}
    out = []
    for group, members in groups.items():
        if group == tuple(baseline):
            continue
        diffs = []
        for r in members:
            key = tuple(r[c] for c in match_on)
            if key in base and r[metric] is not None:
                diffs.append(r[metric] - base[key])
        if len(diffs) < 2:
            continue
        d = np.array(diffs)
        out.append(PairedComparison((), baseline, group, summarise(d), float(np.mean(d < 0.0))))
    return out


__all__ = [
    "BOOTSTRAP_SEED",
    "CONFIDENCE",
    "CRASH_HEIGHT_M",
    "FAILURE_KINDS",
    "METRIC_UNITS",
    "N_RESAMPLES",
    "GroupStats",
    "PairedComparison",
    "Summary",
    "compare_pairs",
    "compare_to_baseline",
    "failure_reasons",
    "group_rows",
    "group_stats",
    "mean_ci",
    "summarise",
]
