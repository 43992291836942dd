"""The station's whole flight (runtime, supervisor, AutoFlight's commands) through the
Crazyflie link on the SITL as a Crazyflie, in lockstep: idle, arm, take-off, hover,
tracking, land, landed; nothing outside U sent."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytest.importorskip("cflib", reason="the crazyflie backend needs cflib")

from controllers.constraint_sets import SetOptions  # noqa: E402 -- after pytest.importorskip
from groundstation.config import StationConfig  # noqa: E402 -- after pytest.importorskip
from groundstation.controller_factory import input_limits  # noqa: E402 -- ditto
from groundstation.estimation.estimator import StateEstimator  # noqa: E402 -- ditto
from groundstation.evaluation.closed_loop import RunSpec, run_closed_loop  # noqa: E402 -- ditto
from groundstation.flight.scripts import AutoFlight  # noqa: E402 -- ditto
from groundstation.flight.segments import SegmentFactory  # noqa: E402 -- ditto
from groundstation.flight.session import attach_flight  # noqa: E402 -- ditto
from groundstation.flight.sitl_process import parse_ready_line  # noqa: E402 -- ditto
from groundstation.logs.reader import read_flight_log  # noqa: E402 -- ditto
from groundstation.logs.report import compute_report, limits_from_meta  # noqa: E402 -- ditto
from groundstation.set_cache import cached_constraint_set  # noqa: E402 -- ditto
from links.crazyflie.thrust import CRAZYFLIE_21  # noqa: E402 -- ditto
from tests.links.crazyflie_sitl import CrazyflieSitl  # noqa: E402 -- ditto
from tests.reliability.flights import waypoints_8s, write  # noqa: E402 -- ditto

NETWORK_FACTOR, NETWORK_SLACK_M = 1.5, 0.005
"""A flight through cflib and the SITL tracks within this of the in-process run."""


@pytest.fixture
def cf_sitl():
    sitl = CrazyflieSitl("--lockstep", "--seed", "3")
    yield sitl
    sitl.stop()


def station_config(sitl: CrazyflieSitl, log_dir, controller: str) -> StationConfig:
    config = StationConfig()
    config = config.replace("vehicle", thrust_max=15.0)  # below the 29 g Crazyflie's 15.15
    config = config.replace("link", backend="crazyflie", url=sitl.uri)
    config = config.replace("mocap", host=sitl.mocap_host, port=sitl.mocap_port)
    config = config.replace("controller", name=controller)
    return config.replace("log", dir=str(log_dir))


@pytest.mark.parametrize("controller", ["fbmpc"])
def test_station_flight_through_the_crazyflie_link(cf_sitl, tmp_path, controller, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # cflib's TOC cache
    config = station_config(cf_sitl, tmp_path, controller)
    limits = input_limits(config)
    input_set = None
    if controller == "fbmpc":
        input_set = cached_constraint_set(
            config.controller.set, limits, SetOptions(n0=config.controller.n0)
        ).polytope
    factory = SegmentFactory(config, limits, input_set)
    script = AutoFlight(hover_s=1.0)
    with attach_flight(config, factory, StateEstimator(), None, lockstep=True) as flight:
        outcome = flight.runtime.run(script)
        flight.finish(outcome)
        directory = flight.recorder.directory
    log = read_flight_log(directory)
    phases = [e["phase_to"] for e in log.events if e["kind"] == "supervisor"]
    reasons = [e.get("reason") for e in log.events if e["kind"] == "supervisor"]
    assert outcome.completed, (outcome.reason, reasons)
    assert phases[:5] == ["idle", "armed", "takeoff", "hover", "tracking"]
    assert phases[-1] == "landed"
    report = compute_report(log)
    assert report.outside_u == 0 and report.refused == 0
    print(f"crazyflie {controller}: RMS {1e3 * report.tracking.rms_total_m:.1f} mm")
    assert report.tracking.rms_total_m < 0.1


def test_the_sitl_ready_line_of_a_crazyflie_names_its_cflib_uri():
    ep = parse_ready_line(
        "SITL READY crtp=udp://127.0.0.1:19850 mocap=127.0.0.1:22223 "
        "profile=crazyflie clock=lockstep seed=0 vehicle=crazyflie"
    )
    assert (ep.mavlink_url, ep.mocap_host, ep.mocap_port) == (
        "udp://127.0.0.1:19850",
        "127.0.0.1",
        22223,
    )


def gs_run_crazyflie(tmp_path, *args: str, lockstep: bool = True) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "groundstation", "run", "--sitl", "--vehicle", "crazyflie"]
    cmd += ["--lockstep"] if lockstep else []
    cmd += ["--quiet", "--log-dir", str(tmp_path / "logs"), "--control-socket", "off", *args]
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}  # cflib's TOC cache
    return subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env)


@pytest.mark.parametrize("ref", ["ref1", "ref2", "ref3", "ref4"])
def test_gs_run_flies_each_reference_through_cflib_with_the_defaults(tmp_path, ref):
    # No configuration file: --vehicle crazyflie alone must fly (T_max from the profile).
    proc = gs_run_crazyflie(tmp_path, "--ref", ref)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "flight completed" in proc.stderr
    (flight,) = sorted((tmp_path / "logs").glob("flight-*"))
    log = read_flight_log(flight)
    assert log.meta["limits"]["thrust_max"] == pytest.approx(CRAZYFLIE_21.thrust_max_m_s2)
    report = compute_report(log)
    assert report.outside_u == 0 and report.refused == 0
    in_process = run_closed_loop(
        RunSpec(ref, "fbmpc", log.meta["set"], "crazyflie"), input_limits(StationConfig())
    )
    bound = NETWORK_FACTOR * in_process.metrics.rms_total_m + NETWORK_SLACK_M
    print(
        f"{ref}: cflib {1e3 * report.tracking.rms_total_m:.2f} mm, "
        f"in-process {1e3 * in_process.metrics.rms_total_m:.2f} mm"
    )
    assert report.tracking.rms_total_m <= bound


def test_gs_run_flies_in_real_time_through_cflib(tmp_path):
    """Real time: the station's deadline pacer, cflib's own threads and the SITL's wall
    clock, with no lockstep to wait for anyone. The 8 s way-point reference of the fault
    flights (``tests/reliability/flights.py``) and a 0.5 s hover keep it to about 15 s of
    wall time; Ref. 1 takes 45 s and proves nothing more about the timing."""
    ref = waypoints_8s(tmp_path)
    short = write(tmp_path / "short.toml", "[flight]\nhover_s = 0.5\n")
    proc = gs_run_crazyflie(tmp_path, "--ref", str(ref), "--config", str(short), lockstep=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "flight completed" in proc.stderr
    (flight,) = sorted((tmp_path / "logs").glob("flight-*"))
    log = read_flight_log(flight)
    assert not log.meta["lockstep"]
    report = compute_report(log)
    assert report.outside_u == 0 and report.refused == 0
    limits, _ = limits_from_meta(log.meta)  # the Crazyflie's U, as flown
    in_process = run_closed_loop(RunSpec(str(ref), "fbmpc", log.meta["set"], "crazyflie"), limits)
    bound = NETWORK_FACTOR * in_process.metrics.rms_total_m + NETWORK_SLACK_M
    print(
        f"real time: cflib {1e3 * report.tracking.rms_total_m:.2f} mm, "
        f"in-process {1e3 * in_process.metrics.rms_total_m:.2f} mm"
    )
    assert report.tracking.rms_total_m <= bound


def test_gs_run_refuses_a_thrust_max_the_crazyflie_cannot_make(tmp_path):
    config = tmp_path / "cf.toml"
    config.write_text("[vehicle]\nthrust_max = 19.62\n")  # the paper's 2 g: not a CF 2.1's
    proc = gs_run_crazyflie(tmp_path, "--config", str(config))
    assert proc.returncode == 1
    assert "exceeds what crazyflie-2.1 produces" in proc.stderr
    assert "[vehicle].thrust_max <= 15.15" in proc.stderr
