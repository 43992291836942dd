"""``gs run --sitl``: whole flights over loopback UDP/TCP against the SITL process.

Every flight is the real command line in a subprocess, which starts the SITL as its own
child; each test checks afterwards that nothing is left running or bound.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from groundstation.child_process import ChildProcess
from groundstation.evaluation.closed_loop import RunSpec, run_closed_loop
from groundstation.logs.reader import read_flight_log
from groundstation.logs.report import compute_report
from tests.reliability.flights import waypoints_8s
from tests.support.processes import start_station, wait_for_phase

RUN_TIMEOUT_S = 240.0

NETWORK_FACTOR = 1.5
NETWORK_SLACK_M = 0.005
"""How much worse than the same controller in-process (gs eval: same plant profile, seed,
estimator and offset-free setting) a flight over the network may track. In lockstep the
network adds no simulated latency, so the two should agree, and for FB-MPC they do within
6 % (measured: network/in-process 6.88/6.89, 76.6/75.9, 22.4/21.2, 14.7/15.1 mm on Ref.
1-4); PWA-MPC on Ref. 4 is the widest, 31.4 against 25.6 mm. The flight starts with a
take-off and hover instead of the in-process run's settling on the reference itself; the
bound leaves room for that start and still fails a network path that doubles the error."""


def gs_run(
    log_dir: Path, *args: str, lockstep: bool = True
) -> tuple[subprocess.CompletedProcess, Path]:
    cmd = [
        sys.executable,
        "-m",
        "groundstation",
        "run",
        "--sitl",
        "--quiet",
        "--log-dir",
        str(log_dir),
        *args,
    ]
    if lockstep:
        cmd.append("--lockstep")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    flights = sorted(log_dir.glob("flight-*"))
    assert len(flights) == 1, (proc.stdout, proc.stderr)
    return proc, flights[0]


def assert_nothing_left(flight: Path) -> None:
    meta = json.loads((flight / "meta.json").read_text())
    sitl = meta["sitl"]
    with pytest.raises(ProcessLookupError):
        os.kill(sitl["pid"], 0)
    host, port = sitl["mocap"].rsplit(":", 1)
    with socket.socket() as tcp:
        tcp.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        tcp.bind((host, int(port)))  # the QTM port is free again
    udp_port = int(sitl["mavlink"].split(",")[0].rsplit(":", 1)[1])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.bind(("127.0.0.1", udp_port))  # and the MAVLink port


def tlog_setpoints(path: Path) -> int:
    log = mavutil.mavlink_connection(str(path))
    count = 0
    while log.recv_match(type="SET_ATTITUDE_TARGET") is not None:
        count += 1
    return count


@pytest.mark.parametrize("controller", ["fbmpc", "pwampc"])
@pytest.mark.parametrize("ref", ["ref1", "ref2", "ref3", "ref4"])
def test_lockstep_flight_completes_and_tracks_as_in_process(tmp_path, ref, controller):
    proc, flight = gs_run(tmp_path, "--ref", ref, "--controller", controller)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "flight completed" in proc.stderr
    log = read_flight_log(flight)
    report = compute_report(log)
    in_process = run_closed_loop(RunSpec(ref, controller, profile="crazyflie"))  # default set
    bound = NETWORK_FACTOR * in_process.metrics.rms_total_m + NETWORK_SLACK_M
    print(
        f"{ref} {controller}: network {1e3 * report.tracking.rms_total_m:.2f} mm, "
        f"in-process {1e3 * in_process.metrics.rms_total_m:.2f} mm"
    )
    assert report.tracking.rms_total_m <= bound
    assert report.outside_u == 0 and report.refused == 0
    phases = [e["phase_to"] for e in log.events if e["kind"] == "supervisor"]
    assert phases[:5] == ["idle", "armed", "takeoff", "hover", "tracking"]
    assert phases[-1] == "landed"
    assert tlog_setpoints(log.tlog_path) > report.ticks
    # log writes that waited for a full writer queue are reported (none is dropped)
    waited = next(e for e in log.events if e["kind"] == "outcome")["write_queue_full"]
    assert sorted(waited) == ["recorder", "tlog"]
    assert all(isinstance(n, int) and n >= 0 for n in waited.values())
    assert log.meta["write_queue_full"] >= waited["recorder"]
    assert_nothing_left(flight)


def start_tracking_flight(log_dir: Path) -> tuple[ChildProcess, Path]:
    """A lockstep flight of Ref. 1 in a subprocess, returned once it is tracking."""
    args = ["run", "--sitl", "--lockstep", "--quiet", "--ref", "ref1", "--log-dir", log_dir]
    station = start_station(args)
    try:
        return station, wait_for_phase(log_dir, station, "tracking", 60.0)
    except AssertionError:
        station.kill()
        raise


def read_events(flight: Path) -> list[dict]:
    return [json.loads(line) for line in (flight / "events.jsonl").read_text().splitlines()]


def test_a_killed_sitl_is_noticed_recorded_and_ends_the_run(tmp_path):
    station, flight = start_tracking_flight(tmp_path)
    try:
        os.kill(json.loads((flight / "meta.json").read_text())["sitl"]["pid"], signal.SIGKILL)
        station.wait(60.0)
        err = station.stderr()
    finally:
        station.kill()
    assert station.returncode == 1
    assert "SITL" in err and "NOT completed" in err
    outcome = read_events(flight)[-1]
    assert outcome["kind"] == "outcome" and not outcome["completed"]
    assert "SITL" in outcome["reason"]
    assert_nothing_left(flight)


def test_ctrl_c_in_the_air_lands_first_then_exits(tmp_path):
    station, flight = start_tracking_flight(tmp_path)
    try:
        station.send_signal(signal.SIGINT)
        station.wait(60.0)
        err = station.stderr()
    finally:
        station.kill()
    assert station.returncode == 1, err
    events = read_events(flight)
    phases = [
        e["phase_to"]
        for e in events
        if e["kind"] == "supervisor" and e["phase_from"] != e["phase_to"]
    ]
    assert phases[-3:] == ["tracking", "landing", "landed"]
    assert "SIGINT" in events[-1]["reason"]
    assert_nothing_left(flight)


def short_reference(tmp_path: Path) -> Path:
    path = tmp_path / "short.csv"
    path.write_text("t,x,y,z\n0,0,0,0.4\n2,0.3,0,0.5\n4,0.3,0.3,0.4\n")
    return path


def short_config(tmp_path: Path) -> Path:
    path = tmp_path / "short.toml"
    path.write_text("[flight]\nhover_s = 0.5\n")
    return path


def test_real_time_flight_has_plausible_timing(tmp_path):
    logs = tmp_path / "logs"
    proc, flight = gs_run(
        logs,
        "--ref",
        str(short_reference(tmp_path)),
        "--config",
        str(short_config(tmp_path)),
        lockstep=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    log = read_flight_log(flight)
    report = compute_report(log)
    period = 0.1  # a way-point file flies Ref. 1's preset, ts = 0.1 s
    # Plausibility, not speed (benchmarks/loop.py measures the tail): ticks start at or
    # after their deadline and well within their period; the loop did not fall behind;
    # a pose reaches the link in under a tick. The report's p99 is over the 41 tracking
    # ticks, so it was their latest: one stall of a loaded machine (176 ms once, in a
    # serial run beside other work) is not the loop's. So: the whole flight's ticks later
    # than half a period are at most one stall and 2 %.
    late = log["tick_late_s"]
    assert 0.0 <= report.tick_late_s.p50 < 0.1 * period
    assert (late >= 0.5 * period).sum() <= 1 + 0.02 * len(late), sorted(late)[-5:]
    assert report.deadline_misses <= 0.02 * report.ticks
    assert 0.0 < report.latency_s.p50 < period
    assert report.tracking.rms_total_m < 0.05
    assert_nothing_left(flight)


def test_flight_through_the_mavsdk_link(tmp_path):
    logs = tmp_path / "logs"
    proc, flight = gs_run(
        logs,
        "--ref",
        str(short_reference(tmp_path)),
        "--config",
        str(short_config(tmp_path)),
        "--link-backend",
        "mavsdk",
        lockstep=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = compute_report(read_flight_log(flight))
    assert report.tracking.rms_total_m < 0.05
    assert report.refused == 0
    assert_nothing_left(flight)


def test_bad_reference_file_refuses_to_fly(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z\n0,0,0,0.4\n0,1,0,0.5\n")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "run",
            "--sitl",
            "--lockstep",
            "--quiet",
            "--ref",
            str(bad),
            "--log-dir",
            str(tmp_path / "logs"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "bad.csv:3" in proc.stderr and "cannot fly" in proc.stderr
    assert not (tmp_path / "logs").exists()  # nothing started, nothing armed


def test_a_sigkilled_station_does_not_leave_its_sitl_running(tmp_path):
    station, flight = start_tracking_flight(tmp_path)
    pid = json.loads((flight / "meta.json").read_text())["sitl"]["pid"]
    station.kill()  # SIGKILL: no cleanup code of the station runs
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)  # polling another process's exit
    else:
        os.kill(pid, signal.SIGKILL)
        raise AssertionError("the SITL outlived its station")
    # The flight log up to the last flush (at most 0.1 s of wall time old) reads back.
    log = read_flight_log(flight)
    assert log.n_ticks > 0 and {"idle", "armed", "takeoff"} <= set(log["phase"])
    assert any("not closed" in w for w in log.warnings)


def test_a_lockstep_flight_with_the_lag_aware_mpc_on_the_rotorpy_plant(tmp_path):
    # The lag-aware FB-MPC ([controller].lag_s, lag_z_s: the step test's mean delays on
    # rotorpy) over MAVLink against rotorpy's Crazyflie as the SITL's plant.
    pytest.importorskip("rotorpy", reason="the rotorpy plant needs the rotorpy extra")
    ref = waypoints_8s(tmp_path)
    config = tmp_path / "lag.toml"
    config.write_text("[controller]\nlag_s = 0.18\nlag_z_s = 0.119\n[flight]\nhover_s = 0.5\n")
    proc, flight = gs_run(
        tmp_path / "logs", "--profile", "rotorpy", "--config", str(config), "--ref", str(ref)
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "flight completed" in proc.stderr
    report = compute_report(read_flight_log(flight))
    assert report.outside_u == 0 and report.refused == 0 and report.fallbacks == 0
    spec = RunSpec(str(ref), profile="rotorpy", lag_s=(0.18, 0.18, 0.119))
    in_process = run_closed_loop(spec)
    bound = NETWORK_FACTOR * in_process.metrics.rms_total_m + NETWORK_SLACK_M
    assert report.tracking.rms_total_m <= bound


WALL_CLOCK_COLUMNS = ("solve_time_s", "step_time_s", "latency_s")
"""The flight log's columns measured on the wall clock (the solver's and the step's
durations, pose-to-setpoint latency): the only ones two lockstep runs may differ in."""

WALL_CLOCK_TIMING = ("solve_time_median_s", "solve_time_p99_s", "step_time_median_s")
"""The outcome event's timing summary fields that are wall-clock durations (with
``step_time_p99_s``); its tick counts and lateness are simulation time."""


WALL_CLOCK_META = ("created", "closed", "write_queue_full")
"""meta.json's wall-clock timestamps of the log's opening and closing, and the count of
log writes that waited for the disk (also in the outcome event)."""


def _same_flight_fields(flight: Path) -> tuple[dict, list[dict], dict, list[tuple], list[dict]]:
    """A flight's log without its wall-clock fields: ticks, events, meta, setpoints sent,
    and the vehicle's messages stamped with simulation time (``time_boot_ms``; its
    HEARTBEATs before the clock runs go once a wall-clock second) up to the last tick
    (after it the mocap stops and the SITL runs on in real time until the link closes)."""
    log = read_flight_log(flight)
    with (flight / "ticks.csv").open(newline="") as file:  # as written: exact floats
        rows = list(csv.DictReader(file))
    ticks = {k: [row[k] for row in rows] for k in rows[0] if k not in WALL_CLOCK_COLUMNS}
    events = []
    for event in log.events:
        if event["kind"] == "outcome":
            timing = event["timing"]
            for key in (*WALL_CLOCK_TIMING, "step_time_p99_s"):
                assert key in timing, (key, timing)  # a rename must not empty the check
                del timing[key]
            del event["write_queue_full"]
        events.append(event)
    meta = {k: v for k, v in log.meta.items() if k not in WALL_CLOCK_META}
    meta.pop("sitl")  # the SITL child's pid and free ports
    for section, key in (("log", "dir"), ("link", "url"), ("mocap", "port")):
        meta["config"][section].pop(key)  # the test's directory, the free ports
    tlog = mavutil.mavlink_connection(str(log.tlog_path))
    sent, stamped = [], []
    last_tick_ms = float(ticks["t"][-1]) * 1e3
    while (msg := tlog.recv_match()) is not None:
        if msg.get_type() == "SET_ATTITUDE_TARGET":
            sent.append((msg.time_boot_ms, tuple(msg.q), msg.thrust, msg.type_mask))
        elif msg.get_srcSystem() == 1 and getattr(msg, "time_boot_ms", math.inf) <= last_tick_ms:
            stamped.append(msg.to_dict())
    return ticks, events, meta, sent, stamped


def test_a_lockstep_flight_is_the_same_for_the_same_seed(tmp_path):
    """Two lockstep flights with one seed write the same log, field by field, but for
    the wall-clock fields named above; the SITL waited only at the control frames."""
    short = tmp_path / "short.toml"
    short.write_text("[flight]\nhover_s = 0.5\n")
    ref = str(waypoints_8s(tmp_path))
    runs = []
    for name in ("a", "b"):
        args = ("--ref", ref, "--config", str(short), "--seed", "7", "--control-socket", "off")
        proc, flight = gs_run(tmp_path / name, *args)
        assert proc.returncode == 0, proc.stderr[-3000:]
        runs.append(_same_flight_fields(flight))
        assert_nothing_left(flight)
    (ticks_a, events_a, meta_a, sent_a, stamped_a) = runs[0]
    (ticks_b, events_b, meta_b, sent_b, stamped_b) = runs[1]
    assert ticks_a.keys() == ticks_b.keys() and len(ticks_a["t"]) > 100
    for column in ticks_a:
        assert ticks_a[column] == ticks_b[column], column
    assert events_a == events_b
    assert meta_a == meta_b and meta_a["lockstep"] and not meta_a["lockstep_every_frame"]
    assert sent_a == sent_b
    assert stamped_a == stamped_b
    kinds = {m["mavpackettype"] for m in stamped_a}
    # the streams the station turned off at first contact never came (the SITL, frozen
    # at t = 0 until the mocap streams, had applied the requests before its first one)
    assert {"ATTITUDE", "LOCAL_POSITION_NED"} <= kinds and "ATTITUDE_QUATERNION" not in kinds
    asked = [(e["t"], e["request"], e["result"]) for e in events_a if e["kind"] == "stream_request"]
    assert asked == [
        (0.0, "set_message_interval ATTITUDE_QUATERNION", "ACCEPTED"),
        (0.0, "set_message_interval BATTERY_STATUS", "ACCEPTED"),
    ]
    # only the ticks answered: one setpoint per tick sent, and the one at t = 0
    assert len(sent_a) == ticks_a["sent"].count("1") + 1, set(ticks_a["sent"])
