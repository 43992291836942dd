"""The fleet supervisor and its geometry, table-tested with a fake clock and fake views."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.interface import ControlResult, FallbackKind, SolveStatus
from groundstation.config.schema import FleetConfig
from groundstation.fleet.scripts import FleetScript, TrackGate
from groundstation.fleet.separation import closest_pair, plan_distance_m, planned_positions
from groundstation.fleet.supervisor import FleetSupervisor, VehicleView
from groundstation.flight.supervisor import Command, Phase

TS = 0.1


def _result(plan: np.ndarray, space: str = "v") -> ControlResult:
    return ControlResult(
        v=plan[0],
        u=np.array([9.81, 0.0, 0.0]),
        status=SolveStatus.SOLVED,
        iterations=1,
        solve_time_s=0.0,
        step_time_s=0.0,
        fallback=False,
        fallback_kind=FallbackKind.NONE,
        reason="",
        plan=plan,
        plan_space=space,
    )


def test_a_plan_integrates_as_the_double_integrator_it_is():
    # constant acceleration a from p0, w0: p(t) = p0 + w0 t + a t^2 / 2, exactly
    a, p0, w0 = np.array([0.5, -1.0, 0.2]), np.array([1.0, 2.0, 0.5]), np.array([0.3, 0.0, -0.1])
    plan = planned_positions(p0, w0, _result(np.tile(a, (20, 1))), TS)
    t = TS * np.arange(21)[:, None]
    np.testing.assert_allclose(plan, p0 + w0 * t + 0.5 * a * t**2, atol=1e-12)
    assert planned_positions(p0, w0, _result(np.zeros((5, 3)), "u"), TS) is None
    assert planned_positions(p0, w0, None, TS) is None


def test_distances_between_plans_and_positions():
    a = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    b = np.array([[0.0, 3, 0], [1.0, 0.4, 0]])
    assert plan_distance_m(a, b) == pytest.approx(0.4)  # at the same instant only
    assert plan_distance_m(a, b[:0]) == math.inf
    d, pair = closest_pair({"x": a[0], "y": a[2], "z": a[1] + [0, 0.3, 0]})
    assert pair == ("x", "z") and d == pytest.approx(math.hypot(1.0, 0.3))
    assert closest_pair({"x": a[0]}) == (math.inf, None)


def _view(name, phase=Phase.TRACKING, at=(0.0, 0.0, 1.0), plan=None, failsafe=None):
    position = np.asarray(at, dtype=float)
    if plan is None:
        plan = np.tile(position, (21, 1))
    return VehicleView(name, phase, position, plan, failsafe)


def _moving(start, velocity, n=21):
    return np.asarray(start) + TS * np.arange(n)[:, None] * np.asarray(velocity)


def test_the_e_stop_kills_every_vehicle_once_whatever_else_happens():
    sup = FleetSupervisor(FleetConfig(), ("a", "b", "c"))
    views = [_view("a"), _view("b", at=(0.1, 0, 1)), _view("c", Phase.IDLE)]
    sup.estop("operator")
    assert sup.estop_pending(3)
    d = sup.update(1.0, views)
    assert d.commands == {n: Command.KILL for n in "abc"}
    assert [(e.kind, e.vehicles) for e in d.events] == [("estop", ("a", "b", "c"))]
    assert not sup.estop_pending(3)
    again = sup.update(1.1, views)
    assert again.commands == {} and again.events == ()
    assert again.overridden == {"a", "b", "c"}


@pytest.mark.parametrize(
    ("policy", "expected"), [("hold", {"b": Command.STOP}), ("land", {"b": Command.LAND})]
)
def test_a_failsafe_lands_that_vehicle_and_holds_or_lands_the_others(policy, expected):
    sup = FleetSupervisor(FleetConfig(on_failsafe=policy), ("a", "b"))
    far = (3.0, 0.0, 1.0)
    d = sup.update(0.0, [_view("a", Phase.LANDING, failsafe="mocap lost"), _view("b", at=far)])
    assert d.commands == expected  # nothing to a: its own supervisor lands it
    assert "b" in d.overridden and "a" not in d.overridden
    if policy == "hold":  # b hovers until a is down, then lands
        held = sup.update(
            1.0, [_view("a", Phase.LANDING, failsafe="x"), _view("b", Phase.HOVER, far)]
        )
        assert held.commands == {}
        down = sup.update(
            2.0, [_view("a", Phase.LANDED, failsafe="x"), _view("b", Phase.HOVER, far)]
        )
        assert down.commands == {"b": Command.LAND}
        assert "down" in down.events[0].reason


def test_estimates_closer_than_the_minimum_hold_both_then_land_them():
    cfg = FleetConfig(min_separation_m=0.5, hold_then_land_s=2.0, separation="positions")
    sup = FleetSupervisor(cfg, ("a", "b", "c"))
    views = [_view("a"), _view("b", at=(0.3, 0, 1)), _view("c", at=(5.0, 0, 1))]
    d = sup.update(10.0, views)
    assert d.commands == {"a": Command.STOP, "b": Command.STOP}
    assert d.events[0].kind == "separation" and d.events[0].distance_m == pytest.approx(0.3)
    assert d.min_distance_m == pytest.approx(0.3)
    hovering = [_view("a", Phase.HOVER), _view("b", Phase.HOVER, (0.3, 0, 1)), views[2]]
    assert sup.update(11.9, hovering).commands == {}
    assert sup.update(12.0, hovering).commands == {"a": Command.LAND, "b": Command.LAND}


def test_separation_off_watches_nothing():
    sup = FleetSupervisor(FleetConfig(separation="off"), ("a", "b"))
    d = sup.update(0.0, [_view("a"), _view("b", at=(0.05, 0, 1))])
    assert d.commands == {} and d.paused == frozenset() and d.events == ()
    assert d.min_distance_m == pytest.approx(0.05)  # still measured


def test_a_lower_priority_plan_in_conflict_pauses_its_reference_until_clear():
    cfg = FleetConfig(min_separation_m=0.5, hold_then_land_s=3.0)
    sup = FleetSupervisor(cfg, ("a", "b"))
    # b's plan crosses a's path 1 s ahead; their estimates are 2 m apart
    a = _view("a", at=(0, 0, 1), plan=_moving((0, 0, 1), (1.0, 0, 0)))
    b = _view("b", at=(1, -1, 1), plan=_moving((1, -1, 1), (0, 1.0, 0)))
    d = sup.update(0.0, [a, b])
    assert d.paused == {"b"} and d.commands == {}
    assert [(e.kind, e.vehicles) for e in d.events] == [("pause", ("b", "a"))]
    # a higher-priority vehicle never waits for a lower one: swapped, a pauses
    swapped = FleetSupervisor(cfg, ("b", "a")).update(0.0, [b, a])
    assert swapped.paused == {"a"}
    # b's plan clear (it waited, a passed): it resumes
    b_clear = _view("b", at=(1, -1, 1), plan=np.tile([1.0, -1.0, 1.0], (21, 1)))
    a_past = _view("a", at=(2, 0, 1), plan=_moving((2, 0, 1), (1.0, 0, 0)))
    d = sup.update(0.5, [a_past, b_clear])
    assert d.paused == frozenset() and [e.kind for e in d.events] == ["resume"]


def test_a_conflict_that_does_not_clear_lands_the_paused_vehicle():
    cfg = FleetConfig(min_separation_m=0.5, hold_then_land_s=3.0)
    sup = FleetSupervisor(cfg, ("a", "b"))
    a = _view("a", Phase.HOVER, at=(1, 0, 1))  # a hovers where b must pass
    b = _view("b", at=(1, -1, 1), plan=_moving((1, -1, 1), (0, 1.0, 0)))
    for t in np.arange(0.0, 3.05, 0.1):
        d = sup.update(float(t), [a, b])
        assert d.paused == {"b"} and d.commands == {}, t
    d = sup.update(3.1, [a, b])
    assert d.commands == {"b": Command.LAND} and "b" not in d.paused
    assert "b" in d.overridden and d.events[-1].kind == "land"


def test_only_tracking_vehicles_pause_and_a_plan_only_counts_airborne():
    sup = FleetSupervisor(FleetConfig(), ("a", "b"))
    a = _view("a", Phase.IDLE, at=(1, 0, 0))
    b = _view("b", at=(1, -1, 1), plan=_moving((1, -1, 1), (0, 1.0, 0)))
    assert sup.update(0.0, [a, b]).paused == frozenset()
    hovering = _view("b", Phase.HOVER, at=(1, -1, 1), plan=_moving((1, -1, 1), (0, 1.0, 0)))
    airborne_a = _view("a", Phase.HOVER, at=(1, 0, 1))
    assert sup.update(0.1, [airborne_a, hovering]).paused == frozenset()


class _Script:
    """A flight script that wants to track from its second call on."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, snap):
        self.calls += 1
        return Command.TRACK if self.calls == 2 else None

    def abort(self, reason: str) -> None:
        pass


