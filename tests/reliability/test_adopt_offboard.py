"""A station that dies while tracking and is back before the vehicle's failsafe: the new
one adopts the vehicle still in OFFBOARD and hovers it where it is, then lands it.

In-process and in lockstep: :func:`groundstation.flight.session.open_flight` starts the SITL and
flies the first station until it tracks; that station then stops dead (no landing, its
link and mocap closed, as if killed). The simulation waits for setpoints, so the vehicle
is still in OFFBOARD, holding the dead station's last target, when a second station
(:func:`groundstation.flight.session.attach_flight`, a new link, mocap, log and runtime) comes.
Headless (:class:`~groundstation.flight.scripts.AutoFlight`), it must not fly the reference
from wherever the vehicle is: it hovers it, lands it with its own landing segment and
disarms it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from controllers.constraint_sets import SetOptions
from groundstation.config import load_config
from groundstation.controller_factory import input_limits
from groundstation.estimation.estimator import StateEstimator
from groundstation.flight.scripts import AutoFlight
from groundstation.flight.segments import SegmentFactory
from groundstation.flight.session import SitlRequest, attach_flight, open_flight
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.flight.supervisor import Phase
from groundstation.logs.reader import read_flight_log
from groundstation.set_cache import cached_constraint_set
from tests.reliability.flights import assert_setpoints_safe, waypoints_8s

WALL_LIMIT_S = 60.0
TRACKED_S = 2.0
"""Simulated seconds of tracking before the first station dies."""
WATCHED_S = 3.0
"""Simulated seconds of hover of the adopted vehicle before the headless script lands it:
long enough to see its swings about the held point die down."""
HOLD_TOLERANCE_M = 0.1
"""How far the adopted vehicle may wander from where it was adopted while it hovers: it
was tracking at about 0.2 m/s, the hover's reference is the point where it was met, and
the new estimator learns the disturbance (the profile's -0.33 m/s^2 in z) from zero
(seen: 48 mm in x, 37 mm of sag in z, both shrinking)."""


def bounded(script, deadline: float):
    def run(snap: Snapshot) -> object:
        if time.monotonic() > deadline:
            return Outcome(False, "test: no end in time")
        return script(snap)

    return run


def test_a_station_back_before_the_failsafe_hovers_the_vehicle_then_lands_it(
    tmp_path: Path,
) -> None:
    config = load_config(None).replace("reference", name=str(waypoints_8s(tmp_path)))
    config = config.replace("flight", hover_s=0.5)
    first_config = config.replace("log", dir=str(tmp_path / "first"))
    second_config = config.replace("log", dir=str(tmp_path / "second"))
    limits = input_limits(config)
    input_set = cached_constraint_set(
        config.controller.set, limits, SetOptions(n0=config.controller.n0)
    ).polytope
    factory = SegmentFactory(first_config, limits, input_set)
    sitl = SitlRequest(lockstep=True)
    deadline = time.monotonic() + WALL_LIMIT_S
    auto = AutoFlight(hover_s=0.5)

    def die_while_tracking(snap: Snapshot) -> object:
        if snap.phase is Phase.TRACKING and snap.segment_time_s >= TRACKED_S:
            return Outcome(False, "test: the station dies")
        return auto(snap)

    with open_flight(first_config, factory, StateEstimator(), sitl) as first:
        died = first.runtime.run(bounded(die_while_tracking, deadline))
        assert died.reason == "test: the station dies", died
        died_at = first.session.snapshot()
        first.session.close()
        first.mocap.close()
        first.link.close()  # dead: no landing, no more setpoints
        second_factory = SegmentFactory(second_config, limits, input_set)
        auto_second = AutoFlight(hover_s=0.5)

        def second_script(snap: Snapshot) -> object:
            if snap.phase is Phase.HOVER and snap.segment_time_s < WATCHED_S:
                return None  # the operator watches it hover a moment, then the script runs
            return auto_second(snap)

        with attach_flight(
            second_config, second_factory, StateEstimator(), first.sitl, lockstep=True
        ) as second:
            outcome = second.runtime.run(bounded(second_script, deadline))
            second.finish(outcome)
            directory = second.recorder.directory

    log = read_flight_log(directory)
    supervisor = [e for e in log.events if e["kind"] == "supervisor"]
    [adoption] = [e for e in supervisor if "adopted" in e["reason"]]
    assert adoption["phase_to"] == "hover", adoption
    assert "(mode OFFBOARD) in the air; hovering it where it is" in adoption["reason"]
    assert adoption["t"] > died_at.t_s  # the same simulation, later
    assert outcome.reason.startswith("landed after abort: the vehicle was armed (hover)")
    phases = list(dict.fromkeys(e["phase_to"] for e in supervisor))
    assert phases == ["hover", "landing", "landed"], phases  # no reference flown
    assert "operator land" in [e["reason"] for e in supervisor]
    actions = [(e["action"], e["result"]) for e in log.events if e["kind"] == "action"]
    # only disarms: the last accepted; one the vehicle denied first (its land detector
    # not yet agreeing, on a loaded machine) is retried, as [safety].disarm_retry_s says
    assert actions[-1] == ("disarm", "ACCEPTED"), actions
    assert all(a == ("disarm", "DENIED") for a in actions[:-1]), actions

    phase = np.asarray(log["phase"])
    hover = phase == "hover"
    est = np.column_stack([np.asarray(log[f"est_{a}"], dtype=float) for a in "xyz"])
    ref = np.column_stack([np.asarray(log[f"ref_{a}"], dtype=float) for a in "xyz"])
    solved = np.asarray(log["status"])[hover]
    assert hover.sum() >= 10 and all(s != "" for s in solved), "the station did not fly it"
    held = ref[hover][0]
    assert np.allclose(ref[hover], held), "the hover reference moved"
    off = np.linalg.norm(est[hover] - held, axis=1)
    wander = off.max()
    assert wander <= HOLD_TOLERANCE_M, wander
    # swinging about the held point and settling, not drifting away: over the watch's
    # last second the widest is at most half the widest of all (seen: out to 38 mm, 72,
    # 34, 28, 13, back to 30, 8, 11, 5 between; how wide depends on the instant the
    # vehicle is met, and the new estimator learns the disturbance from zero)
    last_second = off[-int(round(1.0 / second_factory.sample_time_s)) :]
    assert last_second.max() <= 0.5 * wander, off
    assert est[-1, 2] < 0.05 and assert_setpoints_safe(log)["ticks_sent"] > 0
    print(
        f"\nstation died {TRACKED_S} s into tracking at t = {died_at.t_s:.2f} s; the new "
        f"station adopted the vehicle in OFFBOARD at t = {adoption['t']:.2f} s, hovered it "
        f"at ({', '.join(f'{c:.3f}' for c in held)}) m for {int(hover.sum())} ticks "
        f"(at most {1e3 * wander:.1f} mm off), landed and disarmed it: {outcome.reason}"
    )
