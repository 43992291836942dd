"""``gs report``: metrics of a synthetic flight log against values computed here."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from groundstation.cli.main import main
from groundstation.logs.reader import read_flight_log
from groundstation.logs.recorder import FlightRecorder, TickRecord
from groundstation.logs.report import compute_report, format_report

RATE_HZ = 100.0
THRUST_MAX = 18.0
TILT_MAX = 0.2
PHASES = ["hover"] * 50 + ["tracking"] * 300 + ["landing"] * 50


def _rows():
    """The synthetic flight: per tick, the fields and the error the pose has."""
    rng = np.random.default_rng(7)
    rows = []
    for k, phase in enumerate(PHASES):
        t = 10.0 + k / RATE_HZ
        ref = np.array([0.5 * math.cos(t), 0.5 * math.sin(t), 1.0])
        error = rng.normal(0.0, [0.002, 0.003, 0.004]) if phase == "tracking" else 0.05
        pose = ref - error
        if k in (60, 61):  # no pose at these ticks
            pose = np.full(3, math.nan)
        roll = TILT_MAX if k % 10 == 0 else 0.5 * TILT_MAX * math.sin(t)
        rows.append(
            TickRecord(
                t=t,
                phase=phase,
                ref_x=ref[0],
                ref_y=ref[1],
                ref_z=ref[2],
                pose_t=t - 0.004,
                pose_x=pose[0],
                pose_y=pose[1],
                pose_z=pose[2],
                pose_qw=1.0,
                pose_qx=0.0,
                pose_qy=0.0,
                pose_qz=0.0,
                pose_age=0.004,
                thrust=9.81 + 0.1 * math.sin(t),
                roll=roll,
                pitch=0.0,
                step_time_s=1e-4 * (1 + k % 13),
                solve_time_s=5e-5 * (1 + k % 7),
                status="solved",
                iterations=3,
                fallback=k % 17 == 0,
                sent=k % 29 != 0,
                refused=k % 29 == 0,
                tick_late_s=0.02 if k % 50 == 3 else 1e-5 * (k % 9),
                latency_s=1e-3 + 1e-5 * (k % 11),
            )
        )
    return rows


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Path:
    log_dir = tmp_path_factory.mktemp("logs")
    meta = {
        "rate_hz": RATE_HZ,
        "controller": "fbmpc",
        "limits": {
            "thrust_max": THRUST_MAX,
            "roll_max_rad": TILT_MAX,
            "pitch_max_rad": TILT_MAX,
            "g": 9.81,
        },
    }
    with FlightRecorder.open(log_dir, meta) as rec:
        for k, row in enumerate(_rows()):
            rec.record(row)
            if k == 50:
                rec.event(
                    row.t,
                    "supervisor",
                    phase_from="hover",
                    phase_to="tracking",
                    reason="operator track",
                )
        rec.event(14.0, "supervisor", phase_from="tracking", phase_to="landing", reason="land")
    return rec.directory


def _expected(rows, keep):
    """The metrics written out longhand, without numpy's help where it matters."""
    kept = [r for r in rows if keep(r)]
    with_pose = [r for r in kept if not math.isnan(r.pose_x)]
    errors = [(r.ref_x - r.pose_x, r.ref_y - r.pose_y, r.ref_z - r.pose_z) for r in with_pose]
    n = len(errors)
    rms = [math.sqrt(sum(e[a] ** 2 for e in errors) / n) for a in range(3)]
    norms = [math.sqrt(sum(c * c for c in e)) for e in errors]
    total = math.sqrt(sum(x * x for x in norms) / n)
    step = sorted(r.step_time_s for r in kept)
    return {
        "ticks": len(kept),
        "rms": rms,
        "total": total,
        "max": max(norms),
        "without_pose": len(kept) - n,
        "saturated": sum(1 for r in kept if abs(r.roll) == TILT_MAX) / len(kept),
        "fallbacks": sum(r.fallback for r in kept),
        "refused": sum(r.refused for r in kept),
        "sent": sum(r.sent for r in kept),
        "misses": sum(1 for r in kept if r.tick_late_s >= 1.0 / RATE_HZ),
        "step_median": (step[len(step) // 2 - 1] + step[len(step) // 2]) / 2,
        "late_max": max(r.tick_late_s for r in kept),
    }


def test_metrics_equal_the_values_computed_independently(flight: Path) -> None:
    report = compute_report(read_flight_log(flight))
    want = _expected(_rows(), lambda r: r.phase == "tracking")
    assert report.ticks == want["ticks"] == 300
    m = report.tracking
    np.testing.assert_allclose(m.rms_m, want["rms"], rtol=1e-12)
    assert m.rms_total_m == pytest.approx(want["total"], rel=1e-12)
    assert m.max_error_m == pytest.approx(want["max"], rel=1e-12)
    assert m.without_pose == want["without_pose"] == 2
    assert report.saturation_share == pytest.approx(want["saturated"])
    assert report.outside_u == 0
    assert (report.fallbacks, report.refused, report.sent) == (
        want["fallbacks"],
        want["refused"],
        want["sent"],
    )
    assert report.deadline_misses == want["misses"] == 6
    assert report.step_time_s.p50 == pytest.approx(want["step_median"])
    assert report.tick_late_s.max == want["late_max"]
    assert report.period_s == pytest.approx(0.01)
    assert report.limits["thrust_max"] == THRUST_MAX and report.limits_source == "meta.json"
    assert [e["reason"] for e in report.events] == ["operator track", "land"]
    text = format_report(report)
    assert f"rms x {1e3 * want['rms'][0]:.2f}" in text and "deadline misses 6" in text
    assert "reason=operator track" in text


def test_a_window_cut_and_all_phases(flight: Path) -> None:
    log = read_flight_log(flight)
    report = compute_report(log, "tracking", from_s=1.0, to_s=2.0)
    want = _expected(_rows(), lambda r: r.phase == "tracking" and 11.5 - 1e-9 <= r.t <= 12.5)
    assert report.ticks == want["ticks"] == 101
    np.testing.assert_allclose(report.tracking.rms_m, want["rms"], rtol=1e-12)
    every = compute_report(log, "all")
    assert every.ticks == len(PHASES) and every.tracking.max_error_m > 0.08  # hover's 5 cm


def test_gs_report_json_and_figures(flight: Path, tmp_path: Path, capsys) -> None:
    assert main(["report", str(flight / "ticks.csv"), "--json", "--plot", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    want = _expected(_rows(), lambda r: r.phase == "tracking")
    np.testing.assert_allclose(data["tracking"]["rms_m"], want["rms"], rtol=1e-12)
    assert data["deadline_misses"] == 6 and data["ticks"] == 300
    assert data["from_s"] is None and len(data["events"]) == 2
    for name in ("tracking_error.png", "inputs.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def test_gs_report_text(flight: Path, capsys) -> None:
    assert main(["report", str(flight), "--from", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "phase tracking, cut to 0.5 s" in out and "tracking error (mm" in out


def test_gs_report_errors_are_one_line_with_exit_code_2(tmp_path: Path, capsys) -> None:
    assert main(["report", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a flight log" in err and "missing" in err
    with FlightRecorder.open(tmp_path, {}) as rec:
        rec.record(TickRecord(t=0.0, phase="hover"))
    (rec.directory / "meta.json").write_text("{broken")
    assert main(["report", str(rec.directory)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "meta.json: not JSON" in err
    (rec.directory / "meta.json").write_text('{"limits": {"thrust_max": 5.0}}')
    assert main(["report", str(rec.directory)]) == 2
    assert "thrust_max = 5.0" in capsys.readouterr().err
    (rec.directory / "meta.json").write_text("{}")
    assert main(["report", str(rec.directory), "--from", "2", "--to", "1"]) == 2
    assert "--to 1.0 is before --from 2.0" in capsys.readouterr().err


def test_a_flight_that_never_tracked_still_reports(tmp_path: Path, capsys) -> None:
    with FlightRecorder.open(tmp_path, {}) as rec:
        for k in range(5):
            rec.record(TickRecord(t=0.01 * k, phase="hover"))
    assert main(["report", str(rec.directory), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["ticks"] == 0 and data["tracking"] is None
    assert data["limits_source"] == "default (Table I)"
    assert main(["report", str(rec.directory)]) == 0
    assert "no tick with a pose" in capsys.readouterr().out


def test_reading_a_flight_log_needs_neither_the_evaluation_nor_the_plant():
    # gs report runs where the flight was flown (a lab machine): it must not pull in the
    # SITL's plant through the in-process evaluation.
    code = (
        "import sys, groundstation.cli.report, groundstation.figures.tracking\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'sitl'"
        " or m.startswith('groundstation.evaluation')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
