"""The one vehicle-link interface, :class:`VehicleLink`, and the values that cross it.

Both backends honour it: :class:`links.mavlink_link.MavlinkLink` (pymavlink, the
default, lockstep-capable) and :class:`links.mavsdk_link.MavsdkLink` (MAVSDK 4.x).
Everything here is in our frames and units (z-up FLU world, FLU body, ZYX Euler
angles, mass-normalised thrust in m/s^2); the conversion to MAVLink's NED/FRD and
normalised thrust happens inside the backends, through :mod:`links.frames` only.

The setpoint boundary (docs/architecture.md Safety): :func:`check_setpoint` is the one test a
setpoint passes before it leaves the process -- every value finite, the thrust in
``[0, thrust_max]``, roll and pitch within their bounds. A setpoint that fails is not
sent; the backend counts it and returns False.

The boundary's tally: every call of :func:`check_setpoint` is also counted process-wide
(setpoints checked, refused as not finite, refused as outside ``U``), whichever link
made it; :func:`boundary_counts` returns a snapshot. This is the one piece of
module-level mutable state in ``links``, on purpose: the question it answers ("did
this process ever offer a bad setpoint?") is about the process, not one link. With
the environment variable ``GS_BOUNDARY_TALLY_DIR`` set, a process that checked any
setpoint writes its tally at exit to ``$GS_BOUNDARY_TALLY_DIR/station-<pid>.json``
(``{"role": "station", "pid", "argv", "checked", "refused_non_finite",
"refused_outside_u"}``); the test suite audits these, and a lab can set it to keep a
record of its flights. A process killed by SIGKILL writes nothing.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

from links.mocap.pose import Pose
from links.modes import FlightMode, LandedState

UINT32_MAX = 2**32 - 1


class LinkError(RuntimeError):
    """A vehicle link cannot do what was asked (bad address, missing backend...)."""


@dataclass(frozen=True)
class SetpointLimits:
    """The input box ``U`` a setpoint must lie in (the station builds it from its InputLimits).

    Attributes
    ----------
    thrust_max
        Upper thrust bound, mass-normalised, m/s^2 (the lower bound is 0).
    roll_max_rad, pitch_max_rad
        Bounds on ``|roll|`` and ``|pitch|``, rad, in ``(0, pi/2)``.
    """

    thrust_max: float
    roll_max_rad: float
    pitch_max_rad: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.thrust_max) and self.thrust_max > 0.0):
            raise ValueError(f"SetpointLimits.thrust_max = {self.thrust_max!r} must be > 0")
        for name in ("roll_max_rad", "pitch_max_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value < math.pi / 2):
                raise ValueError(f"SetpointLimits.{name} = {value!r} must lie in (0, pi/2)")


BOUNDARY_TALLY_DIR_ENV = "GS_BOUNDARY_TALLY_DIR"
"""The environment variable naming where a process dumps its tally at exit."""


@dataclass(frozen=True)
class BoundaryCounts:
    """What :func:`check_setpoint` has judged in this process (a snapshot).

    Attributes
    ----------
    checked
        Setpoints checked, refused or not.
    refused_non_finite
        Refused because a value is not finite (NaN, inf) or not a number at all.
    refused_outside_u
        Refused because the setpoint lies outside ``U``.
    """

    checked: int = 0
    refused_non_finite: int = 0
    refused_outside_u: int = 0

    def since(self, earlier: BoundaryCounts) -> BoundaryCounts:
        """The counts added after the snapshot ``earlier``."""
        return BoundaryCounts(
            self.checked - earlier.checked,
            self.refused_non_finite - earlier.refused_non_finite,
            self.refused_outside_u - earlier.refused_outside_u,
        )


class BoundaryTally:
    """Thread-safe counters of :func:`check_setpoint`'s verdicts (one lock per setpoint)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Zero the counts (also in a forked child, whose lock may have been held)."""
        self._lock = threading.Lock()
        self._checked = self._non_finite = self._outside_u = 0

    def record(self, non_finite: bool, outside_u: bool) -> None:
        """Count one checked setpoint and how it was refused, if it was."""
        with self._lock:
            self._checked += 1
            self._non_finite += non_finite
            self._outside_u += outside_u

    def counts(self) -> BoundaryCounts:
        """The current :class:`BoundaryCounts`."""
        with self._lock:
            return BoundaryCounts(self._checked, self._non_finite, self._outside_u)


