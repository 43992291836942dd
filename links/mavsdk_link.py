"""The vehicle link over MAVSDK 4.x (the direct C++ binding, asyncio API).

For users who run MAVSDK already; the pymavlink backend
(:class:`links.mavlink_link.MavlinkLink`) is the default. Same interface
(:class:`links.vehicle.VehicleLink`), same frames: our ``(T, roll, pitch, yaw)`` is
converted through :mod:`links.frames` to MAVSDK's NED/FRD degrees and 0..1 thrust.

Thread model: :meth:`MavsdkLink.connect` starts a thread running an asyncio loop;
MAVSDK's subscriptions run there as tasks and fill the telemetry; calls from other
threads are submitted to that loop. Commands block their caller for at most
``command_timeout_s``; :meth:`MavsdkLink.send_setpoint` does not block (it submits the
call and counts a failure when it completes).

What MAVSDK does differently, and how this backend degrades (explicitly):

- No lockstep. ``offboard.set_attitude`` has no ``time_boot_ms`` (MAVSDK stamps
  SET_ATTITUDE_TARGET itself) and MAVSDK re-sends the last setpoint at 20 Hz on its
  own clock, so the ``time_boot_ms`` argument is ignored and a lockstep SITL cannot
  be driven from here: use it in real time.
- Commands are MAVSDK's: it re-sends and times out by itself, so
  ``CommandResult.attempts`` is 1 (one MAVSDK call) and ``Telemetry.counters
  .commands_sent`` is None. MAVSDK's errors map to ``"DENIED"`` (COMMAND_DENIED*),
  ``"TIMEOUT"``, ``"UNSUPPORTED"``, ``"FAILED"``, or MAVSDK's own name
  (``"NO_SETPOINT_SET"``: MAVSDK refuses to start offboard before a setpoint; it does
  not ask the vehicle).
- Parse errors are MAVSDK's business: ``counters.bad_frames`` is None.
  ``messages_received``, heartbeat age and ``vehicle_time_boot_ms`` come from MAVSDK's
  ``mavlink_direct`` plugin (every message passes through it).
- No ``.tlog`` (MAVSDK has no traffic log); a ``tlog_path`` is refused.
- ``mode`` is MAVSDK's flight-mode enum mapped to our :class:`~links.modes.FlightMode`
  (RETURN_TO_LAUNCH -> RTL), ``landed_state`` its landed state to our
  :class:`~links.modes.LandedState` (TAKING_OFF -> TAKEOFF); a name we lack reads as
  ``UNKNOWN`` / ``UNDEFINED``.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import json
import math
import threading
from collections.abc import Callable, Coroutine
from typing import Any

from links import frames
from links.clock import Clock, MonotonicClock
from links.mocap.pose import Pose
from links.modes import FlightMode, LandedState
from links.transport import parse_address
from links.vehicle import (
    Battery,
    CommandResult,
    LinkCounts,
    LinkError,
    SetpointBook,
    SetpointLimits,
    Telemetry,
)

try:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.exceptions import MavsdkConnectionError
except ImportError:  # mavsdk < 4 (gRPC API) or not installed
    Mavsdk = None
    MavsdkConnectionError = ConnectionError  # never raised: no MAVSDK to raise it

_MODE_NAMES = {"RETURN_TO_LAUNCH": FlightMode.RTL, "FOLLOW_ME": FlightMode.FOLLOW_TARGET}
_LANDED = {"TAKING_OFF": LandedState.TAKEOFF}


def _flight_mode(name: str) -> FlightMode:
    """Our mode for MAVSDK's ``FlightMode`` member name."""
    if name in _MODE_NAMES:
        return _MODE_NAMES[name]
    return FlightMode(name) if name in FlightMode.__members__ else FlightMode.UNKNOWN


def _landed_state(name: str) -> LandedState:
    """Our landed state for MAVSDK's ``LandedState`` member name."""
    if name in _LANDED:
        return _LANDED[name]
    return LandedState(name) if name in LandedState.__members__ else LandedState.UNDEFINED


