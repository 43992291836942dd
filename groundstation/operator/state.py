"""The protocol's messages of the runtime's values: a tick's snapshot, an event, a sample.

The server's side of :mod:`groundstation.operator.protocol`: the runtime's
:class:`~groundstation.flight.snapshot.Snapshot` (numpy arrays, NaN where unknown) turned
into the typed parts of a :class:`~groundstation.operator.protocol.StateSnapshot`
(tuples, ``None`` where unknown).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from groundstation.flight.snapshot import Snapshot
from groundstation.flight.supervisor import Command, Event
from groundstation.operator.protocol import (
    Battery,
    CommandOutcome,
    ControllerState,
    EstimateState,
    EventRecord,
    LinkState,
    MocapState,
    Sample,
    Samples,
    StateSnapshot,
    StatusText,
    TimingState,
    Vector3,
)
from links.mocap.pose import PoseSourceCounts
from links.vehicle import Telemetry

STATUS_TEXTS = 5
"""The vehicle's latest STATUSTEXTs sent in each snapshot."""


def finite_or_none(x: float | None) -> float | None:
    """``x`` as a float, or ``None`` when missing or not finite (JSON has no NaN)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def vector3(values: Iterable[float] | None) -> Vector3 | None:
    """Three components as floats, each ``None`` where not finite."""
    if values is None:
        return None
    x, y, z = (finite_or_none(v) for v in values)
    return (x, y, z)


def event_record(e: Event) -> EventRecord:
    """One supervisor event as sent."""
    return EventRecord(e.time_s, e.phase_from, e.phase_to, e.reason, e.warning)


def link_state(tel: Telemetry) -> LinkState:
    """What the vehicle link knows, as sent."""
    c = tel.counters
    battery = None
    if tel.battery is not None:
        battery = Battery(
            finite_or_none(tel.battery.voltage_v), finite_or_none(tel.battery.remaining)
        )
    return LinkState(
        connected=bool(tel.connected),
        heartbeat_age_s=finite_or_none(tel.heartbeat_age_s),
        mode=tel.mode,
        armed=bool(tel.armed),
        landed_state=tel.landed_state,
        battery=battery,
        messages_received=c.messages_received,
        bad_frames=c.bad_frames,
        setpoints_sent=c.setpoints_sent,
        setpoints_refused=c.setpoints_refused,
        commands_sent=c.commands_sent,
        status_texts=tuple(StatusText(s, t) for s, t in tel.status_texts[-STATUS_TEXTS:]),
    )


def estimate_state(snap: Snapshot) -> EstimateState | None:
    """The estimate as sent (``None`` before the estimator has one)."""
    est = snap.estimate
    if est is None:
        return None
    position, velocity = vector3(est.position), vector3(est.velocity)
    assert position is not None and velocity is not None
    return EstimateState(position, velocity, finite_or_none(est.yaw_rad))


def controller_state(snap: Snapshot, name: str, input_set: str, rate_hz: float) -> ControllerState:
    """The controller's static facts and its last step."""
    res = snap.last_result
    return ControllerState(
        name=name,
        input_set=input_set,
        rate_hz=rate_hz,
        fallbacks=snap.fallbacks,
        last_status=None if res is None else res.status.value,
        u=None if res is None else vector3(res.u),
    )


def timing_state(snap: Snapshot) -> TimingState:
    """How the loop keeps up (percentiles ``None`` before there are samples)."""
    return TimingState(
        solve_time_median_s=finite_or_none(snap.solve_time_median_s),
        solve_time_p99_s=finite_or_none(snap.solve_time_p99_s),
        step_time_p99_s=finite_or_none(snap.step_time_p99_s),
        tick_late_p99_s=finite_or_none(snap.tick_late_p99_s),
        deadline_misses=snap.deadline_misses,
    )


def mocap_state(
    snap: Snapshot, frames: int, dropped: int, invalid: int, rate_hz: float | None
) -> MocapState:
    """The pose feed: the loop's view (age, rejections) and the source's counters."""
    return MocapState(
        pose_age_s=finite_or_none(snap.pose_age_s),
        poses_rejected=snap.poses_rejected,
        frames=frames,
        dropped=dropped,
        invalid=invalid,
        rate_hz=finite_or_none(rate_hz),
    )


def command_outcome(reply: tuple[Command, bool, str] | None) -> CommandOutcome | None:
    """The runtime's ``(command, accepted, reason)`` as sent."""
    return None if reply is None else CommandOutcome(reply[0], bool(reply[1]), str(reply[2]))


def sample_of(snap: Snapshot) -> Sample:
    """One plot sample ``(t, position, reference, u)`` of a tick (``None`` parts missing)."""
    est = snap.estimate
    res = snap.last_result
    return (
        float(snap.t_s),
        None if est is None else vector3(est.position),
        vector3(snap.reference_position),
        None if res is None else vector3(res.u),
    )


def samples_of(first_seq: int, samples: list[Sample]) -> Samples:
    """Samples as the columns of :class:`~groundstation.operator.protocol.Samples`."""
    return Samples(
        first_seq=first_seq,
        t_s=tuple(s[0] for s in samples),
        position_m=tuple(s[1] for s in samples),
        reference_m=tuple(s[2] for s in samples),
        u=tuple(s[3] for s in samples),
    )


def state_snapshot(
    snap: Snapshot,
    seq: int,
    controller: tuple[str, str, float],
    stats: PoseSourceCounts,
    mocap_rate_hz: float | None,
) -> StateSnapshot:
    """The state of a tick as sent, before the parts that differ per client.

    ``controller`` is ``(name, input set, rate_hz)``; ``stats`` the pose source's
    counters and ``mocap_rate_hz`` its frame rate, both read off the control loop.
    """
    return StateSnapshot(
        seq=seq,
        t_s=float(snap.t_s),
        phase=snap.phase,
        segment=snap.segment,
        segment_time_s=finite_or_none(snap.segment_time_s),
        segment_finished=bool(snap.segment_finished),
        vehicle_in_control=bool(snap.vehicle_in_control),
        ticks=snap.ticks,
        link=link_state(snap.telemetry),
        mocap=mocap_state(snap, stats.frames, stats.dropped, stats.invalid, mocap_rate_hz),
        estimate=estimate_state(snap),
        reference_m=vector3(snap.reference_position),
        error_m=finite_or_none(snap.error_m),
        controller=controller_state(snap, *controller),
        timing=timing_state(snap),
        last_reply=command_outcome(snap.last_reply),
        script_reply=command_outcome(snap.script_reply),
    )


class FrameRate:
    """Frames per second of wall time between two reads of a frame counter."""

    def __init__(self) -> None:
        self._last: tuple[int, float] | None = None
        self.rate_hz: float | None = None

    def update(self, frames: int, wall_s: float) -> float | None:
        """The rate since the last update (``None`` until there are two)."""
        if self._last is not None and wall_s > self._last[1]:
            self.rate_hz = (frames - self._last[0]) / (wall_s - self._last[1])
        self._last = (frames, wall_s)
        return self.rate_hz


__all__ = [
    "FrameRate",
    "command_outcome",
    "controller_state",
    "estimate_state",
    "event_record",
    "finite_or_none",
    "link_state",
    "mocap_state",
    "sample_of",
    "samples_of",
    "state_snapshot",
    "timing_state",
    "vector3",
]
