"""The lockstep pacer: which frames it ticks on and which it answers, against a fake
session; and its control instants, held equal to the SITL's (written apart)."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.flight import pacing
from groundstation.flight.pacing import LockstepPacer
from links.clock import SettableClock
from links.mocap.pose import Pose
from sitl import clock as sitl_clock

Q = np.array([1.0, 0.0, 0.0, 0.0])


class FakeSession:
    """Hands out the given frames in order (100 Hz mocap) and notes what the pacer did."""

    def __init__(self, frames: list[int], unknown_ticks: int = 0) -> None:
        self.poses = [Pose(n * 10_000 * 1e-6, n, np.zeros(3), Q, True) for n in frames]
        self.unknown_ticks = unknown_ticks
        """How many ticks the vehicle is not yet known for (the pacer's ticks do not
        reach this fake: ``ticks_of`` counts them down)."""
        self.fused: list[int] = []
        self.answered: list[int] = []
        self.settled_at: list[int | None] = []
        self.clock: SettableClock | None = None

    def next_pose(self, timeout_s: float) -> Pose | None:
        return self.poses.pop(0) if self.poses else None

    def fuse(self, pose: Pose) -> None:
        self.fused.append(pose.frame)

    @property
    def meets_vehicle(self) -> bool:
        return self.unknown_ticks > 0

    def answer_frame(self, now: float) -> None:
        self.answered.append(round(now * 100))

    def settle_link(self) -> None:
        """Notes the station's time when the pacer settles the link (``clock`` is set by
        the test): it must be the previous frame's, so what came before a frame is
        stamped with the time it was sent in."""
        self.settled_at.append(round(self.clock.now() * 100) if self.clock else None)


def ticks_of(
    frames: list[int], ts: float, every_frame: bool, unknown_ticks: int = 0
) -> tuple[list, FakeSession, int]:
    pacer = LockstepPacer(SettableClock(), ts, every_frame=every_frame)
    session = FakeSession(frames, unknown_ticks)
    ticks = []
    while session.poses:
        tick = pacer.next_tick(session)
        if tick is not None:
            ticks.append((round(tick.now_s * 100), round(tick.late_s * 1e6)))
            session.unknown_ticks = max(0, session.unknown_ticks - 1)
    return ticks, session, pacer.deadline_misses


@pytest.mark.parametrize("every_frame", [True, False])
def test_ticks_at_the_control_frames_and_answers_the_others_only_when_every_frame_waits(
    every_frame,
):
    frames = [*range(0, 100), *range(125, 200)]  # a dropout hides frames 100 to 124
    ticks, session, misses = ticks_of(frames, 0.1, every_frame)
    # every tenth frame, on time; after the gap the first frame back, 0.25 s late
    # for the instant at 1.0 s, with the instants at 1.1 and 1.2 s missed
    expected = [(n, 0) for n in range(0, 100, 10)] + [(125, 250_000)]
    expected += [(n, 0) for n in range(130, 200, 10)]
    assert ticks == expected and misses == 2
    assert session.fused == frames  # every frame, in order
    ticked = {n for n, _ in ticks}
    assert session.answered == ([n for n in frames if n not in ticked] if every_frame else [])


def test_a_rate_that_does_not_divide_the_mocap_rate_ticks_after_each_instant():
    ticks, _, misses = ticks_of(list(range(0, 31)), 1 / 30, every_frame=False)
    assert [n for n, _ in ticks] == [0, 4, 7, 10, 14, 17, 20, 24, 27, 30]
    assert [late for _, late in ticks][:4] == [0, 6667, 3333, 0] and misses == 0


def test_a_station_met_mid_flight_counts_the_instants_from_its_first_frame():
    ticks, _, _ = ticks_of(list(range(1234, 1260)), 0.1, every_frame=False)
    assert [n for n, _ in ticks] == [1234, 1244, 1254]
    ticks, _, _ = ticks_of(list(range(1001, 1020)), 1 / 30, every_frame=False)
    assert [n for n, _ in ticks] == [1001, 1005, 1008, 1011, 1015, 1018]


@pytest.mark.parametrize("rate_hz", [10.0, 1 / 0.3, 30.0, 7.0, 100.0, 250.0, 1 / 0.25])
def test_the_control_instants_are_the_sitls(rate_hz):
    for k in range(0, 20_000, 7):
        assert pacing.control_instant_us(k, rate_hz) == sitl_clock.control_instant_us(k, rate_hz)
    for t_us in [*range(0, 2_000_000, 997), 10**9, 10**9 + 1]:
        n = pacing.instants_through(t_us, rate_hz)
        assert n == sitl_clock.instants_through(t_us, rate_hz)
        # the law: n instants at or before t, the next one after it
        assert pacing.control_instant_us(n - 1, rate_hz) <= t_us
        assert pacing.control_instant_us(n, rate_hz) > t_us


@pytest.mark.parametrize("every_frame", [True, False])
def test_the_link_is_settled_before_the_clock_moves_to_a_period_s_first_frame(every_frame):
    """Before the clock moves on, at the old time; at every frame when every frame waits,
    else at the first frame of each control period (the SITL sends a period's MAVLink
    before its frames): frames 0 (a tick), 1, 6 and 11 of ticks at 0, 5 and 10."""
    clock = SettableClock()
    pacer = LockstepPacer(clock, 0.05, every_frame=every_frame)
    session = FakeSession(list(range(13)))
    session.clock = clock
    ticks = []
    while session.poses:
        if pacer.next_tick(session) is not None:
            ticks.append(round(clock.now() * 100))
    assert ticks == [0, 5, 10]
    assert session.settled_at == ([0, *range(12)] if every_frame else [0, 0, 5, 10])


@pytest.mark.parametrize("every_frame", [True, False])
def test_until_the_vehicle_is_known_every_frame_ticks_then_the_instants_from_the_first(
    every_frame,
):
    # a station attached mid-flight: its first two ticks do not know the vehicle (they
    # answer nothing), so the frames after them tick too; then the instants, counted
    # from its first frame, and the frames between answered only when every frame waits
    ticks, session, misses = ticks_of(list(range(700, 731)), 0.1, every_frame, unknown_ticks=2)
    assert [n for n, _ in ticks] == [700, 701, 710, 720, 730] and misses == 0
    assert all(late == 0 for _, late in ticks)
    ticked = {n for n, _ in ticks}
    expected = [n for n in range(700, 731) if n not in ticked] if every_frame else []
    assert session.answered == expected
