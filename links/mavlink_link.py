"""The vehicle link over pymavlink: the default :class:`links.vehicle.VehicleLink` backend.

Thread model: :meth:`MavlinkLink.connect` starts one receive thread, which reads the
transport (``select`` with a 50 ms bound), parses, updates the telemetry, matches
COMMAND_ACKs and sends the GCS HEARTBEAT at 1 Hz. Any thread may send: outgoing
frames go through one lock (sequence number, transport, tlog). Commands block their
caller; one command is in flight at a time, except a kill: its first transmission goes
out at once, ahead of a command still waiting for its ack.

Clocks: ages (``link_age_s``, ``heartbeat_age_s``) are measured on the station's
``clock``. An attempt of a command ends when ``command_timeout_s`` has passed on either
clock: the wall clock, so that a lockstep simulation frozen before its first mocap frame
cannot make a command wait for ever; the station's clock, so that in lockstep, where
simulated time may run many times faster than real time, a lost command is re-sent
after the same simulated delay as in real time. The GCS HEARTBEAT goes out when a
second has passed on either clock.

Lockstep: pass the mocap frame's ``time_boot_ms`` (:func:`links.vehicle.echo_time_boot_ms`)
to :meth:`MavlinkLink.send_setpoint`; it is sent unchanged in SET_ATTITUDE_TARGET.

Streams: ``stream_intervals_us`` asks the vehicle at first contact, with
MAV_CMD_SET_MESSAGE_INTERVAL, to change how often it sends a message (-1: not at all),
as MAVSDK and QGroundControl ask for the streams they want; the station turns off the
ones PX4 sends by default that it never reads (:data:`links.mavlink_telemetry.UNREAD_STREAMS`),
which the vehicle would otherwise encode, and the station parse and log, for nothing.
Each request waits for its COMMAND_ACK before :meth:`MavlinkLink.connect` returns, so a
lockstep vehicle, frozen at t = 0 until the mocap streams, applies it before its first
message of simulation time; the results are kept in :attr:`MavlinkLink.stream_requests`.

Signing: with ``signing_key`` everything sent is signed and only signed frames are
accepted (:mod:`links.signing`); :meth:`MavlinkLink.rejected` counts what was refused.

Why :class:`MavlinkLink` stays one class: its parts (lifecycle, commands with their ack
matching and retries, setpoints, the receive loop, the ``.tlog``) share one set of locks,
one encoder with its sequence number, one parser and one pending command; as mixins in
other modules they would each reach into the others' private state. What needs none of
that lives apart: the COMMAND_LONG vocabulary and the pending command
(:mod:`links.mavlink_commands`), cutting received bytes into messages
(:mod:`links.mavlink_framing`), the telemetry it decodes
(:mod:`links.mavlink_telemetry`), the transports (:mod:`links.transport`), the signing
(:mod:`links.signing`), the ``.tlog`` writer (:mod:`links.tlog`) and the frames
(:mod:`links.frames`). The names this module had before that split (``FORCE_MAGIC``,
``RESULT_NAMES``, ``parse_address`` ...) are still importable from it.
"""

from __future__ import annotations

import contextlib
import math
import selectors
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import all as mavlink

from links import frames
from links.background_writer import BackgroundWriteError
from links.clock import Clock, MonotonicClock
from links.mavlink_commands import (
    ACK_POLL_S,
    FORCE_MAGIC,
    RESULT_NAMES,
    PendingCommand,
    check_stream_intervals,
    command_long_params,
    result_name,
)
from links.mavlink_framing import parse_frames, readable
from links.mavlink_telemetry import TelemetryTracker, is_vehicle_heartbeat
from links.mocap.pose import Pose
from links.modes import FlightMode, px4_mode, set_mode_params
from links.signing import SigningMAVLink
from links.tlog import TlogWriter
from links.transport import LinkAddress, Transport, open_transport, parse_address
from links.vehicle import (
    CommandResult,
    LinkCounts,
    SetpointBook,
    SetpointLimits,
    Telemetry,
    check_command_policy,
)

