"""The loop: it ticks on the pacer's ticks, hands the script's commands on, ends on an
Outcome or a stop; the set-up's objects are frozen out of the collector while it runs;
the segments known from the start are built before it."""

from __future__ import annotations

import gc
import weakref
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import pytest

from groundstation.config import StationConfig
from groundstation.flight.pacing import LoopStalled, RealTimePacer, Tick
from groundstation.flight.runtime import Runtime, setup_frozen
from groundstation.flight.segment_plan import SegmentPlan
from groundstation.flight.segments import Segment, SegmentError
from groundstation.flight.snapshot import Outcome
from groundstation.flight.supervisor import Command, Phase
from groundstation.flight.vehicle_session import VehicleSession
from links.clock import MonotonicClock


@dataclass
class FakePacer:
    """A tick on every other call; raises LoopStalled after ``stall_after`` calls."""

    stall_after: int = 1000
    calls: int = 0

    def next_tick(self, session: object) -> Tick | None:
        self.calls += 1
        if self.calls > self.stall_after:
            raise LoopStalled("no frame")
        return Tick(0.01 * self.calls, 0.0) if self.calls % 2 == 0 else None


@dataclass
class FakeSession:
    pacer: FakePacer = field(default_factory=FakePacer)
    stop_reason: str | None = None
    ticks: list[float] = field(default_factory=list)
    submitted: list[Command] = field(default_factory=list)

    def tick(self, now: float, late: float) -> float:
        self.ticks.append(now)
        return now

    def submit_script(self, command: Command) -> None:
        self.submitted.append(command)


@pytest.fixture(autouse=True)
def _unfrozen() -> None:
    gc.unfreeze()


def test_the_loop_ticks_hands_on_commands_and_freezes_the_setup_meanwhile() -> None:
    session = FakeSession()
    frozen_during: list[int] = []

    def script(now: float) -> Command | Outcome | None:
        frozen_during.append(gc.get_freeze_count())
        if len(session.ticks) == 2:
            return Command.ARM
        return Outcome(True, "done") if len(session.ticks) == 3 else None

    assert Runtime(session).run(script) == Outcome(True, "done")  # type: ignore[arg-type]
    assert session.ticks == [0.02, 0.04, 0.06] and session.submitted == [Command.ARM]
    assert len(frozen_during) == 3 and min(frozen_during) > 0
    assert gc.get_freeze_count() == 0  # given back to the collector


def test_a_stall_or_a_stop_ends_the_run_and_unfreezes() -> None:
    stalled = FakeSession(FakePacer(stall_after=3))
    assert Runtime(stalled).run(lambda _: None) == Outcome(False, "no frame")  # type: ignore[arg-type]
    assert gc.get_freeze_count() == 0
    stopped = FakeSession()

    def stop(_: float) -> None:
        stopped.stop_reason = "fatal"

    assert Runtime(stopped).run(stop) == Outcome(False, "fatal")  # type: ignore[arg-type]
    assert gc.get_freeze_count() == 0


def test_garbage_made_before_is_collected_not_frozen() -> None:
    class Cycle:
        pass

    a = Cycle()
    a.me = a  # type: ignore[attr-defined]
    alive = weakref.ref(a)
    del a
    gc.disable()  # only setup_frozen may collect it
    try:
        assert alive() is not None
        with setup_frozen():
            assert alive() is None  # collected, not frozen
            assert gc.get_freeze_count() > 0
    finally:
        gc.enable()
    assert gc.get_freeze_count() == 0


class CountingFactory:
    """A segment factory that keeps the segments it builds."""

    limits = object()
    sample_time_s = 0.02
    tracking_lead_s = 0.5

    def __init__(self) -> None:
        self.built: list[Segment] = []

    def start_point(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 1.0)

    def _build(self, name: str, start_s: float) -> Segment:
        segment = Segment(name, controller=object(), reference=object(), start_s=start_s)  # type: ignore[arg-type]
        self.built.append(segment)
        return segment

    def tracking(self, start_s: float) -> Segment:
        return self._build("tracking", start_s)

    def hover(self, position: object, start_s: float) -> Segment:
        return self._build("hover", start_s)

    def takeoff(self, start: object, start_s: float) -> Segment:
        return self._build("takeoff", start_s)

    def landing(self, position: object, start_s: float) -> Segment:
        return self._build("landing", start_s)


def session_of(factory: CountingFactory) -> VehicleSession:
    """A session on ``factory`` with nothing else it would use before a tick."""
    link = SimpleNamespace(
        arm=None, start_offboard=None, land=None, disarm=None, kill=None
    )  # what the action runner binds
    return VehicleSession(
        StationConfig(),
        link,  # type: ignore[arg-type]
        mocap=None,  # type: ignore[arg-type]
        pacer=RealTimePacer(MonotonicClock(), 0.02),
        factory=factory,  # type: ignore[arg-type]
        estimator=None,  # type: ignore[arg-type]
    )


