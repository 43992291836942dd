r"""The paper's figures of §IV-C for evaluated runs, drawn with matplotlib (Agg, files only).

* :func:`plot_tracking_error`: the tracking error :math:`e_q = q^\mathrm{ref} - q`,
  :math:`q \in \{x, y, z\}`, against time, one column per reference and one line per
  controller (``fig:trackerror_v2``).
* :func:`plot_inputs`: the inputs ``T``, ``roll``, ``pitch`` against time with the bounds
  of ``U`` as black dashed lines (``fig:Imput_sig_v2``).
* :func:`plot_rms_and_time`: bars of the RMS tracking error per axis and of the
  controller's step time, per reference and controller (``fig:BarRMS``,
  ``fig:Comptime_4ref``).

:func:`write_figures` writes all three as PNG files into a directory and returns their
paths. Each title says what the runs were flown on (:func:`conditions`: the profile, the
controller's state source, offset-free or not). The first two are drawn from plain arrays
(:class:`Curve`, by :func:`tracking_error_figure` and :func:`inputs_figure`), so a flight
log's report (:mod:`groundstation.logs.report`) draws the same figures as ``gs eval``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")  # files only; never a window, whatever the environment says

import matplotlib.pyplot as plt  # noqa: E402 -- after matplotlib.use("Agg")
import numpy as np  # noqa: E402 -- after matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402 -- after matplotlib.use("Agg")
from numpy.typing import NDArray  # noqa: E402 -- after matplotlib.use("Agg")

from controllers.limits import InputLimits  # noqa: E402 -- after matplotlib.use("Agg")

if TYPE_CHECKING:  # a flight's report draws these figures without the plant
    from groundstation.evaluation.closed_loop import RunResult

AXES = ("x", "y", "z")


@dataclass(frozen=True, eq=False)
class Curve:
    """One line in :func:`tracking_error_figure` and :func:`inputs_figure`: plain arrays.

    Attributes
    ----------
    label
        Legend entry (one colour per label across the figure).
    t
        ``(n,)`` time (s).
    error
        ``(n, 3)`` tracking error ``e_q = q_ref - q`` (m); NaN rows are gaps.
    u
        ``(n, 3)`` ``(T, roll, pitch)`` (m/s^2, rad); NaN rows are gaps.
    """

    label: str
    t: NDArray[np.float64]
    error: NDArray[np.float64]
    u: NDArray[np.float64]


def _by_reference(results: Sequence[RunResult]) -> dict[str, list[RunResult]]:
    groups: dict[str, list[RunResult]] = {}
    for result in results:
        groups.setdefault(Path(result.spec.reference).stem, []).append(result)
    return groups


def _curves(results: Sequence[RunResult]) -> dict[str, list[Curve]]:
    return {
        name: [Curve(r.spec.label, r.trace.t, r.trace.error, r.trace.u) for r in runs]
        for name, runs in _by_reference(results).items()
    }


def _labels(results: Sequence[RunResult]) -> list[str]:
    """Run labels in a fixed order (FB-MPC with S_v first), one colour ``C{i}`` each."""
    return _ordered({r.spec.label for r in results})


def _ordered(labels: Iterable[str]) -> list[str]:
    return sorted(set(labels), key=lambda s: (s != "FB-MPC(S_v)", s))


def _colours(panels: Mapping[str, Sequence[Curve]]) -> dict[str, str]:
    labels = _ordered(c.label for curves in panels.values() for c in curves)
    return {label: f"C{i}" for i, label in enumerate(labels)}


def conditions(results: Sequence[RunResult]) -> str:
    """What the runs were flown on, for a figure's title: profile, the controller's state
    source and whether it was offset-free, e.g. ``"crazyflie, estimator, offset-free"``."""
    seen = {
        f"{r.spec.profile}, {r.state_source}, {'offset-free' if r.offset_free else 'without d'}"
        for r in results
    }
    return "; ".join(sorted(seen))


def plot_tracking_error(results: Sequence[RunResult]) -> Figure:
    """``fig:trackerror_v2``: ``e_q`` (mm) per axis (rows) and reference (columns)."""
    title = rf"Tracking error, $e_q = q^{{\mathrm{{ref}}}} - q$ ({conditions(results)})"
    return tracking_error_figure(_curves(results), title)


def tracking_error_figure(
    panels: Mapping[str, Sequence[Curve]],
    title: str = r"Tracking error, $e_q = q^{\mathrm{ref}} - q$",
) -> Figure:
    """``e_q`` (mm) per axis (rows); one column per entry of ``panels`` (its title)."""
    colour = _colours(panels)
    fig, axes = _grid(len(panels))
    for col, curves in enumerate(panels.values()):
        for row in range(3):
            for c in curves:
                axes[row, col].plot(
                    c.t,
                    1e3 * np.asarray(c.error)[:, row],
                    label=c.label,
                    color=colour[c.label],
                    lw=1.0,
                )
    return _finish(fig, axes, list(panels), [f"$e_{axis}$ (mm)" for axis in AXES], title)


def plot_inputs(results: Sequence[RunResult]) -> Figure:
    """``fig:Imput_sig_v2``: ``T``, roll, pitch against their bounds (black dashed)."""
    limits = {name: runs[0].limits for name, runs in _by_reference(results).items()}
    title = f"Input signals with their constraints (black dashed line; {conditions(results)})"
    return inputs_figure(_curves(results), limits, title)


def inputs_figure(
    panels: Mapping[str, Sequence[Curve]],
    limits: Mapping[str, InputLimits],
    title: str = "Input signals with their constraints (black dashed line)",
) -> Figure:
    """``T``, roll, pitch (rows) per entry of ``panels`` (columns), with the bounds of
    that entry's ``U`` (``limits[name]``) as black dashed lines."""
    colour = _colours(panels)
    fig, axes = _grid(len(panels))
    for col, (name, curves) in enumerate(panels.items()):
        lim = limits[name]
        bounds = (
            (0.0, lim.thrust_max),
            (-np.degrees(lim.roll_max_rad), np.degrees(lim.roll_max_rad)),
            (-np.degrees(lim.pitch_max_rad), np.degrees(lim.pitch_max_rad)),
        )
        for row in range(3):
            ax = axes[row, col]
            for c in curves:
                values = np.asarray(c.u)[:, row]
                ax.plot(
                    c.t,
                    values if row == 0 else np.degrees(values),
                    label=c.label,
                    color=colour[c.label],
                    lw=1.0,
                )
            for bound in bounds[row]:
                ax.axhline(bound, color="black", ls="--", lw=1.0)
    labels = ["T (m/s$^2$)", r"$\phi$ (deg)", r"$\theta$ (deg)"]
    return _finish(fig, axes, list(panels), labels, title)


