"""The solver forced to fail mid-flight: the fallback keeps ``u`` inside ``U``; a streak
of fallbacks makes the supervisor land the vehicle.

In-process: the real :func:`groundstation.flight.session.open_flight` (a lockstep SITL child,
the link, the mocap, the recorder) flies a :class:`~groundstation.flight.segments.SegmentFactory`
whose tracking controller solves on a backend that answers ``MAX_ITER`` on chosen steps
(as the controllers' own tests inject failures), so no test hook lives in the station.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from controllers.constraint_sets import SetOptions
from controllers.input_sets import in_u
from controllers.qp import QPBackend, QPResult, SolveStatus, make_backend
from groundstation.config import load_config
from groundstation.controller_factory import input_limits, make_controller
from groundstation.estimation.estimator import StateEstimator
from groundstation.flight.scripts import AutoFlight
from groundstation.flight.segments import Segment, SegmentFactory
from groundstation.flight.session import SitlRequest, open_flight
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.logs.reader import read_flight_log
from groundstation.set_cache import cached_constraint_set
from tests.groundstation.test_gs_run import assert_nothing_left
from tests.reliability.flights import assert_setpoints_safe, waypoints_8s

TRANSIENT = range(11, 16)
"""Tracking solves 11..15 fail: 5 ticks, fewer than the supervisor's streak (10)."""
PERMANENT_FROM = 41
"""From tracking solve 41 (4 s into the segment at 10 Hz) every solve fails."""
WALL_LIMIT_S = 60.0


class FailingBackend:
    """DAQP whose answer is replaced by ``MAX_ITER`` on the solves ``fails(n)`` picks."""

    def __init__(self, problem: object, fails: Callable[[int], bool]) -> None:
        self._inner: QPBackend = make_backend("daqp", problem)
        self.name, self.problem = "failing-daqp", problem
        self.fails = fails
        self.solves = 0

    def reset(self) -> None:
        self._inner.reset()

    def solve(
        self, xi0: NDArray[np.float64], xi_ref: NDArray[np.float64], w_ref: NDArray[np.float64]
    ) -> QPResult:
        result = self._inner.solve(xi0, xi_ref, w_ref)
        self.solves += 1
        if self.fails(self.solves):
            return QPResult(SolveStatus.MAX_ITER, result.x, 10000, result.solve_time_s, -4)
        return result


class FailingTrackingFactory(SegmentFactory):
    """The flight's segments, the tracking one on a :class:`FailingBackend`."""

    def tracking(self, start_s: float) -> Segment:
        cfg = self.config.controller
        controller = make_controller(
            cfg.name,
            self.reference,
            self.preset,
            limits=self.limits,
            input_set=self.input_set,
            set_name=cfg.set,
            backend=lambda problem: FailingBackend(problem, failing_solve),
        )
        return Segment("tracking", controller, self.reference, start_s)


def failing_solve(n: int) -> bool:
    """Whether tracking solve ``n`` (from 1) fails."""
    return n in TRANSIENT or n >= PERMANENT_FROM


def test_solver_failures_fall_back_inside_u_and_a_streak_lands(tmp_path: Path) -> None:
    config = load_config(None)
    config = config.replace("reference", name=str(waypoints_8s(tmp_path)))
    config = config.replace("flight", hover_s=0.5).replace("log", dir=str(tmp_path / "logs"))
    limits = input_limits(config)
    input_set = cached_constraint_set(
        config.controller.set, limits, SetOptions(n0=config.controller.n0)
    ).polytope
    factory = FailingTrackingFactory(config, limits, input_set)
    script = AutoFlight(hover_s=0.5)
    deadline = time.monotonic() + WALL_LIMIT_S

    def bounded(snap: Snapshot) -> object:
        if time.monotonic() > deadline:
            return Outcome(False, f"test: no end within {WALL_LIMIT_S} s of wall clock")
        return script(snap)

    with open_flight(config, factory, StateEstimator(), SitlRequest(lockstep=True)) as flight:
        outcome = flight.runtime.run(bounded)
        flight.finish(outcome)
        directory = flight.recorder.directory
    log = read_flight_log(directory)

    assert not outcome.completed
    assert "controller fallback 10 ticks in a row" in outcome.reason
    phase, fallback = np.asarray(log["phase"]), np.asarray(log["fallback"], dtype=bool)
    t = np.asarray(log["t"])
    tracking = np.flatnonzero(phase == "tracking")
    runs = np.split(tracking, np.flatnonzero(np.diff(tracking) != 1) + 1)
    track = runs[0]
    fb = fallback[track]
    assert list(np.flatnonzero(fb)[:5]) == [i - 1 for i in TRANSIENT]  # ticks 11..15
    assert not fb[15 : PERMANENT_FROM - 1].any()  # recovered after the transient
    assert fb[PERMANENT_FROM - 1 :].all()
    events = [e for e in log.events if e["kind"] == "supervisor"]
    trigger = next(e for e in events if "controller fallback" in e["reason"])
    assert (trigger["phase_from"], trigger["phase_to"]) == ("tracking", "landing")
    # The streak's 10th fallback is seen on the next tick: 10 periods (1 s at 10 Hz).
    streak_s = trigger["t"] - t[track[PERMANENT_FROM - 1]]
    assert abs(streak_s - 10 * factory.sample_time_s) < 1e-6
    actions = [(e["action"], e["result"]) for e in log.events if e["kind"] == "action"]
    assert ("land_vehicle", "ACCEPTED") in actions
    assert events[-1]["phase_to"] == "landed" and events[-1]["reason"] == "vehicle reports disarmed"
    u = np.column_stack([np.asarray(log[c], dtype=float) for c in ("thrust", "roll", "pitch")])
    assert np.all(in_u(u[fallback], limits, tol=1e-9)), "a fallback u outside U"
    counts = assert_setpoints_safe(log)
    print(
        f"\nsolver failures: {int(fallback.sum())} fallback ticks ({len(TRANSIENT)} transient, "
        f"then a streak), every fallback u in U; LAND_VEHICLE at t = {trigger['t']:.2f} s, "
        f"{streak_s:.2f} s after the streak began; "
        f"{counts}"
    )
    assert_nothing_left(directory)
