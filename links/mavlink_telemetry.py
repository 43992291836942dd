"""The vehicle's state as its MAVLink messages tell it, kept for :class:`Telemetry` snapshots.

:class:`TelemetryTracker` takes decoded messages (from one receive thread) and hands
out immutable :class:`links.vehicle.Telemetry` snapshots (to any thread). NED/FRD
values are converted to our frames through :mod:`links.frames` as they arrive.
"""

from __future__ import annotations

import collections
import threading

from pymavlink.dialects.v20 import all as mavlink

from links import frames
from links.clock import Clock
from links.modes import (
    MAV_LANDED_STATE,
    MODE_FLAG_SAFETY_ARMED,
    FlightMode,
    LandedState,
    decode_mode,
)
from links.vehicle import Battery, LinkCounts, Telemetry

UNREAD_STREAMS = (
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
)
"""Streams PX4 sends by default that :class:`TelemetryTracker` does not read (it takes the
attitude from ATTITUDE and the battery from SYS_STATUS): the station turns them off."""


def is_vehicle_heartbeat(msg: mavlink.MAVLink_message) -> bool:
    """A HEARTBEAT from an autopilot (not a GCS, not a companion without autopilot)."""
    return (
        msg.get_type() == "HEARTBEAT"
        and msg.type != mavlink.MAV_TYPE_GCS
        and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
    )


class TelemetryTracker:
    """Accumulates the vehicle's messages; see the module docstring.

    Parameters
    ----------
    clock
        Ages are measured on it.
    link_timeout_s
        ``connected`` while the last message from the vehicle is at most this old.
    status_text_capacity
        How many recent STATUSTEXTs a snapshot carries.
    """

    def __init__(self, clock: Clock, link_timeout_s: float, status_text_capacity: int = 16) -> None:
        if not link_timeout_s > 0.0:
            raise ValueError(f"link_timeout_s = {link_timeout_s!r} must be > 0")
        self._clock = clock
        self._timeout_s = link_timeout_s
        self._lock = threading.Lock()
        self._texts: collections.deque[tuple[int, str]] = collections.deque(
            maxlen=status_text_capacity
        )
        self._fields: dict[str, object] = {}
        self._heartbeat_s: float | None = None
        self._message_s: float | None = None
        self._text_count = 0
        self._messages = 0
        self._bad = 0
        self.invalid = 0
        """Messages refused for a value we cannot use (NaN or inf in a pose or attitude)."""

    def count_bad(self, n: int = 1) -> None:
        """Count ``n`` frames that did not parse."""
        with self._lock:
            self._bad += n

    def on_message(self, msg: mavlink.MAVLink_message) -> bool:
        """Take one good message from the vehicle; False (and counted) when refused.

        A message whose values are not finite is refused whole, so a snapshot never
        holds NaN or inf from the wire (the previous values stay).
        """
        try:
            update = self._update(msg)
        except frames.FrameError:
            with self._lock:
                self.invalid += 1
            return False
        kind = msg.get_type()
        now = self._clock.now()
        with self._lock:
            self._messages += 1
            self._message_s = now
            if kind == "HEARTBEAT":
                self._heartbeat_s = now
            elif kind == "STATUSTEXT":
                text = (
                    msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
                )
                self._texts.append((int(msg.severity), text.rstrip("\0")))
                self._text_count += 1
            self._fields.update(update)
        return True

    @staticmethod
    def _update(msg: mavlink.MAVLink_message) -> dict[str, object]:
        kind = msg.get_type()
        update: dict[str, object] = {}
        if kind == "HEARTBEAT":
            update["armed"] = bool(msg.base_mode & MODE_FLAG_SAFETY_ARMED)
            update["mode"] = (
                decode_mode(msg.base_mode, msg.custom_mode)
                if msg.autopilot == mavlink.MAV_AUTOPILOT_PX4
                else FlightMode.UNKNOWN
            )
            update["system_id"] = msg.get_srcSystem()
        elif kind == "ATTITUDE":  # Euler angles NED/FRD -> FLU, vectors NED -> FLU: a flip
            update["attitude_rad"] = frames.flip_floats(msg.roll, msg.pitch, msg.yaw, "attitude")
            update["attitude_time_ms"] = msg.time_boot_ms
        elif kind == "LOCAL_POSITION_NED":
            update["position_m"] = frames.flip_floats(msg.x, msg.y, msg.z, "position")
            update["velocity_m_s"] = frames.flip_floats(msg.vx, msg.vy, msg.vz, "velocity")
            update["position_time_ms"] = msg.time_boot_ms
        elif kind == "SYS_STATUS":
            if msg.voltage_battery != 65535:
                remaining = None if msg.battery_remaining < 0 else msg.battery_remaining / 100.0
                update["battery"] = Battery(msg.voltage_battery / 1000.0, remaining)
        elif kind == "EXTENDED_SYS_STATE":
            update["landed_state"] = MAV_LANDED_STATE.get(msg.landed_state, LandedState.UNDEFINED)
        time_ms = getattr(msg, "time_boot_ms", None)
        if time_ms is not None:
            update["vehicle_time_boot_ms"] = int(time_ms)
        return update

    def snapshot(self, counters: LinkCounts, last_refusal: str | None) -> Telemetry:
        """The current state; ``counters`` gets this tracker's message and bad-frame counts."""
        with self._lock:
            now = self._clock.now()
            age = None if self._message_s is None else now - self._message_s
            return Telemetry(
                connected=age is not None and age <= self._timeout_s,
                link_age_s=age,
                heartbeat_age_s=None if self._heartbeat_s is None else now - self._heartbeat_s,
                status_texts=tuple(self._texts),
                status_text_count=self._text_count,
                last_refusal=last_refusal,
                counters=LinkCounts(
                    self._messages,
                    self._bad,
                    counters.setpoints_sent,
                    counters.setpoints_refused,
                    counters.commands_sent,
                ),
                **self._fields,  # type: ignore[arg-type]
            )
