"""The runs ``gs eval`` flies together and the table it prints.

* :func:`paper_matrix`: the paper's §IV-C runs (FB-MPC with S_v and PWA-MPC on Ref. 1-4,
  FB-MPC with B_v on Ref. 4).
* :func:`suite_matrix`: one run per reference of a suite (``"paper"``, ``"aggressive"``).
* :func:`format_table`: a text table of evaluated runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from controllers.errors import ControllersError
from controllers.references import suite_names
from groundstation.evaluation.closed_loop import (
    PAPER_CONTROLLERS,
    EvaluationError,
    RunResult,
    RunSpec,
)


def paper_matrix(
    profile: str = "crazyflie",
    backend: str | None = None,
    seed: int = 0,
    duration_s: float | None = None,
    state_source: str = "auto",
    offset_free: bool = True,
) -> tuple[RunSpec, ...]:
    """The runs of §IV-C: Ref. 1-4 with FB-MPC (S_v) and PWA-MPC, and FB-MPC with B_v on
    Ref. 4 (the comparison with the box of Greeff 2018)."""
    runs = [(ref, c, "sv") for ref in ("ref1", "ref2", "ref3", "ref4") for c in PAPER_CONTROLLERS]
    runs.append(("ref4", "fbmpc", "bv"))
    return tuple(
        RunSpec(ref, c, s, profile, backend, seed, duration_s, state_source, offset_free)
        for ref, c, s in runs
    )


def suite_matrix(suite: str, **spec: Any) -> tuple[RunSpec, ...]:
    """One run per reference of the suite ``suite`` (``"paper"``, ``"aggressive"``), each
    with the other :class:`RunSpec` fields ``spec``."""
    try:
        names = suite_names(suite)
    except ControllersError as exc:
        raise EvaluationError(str(exc)) from exc
    return tuple(RunSpec(name, **spec) for name in names)


def format_table(results: list[RunResult]) -> str:
    """One text table: a row per run with every metric (errors in mm, times in µs)."""
    header = (
        f"{'reference':<10} {'controller':<24} {'state':<6} {'ts':>5} {'Np':>3} {'rms x':>7} "
        f"{'rms y':>7} {'rms z':>7} {'rms':>7} {'max':>7} {'sat %':>6} {'med µs':>7} "
        f"{'p99 µs':>7} {'fallb':>5}"
    )
    lines = [header, "-" * len(header)]
    for result in results:
        m = result.metrics
        rx, ry, rz = (1e3 * c for c in m.rms_m)
        lines.append(
            f"{Path(result.spec.reference).stem:<10} {result.spec.label:<24} "
            f"{result.conditions:<6} {result.sample_time_s:>5.2f} {result.horizon:>3d} "
            f"{rx:>7.2f} {ry:>7.2f} {rz:>7.2f} {1e3 * m.rms_total_m:>7.2f} "
            f"{1e3 * m.max_error_m:>7.2f} {100 * m.saturation_share:>6.1f} "
            f"{1e6 * m.step_time_median_s:>7.0f} {1e6 * m.step_time_p99_s:>7.0f} "
            f"{m.fallbacks:>5d}"
        )
    lines.append(
        "errors in mm (e_q = q_ref - q, true position, t >= 0); step times of the whole "
        "controller step; state: true or est(imator), +d: offset-free"
    )
    return "\n".join(lines)


__all__ = ["format_table", "paper_matrix", "suite_matrix"]