_TALLY = BoundaryTally()
os.register_at_fork(after_in_child=_TALLY.reset)


def boundary_counts() -> BoundaryCounts:
    """This process's boundary tally so far (see the module docstring)."""
    return _TALLY.counts()


def _dump_boundary_tally() -> None:
    directory = os.environ.get(BOUNDARY_TALLY_DIR_ENV)
    counts = _TALLY.counts()
    if not directory or counts.checked == 0:
        return
    path = Path(directory) / f"station-{os.getpid()}.json"
    record = {
        "role": "station",
        "pid": os.getpid(),
        "argv": sys.argv,
        "checked": counts.checked,
        "refused_non_finite": counts.refused_non_finite,
        "refused_outside_u": counts.refused_outside_u,
    }
    partial = path.with_name(path.name + ".partial")
    try:  # written whole, then renamed: a reader never sees half a file
        partial.write_text(json.dumps(record))
        os.replace(partial, path)
    except OSError as exc:  # at exit there is no caller left to tell but stderr
        print(f"links: cannot write the boundary tally to {path}: {exc}", file=sys.stderr)


atexit.register(_dump_boundary_tally)


def check_setpoint(
    limits: SetpointLimits, thrust_m_s2: float, roll_rad: float, pitch_rad: float, yaw_rad: float
) -> str | None:
    """None when the setpoint may leave the station, else the reason it may not.

    Every call is counted in the process's boundary tally (:func:`boundary_counts`).

    Parameters
    ----------
    limits
        The box ``U``.
    thrust_m_s2, roll_rad, pitch_rad, yaw_rad
        The setpoint in our frame and units.
    """
    reason, non_finite = _setpoint_refusal(limits, thrust_m_s2, roll_rad, pitch_rad, yaw_rad)
    refused = reason is not None
    _TALLY.record(refused and non_finite, refused and not non_finite)
    return reason


def _setpoint_refusal(
    limits: SetpointLimits, thrust_m_s2: float, roll_rad: float, pitch_rad: float, yaw_rad: float
) -> tuple[str | None, bool]:
    """:func:`check_setpoint`'s reason, and whether it is a non-finite value."""
    values = {"thrust": thrust_m_s2, "roll": roll_rad, "pitch": pitch_rad, "yaw": yaw_rad}
    for name, value in values.items():
        try:
            finite = math.isfinite(value)
        except TypeError:
            return f"{name} = {value!r} is not a number", True
        if not finite:
            return f"{name} = {value!r} is not finite", True
    if not 0.0 <= thrust_m_s2 <= limits.thrust_max:
        return f"thrust = {thrust_m_s2!r} m/s^2 is outside [0, {limits.thrust_max!r}]", False
    if abs(roll_rad) > limits.roll_max_rad:
        return f"roll = {roll_rad!r} rad is outside +-{limits.roll_max_rad!r}", False
    if abs(pitch_rad) > limits.pitch_max_rad:
        return f"pitch = {pitch_rad!r} rad is outside +-{limits.pitch_max_rad!r}", False
    return None, False


def check_command_policy(command_timeout_s: float, command_attempts: int) -> None:
    """A link's retry policy for commands: each attempt waits ``command_timeout_s`` (> 0)
    for the vehicle's answer, at most ``command_attempts`` (>= 1) times."""
    if not (command_timeout_s > 0.0 and command_attempts >= 1):
        raise ValueError(
            f"command_timeout_s = {command_timeout_s!r} must be > 0 and "
            f"command_attempts = {command_attempts!r} >= 1"
        )


