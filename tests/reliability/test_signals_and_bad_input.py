"""SIGTERM in the air, and bad configuration and trajectory files.

SIGTERM: the station lands first, then exits (as for Ctrl-C in
:mod:`tests.groundstation.test_gs_run`). Bad files: one line naming the file, the key or
the line and what is wrong with it, exit code 2, and nothing started (no SITL, no flight
log), so nothing can have been armed. They run ``gs``'s own entry point in-process: a
bad file is caught before any process or socket exists.
"""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from groundstation.cli.main import main
from groundstation.logs.reader import read_flight_log
from tests.groundstation.test_gs_run import assert_nothing_left, read_events, start_tracking_flight
from tests.reliability.flights import assert_setpoints_safe


def test_sigterm_in_the_air_lands_first_then_exits(tmp_path: Path) -> None:
    station, flight = start_tracking_flight(tmp_path)
    try:
        station.send_signal(signal.SIGTERM)
        station.wait(60.0)
        err = station.stderr()
    finally:
        station.kill()
    assert station.returncode == 1, err
    events = read_events(flight)
    phases = [e for e in events if e["kind"] == "supervisor" and e["phase_from"] != e["phase_to"]]
    assert [e["phase_to"] for e in phases[-3:]] == ["tracking", "landing", "landed"]
    assert phases[-2]["reason"] == "operator land"
    assert phases[-1]["reason"] in ("touched down", "vehicle reports disarmed")
    assert "SIGTERM" in events[-1]["reason"] and "landed after abort" in events[-1]["reason"]
    assert_setpoints_safe(read_flight_log(flight))
    print(
        f"\nSIGTERM at t = {phases[-2]['t']:.1f} s: landed at t = {phases[-1]['t']:.1f} s, "
        f"then exit 1 ({events[-1]['reason']})"
    )
    assert_nothing_left(flight)


BAD_CONFIGS = {
    "unknown section": ("[nosuch]\na = 1\n", "unknown section [nosuch]"),
    "unknown key": ("[safety]\nno_such_key = 1\n", "unknown key [safety].no_such_key"),
    "negative timeout": ("[safety]\npose_timeout_s = -1.0\n", "[safety].pose_timeout_s = -1.0"),
    "wrong type": ('[safety]\npose_timeout_s = "soon"\n', "[safety].pose_timeout_s = 'soon'"),
    "roll beyond 90 deg": ("[vehicle]\nroll_max_deg = 120\n", "[vehicle].roll_max_deg = 120"),
    "not TOML": ("[safety\npose_timeout_s = 1\n", "is not valid TOML"),
}

BAD_REFERENCES = {
    "three columns": ("t,x,y\n0,0,0\n1,1,1\n", ":1: expected 4 columns"),
    "NaN": ("t,x,y,z\n0,0,0,0.4\n1,nan,0,0.5\n", ":3: x = nan is not finite"),
    "text": ("t,x,y,z\n0,0,0,0.4\n1,abc,0,0.5\n", ":3: x = 'abc' is not a number"),
    "empty": ("", "too few way-points: 0"),
    "one point": ("t,x,y,z\n0,0,0,0.4\n", "too few way-points: 1"),
    "time backwards": ("t,x,y,z\n0,0,0,0.4\n0,1,0,0.5\n", ":3:"),
    "outside the geofence": ("t,x,y,z\n0,0,0,0.4\n1,50,0,0.5\n", "leaves the geofence"),
}


def gs_run_in_process(tmp_path: Path, *args: str, capsys: pytest.CaptureFixture) -> tuple[int, str]:
    """``gs run --sitl --lockstep ARGS`` through the entry point: (exit code, stderr)."""
    code = main(
        [
            "run",
            "--sitl",
            "--lockstep",
            "--quiet",
            "--control-socket",
            "off",
            "--log-dir",
            str(tmp_path / "logs"),
            *args,
        ]
    )
    return code, capsys.readouterr().err


@pytest.mark.parametrize("case", sorted(BAD_CONFIGS))
def test_a_bad_configuration_is_refused_naming_the_problem(tmp_path, capsys, case) -> None:
    text, expected = BAD_CONFIGS[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, err = gs_run_in_process(tmp_path, "--config", str(path), capsys=capsys)
    assert code == 2, err
    assert expected in err and err.count("\n") == 1, err
    assert not (tmp_path / "logs").exists()  # nothing started, nothing armed


def test_a_missing_configuration_file_is_refused(tmp_path, capsys) -> None:
    code, err = gs_run_in_process(tmp_path, "--config", str(tmp_path / "nope.toml"), capsys=capsys)
    assert code == 2 and "nope.toml" in err and "No such file" in err
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize("case", sorted(BAD_REFERENCES))
def test_a_bad_trajectory_file_is_refused_naming_the_problem(tmp_path, capsys, case) -> None:
    text, expected = BAD_REFERENCES[case]
    path = tmp_path / "bad.csv"
    path.write_text(text)
    code, err = gs_run_in_process(tmp_path, "--ref", str(path), capsys=capsys)
    assert code == 2, err
    assert "cannot fly" in err and "bad.csv" in err and expected in err, err
    assert not (tmp_path / "logs").exists()  # nothing started, nothing armed