class _Snap:
    def __init__(self, t: float, phase: Phase = Phase.HOVER) -> None:
        self.t_s, self.phase = t, phase


def test_the_track_gate_starts_every_member_in_the_same_tick():
    gate = TrackGate({"a", "b", "c"})
    scripts = {
        n: FleetScript(n, _Script(), delay, gate)
        for n, delay in zip("abc", (0, 0.2, 0.4), strict=True)
    }
    sent: dict[str, list[float]] = {n: [] for n in "abc"}
    for t in np.round(np.arange(0.0, 1.5, 0.1), 6):
        for name, script in scripts.items():
            if script(_Snap(float(t))) is Command.TRACK:
                sent[name].append(float(t))
    assert sent["a"] == sent["b"] == sent["c"] and len(sent["a"]) == 1, sent
    # c asked last, at t = 0.5: all go on the next tick
    assert sent["a"] == [0.6]


def test_a_withdrawn_member_is_not_waited_for():
    gate = TrackGate({"a", "b"})
    a = FleetScript("a", _Script(), 0.0, gate)
    assert a(_Snap(0.0)) is None and a(_Snap(0.1)) is None  # asked, waits for b
    gate.withdraw("b")
    assert a(_Snap(0.2)) is None and a(_Snap(0.3)) is Command.TRACK
    leaving = FleetScript("x", _Script(), 0.0, TrackGate({"x", "y"}))
    leaving(_Snap(0.0))
    leaving(_Snap(0.1))
    assert leaving(_Snap(0.2, Phase.LANDING)) is None  # a failsafe: no track after all
    assert "x" in leaving.gate._withdrawn