def _grid(columns: int) -> tuple[Figure, np.ndarray]:
    """Three rows by ``columns``, sharing each column's time axis."""
    return plt.subplots(
        3, columns, figsize=(max(4.0 * columns, 6.5), 6.5), squeeze=False, sharex="col"
    )


def _finish(
    fig: Figure, axes: np.ndarray, names: list[str], ylabels: list[str], title: str
) -> Figure:
    """Grid lines, row labels on the left, column titles on top, time at the bottom."""
    for (row, col), ax in np.ndenumerate(axes):
        ax.grid(True, alpha=0.3)
        if col == 0:
            ax.set_ylabel(ylabels[row])
        if row == 0:
            ax.set_title(names[col])
        if row == axes.shape[0] - 1:
            ax.set_xlabel("t (s)")
    _legend(fig, axes)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_rms_and_time(results: Sequence[RunResult]) -> Figure:
    """``fig:BarRMS`` and ``fig:Comptime_4ref``: RMS per axis (mm) and step time (µs) bars."""
    groups = _by_reference(results)
    labels = _labels(results)
    seen: set[str] = set()
    fig, (ax_rms, ax_time) = plt.subplots(1, 2, figsize=(12.0, 4.2))
    n_bars = len(labels) * 3
    width = 0.8 / n_bars
    for g, (_, runs) in enumerate(groups.items()):
        by_label = {r.spec.label: r for r in runs}
        for i, label in enumerate(labels):
            run = by_label.get(label)
            if run is None:
                continue
            first = label not in seen
            seen.add(label)
            for a, axis in enumerate(AXES):
                x = g - 0.4 + width * (3 * i + a + 0.5)
                ax_rms.bar(
                    x,
                    1e3 * run.metrics.rms_m[a],
                    width,
                    color=f"C{i}",
                    alpha=(1.0, 0.7, 0.4)[a],
                    label=f"{label}$_e$ {axis}" if first else None,
                )
            x = g - 0.4 + (0.8 / len(labels)) * (i + 0.5)
            m = run.metrics
            ax_time.bar(
                x,
                1e6 * m.step_time_median_s,
                0.8 / len(labels),
                color=f"C{i}",
                label=f"{label}$_t$" if first else None,
            )
            ax_time.errorbar(
                x,
                1e6 * m.step_time_median_s,
                yerr=[[0.0], [1e6 * (m.step_time_p99_s - m.step_time_median_s)]],
                color="black",
                capsize=3,
                lw=1.0,
            )
    for ax in (ax_rms, ax_time):
        ax.set_xticks(range(len(groups)), list(groups))
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize="x-small", ncol=2)
    ax_rms.set_ylabel("RMS tracking error (mm)")
    ax_time.set_ylabel("controller step time, median and p99 (µs)")
    fig.suptitle(f"RMS of tracking errors and computation time ({conditions(results)})")
    fig.tight_layout()
    return fig


def _legend(fig: Figure, axes: np.ndarray) -> None:
    """One legend for every run in the figure (columns may show different runs)."""
    entries: dict[str, object] = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(label, handle)
    axes[0, 0].legend(list(entries.values()), list(entries), fontsize="small")


def write_figures(results: Sequence[RunResult], directory: str | Path) -> list[Path]:
    """Write the three figures as PNG into ``directory`` (created); return the paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, draw in (
        ("tracking_error.png", plot_tracking_error),
        ("inputs.png", plot_inputs),
        ("rms_and_time.png", plot_rms_and_time),
    ):
        fig = draw(results)
        path = directory / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
