"""The one vehicle-link interface, :class:`VehicleLink`, and the values that cross it.

Both backends honour it: :class:`links.mavlink_link.MavlinkLink` (pymavlink, the
default, lockstep-capable) and :class:`links.mavsdk_link.MavsdkLink` (MAVSDK 4.x).
Everything here is in our frames and units (z-up FLU world, FLU body, ZYX Euler
angles, mass-normalised thrust in m/s^2); the conversion to MAVLink's NED/FRD and
normalised thrust happens inside the backends, through :mod:`links.frames` only.

The setpoint boundary (DESIGN.md Safety): :func:`check_setpoint` is the one test a
setpoint passes before it leaves the process -- every value finite, the thrust in
``[0, thrust_max]``, roll and pitch within their bounds. A setpoint that fails is not
sent; the backend counts it and returns False.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from links.mocap.pose import Pose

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


def check_setpoint(limits: SetpointLimits, thrust_ms2: float, roll_rad: float,
                   pitch_rad: float, yaw_rad: float) -> str | None:
    """None when the setpoint may leave the station, else the reason it may not.

    Parameters
    ----------
    limits
        The box ``U``.
    thrust_ms2, roll_rad, pitch_rad, yaw_rad
        The setpoint in our frame and units.
    """
    values = {"thrust": thrust_ms2, "roll": roll_rad, "pitch": pitch_rad, "yaw": yaw_rad}
    for name, value in values.items():
        try:
            finite = math.isfinite(value)
        except TypeError:
            return f"{name} = {value!r} is not a number"
        if not finite:
            return f"{name} = {value!r} is not finite"
    if not 0.0 <= thrust_ms2 <= limits.thrust_max:
        return f"thrust = {thrust_ms2!r} m/s^2 is outside [0, {limits.thrust_max!r}]"
    if abs(roll_rad) > limits.roll_max_rad:
        return f"roll = {roll_rad!r} rad is outside +-{limits.roll_max_rad!r}"
    if abs(pitch_rad) > limits.pitch_max_rad:
        return f"pitch = {pitch_rad!r} rad is outside +-{limits.pitch_max_rad!r}"
    return None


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
class LinkCounters:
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
        From the HEARTBEAT; ``mode`` is PX4's name (``"OFFBOARD"``, ``"HOLD"``, ``"LAND"``...).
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
        ``"UNDEFINED"``, ``"ON_GROUND"``, ``"IN_AIR"``, ``"TAKEOFF"`` or ``"LANDING"``.
    status_texts
        The recent STATUSTEXTs, oldest first, as ``(MAV_SEVERITY, text)``.
    status_text_count
        STATUSTEXTs received in all (to notice new ones).
    vehicle_time_boot_ms
        ``time_boot_ms`` of the last message that carries one; None when unknown.
    last_refusal
        Why the last refused setpoint was refused; None if none was.
    counters
        The link's :class:`LinkCounters`.
    """

    connected: bool = False
    link_age_s: float | None = None
    heartbeat_age_s: float | None = None
    armed: bool = False
    mode: str = "UNKNOWN"
    system_id: int | None = None
    attitude_rad: tuple[float, float, float] | None = None
    attitude_time_ms: int | None = None
    position_m: tuple[float, float, float] | None = None
    velocity_m_s: tuple[float, float, float] | None = None
    position_time_ms: int | None = None
    battery: Battery | None = None
    landed_state: str = "UNDEFINED"
    status_texts: tuple[tuple[int, str], ...] = ()
    status_text_count: int = 0
    vehicle_time_boot_ms: int | None = None
    last_refusal: str | None = None
    counters: LinkCounters = LinkCounters()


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

    def send_setpoint(self, thrust_ms2: float, roll_rad: float, pitch_rad: float,
                      yaw_rad: float, time_boot_ms: int) -> bool:
        """Send one attitude + thrust setpoint; False (and counted) when refused."""
        ...

    def send_mocap(self, pose: Pose) -> bool:
        """Forward a mocap pose to the vehicle's estimator; False when not sent."""
        ...