__all__ = [
    "ACK_POLL_S",
    "FORCE_MAGIC",
    "IGNORE_BODY_RATES",
    "POLL_S",
    "RESULT_NAMES",
    "LinkAddress",
    "MavlinkLink",
    "parse_address",
]

IGNORE_BODY_RATES = 0b0000_0111
"""SET_ATTITUDE_TARGET type_mask: ignore roll, pitch and yaw body rates."""

POLL_S = 0.05
"""The receive thread's bound on one wait for bytes (s)."""


class MavlinkLink:
    """A MAVLink 2 vehicle link over UDP, TCP or serial.

    Parameters
    ----------
    address
        A connection string (:mod:`links.transport`): ``udpin:HOST:PORT``,
        ``udpout:HOST:PORT``, ``udp:`` (= udpin), ``tcp:HOST:PORT``, ``/dev/tty..:BAUD``.
    limits
        The box ``U`` every setpoint is checked against.
    clock
        The station's clock (default: wall-clock monotonic).
    vehicle_thrust_max
        The vehicle's ``T_max`` (m/s^2): MAVLink thrust is ``T / vehicle_thrust_max``.
        Must be at least ``limits.thrust_max``.
    system_id, component_id
        Our MAVLink address (a GCS: 255, 190).
    target_system
        Only this vehicle; None: the first autopilot whose HEARTBEAT arrives.
    tlog_path
        Where to write the ``.tlog`` of all traffic; None: no tlog.
    link_timeout_s
        ``Telemetry.connected`` while the vehicle's last message (any type) is at most
        this old.
    command_timeout_s, command_attempts
        Per-attempt wait for a COMMAND_ACK and the number of attempts: an attempt ends
        after ``command_timeout_s`` on the station's clock or ``command_wall_timeout_s``
        of wall clock, whichever comes first.
    command_wall_timeout_s
        The wall-clock bound of an attempt; None: ``command_timeout_s``. A lockstep
        station sets it longer, so that only simulation time decides a retry (a loaded
        machine would otherwise retry at a different simulation time in every run).
    signing_key
        The 32-byte MAVLink 2 signing key (:mod:`links.signing`); None: no signing.
    stream_intervals_us
        Message id -> interval (µs; -1 off, 0 the vehicle's default) requested once, at
        first contact (module docstring); empty: the vehicle's streams are left alone.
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
        system_id: int = 255,
        component_id: int = 190,
        target_system: int | None = None,
        tlog_path: str | Path | None = None,
        link_timeout_s: float = 1.5,
        command_timeout_s: float = 0.5,
        command_attempts: int = 3,
        command_wall_timeout_s: float | None = None,
        signing_key: bytes | None = None,
        stream_intervals_us: Mapping[int, float] | None = None,
    ) -> None:
        self.address = parse_address(address)
        self.stream_intervals_us = check_stream_intervals(stream_intervals_us)
        self.stream_requests: tuple[CommandResult, ...] = ()
        """The answers to the ``stream_intervals_us`` requests, once connected."""
        self._streams_requested = False
        if not (math.isfinite(vehicle_thrust_max) and vehicle_thrust_max >= limits.thrust_max):
            raise ValueError(
                f"vehicle_thrust_max = {vehicle_thrust_max!r} m/s^2 must be finite "
                f"and >= limits.thrust_max = {limits.thrust_max!r}"
            )
        check_command_policy(command_timeout_s, command_attempts)
        if command_wall_timeout_s is None:
            command_wall_timeout_s = command_timeout_s
        check_command_policy(command_wall_timeout_s, command_attempts)
        self.command_wall_timeout_s = command_wall_timeout_s
        self.limits = limits
        self.clock = clock or MonotonicClock()
        self.vehicle_thrust_max = vehicle_thrust_max
        self.target_system = target_system
        self.command_timeout_s = command_timeout_s
        self.command_attempts = command_attempts
        self._tlog_path = None if tlog_path is None else Path(tlog_path)
        self._encoder = SigningMAVLink(signing_key, system_id, component_id)
        self._parser = SigningMAVLink(signing_key)
        self._not_vehicle = 0
        self._parser.robust_parsing = True
        self._tracker = TelemetryTracker(self.clock, link_timeout_s)
        self._send_lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._command_lock = threading.Lock()
        self._ack = threading.Condition()
        self._pending: PendingCommand | None = None
        self._vehicle: tuple[int, int] | None = None
        self._vehicle_seen = threading.Event()
        self._setpoints = SetpointBook(limits)
        self._commands_sent = 0
        self._transport: Transport | None = None
        self._tlog: TlogWriter | None = None
        self.tlog_failure: str | None = None
        """Why the ``.tlog`` ended early (a failed write), or None (:meth:`_log_frame`)."""
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._armed = False
        self._reading = threading.Condition()  # the receive thread between read and handled
        self._read_busy = False
        self.receive_error: str | None = None
        """Why the receive thread ended early (the transport failed), or None."""

    # -- lifecycle --------------------------------------------------------------------

    def connect(self, timeout_s: float) -> bool:
        """Open the transport, start the receive thread, wait for a vehicle HEARTBEAT.

        Returns False when none arrives within ``timeout_s`` (the link stays open and
        keeps listening). Raises :class:`links.vehicle.LinkError` when the transport
        cannot be opened (it names the address). The first time a vehicle is heard, the
        ``stream_intervals_us`` requests go out and are answered (or time out) before
        this returns True; a refused one leaves that stream as the vehicle had it
        (:attr:`stream_requests` says which).
        """
        deadline = time.monotonic() + max(0.0, timeout_s)
        if self._transport is None:
            self._transport = open_transport(self.address, timeout_s)
            if self._tlog_path is not None:
                self._tlog = TlogWriter(self._tlog_path)
            self._stop.clear()
            self._thread = threading.Thread(
                target=self._receive_loop, name=f"mavlink-{self.address}", daemon=True
            )
            self._thread.start()
        while not self._vehicle_seen.is_set():
            self._send_heartbeat()
            # A nudge: a vehicle that only beats once a second answers this at once.
            self._send(
                self._encoder.command_long_encode(
                    self.target_system or 0,
                    0,
                    mavlink.MAV_CMD_REQUEST_MESSAGE,
                    0,
                    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
            with self._state_lock:
                self._commands_sent += 1
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return False
            self._vehicle_seen.wait(min(0.2, remaining))
        if not self._streams_requested:
            self._streams_requested = True
            self.stream_requests = tuple(
                self.command_long(
                    f"set_message_interval {mavlink.mavlink_map[message_id].msgname}",
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    float(message_id),
                    float(interval_us),
                )
                for message_id, interval_us in self.stream_intervals_us.items()
            )
        return True

    def close(self) -> None:
        """Stop the receive thread, close the transport and the tlog (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._send_lock:
            if self._transport is not None:
                self._transport.close()
                self._transport = None
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def local_address(self) -> str:
        """``HOST:PORT`` the transport is bound to (``""`` before :meth:`connect`)."""
        return "" if self._transport is None else self._transport.local_address()

    @property
    def tlog_path(self) -> Path | None:
        """The ``.tlog`` file, or None."""
        return self._tlog_path

    @property
    def tlog_queue_full(self) -> int:
        """Frames that waited for room in the ``.tlog`` writer's queue (none is dropped)."""
        tlog = self._tlog
        return 0 if tlog is None else tlog.queue_full_waits

    # -- telemetry --------------------------------------------------------------------

    def wait_received(self, timeout_s: float) -> bool:
        """Wait until what the transport already holds has been read and handled by the
        receive thread (at most ``timeout_s`` of wall clock); False on timeout or when
        no receive thread runs.

        Lockstep: the SITL sends every message of simulation time up to a frame before
        the frame, so after this the telemetry is the vehicle's as of that frame, not
        as far as the receive thread happened to get (``docs/architecture.md``, Timing).
        """
        transport, thread = self._transport, self._thread
        if transport is None or thread is None or not thread.is_alive():
            return False
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._reading:
            while self._read_busy or readable(transport):
                remaining = deadline - time.monotonic()
                if remaining <= 0.0 or not thread.is_alive():
                    return False
                self._reading.wait(min(remaining, POLL_S))
        return True

    def telemetry(self) -> Telemetry:
        """The current :class:`links.vehicle.Telemetry` snapshot."""
        book = self._setpoints
        with self._state_lock:
            counters = LinkCounts(0, 0, book.sent, book.refused, self._commands_sent)
        return self._tracker.snapshot(counters, book.last_refusal)

    def rejected(self) -> dict[str, int]:
        """Refused inbound frames by reason: signing's, not our vehicle's, invalid values."""
        return {
            **self._parser.rejects,
            "not_vehicle": self._not_vehicle,
            "invalid_value": self._tracker.invalid,
        }

    # -- commands ---------------------------------------------------------------------

    def arm(self) -> CommandResult:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM, param1 = 1)."""
        return self.command_long("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def disarm(self) -> CommandResult:
        """Disarm (param1 = 0); the vehicle refuses it in the air."""
        return self.command_long("disarm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)

    def kill(self) -> CommandResult:
        """Forced disarm (param2 = 21196): motors off at once, in the air too."""
        return self.command_long(
            "kill", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, float(FORCE_MAGIC), urgent=True
        )

    def start_offboard(self) -> CommandResult:
        """DO_SET_MODE OFFBOARD; PX4 denies it unless setpoints are streaming already."""
        return self.set_mode(FlightMode.OFFBOARD, "start_offboard")

    def hold(self) -> CommandResult:
        """DO_SET_MODE AUTO.LOITER (HOLD)."""
        return self.set_mode(FlightMode.HOLD, "hold")

    def land(self) -> CommandResult:
        """MAV_CMD_NAV_LAND here (NaN = current yaw and position)."""
        nan = math.nan
        return self.command_long(
            "land", mavlink.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0, nan, nan, nan, nan
        )

    def set_mode(self, mode: FlightMode | str, name: str | None = None) -> CommandResult:
        """DO_SET_MODE to a PX4 mode (``FlightMode.OFFBOARD``, or its name ``"POSCTL"``...)."""
        params = set_mode_params(px4_mode(mode), self._armed)
        return self.command_long(name or f"set_mode {mode}", mavlink.MAV_CMD_DO_SET_MODE, *params)

    def command_long(
        self, name: str, command: int, *params: float, urgent: bool = False
    ) -> CommandResult:
        """Send COMMAND_LONG ``command`` and wait for its ACK, retrying on silence.

        Each attempt waits ``command_timeout_s`` (on either clock: module docstring) for
        a COMMAND_ACK with this command id from the vehicle; IN_PROGRESS extends the
        wait. Re-sends carry an incremented ``confirmation``, and vehicles treat them
        idempotently. ``urgent``: one transmission at once, before waiting for a
        command in flight to end (the kill).
        """
        if self._vehicle is None:
            return CommandResult(False, "NOT_CONNECTED", 0, name)
        p = command_long_params(params)
        if urgent:
            self._send(self._encoder.command_long_encode(*self._vehicle, command, 0, *p))
            with self._state_lock:
                self._commands_sent += 1
        with self._command_lock:
            pending = PendingCommand(command)
            with self._ack:
                self._pending = pending
            try:
                for attempt in range(1, self.command_attempts + 1):
                    target_system, target_component = self._vehicle
                    deadline = self._ack_deadline()  # before the frame can be answered
                    pending.station_deadline = deadline[1]
                    self._send(
                        self._encoder.command_long_encode(
                            target_system, target_component, command, attempt - 1, *p
                        )
                    )
                    with self._state_lock:
                        self._commands_sent += 1
                    with self._ack:
                        while True:
                            if pending.result == mavlink.MAV_RESULT_IN_PROGRESS:
                                pending.result = None
                                deadline = self._ack_deadline()
                                pending.station_deadline = deadline[1]
                            if pending.result is not None:
                                result = result_name(pending.result)
                                return CommandResult(result == "ACCEPTED", result, attempt, name)
                            remaining = deadline[0] - time.monotonic()
                            if remaining <= 0.0 or self.clock.now() >= deadline[1]:
                                break
                            self._ack.wait(min(remaining, ACK_POLL_S))
                return CommandResult(False, "TIMEOUT", self.command_attempts, name)
            finally:
                with self._ack:
                    self._pending = None

    def _ack_deadline(self) -> tuple[float, float]:
        """When an attempt ends: ``(wall clock, station clock)``, whichever comes first."""
        return (
            time.monotonic() + self.command_wall_timeout_s,
            self.clock.now() + self.command_timeout_s,
        )

    def awaiting_answer(self) -> bool:
        """Whether a command waits for an answer that has not come, in an attempt not yet
        over on the station's clock: what a lockstep station waits for before reading
        the results of its actions, so that an answer is
        taken at the same tick in every run."""
        with self._ack:
            pending = self._pending
            return (
                pending is not None
                and pending.result is None
                and self.clock.now() < pending.station_deadline
            )

    # -- setpoints and mocap ----------------------------------------------------------

    def send_setpoint(
        self,
        thrust_m_s2: float,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        time_boot_ms: int,
    ) -> bool:
        """Send SET_ATTITUDE_TARGET from our ``(T, roll, pitch, yaw)``, checked against ``U``.

        The attitude goes out as the LOCAL_NED -> BODY_FRD quaternion and the thrust as
        ``T / vehicle_thrust_max`` (:func:`links.frames.attitude_target_from_flu`), body
        rates ignored (type_mask 7). Not finite, outside ``limits``, a ``time_boot_ms``
        that is no uint32, or no vehicle to send to: nothing is sent, the refusal is
        counted (``Telemetry.counters.setpoints_refused``, reason in
        ``Telemetry.last_refusal``) and False returned.
        """
        reason = self._setpoints.check(thrust_m_s2, roll_rad, pitch_rad, yaw_rad)
        if reason is None and not (
            isinstance(time_boot_ms, int) and 0 <= time_boot_ms <= 2**32 - 1
        ):
            reason = f"time_boot_ms = {time_boot_ms!r} is not a uint32"
        if reason is None and self._vehicle is None:
            reason = "no vehicle connected"
        target = None
        if reason is None:
            try:
                target = frames.attitude_target_from_flu(
                    thrust_m_s2, roll_rad, pitch_rad, yaw_rad, self.vehicle_thrust_max
                )
            except frames.FrameError as exc:
                reason = str(exc)
        if target is None:
            return self._setpoints.refuse(str(reason))
        system, component = self._vehicle
        msg = self._encoder.set_attitude_target_encode(
            time_boot_ms,
            system,
            component,
            IGNORE_BODY_RATES,
            [float(c) for c in target.q_ned_frd],
            0.0,
            0.0,
            0.0,
            target.thrust_norm,
        )
        if self._send(msg):
            return self._setpoints.accept()
        return self._setpoints.refuse("the transport could not send")

    def send_mocap(self, pose: Pose) -> bool:
        """Forward a valid pose as ATT_POS_MOCAP (NED, FRD in NED); False when not sent."""
        if not pose.valid:
            return False
        try:
            position = frames.world_flu_to_ned(pose.position_m)
            q = frames.quaternion_ned_frd_from_flu(frames.euler_from_quaternion(pose.q_wxyz))
        except frames.FrameError:
            return False
        msg = self._encoder.att_pos_mocap_encode(
            max(0, round(pose.t_s * 1e6)),
            [float(c) for c in q],
            float(position[0]),
            float(position[1]),
            float(position[2]),
        )
        return self._send(msg)

    # -- internals --------------------------------------------------------------------

    def _send(self, msg: mavlink.MAVLink_message) -> bool:
        with self._send_lock:
            if self._transport is None:
                return False
            buf = msg.pack(self._encoder)
            self._encoder.seq = (self._encoder.seq + 1) % 256
            ok = self._transport.write(buf)
            if ok and self._tlog is not None:
                self._log_frame(buf)
            return ok

    def _log_frame(self, frame: bytes) -> None:
        """Append ``frame`` (one sent) to the ``.tlog``. A failed write (a full disk)
        ends the ``.tlog``, never the link: a frame the vehicle must get, or the receive
        thread that hears it, does not wait on the log. The failure is kept in
        :attr:`tlog_failure` for the station to report; the frames after it are not
        logged."""
        tlog = self._tlog
        if tlog is not None:
            self._logged(tlog, tlog.write, frame)

    def _log_frames(self, frames: list[bytes]) -> None:
        """Append ``frames`` (one datagram's, received) to the ``.tlog`` in one hand-over,
        as :meth:`_log_frame` each."""
        tlog = self._tlog
        if tlog is not None and frames:
            self._logged(tlog, tlog.write_many, frames)

    def _logged(self, tlog: TlogWriter, write: Callable[[Any], None], data: Any) -> None:
        try:
            write(data)
        except BackgroundWriteError as exc:
            self._tlog = None
            self.tlog_failure = f"{exc}; the .tlog ends there"
            with contextlib.suppress(BackgroundWriteError):
                tlog.close()

    def _send_heartbeat(self) -> None:
        self._send(
            self._encoder.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        )

    def _receive_loop(self) -> None:
        transport = self._transport
        if transport is None:
            return
        selector = selectors.DefaultSelector()
        selector.register(transport.fileno(), selectors.EVENT_READ)
        beat_wall, beat_clock = time.monotonic(), self.clock.now()
        try:
            while not self._stop.is_set():
                if selector.select(POLL_S):
                    with self._reading:
                        self._read_busy = True
                    try:
                        for chunk in transport.read():
                            self._on_bytes(chunk, transport.datagrams)
                    finally:
                        with self._reading:
                            self._read_busy = False
                            self._reading.notify_all()
                now_wall, now_clock = time.monotonic(), self.clock.now()
                if now_wall - beat_wall >= 1.0 or now_clock - beat_clock >= 1.0:
                    beat_wall, beat_clock = now_wall, now_clock
                    self._send_heartbeat()
        except (OSError, ValueError) as exc:  # the transport failed under us
            if not self._stop.is_set():
                self.receive_error = f"{self.address}: {exc}"
        finally:
            selector.close()

    def _on_bytes(self, data: bytes, datagram: bool) -> None:
        good, bad = parse_frames(self._parser, data, datagram)
        if bad:
            self._tracker.count_bad(bad)
        if self._tlog is not None:  # each logged before any is handled, as they came
            self._log_frames([msg.get_msgbuf() for msg in good])
        for msg in good:
            self._on_message(msg)

    def _on_message(self, msg: mavlink.MAVLink_message) -> None:
        if self._vehicle is None:
            if not is_vehicle_heartbeat(msg) or (
                self.target_system is not None and msg.get_srcSystem() != self.target_system
            ):
                return
            self._vehicle = (msg.get_srcSystem(), msg.get_srcComponent())
        kind = msg.get_type()
        if msg.get_srcSystem() != self._vehicle[0] or (
            kind == "HEARTBEAT" and msg.type == mavlink.MAV_TYPE_GCS
        ):
            self._not_vehicle += 1
            return
        if kind == "HEARTBEAT":
            self._armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self._tracker.on_message(msg)
        if kind == "HEARTBEAT":
            self._vehicle_seen.set()
        elif kind == "COMMAND_ACK":
            with self._ack:
                pending = self._pending
                ours = getattr(msg, "target_system", 0) in (0, self._encoder.srcSystem)
                if pending is not None and msg.command == pending.command and ours:
                    pending.result = msg.result
                    self._ack.notify_all()