class SetpointBook:
    """A link's setpoint bookkeeping: the boundary check, and what was sent and refused.

    Every backend keeps one, so the counts in ``Telemetry.counters`` and the reason in
    ``Telemetry.last_refusal`` mean the same for all of them. Thread-safe: a backend may
    learn of a failed send on another thread (:meth:`unsend`).
    """

    def __init__(self, limits: SetpointLimits) -> None:
        self.limits = limits
        self._lock = threading.Lock()
        self.sent = self.refused = 0
        self.last_refusal: str | None = None

    def check(
        self, thrust_m_s2: float, roll_rad: float, pitch_rad: float, yaw_rad: float
    ) -> str | None:
        """:func:`check_setpoint` against this link's ``U`` (counted in the tally)."""
        return check_setpoint(self.limits, thrust_m_s2, roll_rad, pitch_rad, yaw_rad)

    def refuse(self, reason: str) -> bool:
        """Count a setpoint that was not sent, with why; returns False for the caller."""
        with self._lock:
            self.refused += 1
            self.last_refusal = reason
        return False

    def accept(self) -> bool:
        """Count a setpoint that was sent; returns True for the caller."""
        with self._lock:
            self.sent += 1
        return True

    def unsend(self, reason: str) -> None:
        """A setpoint counted as sent failed later (an asynchronous send): refused."""
        with self._lock:
            self.sent -= 1
        self.refuse(reason)


