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
paths.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a window, whatever the environment says

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from groundstation.evaluation import RunResult  # noqa: E402

AXES = ("x", "y", "z")


def _by_reference(results: Sequence[RunResult]) -> dict[str, list[RunResult]]:
    groups: dict[str, list[RunResult]] = {}
    for result in results:
        groups.setdefault(Path(result.spec.reference).stem, []).append(result)
    return groups


def _labels(results: Sequence[RunResult]) -> list[str]:
    """Run labels in a fixed order (FB-MPC with S_v first), one colour ``C{i}`` each."""
    return sorted({r.spec.label for r in results}, key=lambda s: (s != "FB-MPC(S_v)", s))


def plot_tracking_error(results: Sequence[RunResult]) -> Figure:
    """``fig:trackerror_v2``: ``e_q`` (mm) per axis (rows) and reference (columns)."""
    groups = _by_reference(results)
    colour = {label: f"C{i}" for i, label in enumerate(_labels(results))}
    fig, axes = plt.subplots(
        3, len(groups), figsize=(4.0 * len(groups), 6.5), squeeze=False, sharex="col"
    )
    for col, (name, runs) in enumerate(groups.items()):
        for row, axis in enumerate(AXES):
            ax = axes[row, col]
            for run in runs:
                ax.plot(run.trace.t, 1e3 * run.trace.error[:, row], label=run.spec.label,
                        color=colour[run.spec.label], lw=1.0)  # fmt: skip
            ax.grid(True, alpha=0.3)
            if col == 0:
                ax.set_ylabel(f"$e_{axis}$ (mm)")
            if row == 0:
                ax.set_title(name)
            if row == 2:
                ax.set_xlabel("t (s)")
    _legend(fig, axes)
    fig.suptitle(r"Tracking error, $e_q = q^{\mathrm{ref}} - q$")
    fig.tight_layout()
    return fig


def plot_inputs(results: Sequence[RunResult]) -> Figure:
    """``fig:Imput_sig_v2``: ``T``, roll, pitch against their bounds (black dashed)."""
    groups = _by_reference(results)
    colour = {label: f"C{i}" for i, label in enumerate(_labels(results))}
    fig, axes = plt.subplots(
        3, len(groups), figsize=(4.0 * len(groups), 6.5), squeeze=False, sharex="col"
    )
    for col, (name, runs) in enumerate(groups.items()):
        limits = runs[0].limits
        bounds = (
            (0.0, limits.thrust_max),
            (-np.degrees(limits.roll_max_rad), np.degrees(limits.roll_max_rad)),
            (-np.degrees(limits.pitch_max_rad), np.degrees(limits.pitch_max_rad)),
        )
        labels = ("T (m/s$^2$)", r"$\phi$ (deg)", r"$\theta$ (deg)")
        for row in range(3):
            ax = axes[row, col]
            for run in runs:
                values = run.trace.u[:, row]
                ax.plot(run.trace.t, values if row == 0 else np.degrees(values),
                        label=run.spec.label, color=colour[run.spec.label], lw=1.0)  # fmt: skip
            for bound in bounds[row]:
                ax.axhline(bound, color="black", ls="--", lw=1.0)
            ax.grid(True, alpha=0.3)
            if col == 0:
                ax.set_ylabel(labels[row])
            if row == 0:
                ax.set_title(name)
            if row == 2:
                ax.set_xlabel("t (s)")
    _legend(fig, axes)
    fig.suptitle("Input signals with their constraints (black dashed line)")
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
                ax_rms.bar(x, 1e3 * run.metrics.rms_m[a], width,
                           color=f"C{i}", alpha=(1.0, 0.7, 0.4)[a],
                           label=f"{label}$_e$ {axis}" if first else None)  # fmt: skip
            x = g - 0.4 + (0.8 / len(labels)) * (i + 0.5)
            m = run.metrics
            ax_time.bar(x, 1e6 * m.step_time_median_s, 0.8 / len(labels), color=f"C{i}",
                        label=f"{label}$_t$" if first else None)  # fmt: skip
            ax_time.errorbar(x, 1e6 * m.step_time_median_s,
                             yerr=[[0.0], [1e6 * (m.step_time_p99_s - m.step_time_median_s)]],
                             color="black", capsize=3, lw=1.0)  # fmt: skip
    for ax in (ax_rms, ax_time):
        ax.set_xticks(range(len(groups)), list(groups))
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize="x-small", ncol=2)
    ax_rms.set_ylabel("RMS tracking error (mm)")
    ax_time.set_ylabel("controller step time, median and p99 (µs)")
    fig.suptitle("RMS of tracking errors and computation time")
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
