"""What the vehicle reports and how often: PX4's default streams, settable per message.

Rates are kept in integer microseconds of simulation time, so a schedule is exact
and identical from run to run. ``MAV_CMD_SET_MESSAGE_INTERVAL`` (param1 = message id,
param2 = interval in µs, -1 = off, 0 = default) changes them;
``MAV_CMD_REQUEST_MESSAGE`` sends one message once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl import quaternion as quat
from sitl.battery import Battery
from sitl.dynamics import PlantState
from sitl.px4_modes import Commander, MavResult

HEARTBEAT = 0
SYS_STATUS = 1
ATTITUDE = 30
ATTITUDE_QUATERNION = 31
LOCAL_POSITION_NED = 32
BATTERY_STATUS = 147
AUTOPILOT_VERSION = 148
EXTENDED_SYS_STATE = 245

DEFAULT_INTERVALS_US: dict[int, int] = {
    HEARTBEAT: 1_000_000,  # 1 Hz, as every MAVLink component
    SYS_STATUS: 1_000_000,
    BATTERY_STATUS: 1_000_000,
    EXTENDED_SYS_STATE: 200_000,  # 5 Hz
    ATTITUDE: 20_000,  # 50 Hz
    ATTITUDE_QUATERNION: 20_000,
    LOCAL_POSITION_NED: 20_000,
}
"""Streams and their default intervals (µs); the set a SET_MESSAGE_INTERVAL may change."""

REQUESTABLE = frozenset(DEFAULT_INTERVALS_US) | {AUTOPILOT_VERSION}
"""Messages MAV_CMD_REQUEST_MESSAGE can ask for (HOME_POSITION is not: UNSUPPORTED)."""

PX4_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255  # v1.14.0, FIRMWARE_VERSION_TYPE_OFFICIAL


@dataclass(frozen=True)
class VehicleReport:
    """Everything a telemetry message may need, at one simulation instant."""

    time_us: int
    state: PlantState
    commander: Commander
    battery: Battery
    bad_frames: int
    frames_in: int


class TelemetrySchedule:
    """Next due time of each stream, in µs of simulation time."""

    def __init__(self) -> None:
        self._interval_us = dict(DEFAULT_INTERVALS_US)
        self._next_us = dict.fromkeys(DEFAULT_INTERVALS_US, 0)
        self._due_us = self._earliest()  # asked twice a frame: kept, not recomputed

    def set_interval(self, message_id: int, interval_us: float, now_us: int) -> MavResult:
        """Apply MAV_CMD_SET_MESSAGE_INTERVAL; UNSUPPORTED for a message we do not stream."""
        if message_id not in DEFAULT_INTERVALS_US:
            return MavResult.UNSUPPORTED
        if not math.isfinite(interval_us):
            return MavResult.DENIED
        if interval_us < 0:
            self._interval_us[message_id] = -1
        elif interval_us == 0:
            self._interval_us[message_id] = DEFAULT_INTERVALS_US[message_id]
        else:
            self._interval_us[message_id] = max(1000, int(interval_us))  # at most 1 kHz
        self._next_us[message_id] = now_us
        self._due_us = self._earliest()
        return MavResult.ACCEPTED

    def interval_us(self, message_id: int) -> int:
        """The current interval of a stream, µs (-1 = off)."""
        return self._interval_us[message_id]

    def next_due_us(self) -> int | None:
        """The earliest due time of any enabled stream."""
        return self._due_us

    def _earliest(self) -> int | None:
        due = [t for m, t in self._next_us.items() if self._interval_us[m] > 0]
        return min(due) if due else None

    def take_due(self, now_us: int) -> list[int]:
        """The streams due at ``now_us`` (in id order), each rescheduled one interval on."""
        out = []
        for message_id in sorted(self._next_us):
            interval = self._interval_us[message_id]
            if interval > 0 and self._next_us[message_id] <= now_us:
                out.append(message_id)
                nxt = self._next_us[message_id] + interval
                self._next_us[message_id] = nxt if nxt > now_us else now_us + interval
        if out:
            self._due_us = self._earliest()
        return out


def build(message_id: int, report: VehicleReport, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    """The message ``message_id`` describing ``report`` (one of :data:`REQUESTABLE`)."""
    s, c, b = report.state, report.commander, report.battery
    time_ms = (report.time_us // 1000) & 0xFFFFFFFF
    if message_id == HEARTBEAT:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if c.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if c.armed else mavlink.MAV_STATE_STANDBY
        return mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, c.mode.custom_mode, status
        )
    if message_id == SYS_STATUS:
        sensors = (
            mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        )
        total = report.frames_in + report.bad_frames
        drop = min(10000, (10000 * report.bad_frames) // total) if total else 0
        return mav.sys_status_encode(
            sensors,
            sensors,
            sensors,
            100,
            int(b.voltage_v * 1000),
            int(b.current_a * 100),
            int(round(b.fraction * 100)),
            drop,
            min(65535, report.bad_frames),
            0,
            0,
            0,
            0,
        )
    if message_id == BATTERY_STATUS:
        cells = [65535] * 10
        cells[0] = min(65534, int(b.voltage_v * 1000))
        return mav.battery_status_encode(
            0,
            mavlink.MAV_BATTERY_FUNCTION_ALL,
            mavlink.MAV_BATTERY_TYPE_LIPO,
            32767,
            cells,
            int(b.current_a * 100),
            int(b.consumed_mah),
            -1,
            int(round(b.fraction * 100)),
        )
    if message_id == EXTENDED_SYS_STATE:
        return mav.extended_sys_state_encode(
            mavlink.MAV_VTOL_STATE_UNDEFINED, int(c.landed_state(s))
        )
    if message_id == ATTITUDE:
        roll, pitch, yaw = quat.to_euler(s.q_ned_frd)
        return mav.attitude_encode(time_ms, roll, pitch, yaw, 0.0, 0.0, 0.0)
    if message_id == ATTITUDE_QUATERNION:
        w, x, y, z = s.q_ned_frd
        return mav.attitude_quaternion_encode(time_ms, w, x, y, z, 0.0, 0.0, 0.0)
    if message_id == LOCAL_POSITION_NED:
        p, v = s.position_ned, s.velocity_ned
        return mav.local_position_ned_encode(
            time_ms, float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2])
        )
    if message_id == AUTOPILOT_VERSION:
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        )
        return mav.autopilot_version_encode(
            caps, PX4_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1
        )
    raise ValueError(f"message id {message_id!r} is not one the vehicle can build")


def statustext(mav: mavlink.MAVLink, severity: int, text: str) -> mavlink.MAVLink_message:
    """A STATUSTEXT (text cut to the field's 50 characters)."""
    return mav.statustext_encode(int(severity), text.encode("ascii", "replace")[:50])