def echo_time_boot_ms(t_s: float) -> int:
    """The ``time_boot_ms`` that answers a mocap frame stamped ``t_s`` in lockstep.

    The SITL releases frame ``i`` (``t_i`` µs) on a setpoint with
    ``time_boot_ms >= t_i // 1000``; rounding to µs first makes float error harmless.
    """
    if not (math.isfinite(t_s) and t_s >= 0.0):
        raise ValueError(f"frame time t_s = {t_s!r} must be finite and >= 0")
    return min(UINT32_MAX, round(t_s * 1e6) // 1000)


@dataclass(frozen=True)
class Battery:
    """Battery state: ``voltage_v`` (V) and ``remaining`` (0..1, None when unknown)."""

    voltage_v: float
    remaining: float | None


@dataclass(frozen=True)
class LinkCounts:
    """Counters since the link was made; None where a backend cannot count.

    Attributes
    ----------
    messages_received
        Good MAVLink messages from the vehicle.
    bad_frames
        Frames that failed to parse (bad CRC, BAD_DATA, truncated).
    setpoints_sent, setpoints_refused
        Setpoints sent, and refused at the boundary (not finite or outside ``U``).
    commands_sent
        COMMAND_LONG transmissions, retries included.
    """

    messages_received: int | None = 0
    bad_frames: int | None = 0
    setpoints_sent: int = 0
    setpoints_refused: int = 0
    commands_sent: int | None = 0


@dataclass(frozen=True)
class Telemetry:
    """What the link knows about the vehicle at one instant, in our frames.

    Attributes
    ----------
    connected
        A message from the vehicle arrived within the link's timeout (``link_age_s``).
    link_age_s
        Age of the last good message from the vehicle, any type, on the link's clock;
        None before the first. Link health is judged by it: at 1 Hz, HEARTBEAT alone
        would read one lost datagram as a lost link.
    heartbeat_age_s
        Age of the last vehicle HEARTBEAT (which carries ``armed`` and ``mode``); None
        before the first.
    armed, mode
        From the HEARTBEAT; ``mode`` is a :class:`~links.modes.FlightMode` (``OFFBOARD``,
        ``HOLD``, ``LAND``...; ``UNKNOWN`` before the first or for a mode PX4 has no name for).
    system_id
        The vehicle's MAVLink system id; None before its first HEARTBEAT.
    attitude_rad
        ``(roll, pitch, yaw)`` ZYX in our FLU frames, rad; None before the first.
    attitude_time_ms
        The vehicle's ``time_boot_ms`` of that attitude.
    position_m, velocity_m_s
        From LOCAL_POSITION_NED, in our z-up world; None when the vehicle sends none.
    position_time_ms
        The vehicle's ``time_boot_ms`` of that position.
    battery
        None when the vehicle reports none.
    landed_state
        The land detector's :class:`~links.modes.LandedState` (``UNDEFINED`` when the
        vehicle reports none).
    status_texts
        The recent STATUSTEXTs, oldest first, as ``(MAV_SEVERITY, text)``.
    status_text_count
        STATUSTEXTs received in all (to notice new ones).
    vehicle_time_boot_ms
        ``time_boot_ms`` of the last message that carries one; None when unknown.
    last_refusal
        Why the last refused setpoint was refused; None if none was.
    counters
        The link's :class:`LinkCounts`.
    """

    connected: bool = False
    link_age_s: float | None = None
    heartbeat_age_s: float | None = None
    armed: bool = False
    mode: FlightMode = FlightMode.UNKNOWN
    system_id: int | None = None
    attitude_rad: tuple[float, float, float] | None = None
    attitude_time_ms: int | None = None
    position_m: tuple[float, float, float] | None = None
    velocity_m_s: tuple[float, float, float] | None = None
    position_time_ms: int | None = None
    battery: Battery | None = None
    landed_state: LandedState = LandedState.UNDEFINED
    status_texts: tuple[tuple[int, str], ...] = ()
    status_text_count: int = 0
    vehicle_time_boot_ms: int | None = None
    last_refusal: str | None = None
    counters: LinkCounts = LinkCounts()


@dataclass(frozen=True)
class CommandResult:
    """How a command ended.

    Attributes
    ----------
    accepted
        True only for an ACCEPTED acknowledgement.
    result
        ``"ACCEPTED"``, ``"DENIED"``, ``"TEMPORARILY_REJECTED"``, ``"UNSUPPORTED"``,
        ``"FAILED"``, ``"TIMEOUT"`` (no ACK after every attempt), ``"NOT_CONNECTED"``
        (no vehicle known, nothing sent), or a backend's own reason.
    attempts
        Transmissions made (1 = no retry).
    command
        What was asked (``"arm"``, ``"start_offboard"``...).
    """

    accepted: bool
    result: str
    attempts: int
    command: str


@runtime_checkable
class VehicleLink(Protocol):
    """The vehicle, as the station sees it; see the module docstring.

    Thread model: ``telemetry()`` and ``send_setpoint()`` are safe to call from the
    control loop's thread while the backend's own thread receives; commands block
    their caller (bounded by the backend's timeout and attempts) and may come from
    any thread.
    """

    wants_mocap: bool
    """Whether the station forwards every mocap pose (:meth:`send_mocap`): a vehicle
    whose onboard estimator needs the mocap (a Crazyflie) says True."""

    def connect(self, timeout_s: float) -> bool:
        """Open the link and wait (at most ``timeout_s``) for a vehicle HEARTBEAT."""
        ...

    def close(self) -> None:
        """Stop the link's thread and close everything (idempotent)."""
        ...

    def telemetry(self) -> Telemetry:
        """The current :class:`Telemetry` snapshot."""
        ...

    def arm(self) -> CommandResult:
        """MAV_CMD_COMPONENT_ARM_DISARM(1)."""
        ...

    def disarm(self) -> CommandResult:
        """MAV_CMD_COMPONENT_ARM_DISARM(0); the vehicle refuses it in the air."""
        ...

    def kill(self) -> CommandResult:
        """Forced disarm (param2 = 21196): the motors stop, in the air too."""
        ...

    def start_offboard(self) -> CommandResult:
        """Switch to OFFBOARD (DENIED unless setpoints are already streaming)."""
        ...

    def hold(self) -> CommandResult:
        """Switch to AUTO.LOITER (HOLD)."""
        ...

    def land(self) -> CommandResult:
        """MAV_CMD_NAV_LAND at the current position."""
        ...

    def send_setpoint(
        self,
        thrust_m_s2: float,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        time_boot_ms: int,
    ) -> bool:
        """Send one attitude + thrust setpoint; False (and counted) when refused."""
        ...

    def send_mocap(self, pose: Pose) -> bool:
        """Forward a mocap pose to the vehicle's estimator; False when not sent."""
        ...