def test_the_segments_known_from_the_start_are_built_before_the_loop_and_later_ones_fresh() -> None:
    factory = CountingFactory()
    session = session_of(factory)
    ahead = list(factory.built)  # at construction, before any tick
    assert [s.name for s in ahead] == ["tracking", "hover"]
    first = session.plan.take("tracking", 10.0, factory.tracking)
    assert first is ahead[0] and first.start_s == 10.0 and len(factory.built) == 2
    second = session.plan.take("tracking", 20.0, factory.tracking)
    assert second is factory.built[2] and second.start_s == 20.0  # a fresh controller
    assert second.controller is not first.controller
    hover = session.plan.take("hover", 5.0, lambda t: factory.hover(None, t))
    assert hover is ahead[1] and hover.start_s == 5.0 and len(factory.built) == 3


def test_each_phase_flies_its_segment_the_ones_built_ahead_first() -> None:
    """Take-off (once the vehicle accepts offboard), the hover after it and the first
    tracking are the segments of a flight; a later hover is built where the vehicle is;
    nothing flies on the ground or while the vehicle flies itself."""
    factory = CountingFactory()
    plan = SegmentPlan(factory)  # type: ignore[arg-type]
    tracking, hover = factory.built
    here = np.array([0.1, 0.2, 0.9])
    plan.enter(Phase.TAKEOFF, 1.0, here, vehicle_in_control=False)
    assert plan.segment is None  # until the vehicle accepts offboard
    plan.take_off(here, 1.2)
    assert plan.segment is factory.built[2] and plan.segment.name == "takeoff"
    plan.enter(Phase.HOVER, 3.0, here, vehicle_in_control=False)
    assert plan.segment is hover and hover.start_s == 3.0
    plan.enter(Phase.TRACKING, 5.0, here, vehicle_in_control=False)
    assert plan.segment is tracking and tracking.start_s == 5.0 + factory.tracking_lead_s
    assert plan.built_ahead == frozenset()
    plan.enter(Phase.HOVER, 9.0, here, vehicle_in_control=False)  # after tracking: fresh
    assert plan.segment is factory.built[3] and plan.segment.start_s == 9.0
    plan.enter(Phase.LANDING, 11.0, here, vehicle_in_control=False)
    assert plan.segment.name == "landing"
    plan.enter(Phase.LANDED, 13.0, here, vehicle_in_control=False)
    assert plan.segment is None
    plan.enter(Phase.HOVER, 14.0, here, vehicle_in_control=True)
    assert plan.segment is None and len(factory.built) == 5


class SetlessFactory(CountingFactory):
    """A factory that cannot build tracking (FB-MPC without its constraint set), as a
    station that only lands a vehicle it met is given."""

    def tracking(self, start_s: float) -> Segment:
        raise SegmentError("tracking segment: FB-MPC needs a constraint set (input_set is None)")


def test_a_factory_that_cannot_build_tracking_fails_only_when_tracking_starts() -> None:
    factory = SetlessFactory()
    session = session_of(factory)
    assert session.plan.built_ahead == {"hover"}
    with pytest.raises(SegmentError, match="needs a constraint set"):
        session.plan.take("tracking", 1.0, factory.tracking)


def test_a_flight_log_that_ended_early_is_one_warning_and_the_supervisor_sees_it() -> None:
    session = session_of(CountingFactory())
    session.recorder = SimpleNamespace(failure=None, event=lambda *a, **k: None)
    no_events = SimpleNamespace(events=())
    session._log_events(no_events)  # type: ignore[arg-type]
    assert session._events == []
    session.recorder.failure = "writing ticks.csv failed: No space left on device"
    for _ in range(3):
        session._log_events(no_events)  # type: ignore[arg-type]
    [warning] = session._events
    assert warning.warning and warning.reason == f"flight log: {session.recorder.failure}"


def test_a_link_log_that_ended_early_is_one_warning_for_the_operator() -> None:
    session = session_of(CountingFactory())
    session.link.tlog_failure = "writer f.tlog: No space left on device; the .tlog ends there"
    no_events = SimpleNamespace(events=())
    for _ in range(3):  # ticks after the failure: said once
        session._log_events(no_events)  # type: ignore[arg-type]
    [warning] = [e for e in session._events if e.reason.startswith("link log: ")]
    assert warning.warning and warning.phase_from is warning.phase_to is session.supervisor.phase
    assert "No space left on device" in warning.reason
