"""The control socket's protocol: version, message shapes, and how they are built.

Newline-delimited JSON over a local Unix stream socket, one object per line, UTF-8.
Times are in s, positions in m, angles in rad, thrust in m/s^2; a missing or
non-finite number is ``null``. Every message has a ``"type"``.

server -> client

``hello``
    First on connect, and in answer to a client's hello (then with its ``id``)::

        {"type": "hello", "version": 1, "pid": int, "reference": str,
         "controller": str, "set": str, "backend": str, "preset": str,
         "rate_hz": float, "lockstep": bool, "log_dir": str,
         "limits": {"thrust_max_m_s2", "roll_max_rad", "pitch_max_rad"},
         "snapshot_rate_hz": float, "sample_window_s": float,
         "commands": [str], "phases": [str]}

``snapshot``
    At ``snapshot_rate_hz`` (and once on connect): the state after the latest tick
    (:func:`snapshot_fields`), plus what is new for this client since its last
    snapshot: ``"events"`` (supervisor transitions, :func:`event_fields`; the first
    snapshot carries the history, up to 200) with ``"event_seq"`` the number of the
    first, ``"samples"`` (:func:`sample_columns`; the first carries the last
    ``sample_window_s``), and ``"snapshots_dropped"`` (snapshots this client missed
    because it did not read).

``reply``
    ``{"type": "reply", "id": N | null, "accepted": bool, "reason": str}``: one per
    request; ``id`` is the request's (``null`` when the line could not be read).

``bye``
    ``{"type": "bye", "reason": str}``: the server closes (the flight is over).

client -> server

``{"type": "hello", "id": N}`` (``id`` optional) and
``{"type": "command", "id": N, "command": C}`` with ``C`` one of :data:`COMMANDS`,
answered with the supervisor's ``(accepted, reason)``. A line that is not JSON, not an
object, of an unknown type or command is answered ``accepted: false`` with the reason.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from groundstation.flight.snapshot import Snapshot
from groundstation.flight.supervisor import Command, Event

PROTOCOL_VERSION = 1
COMMANDS = tuple(c.value for c in Command)
"""The operator commands a client may send."""

Sample = tuple[float, tuple[float, ...] | None, tuple[float, ...] | None, tuple[float, ...] | None]
"""One plot sample: ``(t_s, position_m, reference_m, u)``, ``None`` where missing."""


def finite_or_none(x: float | None) -> float | None:
    """``x`` as a float, or ``None`` when missing or not finite (JSON has no NaN)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _vector(values: Iterable[float] | None) -> list[float | None] | None:
    return None if values is None else [finite_or_none(v) for v in values]


def event_fields(e: Event) -> dict[str, Any]:
    """One supervisor event as sent: ``{"t_s", "from", "to", "reason", "warning"}``."""
    return {
        "t_s": e.time_s,
        "from": e.phase_from.value,
        "to": e.phase_to.value,
        "reason": e.reason,
        "warning": e.warning,
    }


def snapshot_fields(snap: Snapshot, controller: dict[str, Any]) -> dict[str, Any]:
    """The per-snapshot state of the protocol (times in s, positions in m, SI).

    ``controller`` holds the static ``name``, ``set`` and ``rate_hz``, repeated here so
    that a panel needs one message only.
    """
    tel = snap.telemetry
    c = tel.counters
    est = snap.estimate
    res = snap.last_result
    battery = None
    if tel.battery is not None:
        battery = {
            "voltage_v": finite_or_none(tel.battery.voltage_v),
            "remaining": finite_or_none(tel.battery.remaining),
        }
    return {
        "t_s": snap.t_s,
        "phase": snap.phase.value,
        "segment": snap.segment,
        "segment_time_s": finite_or_none(snap.segment_time_s),
        "segment_finished": snap.segment_finished,
        "vehicle_in_control": snap.vehicle_in_control,
        "ticks": snap.ticks,
        "link": {
            "connected": tel.connected,
            "heartbeat_age_s": finite_or_none(tel.heartbeat_age_s),
            "mode": tel.mode,
            "armed": tel.armed,
            "landed_state": tel.landed_state,
            "battery": battery,
            "messages_received": c.messages_received,
            "bad_frames": c.bad_frames,
            "setpoints_sent": c.setpoints_sent,
            "setpoints_refused": c.setpoints_refused,
            "commands_sent": c.commands_sent,
            "status_texts": [list(s) for s in tel.status_texts[-5:]],
        },
        "mocap": {
            "pose_age_s": finite_or_none(snap.pose_age_s),
            "poses_rejected": snap.poses_rejected,
        },
        "estimate": None
        if est is None
        else {
            "position_m": _vector(est.position),
            "velocity_m_s": _vector(est.velocity),
            "yaw_rad": finite_or_none(est.yaw_rad),
        },
        "reference_m": _vector(snap.reference_position),
        "error_m": finite_or_none(snap.error_m),
        "controller": {
            **controller,
            "solve_time_median_s": finite_or_none(snap.solve_time_median_s),
            "solve_time_p99_s": finite_or_none(snap.solve_time_p99_s),
            "step_time_p99_s": finite_or_none(snap.step_time_p99_s),
            "tick_late_p99_s": finite_or_none(snap.tick_late_p99_s),
            "deadline_misses": snap.deadline_misses,
            "fallbacks": snap.fallbacks,
            "last_status": None if res is None else res.status.value,
            "u": None if res is None else _vector(res.u),
        },
        "last_reply": None
        if snap.last_reply is None
        else {
            "command": snap.last_reply[0].value,
            "accepted": snap.last_reply[1],
            "reason": snap.last_reply[2],
        },
    }


def sample_of(snap: Snapshot) -> Sample:
    """One plot sample ``(t, position, reference, u)`` of a tick (``None`` parts missing)."""
    est = snap.estimate
    res = snap.last_result
    return (
        snap.t_s,
        None if est is None else tuple(est.position.tolist()),
        snap.reference_position,
        None if res is None else tuple(res.u.tolist()),
    )


def sample_columns(first_seq: int, samples: list[Sample]) -> dict[str, Any]:
    """Samples as columns: ``{"first_seq", "t_s", "position_m", "reference_m", "u"}``.

    ``u`` is ``(T, roll, pitch)`` (m/s^2, rad, rad); a missing vector is ``null``.
    Sample ``i`` has sequence number ``first_seq + i``: a client that sees a gap
    between two snapshots knows the ring dropped samples.
    """
    return {
        "first_seq": first_seq,
        "t_s": [s[0] for s in samples],
        "position_m": [_vector(s[1]) for s in samples],
        "reference_m": [_vector(s[2]) for s in samples],
        "u": [_vector(s[3]) for s in samples],
    }


def reply(request_id: object, accepted: bool, reason: str) -> dict[str, Any]:
    """A ``reply`` message."""
    return {"type": "reply", "id": request_id, "accepted": accepted, "reason": reason}


__all__ = [
    "COMMANDS",
    "PROTOCOL_VERSION",
    "Sample",
    "event_fields",
    "finite_or_none",
    "reply",
    "sample_columns",
    "sample_of",
    "snapshot_fields",
]
