"""Figures of a sweep (matplotlib, Agg): a box plot per group, heat maps over two axes.

* :func:`box_plot`: the metric of every flown run, one box per group (``--by``), the
  median, quartiles and the runs beyond the whiskers drawn.
* :func:`heat_maps`: the mean of the metric over two numeric settings (a tuning grid,
  e.g. ``q_scale`` and ``r_scale``), one panel per value of every other setting that
  varies in the results (e.g. ``ts_s``), the seeds averaged; the best cell of each panel
  is outlined.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.sweep.report import show
from groundstation.sweep.runs import SETTING_NAMES
from groundstation.sweep.statistics import METRIC_UNITS, group_rows


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def box_plot(
    rows: Sequence[Mapping[str, Any]], by: Sequence[str], metric: str, path: Path, title: str
) -> Path:
    """A box per group of the flown runs' ``metric``; written to ``path`` (PNG)."""
    plt = _pyplot()
    unit, factor = METRIC_UNITS.get(metric, ("", 1.0))
    groups = group_rows((r for r in rows if r["status"] == "ok"), by)
    labels = [", ".join(show(v) for v in g) for g in groups]
    data = [
        [factor * r[metric] for r in members if r[metric] is not None]
        for members in groups.values()
    ]
    fig, ax = plt.subplots(figsize=(max(5.0, 0.8 * len(labels) + 2), 4.0))
    ax.boxplot(data, showmeans=True)
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right")
    ax.set_ylabel(f"{metric} ({unit})" if unit else metric)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def varying_settings(rows: Sequence[Mapping[str, Any]], leave_out: Sequence[str]) -> list[str]:
    """Settings that take more than one value in ``rows`` (``leave_out`` left out)."""
    return [c for c in SETTING_NAMES if c not in leave_out and len({r[c] for r in rows}) > 1]


def heat_maps(
    rows: Sequence[Mapping[str, Any]], x: str, y: str, metric: str, path: Path, title: str
) -> Path:
    """Mean ``metric`` over settings ``x`` and ``y`` (module docstring); PNG at ``path``."""
    plt = _pyplot()
    unit, factor = METRIC_UNITS.get(metric, ("", 1.0))
    flown = [r for r in rows if r["status"] == "ok" and r[metric] is not None]
    facets = varying_settings(flown, (x, y, "seed"))
    panels = group_rows(flown, facets) if facets else {(): flown}
    xs = sorted({r[x] for r in flown}, key=_key)
    ys = sorted({r[y] for r in flown}, key=_key)
    means = []
    for members in panels.values():
        grid = np.full((len(ys), len(xs)), math.nan)
        for (i, vy), (j, vx) in itertools.product(enumerate(ys), enumerate(xs)):
            cell = [factor * r[metric] for r in members if r[x] == vx and r[y] == vy]
            if cell:
                grid[i, j] = float(np.mean(cell))
        means.append(grid)
    finite = np.concatenate([g[np.isfinite(g)] for g in means]) if means else np.array([])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    fig, axes = plt.subplots(1, len(means), figsize=(5.0 * len(means) + 1.5, 4.2), squeeze=False)
    fig.subplots_adjust(wspace=0.35, bottom=0.15)
    image = None
    for ax, (facet, grid) in zip(axes[0], zip(panels, means, strict=True), strict=True):
        image = ax.imshow(grid, origin="lower", cmap="viridis", vmin=vmin, vmax=vmax)
        ax.set_xticks(range(len(xs)), [show(v) for v in xs])
        ax.set_yticks(range(len(ys)), [show(v) for v in ys])
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        ax.set_title(
            ", ".join(f"{c} = {show(v)}" for c, v in zip(facets, facet, strict=True)) or title
        )
        for (i, j), value in np.ndenumerate(grid):
            if math.isfinite(value):
                ax.text(j, i, f"{value:.1f}", ha="center", va="center", fontsize=7, color="w")
        if np.isfinite(grid).any():
            i, j = np.unravel_index(np.nanargmin(grid), grid.shape)
            ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="r", lw=2))
    if image is not None:
        fig.colorbar(image, ax=axes[0].tolist(), label=f"mean {metric} ({unit})")
    fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _key(value: Any) -> tuple[int, Any]:
    return (0, value) if isinstance(value, int | float) else (1, str(value))


__all__ = ["box_plot", "heat_maps", "varying_settings"]
