"""What a Crazyflie's log blocks say, as the station's :class:`links.vehicle.Telemetry`.

Pure bookkeeping, no cflib: :class:`CrazyflieTelemetry` is fed the log blocks' samples
(``name -> value`` dicts and the log timestamp, ms since boot), every received packet
and the link's own control state, and makes the snapshot. Ages are on the station's
clock.

Mapping (firmware ``src/modules/src/supervisor.c`` ``updateLogData``; log names as in
the firmware's TOC):

- ``supervisor.info`` (u16 bitfield): b0 can be armed, b1 armed, b2 auto-arming, b3 can
  fly, b4 flying, b5 tumbled, b6 locked, b7 crashed, b8 high-level commander active,
  b9 high-level trajectory finished, b10 high-level commander disabled.
  ``heartbeat_age_s`` is the age of the last ``supervisor.info`` sample: it carries what
  MAVLink's HEARTBEAT carries (armed, mode).
- ``armed``: b1, except on an auto-arming vehicle (b2: brushed Crazyflie 2.x, which arms
  itself when its pre-flight checks pass) where it is also the station's intent: armed
  from :meth:`~links.crazyflie.link.CrazyflieLink.arm` until a disarm, a kill or the end
  of a landing, or while the vehicle flies (b4). Without that, a station would meet an
  "armed" vehicle on every connect and try to disarm it for ever (it re-arms itself).
- ``landed_state``: ``"ON_GROUND"`` while b4 (the firmware's "flying") is clear: no
  motor above idle thrust in the last 2 s (``supervisor.c`` ``isFlyingCheck``);
  ``"LANDING"`` while b4 and the link's high-level land runs; ``"UNDEFINED"`` while b4
  otherwise, and before the first sample. The firmware has no land detector: b4 says
  the motors run, and a vehicle that the station holds on the floor at hover thrust has
  them running. ``"UNDEFINED"`` makes the station judge a touch-down by its own estimate
  (height, vertical speed), as it does for a vehicle without a land detector; reporting
  ``"IN_AIR"`` would keep it waiting for motors that only it can stop.
- ``mode`` (a string; PX4's names where the meaning is the one the station's supervisor
  keys on, ``CF_`` names for what only a Crazyflie has), first match wins:
  ``"CF_LOCKED"`` (b6: after the watchdog's 2 s or an emergency stop; reboot required),
  ``"CF_CRASHED"`` (b7), ``"CF_TUMBLED"`` (b5), ``"LAND"`` (the link's high-level land),
  ``"HOLD"`` (the link's high-level hover), ``"OFFBOARD"`` (the link streams low-level
  attitude setpoints: the station flies), ``"CF_HL"`` (b8, a high-level trajectory the
  link did not start), ``"CF_IDLE"`` (nothing flies it: motors off).
- ``attitude_rad`` from ``stateEstimate.qw/qx/qy/qz`` (the estimator's quaternion, world
  and body x forward, y left, z up: our FLU frames), so the firmware's inverted legacy
  pitch never enters; ``position_m``, ``velocity_m_s`` from ``stateEstimate.x/y/z``,
  ``.vx/vy/vz`` (same world frame as the external poses the link sends).
- ``status_texts``: the vehicle's console lines (CRTP port 0, cflib ``Console``;
  "Locked, reboot required", "free falling!"...), severity 6 (INFO), the last 16.
- ``battery``: ``pm.vbat`` (V) and ``pm.batteryLevel`` (%) when logged.
  ``pm.state`` (0 battery, 1 charging, 2 charged, 3 low power, 4 shutdown) is kept in
  :attr:`CrazyflieTelemetry.power_state`.
"""

from __future__ import annotations

import collections
import math
import threading
from dataclasses import dataclass

from links.clock import Clock
from links.frames import FrameError, euler_from_quaternion
from links.modes import FlightMode, LandedState
from links.vehicle import Battery, LinkCounts, Telemetry

CAN_ARM = 1 << 0
ARMED = 1 << 1
AUTO_ARM = 1 << 2
CAN_FLY = 1 << 3
FLYING = 1 << 4
TUMBLED = 1 << 5
LOCKED = 1 << 6
CRASHED = 1 << 7
HL_ACTIVE = 1 << 8
HL_FINISHED = 1 << 9
HL_DISABLED = 1 << 10


