"""The station's whole flight (runtime, supervisor, AutoFlight's commands) through the
Crazyflie link on the SITL as a Crazyflie, in lockstep: idle, arm, take-off, hover,
tracking, land, landed; nothing outside U sent."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys

import pytest

pytest.importorskip("cflib", reason="the crazyflie backend needs cflib")

from groundstation.config import StationConfig  # noqa: E402 -- after pytest.importorskip
from groundstation.set_cache import cached_constraint_set  # noqa: E402 -- after pytest.importorskip
from tests.links.crazyflie_sitl import CrazyflieSitl  # noqa: E402 -- after pytest.importorskip


def _station(name: str, *modules: str):
    """``name`` from the first of ``modules`` that has it: groundstation's sub-packages
    (main since its restructuring) or the flat modules this branch started from."""
    for module in modules:
        try:
            return getattr(importlib.import_module(module), name)
        except (ModuleNotFoundError, AttributeError):
            continue
    raise ImportError(f"{name} is in none of {modules}")


input_limits = _station(
    "input_limits", "groundstation.controller_factory", "groundstation.flight.runtime"
)
StateEstimator = _station(
    "StateEstimator", "groundstation.estimation.estimator", "groundstation.estimation.estimator"
)
AutoFlight = _station(
    "AutoFlight", "groundstation.flight.session.scripts", "groundstation.flight.scripts"
)
SegmentFactory = _station(
    "SegmentFactory", "groundstation.flight.session.segments", "groundstation.flight.segments"
)
attach_flight = _station(
    "attach_flight", "groundstation.flight.session.session", "groundstation.flight.session"
)
parse_ready_line = _station(
    "parse_ready_line",
    "groundstation.flight.session.sitl_process",
    "groundstation.flight.sitl_process",
)
read_flight_log = _station(
    "read_flight_log", "groundstation.logs.reader", "groundstation.logs.recorder"
)
compute_report = _station(
    "compute_report", "groundstation.logs.report", "groundstation.logs.report"
)


@pytest.fixture
def cf_sitl():
    sitl = CrazyflieSitl("--lockstep", "--seed", "3")
    yield sitl
    sitl.stop()


def station_config(sitl: CrazyflieSitl, log_dir, controller: str) -> StationConfig:
    config = StationConfig()
    config = config.replace("vehicle", thrust_max=15.0)  # the 29 g Crazyflie's 15.15 m/s^2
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
        from controllers.constraint_sets import SetOptions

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


def test_gs_run_sitl_lockstep_with_the_crazyflie_backend(tmp_path):
    config = tmp_path / "cf.toml"
    config.write_text("[vehicle]\nthrust_max = 15.0\n")
    cmd = [
        sys.executable,
        "-m",
        "groundstation",
        "run",
        "--sitl",
        "--lockstep",
        "--quiet",
        "--link-backend",
        "crazyflie",
        "--config",
        str(config),
        "--ref",
        "ref1",
        "--log-dir",
        str(tmp_path / "logs"),
    ]
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "flight completed" in proc.stderr
    (flight,) = sorted((tmp_path / "logs").glob("flight-*"))
    report = compute_report(read_flight_log(flight))
    assert report.outside_u == 0 and report.refused == 0
    assert report.tracking.rms_total_m < 0.1


def test_gs_run_refuses_a_thrust_max_the_crazyflie_cannot_make(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "groundstation",
        "run",
        "--sitl",
        "--lockstep",
        "--quiet",
        "--link-backend",
        "crazyflie",
        "--log-dir",
        str(tmp_path / "logs"),
    ]
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 1
    assert "exceeds what crazyflie-2.1 produces" in proc.stderr
    assert "[vehicle].thrust_max <= 15.15" in proc.stderr
