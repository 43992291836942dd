"""Two vehicle sessions side by side in one process, each against its own lockstep SITL.

A fleet will hold several :class:`~groundstation.flight.vehicle_session.VehicleSession`
objects in one station process; this shows they share nothing: each has its own link,
pose source, estimator, supervisor, recorder and pacer, and what happens to one (here a
kill while tracking) does not reach the other, which flies its whole flight.
"""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path

from controllers.constraint_sets import SetOptions
from groundstation.config import load_config
from groundstation.controller_factory import input_limits
from groundstation.estimation.estimator import StateEstimator
from groundstation.flight.scripts import AutoFlight
from groundstation.flight.segments import SegmentFactory
from groundstation.flight.session import SitlRequest, open_flight
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.flight.supervisor import Command, Phase
from groundstation.logs.reader import read_flight_log
from groundstation.logs.report import compute_report
from groundstation.set_cache import cached_constraint_set
from tests.reliability.flights import assert_setpoints_safe, waypoints_8s

WALL_LIMIT_S = 90.0


def test_two_sessions_fly_side_by_side_and_a_kill_of_one_leaves_the_other_flying(
    tmp_path: Path,
) -> None:
    config = load_config(None).replace("reference", name=str(waypoints_8s(tmp_path)))
    config = config.replace("flight", hover_s=0.5)
    limits = input_limits(config)
    input_set = cached_constraint_set(
        config.controller.set, limits, SetOptions(n0=config.controller.n0)
    ).polytope
    deadline = time.monotonic() + WALL_LIMIT_S
    outcomes: dict[str, Outcome] = {}
    auto = {"a": AutoFlight(hover_s=0.5), "b": AutoFlight(hover_s=0.5)}

    def script(name: str):
        def run(snap: Snapshot) -> object:
            if time.monotonic() > deadline:
                return Outcome(False, "test: no end in time")
            if name == "a" and snap.phase is Phase.TRACKING and snap.segment_time_s >= 1.0:
                return Command.KILL
            return auto[name](snap)

        return run

    with contextlib.ExitStack() as stack:
        flights = {}
        for name, seed in (("a", 1), ("b", 2)):
            vehicle_config = config.replace("log", dir=str(tmp_path / name))
            factory = SegmentFactory(vehicle_config, limits, input_set)
            flights[name] = stack.enter_context(
                open_flight(
                    vehicle_config, factory, StateEstimator(), SitlRequest(seed=seed, lockstep=True)
                )
            )

        def fly(name: str) -> None:
            outcomes[name] = flights[name].runtime.run(script(name))
            flights[name].finish(outcomes[name])

        threads = [threading.Thread(target=fly, args=(name,)) for name in flights]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(WALL_LIMIT_S + 10.0)
        sessions = {name: flight.session for name, flight in flights.items()}
        directories = {name: flight.recorder.directory for name, flight in flights.items()}
        pids = {flight.sitl.process.pid for flight in flights.values()}

    assert len(pids) == 2, "each session flies its own SITL"
    assert sessions["a"].supervisor is not sessions["b"].supervisor
    assert sessions["a"].estimator is not sessions["b"].estimator
    assert outcomes["a"] == Outcome(False, "killed"), outcomes["a"]
    assert outcomes["b"].completed, outcomes["b"]

    killed = read_flight_log(directories["a"])
    flown = read_flight_log(directories["b"])
    assert "killed" in [e["phase_to"] for e in killed.events if e["kind"] == "supervisor"]
    phases = [e["phase_to"] for e in flown.events if e["kind"] == "supervisor"]
    assert "killed" not in phases and phases[-1] == "landed", phases
    report = compute_report(flown)
    assert report.tracking is not None and report.tracking.rms_total_m < 0.05
    for log in (killed, flown):
        assert_setpoints_safe(log)