def mavsdk_url(address: str) -> str:
    """MAVSDK's URL for one of our connection strings (``udpin:H:P`` -> ``udpin://H:P``)."""
    a = parse_address(address)
    if a.kind == "serial":
        return f"serial://{a.device}:{a.baud}"
    return {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout"}[a.kind] + f"://{a.host}:{a.port}"


def _result_name(exc: Exception) -> str:
    result = getattr(exc, "result", None)
    name = getattr(getattr(result, "result", result), "name", None) or type(exc).__name__
    if name.startswith("COMMAND_DENIED"):
        return "DENIED"
    return name


class MavsdkLink:
    """A :class:`links.vehicle.VehicleLink` over MAVSDK 4.x; see the module docstring.

    Parameters
    ----------
    address
        Our connection string (``udpin:HOST:PORT``, ``udpout:...``, ``tcp:...``, serial).
    limits
        The box ``U`` every setpoint is checked against.
    clock
        Ages are measured on it (default: wall-clock monotonic).
    vehicle_thrust_max
        The vehicle's ``T_max`` (m/s^2) for the normalised thrust.
    link_timeout_s
        ``connected`` while the vehicle's last message (any type) is at most this old.
    command_timeout_s
        Longest wait for one MAVSDK command call (wall clock).
    tlog_path
        Must be None: MAVSDK writes no tlog.
    """

    wants_mocap = False
    """Poses are not forwarded: PX4 fuses external vision only when EKF2_EV_CTRL says so."""

    def __init__(
        self,
        address: str,
        *,
        limits: SetpointLimits,
        clock: Clock | None = None,
        vehicle_thrust_max: float = frames.DEFAULT_THRUST_MAX,
        link_timeout_s: float = 1.5,
        command_timeout_s: float = 5.0,
        tlog_path: object = None,
    ) -> None:
        if Mavsdk is None:
            raise LinkError(
                "the MAVSDK backend needs mavsdk>=4 (mavsdk.asyncio); pip install 'mavsdk>=4'"
            )
        if tlog_path is not None:
            raise LinkError(
                f"tlog_path = {tlog_path!r}: the MAVSDK backend cannot write a "
                "tlog; use the pymavlink backend"
            )
        if not (math.isfinite(vehicle_thrust_max) and vehicle_thrust_max >= limits.thrust_max):
            raise ValueError(
                f"vehicle_thrust_max = {vehicle_thrust_max!r} m/s^2 must be finite "
                f"and >= limits.thrust_max = {limits.thrust_max!r}"
            )
        self.url = mavsdk_url(address)
        self.limits, self.vehicle_thrust_max = limits, vehicle_thrust_max
        self.clock = clock or MonotonicClock()
        self.link_timeout_s, self.command_timeout_s = link_timeout_s, command_timeout_s
        self._lock = threading.Lock()
        self._fields: dict[str, Any] = {}
        self._texts: collections.deque[tuple[int, str]] = collections.deque(maxlen=16)
        self._text_count = self._messages = 0
        self._heartbeat_s: float | None = None
        self._message_s: float | None = None
        self._setpoints = SetpointBook(limits)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._mavsdk = None
        self._plugins: dict[str, Any] = {}
        self._tasks: list[asyncio.Task] = []

    # -- lifecycle --------------------------------------------------------------------

    def connect(self, timeout_s: float) -> bool:
        """Start MAVSDK on its loop thread and wait for an autopilot (at most ``timeout_s``).

        Raises :class:`links.vehicle.LinkError` when MAVSDK cannot open the connection
        (a serial device that is not there, a TCP port nobody listens on)."""
        if self._loop is None:
            self._loop = asyncio.new_event_loop()
            self._thread = threading.Thread(
                target=self._loop.run_forever, name="mavsdk", daemon=True
            )
            self._thread.start()
        try:
            return bool(self._call(self._connect(timeout_s), timeout_s + 2.0))
        except (concurrent.futures.TimeoutError, TimeoutError):
            return False
        except MavsdkConnectionError as exc:
            raise LinkError(f"MAVSDK cannot open {self.url}: {exc}") from exc

    def close(self) -> None:
        """Cancel the subscriptions, destroy MAVSDK, stop the loop thread (idempotent)."""
        loop, thread = self._loop, self._thread
        if loop is None:
            return
        try:
            self._call(self._shutdown(), 5.0)
        except (concurrent.futures.TimeoutError, TimeoutError, RuntimeError):
            pass
        loop.call_soon_threadsafe(loop.stop)
        if thread is not None:
            thread.join(timeout=5.0)
        loop.close()
        self._loop = self._thread = None

    # -- telemetry --------------------------------------------------------------------

    def telemetry(self) -> Telemetry:
        """The current snapshot (``bad_frames`` and ``commands_sent`` are None here)."""
        with self._lock:
            now = self.clock.now()
            age = None if self._message_s is None else now - self._message_s
            return Telemetry(
                connected=age is not None and age <= self.link_timeout_s,
                link_age_s=age,
                heartbeat_age_s=None if self._heartbeat_s is None else now - self._heartbeat_s,
                status_texts=tuple(self._texts),
                status_text_count=self._text_count,
                last_refusal=self._setpoints.last_refusal,
                counters=LinkCounts(
                    self._messages, None, self._setpoints.sent, self._setpoints.refused, None
                ),
                **self._fields,
            )

    # -- commands ---------------------------------------------------------------------

    def arm(self) -> CommandResult:
        """``action.arm()``."""
        return self._command("arm", "action", lambda p: p.arm())

    def disarm(self) -> CommandResult:
        """``action.disarm()``."""
        return self._command("disarm", "action", lambda p: p.disarm())

    def kill(self) -> CommandResult:
        """``action.kill()`` (MAVSDK sends the forced disarm, 21196)."""
        return self._command("kill", "action", lambda p: p.kill())

    def start_offboard(self) -> CommandResult:
        """``offboard.start()``: refused by MAVSDK itself before any setpoint."""
        return self._command("start_offboard", "offboard", lambda p: p.start())

    def hold(self) -> CommandResult:
        """``action.hold()`` (AUTO.LOITER)."""
        return self._command("hold", "action", lambda p: p.hold())

    def land(self) -> CommandResult:
        """``action.land()``."""
        return self._command("land", "action", lambda p: p.land())

    # -- setpoints and mocap ----------------------------------------------------------

    def send_setpoint(
        self,
        thrust_m_s2: float,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        time_boot_ms: int,
    ) -> bool:
        """``offboard.set_attitude`` from our frame, checked against ``U`` first.

        ``time_boot_ms`` is ignored (see the module docstring: no lockstep here).
        """
        from mavsdk.plugins.offboard import Attitude  # optional backend

        reason = self._setpoints.check(thrust_m_s2, roll_rad, pitch_rad, yaw_rad)
        if reason is None and "offboard" not in self._plugins:
            reason = "no vehicle connected"
        attitude = None
        if reason is None:
            try:
                roll, pitch, yaw = frames.euler_flu_to_ned([roll_rad, pitch_rad, yaw_rad])
                thrust = float(frames.thrust_to_norm(thrust_m_s2, self.vehicle_thrust_max))
                attitude = Attitude(
                    math.degrees(roll), math.degrees(pitch), math.degrees(yaw), thrust
                )
            except frames.FrameError as exc:
                reason = str(exc)
        if attitude is None:
            return self._setpoints.refuse(str(reason))
        future = asyncio.run_coroutine_threadsafe(
            self._plugins["offboard"].set_attitude(attitude), self._loop
        )
        future.add_done_callback(self._on_setpoint_done)
        return self._setpoints.accept()

    def send_mocap(self, pose: Pose) -> bool:
        """``mocap.set_attitude_position_mocap`` (NED, FRD in NED); False when not sent."""
        from mavsdk.plugins.mocap import (
            AttitudePositionMocap,
            Covariance,
            PositionBody,
            Quaternion,
        )

        if not pose.valid or "mocap" not in self._plugins:
            return False
        try:
            p = frames.world_flu_to_ned(pose.position_m)
            q = frames.quaternion_ned_frd_from_flu(frames.euler_from_quaternion(pose.q_wxyz))
        except frames.FrameError:
            return False
        message = AttitudePositionMocap(
            max(0, round(pose.t_s * 1e6)),
            Quaternion(*(float(c) for c in q)),
            PositionBody(float(p[0]), float(p[1]), float(p[2])),
            Covariance([math.nan]),
        )
        asyncio.run_coroutine_threadsafe(
            self._plugins["mocap"].set_attitude_position_mocap(message), self._loop
        )
        return True

    # -- internals --------------------------------------------------------------------

    def _call(self, coroutine: Coroutine, timeout_s: float) -> Any:
        if self._loop is None:
            coroutine.close()
            raise RuntimeError("the MAVSDK link is not connected")
        return asyncio.run_coroutine_threadsafe(coroutine, self._loop).result(timeout_s)

    def _command(self, name: str, plugin: str, call: Callable[[Any], Coroutine]) -> CommandResult:
        if plugin not in self._plugins:
            return CommandResult(False, "NOT_CONNECTED", 0, name)
        try:
            self._call(call(self._plugins[plugin]), self.command_timeout_s)
        except (concurrent.futures.TimeoutError, TimeoutError):
            return CommandResult(False, "TIMEOUT", 1, name)
        except Exception as exc:  # ActionError / OffboardError carry .result
            return CommandResult(False, _result_name(exc), 1, name)
        return CommandResult(True, "ACCEPTED", 1, name)

    def _on_setpoint_done(self, future: concurrent.futures.Future) -> None:
        if future.cancelled() or future.exception() is not None:
            self._setpoints.unsend(f"MAVSDK set_attitude failed: {future.exception()!r}")

    async def _connect(self, timeout_s: float) -> bool:
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.mocap import MocapAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        if "action" in self._plugins:
            return True
        if self._mavsdk is None:
            self._mavsdk = Mavsdk(
                Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            )
            await self._mavsdk.add_any_connection(self.url)
        system = await self._mavsdk.first_autopilot(timeout_s=max(0.01, timeout_s))
        if system is None:
            return False
        telemetry = TelemetryAsync(system)
        direct = MavlinkDirectAsync(system)
        self._plugins.update(
            action=ActionAsync(system),
            offboard=OffboardAsync(system),
            mocap=MocapAsync(system),
            telemetry=telemetry,
            direct=direct,
        )
        with self._lock:
            self._fields["system_id"] = await system.get_system_id()
        streams = {
            "armed": (telemetry.subscribe_armed, lambda v: {"armed": bool(v)}),
            "mode": (
                telemetry.subscribe_flight_mode,
                lambda v: {"mode": _flight_mode(v.name)},
            ),
            "attitude": (telemetry.subscribe_attitude_euler, self._attitude),
            "position": (telemetry.subscribe_position_velocity_ned, self._position),
            "battery": (telemetry.subscribe_battery, self._battery),
            "landed": (
                telemetry.subscribe_landed_state,
                lambda v: {"landed_state": _landed_state(v.name)},
            ),
            "text": (telemetry.subscribe_status_text, self._status_text),
            "direct": (lambda: direct.subscribe_message(""), self._raw),
        }
        loop = asyncio.get_running_loop()
        self._tasks = [loop.create_task(self._follow(f, on)) for f, on in streams.values()]
        return True

    async def _follow(self, subscribe: Callable, on: Callable[[Any], dict | None]) -> None:
        async for value in subscribe():
            update = on(value)
            if update:
                with self._lock:
                    self._fields.update(update)

    @staticmethod
    def _attitude(e) -> dict:
        roll, pitch, yaw = frames.euler_ned_to_flu(
            [math.radians(e.roll_deg), math.radians(e.pitch_deg), math.radians(e.yaw_deg)]
        )
        return {"attitude_rad": (float(roll), float(pitch), float(yaw))}

    @staticmethod
    def _position(pv) -> dict:
        p, v = pv.position, pv.velocity
        pos = frames.world_ned_to_flu([p.north_m, p.east_m, p.down_m])
        vel = frames.world_ned_to_flu([v.north_m_s, v.east_m_s, v.down_m_s])
        return {
            "position_m": tuple(float(c) for c in pos),
            "velocity_m_s": tuple(float(c) for c in vel),
        }

    @staticmethod
    def _battery(b) -> dict | None:
        if not math.isfinite(b.voltage_v):
            return None
        remaining = b.remaining_percent / 100.0 if math.isfinite(b.remaining_percent) else None
        return {"battery": Battery(float(b.voltage_v), remaining)}

    def _status_text(self, s) -> None:
        with self._lock:
            # MAVSDK's StatusTextType runs DEBUG 0 .. EMERGENCY 7, MAV_SEVERITY the other way
            self._texts.append((7 - int(s.type), s.text))
            self._text_count += 1

    def _raw(self, message) -> dict | None:
        now = self.clock.now()
        update: dict[str, Any] = {}
        with self._lock:
            self._messages += 1
            self._message_s = now
            if message.message_name == "HEARTBEAT":
                self._heartbeat_s = now
        if '"time_boot_ms"' in message.fields_json:
            try:
                fields = json.loads(message.fields_json)
                update["vehicle_time_boot_ms"] = int(fields["time_boot_ms"])
            except (ValueError, KeyError, TypeError):
                pass
        if message.message_name == "ATTITUDE" and "vehicle_time_boot_ms" in update:
            update["attitude_time_ms"] = update["vehicle_time_boot_ms"]
        if message.message_name == "LOCAL_POSITION_NED" and "vehicle_time_boot_ms" in update:
            update["position_time_ms"] = update["vehicle_time_boot_ms"]
        return update

    async def _shutdown(self) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks = []
        self._plugins.clear()
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
