"""The in-process evaluation and the paper's claims of §IV-C on our plant.

Claims (issue 3, "What must show"):

* ``ideal``: FB-MPC tracks each reference with RMS under 1 mm once the start transient
  is over. Window: from 5 s to one horizon ``Np ts`` before the reference's end (there
  every reference stops and the MPC brakes for it ahead of time).
* ``crazyflie``: FB-MPC never leaves U.
* Ref. 2: FB-MPC's RMS is below PWA-MPC's.
* Ref. 4: FB-MPC with S_v is at least as good as with B_v.

Every run is the reference's full duration except where a test says otherwise. Runs
are shared within the module (fixtures), so each is flown once.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from controllers.input_sets import in_u
from controllers.references import get_reference
from groundstation.cli import main
from groundstation.evaluation import (
    EvaluationError,
    RunResult,
    RunSpec,
    format_table,
    on_boundary_of_u,
    paper_matrix,
    run_closed_loop,
)

TRANSIENT_S = 5.0


@pytest.fixture(scope="module")
def fly():
    """Fly a spec once per module and hand out the same result afterwards."""
    cache: dict[RunSpec, RunResult] = {}

    def run(spec: RunSpec) -> RunResult:
        if spec not in cache:
            cache[spec] = run_closed_loop(spec)
        return cache[spec]

    return run


def _steady(result: RunResult):
    end = result.trace.t[-1] - result.horizon * result.sample_time_s
    return result.metrics_between(TRANSIENT_S, end)


# ----- ideal: exact linearisation -------------------------------------------------------------


@pytest.mark.parametrize(
    "ref",
    [
        "ref1",
        pytest.param(
            "ref2",
            marks=pytest.mark.xfail(
                reason=(
                    "Ref. 2 is steps: every 3.75 s a new start transient, and with a 5 s "
                    "horizon the MPC starts for the next set point before it arrives. "
                    "Measured RMS over 5 s..28.75 s: 83.0 mm (x 49.3, y 55.0, z 37.9), "
                    "max 236 mm. The vehicle does settle: within 0.04 mm of the last set "
                    "point (test_ideal_fbmpc_settles_on_the_last_step)."
                ),
                strict=True,
            ),
        ),
        "ref3",
        "ref4",
    ],
)
def test_ideal_fbmpc_tracks_within_1mm_after_the_start_transient(fly, ref: str) -> None:
    result = fly(RunSpec(ref, "fbmpc", "sv", "ideal"))
    steady = _steady(result)
    assert steady.steps > 50
    assert steady.rms_total_m < 1e-3, steady


def test_ideal_fbmpc_settles_on_the_last_step(fly) -> None:
    # Ref. 2's last step is at 30 s; fly 10 s past it (the reference holds it).
    result = fly(RunSpec("ref2", "fbmpc", "sv", "ideal", duration_s=40.0))
    assert result.metrics_between(36.0, 40.0).max_error_m < 1e-3


def test_ideal_run_starts_in_hover_at_the_start_point(fly) -> None:
    result = fly(RunSpec("ref1", "fbmpc", "sv", "ideal"))
    start = get_reference("ref1").sample(0.0).position[0]
    np.testing.assert_allclose(result.trace.position[0], start, atol=1e-4)
    # not exactly at rest: the horizon sees the reference start and the MPC leaves early
    np.testing.assert_allclose(result.trace.velocity[0], 0.0, atol=2e-3)
    np.testing.assert_allclose(result.trace.u[0], [9.81, 0.0, 0.0], atol=1e-3)
    assert np.all(np.abs(result.trace.yaw) < 1e-9)
    assert result.trace.t[0] == 0.0 and result.trace.t[-1] == pytest.approx(30.0)


# ----- crazyflie: U is never left -------------------------------------------------------------


@pytest.mark.parametrize("ref", ["ref1", "ref2", "ref3", "ref4"])
def test_crazyflie_fbmpc_never_leaves_U(fly, ref: str) -> None:
    result = fly(RunSpec(ref, "fbmpc", "sv", "crazyflie"))
    assert np.all(in_u(result.trace.u, result.limits, tol=1e-9))
    assert result.metrics.outside_u == 0
    assert result.metrics.fallbacks == 0
    assert result.metrics.saturation_share == 0.0  # S_v lies strictly inside V


# ----- the comparisons of §IV-C ---------------------------------------------------------------


@pytest.mark.xfail(
    reason=(
        "Not reproduced on our crazyflie plant with Table III's weights: RMS FB-MPC 168.9 mm "
        "vs PWA-MPC 164.3 mm (x 51.8/41.6, y 51.6/41.7, z 152.2/153.4 mm); on ideal 79.0 vs "
        "68.2 mm. Neither saturates (0 % of steps on the boundary of U). PWA-MPC's "
        "R = diag(5, 75, 75) on (T, rad, rad) costs a 1 m/s^2 lateral acceleration about "
        "0.8, FB-MPC's R = 5 I about 5: PWA-MPC is the more aggressive one on steps."
    ),
    strict=True,
)
def test_ref2_fbmpc_rms_is_below_pwampc(fly) -> None:
    fb = fly(RunSpec("ref2", "fbmpc", "sv", "crazyflie"))
    pwa = fly(RunSpec("ref2", "pwampc", "sv", "crazyflie"))
    assert fb.metrics.rms_total_m < pwa.metrics.rms_total_m


def test_ref4_fbmpc_with_sv_is_at_least_as_good_as_with_bv(fly) -> None:
    sv = fly(RunSpec("ref4", "fbmpc", "sv", "crazyflie"))
    bv = fly(RunSpec("ref4", "fbmpc", "bv", "crazyflie"))
    assert sv.metrics.rms_total_m <= bv.metrics.rms_total_m + 1e-9
    # Equal, in fact: Ref. 4 asks at most ~0.1 m/s^2 and neither set is ever active.
    assert sv.metrics.rms_total_m == pytest.approx(bv.metrics.rms_total_m, rel=1e-6)


# ----- the machinery --------------------------------------------------------------------------


def test_paper_matrix_is_nine_runs() -> None:
    specs = paper_matrix()
    assert len(specs) == 9
    assert [s.label for s in specs].count("PWA-MPC") == 4
    assert specs[-1] == RunSpec("ref4", "fbmpc", "bv", "crazyflie")


def test_table_lists_every_run(fly) -> None:
    results = [
        fly(RunSpec("ref1", "fbmpc", "sv", "ideal")),
        fly(RunSpec("ref4", "fbmpc", "bv", "crazyflie")),
    ]
    table = format_table(results)
    assert "FB-MPC(S_v)" in table and "FB-MPC(B_v)" in table
    assert len(table.splitlines()) == 2 + 2 + 1


def test_pwampc_runs_on_osqp_too() -> None:
    result = run_closed_loop(
        RunSpec("ref1", "pwampc", profile="ideal", backend="osqp", duration_s=3.0)
    )
    assert result.metrics.fallbacks == 0
    assert result.metrics.rms_total_m < 1e-3


def test_yaw_frame_set_runs() -> None:
    result = run_closed_loop(RunSpec("ref3", "fbmpc", "yaw", "crazyflie", duration_s=4.0))
    assert np.all(in_u(result.trace.u, result.limits))


def test_saturation_is_counted_on_the_boundary() -> None:
    from controllers.limits import InputLimits

    limits = InputLimits()
    r, p = limits.roll_max_rad, limits.pitch_max_rad
    u = np.array(
        [[9.81, 0, 0], [limits.thrust_max, 0, 0], [9.81, r, 0], [9.81, 0, -p], [0, 0, 0],
         [9.81, 0.9 * r, 0]]
    )  # fmt: skip
    assert on_boundary_of_u(u, limits).tolist() == [False, True, True, True, True, False]


def test_bad_names_are_evaluation_errors() -> None:
    with pytest.raises(EvaluationError, match="'lqr'"):
        RunSpec("ref1", controller="lqr")
    with pytest.raises(EvaluationError, match="'zz'"):
        RunSpec("ref1", constraint_set="zz")
    with pytest.raises(EvaluationError, match="'mars'"):
        RunSpec("ref1", profile="mars")
    with pytest.raises(EvaluationError, match="'ref7'"):
        run_closed_loop(RunSpec("ref7"))


# ----- gs eval --------------------------------------------------------------------------------


def test_gs_eval_prints_the_table(capsys) -> None:
    assert main(["eval", "--ref", "ref1", "--profile", "ideal", "--duration", "2"]) == 0
    out = capsys.readouterr().out
    assert "ref1" in out and "FB-MPC(S_v)" in out and "rms" in out


def test_gs_eval_json_and_plots(tmp_path: Path, capsys) -> None:
    argv = ["eval", "--ref", "ref3", "--controller", "pwampc", "--profile", "ideal",
            "--duration", "2", "--json", "--plot", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    assert data[0]["label"] == "PWA-MPC" and data[0]["horizon"] == 10
    expected = {"rms_m", "rms_total_m", "max_error_m", "saturation_share", "step_time_median_s",
                "step_time_p99_s", "fallbacks"}  # fmt: skip
    assert set(data[0]["metrics"]) >= expected
    for name in ("tracking_error.png", "inputs.png", "rms_and_time.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def test_gs_eval_all(capsys) -> None:
    assert main(["eval", "--all", "--profile", "ideal", "--duration", "1"]) == 0
    out = capsys.readouterr().out
    assert out.count("PWA-MPC") == 4 and "FB-MPC(B_v)" in out


def test_gs_eval_user_file_and_its_errors(tmp_path: Path, capsys) -> None:
    good = tmp_path / "hop.csv"
    good.write_text("t,x,y,z\n0,0,0,0.5\n3,0.2,0.1,0.6\n6,0,0,0.5\n")
    assert main(["eval", "--ref", str(good), "--profile", "ideal"]) == 0
    assert "hop" in capsys.readouterr().out
    bad = tmp_path / "bad.csv"
    bad.write_text("0,0,0,0.5\n2,0,0\n")
    assert main(["eval", "--ref", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.csv:2" in err and "expected 4 columns" in err
    assert main(["eval", "--ref", "ref9"]) == 2
    assert "unknown reference 'ref9'" in capsys.readouterr().err
