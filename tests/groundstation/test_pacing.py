"""The real-time pacers against a pose stream fed by hand, on a clock that moves only
when the stream's script says: when each tick runs, on which pose, and how late.

:class:`ScriptedStream` stands for a vehicle session: ``next_pose(timeout)`` moves the
station's clock to the next pose's arrival when it comes within the timeout (and hands
the pose over), else to the end of the timeout; ``fuse`` records the pose. So the
schedule is checked exactly, with no wall clock anywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from groundstation.config import load_config
from groundstation.flight import pacing
from groundstation.flight.pacing import (
    LockstepPacer,
    PoseTriggeredPacer,
    RealTimePacer,
    Tick,
)
from groundstation.flight.session import make_pacer
from links.clock import MonotonicClock, SettableClock
from links.mocap.buffer import PoseBuffer
from links.mocap.pose import Pose

TS = 0.005
"""The control period of these tests (200 Hz), s."""
TRANSPORT_S = 0.0003
"""Stamp to arrival of an on-time pose, s (the station's clock starts at the stamps' 0)."""


def pose(frame: int, stamp_s: float) -> Pose:
    return Pose(stamp_s, frame, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), True)


@dataclass
class ScriptedStream:
    """A session whose poses arrive at scripted station times (see the module docstring)."""

    clock: SettableClock
    arrivals: list[tuple[float, Pose]]
    fused: list[Pose] = field(default_factory=list)
    last_frame: int = -1

    def next_pose(self, timeout_s: float) -> Pose | None:
        now = self.clock.now()
        pending = [(t, p) for t, p in self.arrivals if p.frame > self.last_frame]
        if pending and pending[0][0] <= now + timeout_s:
            # like PoseBuffer.wait_next: the newest pose that has arrived by then
            arrived = max(pending[0][0], now)
            newest = [p for t, p in pending if t <= arrived][-1]
            self.clock.set(arrived)
            return newest
        self.clock.set(now + timeout_s)
        return None

    def fuse(self, p: Pose) -> None:
        self.last_frame = max(self.last_frame, p.frame)
        self.fused.append(p)


def run(pacer, stream: ScriptedStream, until_s: float) -> list[tuple[Tick, int]]:
    """Every tick up to station time ``until_s``, with the newest frame fused before it."""
    ticks = []
    while stream.clock.now() < until_s:
        tick = pacer.next_tick(stream)
        if tick is not None:
            ticks.append((tick, stream.last_frame))
    return ticks


def on_time(frames: range, period_s: float, transport_s: float = TRANSPORT_S):
    return [(k * period_s + transport_s, pose(k, k * period_s)) for k in frames]


def start(arrivals) -> tuple[PoseTriggeredPacer, ScriptedStream]:
    clock = SettableClock()
    return PoseTriggeredPacer(clock, TS), ScriptedStream(clock, arrivals)


def test_each_tick_runs_when_the_pose_that_completes_its_period_arrives():
    pacer, stream = start(on_time(range(200), TS))
    ticks = run(pacer, stream, 199 * TS)  # the last tick: pose 199's, at 199 TS + 0.3 ms
    # the first tick runs on the first pose, then one on every pose, at its arrival
    assert [frame for _, frame in ticks] == list(range(200))
    for k, (tick, _) in enumerate(ticks):
        assert tick.now_s == pytest.approx(k * TS + TRANSPORT_S, abs=1e-12)
        assert tick.late_s == pytest.approx(0.0, abs=1e-12)  # every pose came on its best path
    assert (pacer.pose_ticks, pacer.watchdog_ticks, pacer.deadline_misses) == (200, 0, 0)


def test_with_the_mocap_at_twice_the_rate_the_pose_at_the_instant_ticks_the_one_between_not():
    pacer, stream = start(on_time(range(400), TS / 2))
    ticks = run(pacer, stream, 199 * TS)
    assert [frame for _, frame in ticks] == list(range(0, 399, 2))
    assert [p.frame for p in stream.fused] == list(range(399))  # the others are fused too
    assert pacer.watchdog_ticks == 0


def test_late_is_measured_against_the_instant_the_pose_could_arrive_at_the_earliest():
    arrivals = on_time(range(100), TS)
    arrivals[50] = (50 * TS + TRANSPORT_S + 0.001, arrivals[50][1])  # 1 ms late on the way
    pacer, stream = start(arrivals)
    ticks = dict((frame, tick) for tick, frame in run(pacer, stream, 99 * TS))
    assert ticks[50].late_s == pytest.approx(0.001, abs=1e-12)
    assert ticks[50].now_s == pytest.approx(50 * TS + TRANSPORT_S + 0.001, abs=1e-12)
    assert ticks[51].late_s == pytest.approx(0.0, abs=1e-12)
    assert pacer.watchdog_ticks == 0


def test_a_pose_after_the_watchdog_is_fused_but_does_not_tick_its_period_again():
    arrivals = on_time(range(100), TS)
    late_by = 0.7 * TS  # past the watchdog's 0.5 TS, before the next instant
    arrivals[40] = (40 * TS + TRANSPORT_S + late_by, arrivals[40][1])
    pacer, stream = start(arrivals)
    ticks = run(pacer, stream, 99 * TS)
    times = np.array([tick.now_s for tick, _ in ticks])
    watchdog = 40 * TS + TRANSPORT_S + 0.5 * TS  # on the station's clock: instant + margin
    by_time = {math.floor(t / TS): (tick, f) for (tick, f), t in zip(ticks, times, strict=True)}
    tick40, frame_before = by_time[40]
    assert tick40.now_s == pytest.approx(watchdog, abs=1e-12)
    assert frame_before == 39  # it ran on the pose before
    assert tick40.late_s == pytest.approx(0.5 * TS, abs=1e-12)
    assert 40 in [p.frame for p in stream.fused]
    # one tick per period: no two ticks closer than the watchdog's margin
    assert len(ticks) == 100 and np.min(np.diff(times)) >= 0.5 * TS - 1e-12
    assert ticks[41][1] == 41 and ticks[41][0].now_s == pytest.approx(41 * TS + TRANSPORT_S)
    assert (pacer.pose_ticks, pacer.watchdog_ticks, pacer.deadline_misses) == (99, 1, 0)


def test_when_the_poses_stop_the_watchdog_ticks_every_period_and_the_pose_age_grows():
    arrivals = on_time(range(20), TS) + on_time(range(420, 440), TS)  # 2 s without mocap
    pacer, stream = start(arrivals)
    ticks = run(pacer, stream, 439 * TS)
    gap = [tick for tick, frame in ticks if frame == 19][1:]  # the ticks on frame 19's pose
    assert len(gap) == 400  # one per period, though no pose came
    times = np.array([t.now_s for t in gap])
    np.testing.assert_allclose(np.diff(times), TS, atol=1e-9)
    np.testing.assert_allclose(times - np.arange(20, 420) * TS, TRANSPORT_S + 0.5 * TS, atol=1e-9)
    pose_age = times - 19 * TS
    assert pose_age[-1] > 1.9  # what the supervisor's mocap timeout reads (next test)
    # the stream comes back: the tick is on its pose again
    assert [f for _, f in ticks[-19:]] == list(range(421, 440))
    assert pacer.deadline_misses == 0 and pacer.watchdog_ticks == 400


def test_the_mocap_failsafe_fires_on_the_watchdog_ticks_of_a_dropout():
    from groundstation.flight.safety import SafetyConfig
    from groundstation.flight.supervisor import Observations, Phase, Supervisor
    from links.modes import FlightMode

    arrivals = on_time(range(20), TS) + on_time(range(1000, 1001), TS)
    pacer, stream = start(arrivals)
    supervisor = Supervisor(SafetyConfig(), phase=Phase.HOVER, armed_seen=True, offboard_seen=True)
    timeout = SafetyConfig().pose_timeout_s
    decisions = []
    for tick, _ in run(pacer, stream, 999 * TS):
        obs = Observations(
            link_age_s=0.0,
            armed=True,
            mode=FlightMode.OFFBOARD,
            pose_age_s=tick.now_s - stream.fused[-1].t_s,
            pose_valid=True,
            position_m=(0.0, 0.0, 0.5),
        )
        decisions.append((tick.now_s, supervisor.update(tick.now_s, obs)))
    lost = [(t, e) for t, d in decisions for e in d.events if e.reason.startswith("mocap lost")]
    assert lost, "the supervisor never saw the mocap lost"
    t_lost, event = lost[0]
    assert event.phase_from is Phase.HOVER and event.phase_to is not Phase.HOVER
    # on the first watchdog tick past the pose timeout: within a period of it
    assert 19 * TS + timeout < t_lost <= 19 * TS + timeout + TS


def test_before_the_first_pose_the_watchdog_ticks_every_period():
    pacer, stream = start(on_time(range(100, 140), TS))  # the first pose at 0.5 s
    ticks = run(pacer, stream, 139 * TS)
    before = [tick.now_s for tick, frame in ticks if frame < 0]
    np.testing.assert_allclose(before, 0.5 * TS + TS * np.arange(len(before)), atol=1e-9)
    assert len(before) == 100  # 0.0025 .. 0.4975 s
    after = [frame for _, frame in ticks if frame >= 0]
    assert after == list(range(100, 140))


def test_a_stalled_loop_counts_its_missed_periods_and_does_not_catch_up_in_a_burst():
    pacer, stream = start(on_time(range(100), TS))
    ticks = run(pacer, stream, 20 * TS)
    stream.clock.set(stream.clock.now() + 3.2 * TS)  # the loop held up for 16 ms
    ticks += run(pacer, stream, 60 * TS)
    times = np.array([t.now_s for t, _ in ticks])
    assert np.min(np.diff(times)) > 0.5 * TS - 1e-12
    assert pacer.deadline_misses == 2  # the watchdog deadlines passed by two whole periods
    assert ticks[-1][1] == 60  # back on its poses


def test_stamps_that_jump_back_cannot_silence_the_loop():
    arrivals = on_time(range(50), TS)
    # the source's clock restarts at 0 (new frame numbers, old stamps): once the old
    # offsets leave the source-time window, the instants map 0.25 s into the future
    arrivals += [(t + 50 * TS, pose(p.frame + 50, p.t_s)) for t, p in on_time(range(700), TS)]
    pacer, stream = start(arrivals)
    ticks = run(pacer, stream, 749 * TS)
    times = np.array([t.now_s for t, _ in ticks])
    assert np.max(np.diff(times)) <= TS + 0.5 * TS + 1e-9
    assert len(ticks) >= 740


def test_the_watchdog_margin_must_lie_inside_the_period():
    with pytest.raises(ValueError, match="watchdog_fraction = 1.0"):
        PoseTriggeredPacer(SettableClock(), TS, 1.0)
    with pytest.raises(ValueError, match="watchdog_fraction = 0.0"):
        PoseTriggeredPacer(SettableClock(), TS, 0.0)


def test_the_deadline_pacer_ticks_on_its_deadlines_and_a_pose_waits_for_the_next():
    clock = SettableClock()
    stream = ScriptedStream(clock, on_time(range(100), TS, transport_s=0.0004))
    pacer = RealTimePacer(clock, TS)
    ticks = run(pacer, stream, 50 * TS)
    np.testing.assert_allclose([t.now_s for t, _ in ticks], TS * np.arange(len(ticks)))
    # the tick at k TS runs on pose k - 1, which arrived 4.6 ms before
    assert [f for _, f in ticks[1:]] == list(range(len(ticks) - 1))


def test_the_configuration_chooses_the_pacer():
    config = load_config(None)
    assert isinstance(make_pacer(config, MonotonicClock(), TS, False), PoseTriggeredPacer)
    off = config.replace("mocap", tick_on_pose=False)
    assert isinstance(make_pacer(off, MonotonicClock(), TS, False), RealTimePacer)
    assert isinstance(make_pacer(config, SettableClock(), TS, True), LockstepPacer)
    watchdog = make_pacer(config.replace("mocap", tick_watchdog=0.25), MonotonicClock(), TS, False)
    assert watchdog.margin_s == pytest.approx(0.25 * TS)


def test_the_buffer_stamps_each_pose_with_its_hand_over():
    import time

    buffer = PoseBuffer(SettableClock())
    before = time.perf_counter()
    buffer.publish(pose(1, 0.0))
    after = time.perf_counter()
    got = buffer.wait_next(0, 0.0)
    assert got is not None and before <= got.received_s <= after
    assert math.isnan(pose(2, 0.0).received_s)  # a source that does not say


def test_a_deadline_tick_skips_the_missed_deadlines_and_counts_them():
    tick, next_s, missed = pacing.deadline_tick(1.0, 1.0, 0.1)  # on time
    assert (tick.now_s, tick.late_s, missed) == (1.0, 0.0, 0) and next_s == pytest.approx(1.1)
    tick, next_s, missed = pacing.deadline_tick(1.0, 1.25, 0.1)  # 1.1 and 1.2 missed
    assert tick.late_s == pytest.approx(0.25) and missed == 2 and next_s == pytest.approx(1.3)


def test_the_stall_watch_counts_wall_clock_from_the_first_wait_and_each_frame(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(pacing.time, "monotonic", lambda: now[0])
    watch = pacing.FrameStallWatch()
    watch.waiting()
    now[0] += pacing.LOCKSTEP_STALL_S
    watch.check()  # at the bound: not yet
    watch.frame()
    now[0] += pacing.LOCKSTEP_STALL_S  # a frame reset the count
    watch.waiting()  # later waits do not restart it
    watch.check()
    now[0] += 0.01
    with pytest.raises(pacing.LoopStalled, match="the SITL stalled or died"):
        watch.check()