CONSOLE_SEVERITY = 6
"""MAV_SEVERITY_INFO: what a console line counts as among the status texts."""


class Control:
    """Who the link lets fly the vehicle (the link's own state, not the vehicle's)."""

    IDLE = "idle"
    """Nothing: the link answers setpoints with notify-setpoint-stop (motors stay off)."""
    STREAM = "stream"
    """The station: low-level attitude setpoints at commander priority 2."""
    LAND = "land"
    """The high-level commander, landing."""
    HOLD = "hold"
    """The high-level commander, hovering where the vehicle was."""


@dataclass(frozen=True)
class Sample:
    """One log block's sample: ``values`` by complete name, ``time_ms`` since boot."""

    time_ms: int
    values: dict[str, float]


class CrazyflieTelemetry:
    """The latest of everything the vehicle said; thread-safe (module docstring).

    Parameters
    ----------
    clock
        The station's clock.
    link_timeout_s
        ``connected`` while the last packet (any kind) is at most this old.
    """

    def __init__(self, clock: Clock, link_timeout_s: float) -> None:
        self.clock = clock
        self.link_timeout_s = link_timeout_s
        self._lock = threading.Lock()
        self._values: dict[str, float] = {}
        self._packet_s: float | None = None
        self._info_s: float | None = None
        self._info: int | None = None
        self._time_ms: int | None = None
        self._attitude_ms: int | None = None
        self._position_ms: int | None = None
        self._packets = 0
        self._position_samples = 0
        self._console = ""
        self._texts: collections.deque[tuple[int, str]] = collections.deque(maxlen=16)
        self._text_count = 0
        self.invalid = 0
        """Samples with a value that is not finite (ignored)."""

    def on_packet(self) -> None:
        """Count a packet from the vehicle (any port) and note when it came."""
        now = self.clock.now()
        with self._lock:
            self._packets += 1
            self._packet_s = now

    def on_sample(self, sample: Sample) -> None:
        """Take one log block's sample."""
        now = self.clock.now()
        values = {}
        for name, value in sample.values.items():
            if isinstance(value, float) and not math.isfinite(value):
                self.invalid += 1
                continue
            values[name] = value
        with self._lock:
            self._values.update(values)
            self._time_ms = sample.time_ms
            if "supervisor.info" in values:
                self._info = int(values["supervisor.info"])
                self._info_s = now
            if "stateEstimate.qw" in values:
                self._attitude_ms = sample.time_ms
            if "stateEstimate.x" in values:
                self._position_ms = sample.time_ms
                self._position_samples += 1

    def on_console(self, text: str) -> None:
        """Take console text; every complete line becomes a status text."""
        with self._lock:
            *lines, self._console = (self._console + text).split("\n")
            for line in lines:
                if line.strip():
                    self._texts.append((CONSOLE_SEVERITY, line.strip()))
                    self._text_count += 1
            self._console = self._console[-200:]

    def on_info(self, info: int) -> None:
        """Take a ``supervisor.info`` bitfield that came as the answer to a request."""
        now = self.clock.now()
        with self._lock:
            self._info = int(info)
            self._info_s = now

    @property
    def info(self) -> int | None:
        """The last ``supervisor.info`` bitfield, or None."""
        with self._lock:
            return self._info

    @property
    def position_samples(self) -> int:
        """How many samples of ``stateEstimate.x`` (the on-board position) came so far."""
        with self._lock:
            return self._position_samples

    def info_age_s(self) -> float | None:
        """Age of the last ``supervisor.info`` sample, s; None before the first."""
        with self._lock:
            return None if self._info_s is None else self.clock.now() - self._info_s

    def value(self, name: str) -> float | None:
        """The last value of the log variable ``name``, or None."""
        with self._lock:
            return self._values.get(name)

    @property
    def power_state(self) -> int | None:
        """``pm.state``: 0 battery, 1 charging, 2 charged, 3 low power, 4 shutdown."""
        value = self.value("pm.state")
        return None if value is None else int(value)

    def snapshot(
        self, control: str, armed_intent: bool, counters: LinkCounts, last_refusal: str | None
    ) -> Telemetry:
        """The :class:`links.vehicle.Telemetry` for the link's ``control`` and intent."""
        now = self.clock.now()
        with self._lock:
            v = dict(self._values)
            info, info_s, packet_s = self._info, self._info_s, self._packet_s
            time_ms, att_ms, pos_ms = self._time_ms, self._attitude_ms, self._position_ms
            packets = self._packets
            texts, text_count = tuple(self._texts), self._text_count
        link_age = None if packet_s is None else now - packet_s
        return Telemetry(
            connected=link_age is not None and link_age <= self.link_timeout_s,
            link_age_s=link_age,
            heartbeat_age_s=None if info_s is None else now - info_s,
            armed=armed_from(info, armed_intent),
            mode=mode_from(info, control),
            attitude_rad=_attitude(v),
            attitude_time_ms=att_ms if _attitude(v) is not None else None,
            position_m=_vector(v, "stateEstimate.x", "stateEstimate.y", "stateEstimate.z"),
            velocity_m_s=_vector(v, "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz"),
            position_time_ms=pos_ms,
            battery=_battery(v),
            landed_state=landed_state_from(info, control),
            status_texts=texts,
            status_text_count=text_count,
            vehicle_time_boot_ms=time_ms,
            last_refusal=last_refusal,
            counters=LinkCounts(
                packets,
                None,
                counters.setpoints_sent,
                counters.setpoints_refused,
                counters.commands_sent,
            ),
        )


