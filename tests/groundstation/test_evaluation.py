"""The in-process evaluation and the paper's claims of §IV-C on our plant.

Claims (issue 3, "What must show"):

* ``ideal``: FB-MPC tracks each reference with RMS under 1 mm once the start transient
  is over. Window: from 5 s to one horizon ``Np ts`` before the reference's end (there
  every reference stops and the MPC brakes for it ahead of time).
* ``crazyflie``: FB-MPC never leaves U.
* Ref. 2: FB-MPC's RMS is below PWA-MPC's.
* Ref. 4: FB-MPC with S_v is at least as good as with B_v.

Beyond the paper: on ``crazyflie`` the offset-free MPC (the estimator's disturbance
``d`` fed to the controller) removes the z sag of the plant's 3.3 % thrust shortfall.

Runs on ``crazyflie`` give the controller the runtime's estimator (fed with the plant's
mocap poses), on ``ideal`` the true state; offset-free is on unless a test says
otherwise. Every run is the reference's full duration except where a test says
otherwise. Runs are shared within the module (fixtures), so each is flown once.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from controllers.input_sets import in_u
from controllers.references import get_reference
from groundstation.cli.main import main
from groundstation.evaluation.closed_loop import (
    SETTLE_S,
    EvaluationError,
    RunResult,
    RunSpec,
    on_boundary_of_u,
    run_closed_loop,
)
from groundstation.evaluation.matrix import format_table, paper_matrix

# under pytest-xdist (make test) every test here is on one worker: the module-scoped
# ``fly`` flies each spec once for every test that reads it
pytestmark = pytest.mark.xdist_group("evaluation")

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
    assert result.state_source == "estimator" and result.offset_free
    # every pose of the 100 Hz mocap fused, settling included
    assert result.estimator.accepted == pytest.approx(100 * (result.trace.t[-1] + SETTLE_S), abs=1)


# ----- crazyflie: offset-free ---------------------------------------------------------------


def test_crazyflie_offset_free_removes_the_z_sag(fly) -> None:
    # Measured on Ref. 1 (z RMS, t >= 0): FB-MPC 2.86 mm with d vs 40.9 mm without
    # (thrust 2.3 % short of the model); x and y change by under 0.6 mm. (PWA-MPC is
    # not flown here, to keep the module short; every reference: `gs eval --all
    # [--no-offset-free]`.)
    with_d = fly(RunSpec("ref1", "fbmpc", "sv", "crazyflie"))
    without = fly(RunSpec("ref1", "fbmpc", "sv", "crazyflie", offset_free=False))
    assert without.metrics.rms_m[2] > 0.03  # the sag: 2.3 % of g short, MPC without d
    assert with_d.metrics.rms_m[2] < 0.1 * without.metrics.rms_m[2]
    assert with_d.metrics.rms_m[2] < 5e-3
    # the error left is mostly below the reference without d, centred with it
    assert np.mean(without.trace.error[:, 2]) > 0.03
    assert abs(np.mean(with_d.trace.error[:, 2])) < 2e-3
    assert with_d.metrics.rms_total_m < without.metrics.rms_total_m
    assert (with_d.conditions, without.conditions) == ("est+d", "est")


def test_crazyflie_estimator_learns_the_thrust_shortfall(fly) -> None:
    # thrust_gain 0.977: d_z = -(1 - 0.977) g = -0.226 m/s^2 in hover (measured mean
    # over Ref. 1: -0.230, the rest is the attitude/motor lag on the reference's moves)
    result = fly(RunSpec("ref1", "fbmpc", "sv", "crazyflie"))
    d = result.trace.disturbance
    assert np.mean(d[:, 2]) == pytest.approx(-0.023 * 9.81, rel=0.1)
    assert np.all(np.abs(np.mean(d[:, :2], axis=0)) < 0.02)
    # the estimate the controller flew on: sub-millimetre at the control instants
    est_error = result.trace.position_est - result.trace.position
    assert np.sqrt(np.mean(est_error**2)) < 1e-3


# ----- the comparisons of §IV-C ---------------------------------------------------------------


@pytest.mark.parametrize(
    "offset_free",
    [
        True,
        pytest.param(
            False,
            marks=pytest.mark.xfail(
                reason=(
                    "Not reproduced without d on our crazyflie plant with Table III's "
                    "weights, with the runtime's estimator: RMS FB-MPC 128.4 mm vs PWA-MPC "
                    "123.6 mm (x 49.3/39.3, y 49.5/39.7, z 107.7/110.2 mm); neither "
                    "saturates. PWA-MPC's R = diag(5, 75, 75) on (T, rad, rad) costs a 1 m/s^2 "
                    "lateral acceleration about 0.8, FB-MPC's R = 5 I about 5: PWA-MPC is "
                    "the more aggressive one on steps, and x, y are where it wins. "
                    "Offset-free it is the other way round on the identified plant (75.9 "
                    "against 122.2 mm; PWA-MPC on the boundary of U in 36 % of the steps)."
                ),
                strict=True,
            ),
        ),
    ],
    ids=["offset-free", "without-d"],
)
def test_ref2_fbmpc_rms_is_below_pwampc(fly, offset_free: bool) -> None:
    fb = fly(RunSpec("ref2", "fbmpc", "sv", "crazyflie", offset_free=offset_free))
    pwa = fly(RunSpec("ref2", "pwampc", "sv", "crazyflie", offset_free=offset_free))
    assert fb.metrics.rms_total_m < pwa.metrics.rms_total_m


def test_ref4_fbmpc_with_sv_is_at_least_as_good_as_with_bv_without_d(fly) -> None:
    # The paper's MPC (no d): equal, in fact, as Ref. 4 asks at most ~0.6 m/s^2 and
    # neither set is ever active (measured RMS 81.01 mm both).
    sv = fly(RunSpec("ref4", "fbmpc", "sv", "crazyflie", offset_free=False))
    bv = fly(RunSpec("ref4", "fbmpc", "bv", "crazyflie", offset_free=False))
    assert sv.metrics.rms_total_m <= bv.metrics.rms_total_m + 1e-9
    assert sv.metrics.rms_total_m == pytest.approx(bv.metrics.rms_total_m, rel=1e-6)


def test_ref4_fbmpc_with_sv_and_bv_offset_free_differ_only_by_the_settling(fly) -> None:
    # Offset-free, S_v and B_v are 15.141 mm RMS both (to the micrometre): the two
    # differ only through the settling period before t = 0, where the climb-back after
    # the motors' spin-up touches B_v (S_v never), which leaves the runs 0.48 mm apart
    # at t = 0, decaying to 0.02 mm after 5 s; on t >= 0 neither set is active. Not the
    # paper's claim broken, but not "at least as good" to the
    # micrometre either: asserted as equal within 0.1 %.
    sv = fly(RunSpec("ref4", "fbmpc", "sv", "crazyflie"))
    bv = fly(RunSpec("ref4", "fbmpc", "bv", "crazyflie"))
    assert sv.metrics.rms_total_m == pytest.approx(bv.metrics.rms_total_m, rel=1e-3)
    gap = np.linalg.norm(sv.trace.position - bv.trace.position, axis=1)
    assert gap[0] < 1e-3 and np.all(gap[sv.trace.t >= 5.0] < 5e-5) and gap[-1] < 1e-8


# ----- the machinery --------------------------------------------------------------------------


def test_paper_matrix_is_nine_runs() -> None:
    specs = paper_matrix()
    assert len(specs) == 9
    assert [s.label for s in specs].count("PWA-MPC") == 4
    assert specs[-1] == RunSpec("ref4", "fbmpc", "bv", "crazyflie")
    off = paper_matrix(state_source="true", offset_free=False)
    assert all(s.state_source == "true" and not s.offset_free for s in off)
    assert [s.label for s in off].count("PWA-MPC w/o d") == 4


def test_state_source_and_offset_free_are_recorded() -> None:
    auto_ideal = RunSpec("ref1", profile="ideal")
    assert auto_ideal.resolved_state_source == "true"
    assert RunSpec("ref1").resolved_state_source == "estimator"
    result = run_closed_loop(
        RunSpec("ref3", profile="crazyflie", duration_s=1.0, state_source="true", offset_free=False)
    )
    assert (result.state_source, result.offset_free, result.conditions) == ("true", False, "true")
    # the estimator runs all the same (settling included), so d is in the trace
    assert result.estimator.accepted == pytest.approx(100 * (1.0 + SETTLE_S), abs=1)
    assert result.trace.disturbance[-1, 2] == pytest.approx(-0.23, abs=0.05)
    data = result.to_json()
    assert data["state_source"] == "true" and data["offset_free"] is False
    assert data["estimator"]["jumps"] == 0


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


@pytest.mark.xfail(
    reason=(
        "Not on the identified crazyflie plant (attitude lag 0.145 s after 0.032 s): the "
        "larger yaw-frame set lets the MPC ask for more than the slow attitude delivers; "
        "RMS 24.47 mm against S_v's 21.18 (max 67.5 against 48.4 mm), the inscribed set "
        "24.21. On the earlier 50 ms first-order lag it was 13.73 against 14.33."
    ),
    strict=True,
)
def test_ref3_yaw_frame_set_tracks_at_least_as_well_as_sv(fly) -> None:
    # The yaw-frame set (volume 301.9 (m/s^2)^3 against S_v's 124.0) is active on Ref. 3
    # only where S_v is too: the step before the circle starts (t = -0.2 s, the MPC
    # leaves early for the circle's jump in speed) and the stop at its end. Measured
    # RMS 13.73 mm against 14.33 (max 46.0 against 55.5 mm); the inscribed set 13.73.
    sv = fly(RunSpec("ref3", "fbmpc", "sv", "crazyflie"))
    yaw = fly(RunSpec("ref3", "fbmpc", "yaw", "crazyflie"))
    assert yaw.metrics.rms_total_m <= sv.metrics.rms_total_m
    assert yaw.metrics.max_error_m <= sv.metrics.max_error_m
    assert yaw.metrics.outside_u == 0 and yaw.metrics.fallbacks == 0


def test_yaw_frame_set_runs() -> None:
    result = run_closed_loop(RunSpec("ref3", "fbmpc", "yaw", "crazyflie", duration_s=4.0))
    assert np.all(in_u(result.trace.u, result.limits))


def test_mocap_quaternion_conversion_matches_the_frames_module() -> None:
    from groundstation.evaluation.mocap_feed import quaternion_flu
    from links.frames import euler_flu_from_quaternion_ned_frd, quaternion_from_euler

    rng = np.random.default_rng(7)
    for q in rng.normal(size=(50, 4)):
        q /= np.linalg.norm(q)
        expected = quaternion_from_euler(euler_flu_from_quaternion_ned_frd(q))
        got = quaternion_flu(q)
        assert min(np.abs(got - expected).max(), np.abs(got + expected).max()) < 1e-12


def test_saturation_is_counted_on_the_boundary() -> None:
    from controllers.limits import InputLimits

    limits = InputLimits()
    r, p = limits.roll_max_rad, limits.pitch_max_rad
    u = np.array(
        [
            [9.81, 0, 0],
            [limits.thrust_max, 0, 0],
            [9.81, r, 0],
            [9.81, 0, -p],
            [0, 0, 0],
            [9.81, 0.9 * r, 0],
        ]
    )
    assert on_boundary_of_u(u, limits).tolist() == [False, True, True, True, True, False]


def test_evaluation_builds_the_runtime_s_controller() -> None:
    from controllers.constraint_sets import SetOptions, build_constraint_set
    from controllers.limits import InputLimits
    from groundstation.config import ControllerConfig, ReferenceConfig, StationConfig
    from groundstation.evaluation.closed_loop import build_controller
    from groundstation.flight.segments import SegmentFactory

    limits = InputLimits()
    for name, cset in (("fbmpc", "yaw"), ("pwampc", "sv")):
        config = StationConfig(
            controller=ControllerConfig(name=name, set=cset), reference=ReferenceConfig("ref3")
        )
        input_set = build_constraint_set(cset, limits, options=SetOptions(n0=2))
        flown = SegmentFactory(config, limits, input_set).tracking(0.0).controller
        evaluated, _ = build_controller(
            RunSpec("ref3", name, cset, backend="daqp"), get_reference("ref3"), limits
        )
        assert type(flown) is type(evaluated)
        assert flown.sample_time_s == evaluated.sample_time_s
        assert getattr(flown, "frame", None) == getattr(evaluated, "frame", None)


def test_bad_names_are_evaluation_errors() -> None:
    with pytest.raises(EvaluationError, match="'lqr'"):
        RunSpec("ref1", controller="lqr")
    with pytest.raises(EvaluationError, match="'zz'"):
        RunSpec("ref1", constraint_set="zz")
    with pytest.raises(EvaluationError, match="'mars'"):
        RunSpec("ref1", profile="mars")
    with pytest.raises(EvaluationError, match="'mocap'"):
        RunSpec("ref1", state_source="mocap")
    with pytest.raises(EvaluationError, match="'ref7'"):
        run_closed_loop(RunSpec("ref7"))


# ----- gs eval --------------------------------------------------------------------------------


def test_gs_eval_prints_the_table(capsys) -> None:
    assert main(["eval", "--ref", "ref1", "--profile", "ideal", "--duration", "2"]) == 0
    out = capsys.readouterr().out
    assert "ref1" in out and "FB-MPC(yaw)" in out and "rms" in out  # the default set
    assert "state true, offset-free on" in out and " true+d " in out
    assert (
        main(["eval", "--ref", "ref1", "--set", "sv", "--profile", "ideal", "--duration", "1"]) == 0
    )
    assert "FB-MPC(S_v)" in capsys.readouterr().out  # the paper's set, one flag away


def test_gs_eval_flies_the_aggressive_suite_with_any_controller(capsys) -> None:
    argv = ["eval", "--suite", "aggressive", "--profile", "ideal", "--duration", "1", "--json"]
    assert main([*argv, "--controller", "geometric"]) == 0
    runs = json.loads(capsys.readouterr().out)
    names = [r["spec"]["reference"] for r in runs]
    assert names == ["fig8-slow", "fig8-medium", "fig8-fast", "circle-fast", "zigzag", "bounce"]
    assert all(r["label"] == "geometric(yaw)" and r["sample_time_s"] == 0.02 for r in runs)
    assert all(r["metrics"]["fallbacks"] == 0 for r in runs)


def test_gs_eval_horizon_in_seconds_keeps_the_preview(capsys) -> None:
    argv = ["eval", "--ref", "ref3", "--profile", "ideal", "--duration", "1", "--json"]
    assert main([*argv, "--rate-hz", "25"]) == 0
    shrunk = json.loads(capsys.readouterr().out)[0]
    assert main([*argv, "--rate-hz", "25", "--horizon-s", "2.0"]) == 0
    kept = json.loads(capsys.readouterr().out)[0]
    assert (shrunk["sample_time_s"], shrunk["horizon"]) == (0.04, 10)  # Np kept: 0.4 s
    assert (kept["sample_time_s"], kept["horizon"]) == (0.04, 50)  # Table III's 2 s
    assert main([*argv, "--lag-s", "0.18", "--lag-z-s", "0.07", "--drag-per-s", "0.24"]) == 0
    lagged = json.loads(capsys.readouterr().out)[0]
    assert lagged["label"] == "FB-MPC(yaw)+lag" and lagged["spec"]["lag_s"] == [0.18, 0.18, 0.07]


def test_gs_eval_json_and_plots(tmp_path: Path, capsys) -> None:
    argv = [
        "eval",
        "--ref",
        "ref3",
        "--controller",
        "pwampc",
        "--profile",
        "ideal",
        "--duration",
        "2",
        "--state",
        "estimator",
        "--no-offset-free",
        "--json",
        "--plot",
        str(tmp_path),
    ]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    assert data[0]["label"] == "PWA-MPC w/o d" and data[0]["horizon"] == 10
    assert data[0]["state_source"] == "estimator" and data[0]["offset_free"] is False
    assert data[0]["spec"]["state_source"] == "estimator"
    expected = {
        "rms_m",
        "rms_total_m",
        "max_error_m",
        "saturation_share",
        "step_time_median_s",
        "step_time_p99_s",
        "fallbacks",
    }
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
