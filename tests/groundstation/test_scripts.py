"""The flight scripts of ``gs run`` answer snapshots: what each one asks for, and when a
headless flight gives up and lands."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from groundstation.estimation.estimator import Estimate
from groundstation.flight.scripts import AutoFlight
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.flight.supervisor import Command, Event, Phase
from links.modes import FlightMode
from links.vehicle import Telemetry

NAN3 = np.full(3, math.nan)


def snapshot(t_s: float, phase: Phase, *events: Event, finished: bool = False) -> Snapshot:
    estimate = Estimate(t_s, np.array([0.0, 0.0, 1.0]), NAN3, NAN3, 0.0, t_s, True, NAN3)
    return Snapshot(
        t_s=t_s,
        phase=phase,
        telemetry=Telemetry(connected=True, armed=True, mode=FlightMode.OFFBOARD),
        estimate=estimate,
        reference_position=None,
        segment=phase.value,
        segment_time_s=0.0,
        segment_finished=finished,
        last_result=None,
        solve_time_median_s=math.nan,
        solve_time_p99_s=math.nan,
        step_time_p99_s=math.nan,
        tick_late_p99_s=math.nan,
        deadline_misses=0,
        fallbacks=0,
        setpoints_refused=0,
        pose_age_s=0.004,
        poses_rejected=0,
        vehicle_in_control=False,
        events=events,
        ticks=1,
    )


def flown_to_hover(script: AutoFlight) -> None:
    """Idle, armed, take-off, hover at t = 0 (a vehicle met in the air would be adopted)."""
    assert script(snapshot(-3.0, Phase.IDLE)) is Command.ARM
    assert script(snapshot(-2.0, Phase.ARMED)) is Command.TAKEOFF
    assert script(snapshot(-1.0, Phase.TAKEOFF)) is None
    assert script(snapshot(0.0, Phase.HOVER)) is None


def test_the_sequence_asks_track_after_the_hover_then_stop_then_land():
    script = AutoFlight(hover_s=1.0)
    flown_to_hover(script)
    assert script(snapshot(1.0, Phase.HOVER)) is Command.TRACK
    assert script(snapshot(1.1, Phase.TRACKING)) is None
    assert script(snapshot(5.0, Phase.TRACKING, finished=True)) is Command.STOP
    assert script(snapshot(5.1, Phase.HOVER)) is None
    assert script(snapshot(6.1, Phase.HOVER)) is Command.LAND


def test_a_tracking_the_supervisor_stopped_ends_in_a_landing_once_the_link_is_back():
    # A lost link while tracking: the supervisor hovers and resumes only when told. A
    # headless run is told by no one: once the link is back, the vehicle still flown by
    # the station, it lands it instead of hovering until its phase timeout.
    script = AutoFlight(hover_s=1.0)
    flown_to_hover(script)
    assert script(snapshot(1.0, Phase.HOVER)) is Command.TRACK
    script(snapshot(1.1, Phase.TRACKING))
    lost = Event(2.0, Phase.TRACKING, Phase.HOVER, "vehicle link lost", warning=True)
    silent = Telemetry(connected=False, armed=True, mode=FlightMode.OFFBOARD, heartbeat_age_s=1.6)
    assert script(dataclasses.replace(snapshot(2.0, Phase.HOVER, lost), telemetry=silent)) is None
    back = Telemetry(connected=True, armed=True, mode=FlightMode.OFFBOARD, heartbeat_age_s=0.1)
    assert script(dataclasses.replace(snapshot(2.5, Phase.HOVER, lost), telemetry=back)) is (
        Command.LAND
    )
    assert script.aborted == "vehicle link lost; still flown by the station: landing"
    landed = dataclasses.replace(snapshot(4.0, Phase.LANDED), telemetry=Telemetry(armed=False))
    outcome = script(landed)
    assert outcome is not None and not outcome.completed
    assert (
        outcome.reason
        == "landed after abort: vehicle link lost; still flown by the station: landing"
    )


def test_a_command_refused_in_the_air_lands_first_then_ends_with_the_reason():
    """Tracking refused in the hover (the flight log broken): the run does not end with
    the vehicle in the air; it lands it and ends, not completed, with the refusal."""
    script = AutoFlight(hover_s=1.0)
    flown_to_hover(script)
    assert script(snapshot(1.0, Phase.HOVER)) is Command.TRACK
    refusal = (Command.TRACK, False, "flight log failed: no flight or tracking without it")
    refused = dataclasses.replace(snapshot(1.1, Phase.HOVER), script_reply=refusal)
    assert script(refused) is Command.LAND
    assert script(dataclasses.replace(snapshot(1.2, Phase.HOVER), script_reply=refusal)) is None
    landing = (Command.LAND, True, "landing")
    assert script(dataclasses.replace(snapshot(1.3, Phase.LANDING), script_reply=landing)) is None
    down = dataclasses.replace(snapshot(5.0, Phase.LANDED), script_reply=landing)
    down = dataclasses.replace(down, telemetry=Telemetry(connected=True, armed=False))
    outcome = script(down)
    assert isinstance(outcome, Outcome) and not outcome.completed
    assert outcome.reason == "landed after abort: track refused: " + refusal[2]


def test_a_command_refused_on_the_ground_ends_the_run_at_once():
    script = AutoFlight()
    assert script(snapshot(0.0, Phase.IDLE)) is Command.ARM
    refusal = (Command.ARM, False, "flight log failed: no flight or tracking without it")
    outcome = script(dataclasses.replace(snapshot(0.1, Phase.IDLE), script_reply=refusal))
    assert outcome == Outcome(False, "arm refused: " + refusal[2])