def armed_from(info: int | None, armed_intent: bool) -> bool:
    """``Telemetry.armed`` from ``supervisor.info`` and the station's intent (docstring)."""
    if info is None or not info & ARMED:
        return False
    if info & AUTO_ARM:
        return armed_intent or bool(info & FLYING)
    return True


def mode_from(info: int | None, control: str) -> FlightMode:
    """``Telemetry.mode`` (module docstring)."""
    bits = info or 0
    if bits & LOCKED:
        return FlightMode.CF_LOCKED
    if bits & CRASHED:
        return FlightMode.CF_CRASHED
    if bits & TUMBLED:
        return FlightMode.CF_TUMBLED
    if control == Control.LAND:
        return FlightMode.LAND
    if control == Control.HOLD:
        return FlightMode.HOLD
    if control == Control.STREAM:
        return FlightMode.OFFBOARD
    if bits & HL_ACTIVE:
        return FlightMode.CF_HL
    return FlightMode.CF_IDLE


def landed_state_from(info: int | None, control: str) -> LandedState:
    """``Telemetry.landed_state`` (module docstring)."""
    if info is None:
        return LandedState.UNDEFINED
    if not info & FLYING:
        return LandedState.ON_GROUND
    return LandedState.LANDING if control == Control.LAND else LandedState.UNDEFINED


def _vector(v: dict[str, float], *names: str) -> tuple[float, float, float] | None:
    if not all(n in v for n in names):
        return None
    x, y, z = (float(v[n]) for n in names)
    return (x, y, z)


def _attitude(v: dict[str, float]) -> tuple[float, float, float] | None:
    names = ("stateEstimate.qw", "stateEstimate.qx", "stateEstimate.qy", "stateEstimate.qz")
    if not all(n in v for n in names):
        return None
    q = [float(v[n]) for n in names]
    norm = math.sqrt(sum(c * c for c in q))
    if not norm > 0.5:  # the estimator logs unit quaternions; zeros mean "not yet"
        return None
    try:
        roll, pitch, yaw = (float(a) for a in euler_from_quaternion([c / norm for c in q]))
    except FrameError:
        return None
    return (roll, pitch, yaw)


def _battery(v: dict[str, float]) -> Battery | None:
    if "pm.vbat" not in v:
        return None
    level = v.get("pm.batteryLevel")
    remaining = None if level is None else min(1.0, max(0.0, float(level) / 100.0))
    return Battery(float(v["pm.vbat"]), remaining)
