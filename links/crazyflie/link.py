"""The vehicle link to a Crazyflie over cflib: the ``crazyflie`` backend of ``VehicleLink``.

URIs are cflib's: ``radio://0/80/2M/E7E7E7E7E7`` (Crazyradio), ``udp://127.0.0.1:PORT``
(the bundled SITL; cflib >= 0.1.32's UDP format), ``usb://0``.

What each protocol method does on a Crazyflie (firmware 2026.08, CRTP protocol 12)
------------------------------------------------------------------------------------
``connect``
    ``Crazyflie.open_link(uri)``; waits for ``fully_connected`` (TOCs and every parameter
    value read: ``param.set_value`` needs it) at most ``timeout_s`` of wall clock, else
    closes and returns False (cflib never retries a lost reply, so a half-open link is
    not kept). Then writes the estimator, the controller, the attitude modes and the
    external pose's deviations, each confirmed by the vehicle's echo, and starts two log
    blocks at 20 Hz (which and why: :mod:`links.crazyflie.vehicle_setup`; what they say:
    :mod:`links.crazyflie.telemetry`).
``send_setpoint``
    :func:`links.vehicle.check_setpoint` first, through the link's
    :class:`links.vehicle.SetpointBook` as in both MAVLink links (counted process-wide;
    a refusal sends nothing, is counted in ``setpoints_refused`` and returns False).
    Then exactly one packet: while the station streams (after
    :meth:`CrazyflieLink.start_offboard`), ``Commander.send_setpoint`` with the legacy
    attitude setpoint, the first one with zero thrust (the firmware's thrust lock opens
    on a 0, ``crtp_commander_rpyt.c``);
    otherwise ``Commander.send_notify_setpoint_stop()``, which flies nothing (the
    high-level commander keeps the priority: idle, landing or hovering) and keeps the
    commander watchdog fed. So setpoints outside "offboard" are not flown, as PX4
    ignores them outside OFFBOARD, and every call answers a lockstep frame.
``send_mocap``
    ``Extpos.send_extpose(x, y, z, qx, qy, qz, qw)`` (port 6, channel 1) for every valid
    pose: the mocap world is the Crazyflie's world (both x forward, y left, z up), so the
    Kalman estimator shares the station's frame.
``arm``
    ``kalman.resetEstimation`` 1 then 0, waits until the on-board estimate is within
    ``estimate_tolerance_m`` of the last pose sent (if any was;
    :func:`links.crazyflie.vehicle_setup.reset_estimator`), then
    ``Supervisor.send_arming_request(True)`` and waits for the vehicle's answer (9:1
    ``81 success armed``): ACCEPTED or DENIED, TIMEOUT after every attempt. A brushed
    Crazyflie arms itself (auto-arming); the request is then a no-op that says yes.
``disarm``
    DENIED while the motors run (b4) with the on-board height above
    ``disarm_max_height_m`` or unknown: the firmware would cut the motors in the air.
    Else ``send_notify_setpoint_stop()`` (streaming ends without the watchdog tripping,
    the idle high-level commander's null setpoints stop the motors), then, once the
    firmware no longer says "flying" (b4 clear: no motor above idle for 2 s, its state
    Landed), ``send_arming_request(False)``. Never before: a disarm in the firmware's
    Flying state is its free-fall exception, motors off and **locked until a reboot**
    (``transitionsFlying`` in ``src/modules/src/supervisor_state_machine.c``), so a
    disarm right at touch-down would lock every Crazyflie the station lands. DENIED
    when b4 does not clear within ``motors_idle_timeout_s``.
``kill``
    ``Supervisor.send_emergency_stop()``: motors off at once, in the air too; the
    firmware then stays locked until a reboot. ACCEPTED once the vehicle reports locked.
``start_offboard``
    The Crazyflie has no offboard mode: the ground station takes the low-level commander.
    DENIED unless the vehicle can fly (``supervisor.info`` b3) and is armed; else the
    link begins streaming (the next setpoint is the zero-thrust unlock).
``hold``
    ``send_notify_setpoint_stop()`` then ``HighLevelCommander.takeoff(z, d, yaw=None)``
    with ``z`` the on-board estimate's height: the firmware plans a take-off from where
    the vehicle is (``commanderRelaxPriority`` tells the planner the current state) to
    the same ``x, y`` at height ``z``, keeping its yaw, and hovers there. A take-off and
    not ``go_to(0, 0, 0, 0, relative=True)``: a take-off starts from the stopped planner
    that a low-level stream leaves behind (``plan_takeoff`` needs the planner idle, and
    every priority-2 setpoint stops it), and the bundled SITL refuses a go-to unless its
    planner already flies. Mode ``"HOLD"``; DENIED without an estimate.
``land``
    ``send_notify_setpoint_stop()`` then ``HighLevelCommander.land(0.0, d)``, ``d`` from
    the height at ``land_speed_m_s``: the vehicle's own landing (needs the Kalman
    estimator fed with poses). Mode ``"LAND"``; when it is down (not flying, b4) the link
    stops the planner (``HighLevelCommander.stop``: motors off) and drops the arming
    intent, so the station sees it disarmed, as after PX4's auto-disarm.
``close``
    ``send_notify_setpoint_stop()`` (never a bare end of stream: the firmware's watchdog
    would lock a vehicle that flew in the last 2 s), then closes the driver. Not
    ``Crazyflie.close_link()`` alone: it sends an all-zero legacy setpoint first, which
    takes the priority back from the high-level commander and then goes silent.

Commands confirm what they can: the supervisor's bitfield (9:0 ``0C`` -> ``8C u16``) is
asked for before start_offboard and after land, hold and kill. High-level commands
carry no acknowledgement in CRTP: land and hold are ACCEPTED when the bitfield shows the
high-level commander active (b8), "UNCONFIRMED" otherwise. The requests and their
answers meet in :mod:`links.crazyflie.supervisor_port`.

Lockstep (the SITL's contract, ``sitl/crazyflie/__init__.py``): CRTP has no timestamps;
a frame is released by the first *setpoint packet* (ports 3, 7, 8) after it. The
runtime answers each frame with one :meth:`send_setpoint` (one packet) after the pose's
:meth:`send_mocap` (not a setpoint packet), so ``time_boot_ms`` is not sent (checked as
a uint32 only). ``land`` and ``hold`` send two setpoint packets of their own (notify-stop
and the high-level command) and ``arm``'s parameter writes none: a land or hold may
release one frame early.

Counters: ``messages_received`` counts every packet from the vehicle (pings' echoes
too), ``bad_frames`` is None (cflib parses), ``commands_sent`` counts command and
parameter packets. :attr:`CrazyflieLink.latency_ms` is cflib's link-statistics latency
(95th percentile of the 15:0 echo round trip, ms).

What is here and what is apart: this module is the link's state and its protocol
methods, one class, because its commands, its setpoint stream and its teardown share
one ``Crazyflie`` object, its locks and its control state (who flies the vehicle now),
and each method's decisions are read best beside the others'. The parts that stand
alone are apart: the sign chain (:mod:`links.crazyflie.setpoint`), the thrust model
(:mod:`links.crazyflie.thrust`), the telemetry from log blocks
(:mod:`links.crazyflie.telemetry`), the supervisor port's requests and answers
(:mod:`links.crazyflie.supervisor_port`), the parameters and log blocks the link sets
up (:mod:`links.crazyflie.vehicle_setup`), cflib's import and URIs
(:mod:`links.crazyflie.cflib_driver`) and the waits on two clocks
(:mod:`links.crazyflie.deadline`).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from links.clock import Clock, MonotonicClock
from links.crazyflie.cflib_driver import URI_SCHEMES, default_toc_cache, load_cflib
from links.crazyflie.deadline import POLL_S, Deadline
from links.crazyflie.setpoint import ZERO_THRUST, RpytSetpoint, rpyt_from_flu
from links.crazyflie.supervisor_port import PORT_SUPERVISOR, SupervisorPort
from links.crazyflie.telemetry import (
    ARMED,
    CAN_FLY,
    FLYING,
    HL_ACTIVE,
    LOCKED,
    Control,
    CrazyflieTelemetry,
    Sample,
    armed_from,
)
from links.crazyflie.thrust import CRAZYFLIE_21, ThrustError, ThrustModel
from links.crazyflie.vehicle_setup import (
    configure_vehicle,
    connect_parameters,
    reset_estimator,
    set_param,
)
from links.mocap.pose import Pose
from links.vehicle import (
    UINT32_MAX,
    CommandResult,
    LinkCounts,
    LinkError,
    SetpointBook,
    SetpointLimits,
    Telemetry,
    check_command_policy,
)


class CrazyflieLink:
    """A :class:`links.vehicle.VehicleLink` to a Crazyflie over cflib (module docstring).

    Parameters
    ----------
    url
        A cflib URI (``radio://...``, ``udp://HOST:PORT``, ``usb://N``).
    limits
        The box ``U`` every setpoint is checked against; its ``thrust_max`` must not
        exceed the vehicle's ``thrust_model.thrust_max_m_s2``.
    clock
        The station's clock (default: wall-clock monotonic); ages are measured on it.
    thrust_model
        The vehicle's force-per-command model and mass (:mod:`links.crazyflie.thrust`).
    link_timeout_s
        ``Telemetry.connected`` while the last packet (any kind) is at most this old.
    command_timeout_s, command_attempts
        Per-attempt wait for a command's answer (either clock) and the attempts.
    ext_pos_std_m, ext_quat_std
        ``locSrv.extPosStdDev`` (m) and ``locSrv.extQuatStdDev`` (rad) for the poses.
    estimate_tolerance_m, estimate_timeout_s
        How close the on-board estimate must come to the last pose after the reset at
        :meth:`arm`, and within how long (either clock).
    land_speed_m_s, hold_duration_s
        The high-level land's mean descent speed and the hold's braking time.
    disarm_max_height_m
        Highest on-board height estimate (m) at which a disarm is taken while the motors
        run (a touch-down the station judged by its estimate).
    motors_idle_timeout_s
        How long a disarm waits (either clock; the wall clock 5 times as long) for the
        firmware's "flying" bit to clear after the motors stop (its hysteresis is 2 s).
    crazyflie_factory
        Makes the ``cflib.crazyflie.Crazyflie`` (tests pass a fake); default cflib's.
    rw_cache
        cflib's TOC cache directory: a vehicle whose TOC checksum is known connects
        without downloading its TOCs (seconds over the radio). Default
        :func:`links.crazyflie.cflib_driver.default_toc_cache`
        (``$XDG_CACHE_HOME/gs/cflib-toc``); ``""``: none.
    """

    wants_mocap = True
    """The station forwards every mocap pose (:meth:`send_mocap`): the Kalman estimator
    and the high-level land run on them."""

    def __init__(
        self,
        url: str,
        *,
        limits: SetpointLimits,
        clock: Clock | None = None,
        thrust_model: ThrustModel = CRAZYFLIE_21,
        link_timeout_s: float = 1.5,
        command_timeout_s: float = 0.5,
        command_attempts: int = 3,
        ext_pos_std_m: float = 0.01,
        ext_quat_std: float = 8e-3,
        estimate_tolerance_m: float = 0.05,
        estimate_timeout_s: float = 3.0,
        land_speed_m_s: float = 0.3,
        hold_duration_s: float = 1.0,
        disarm_max_height_m: float = 0.1,
        motors_idle_timeout_s: float = 3.0,
        crazyflie_factory: Callable[..., Any] | None = None,
        rw_cache: str | None = None,
    ) -> None:
        if not any(url.startswith(s) for s in URI_SCHEMES):
            raise LinkError(
                f"crazyflie url = {url!r}: a cflib URI starts with "
                f"{', '.join(URI_SCHEMES)} (e.g. radio://0/80/2M/E7E7E7E7E7)"
            )
        if limits.thrust_max > thrust_model.thrust_max_m_s2 * (1 + 1e-12):
            raise LinkError(
                f"thrust_max = {limits.thrust_max!r} m/s^2 exceeds what {thrust_model.name} "
                f"produces (T_max = {thrust_model.thrust_max_m_s2:.3f} m/s^2 at command "
                f"{thrust_model.command_cap}): set [vehicle].thrust_max <= "
                f"{math.floor(thrust_model.thrust_max_m_s2 * 100) / 100}"
            )
        check_command_policy(command_timeout_s, command_attempts)
        self.url = url
        self.limits = limits
        self.clock = clock or MonotonicClock()
        self.thrust_model = thrust_model
        self.command_timeout_s = command_timeout_s
        self.command_attempts = command_attempts
        self.ext_pos_std_m, self.ext_quat_std = ext_pos_std_m, ext_quat_std
        self.estimate_tolerance_m = estimate_tolerance_m
        self.estimate_timeout_s = estimate_timeout_s
        self.land_speed_m_s, self.hold_duration_s = land_speed_m_s, hold_duration_s
        self.disarm_max_height_m = disarm_max_height_m
        self.motors_idle_timeout_s = motors_idle_timeout_s
        self._factory = crazyflie_factory
        self._rw_cache = default_toc_cache() if rw_cache is None else (rw_cache or None)
        self._tracker = CrazyflieTelemetry(self.clock, link_timeout_s)
        self._lock = threading.Lock()  # counters, control state
        self._tx = threading.Lock()  # control decision + its packet, atomically
        self._command_lock = threading.Lock()
        self._supervisor = SupervisorPort(self._tracker, self.clock, self._count_commands)
        self._control = Control.IDLE
        self._unlock_pending = False
        self._armed_intent = False
        self._setpoints = SetpointBook(limits)
        self._commands = 0
        self._last_pose: Pose | None = None
        self._cf: Any = None
        self._log_configs: list[Any] = []
        self._fully_connected = threading.Event()
        self._failed: str | None = None
        self._lost: str | None = None
        self._latency_ms: float | None = None
        self.params_set: dict[str, float] = {}
        """The parameters :meth:`connect` wrote, as the vehicle echoed them."""

    # -- lifecycle --------------------------------------------------------------------

    def connect(self, timeout_s: float) -> bool:
        """Open the link, configure the vehicle, start the log blocks (module docstring).

        False when cflib is not fully connected within ``timeout_s`` (wall clock) or the
        connection failed (:attr:`connect_error` says why); the link is then closed.
        """
        if self._cf is not None and self._fully_connected.is_set() and self._lost is None:
            return True
        self._teardown()
        crtp, crazyflie_cls, _ = load_cflib()
        crtp.init_drivers()
        factory = self._factory or crazyflie_cls
        cf = factory(rw_cache=self._rw_cache)
        self._fully_connected.clear()
        self._failed = self._lost = None
        cf.fully_connected.add_callback(lambda uri: self._fully_connected.set())
        cf.connection_failed.add_callback(self._on_failed)
        cf.connection_lost.add_callback(self._on_lost)
        cf.packet_received.add_callback(self._on_packet)
        cf.add_port_callback(PORT_SUPERVISOR, self._supervisor.on_packet)
        cf.link_statistics.latency_updated.add_callback(self._on_latency)
        console = getattr(cf, "console", None)
        if console is not None:
            console.receivedChar.add_callback(self._tracker.on_console)
        self._cf = cf
        cf.open_link(self.url)
        deadline = time.monotonic() + max(0.0, timeout_s)
        while not self._fully_connected.is_set() and self._failed is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                self._failed = f"not fully connected within {timeout_s} s"
                break
            self._fully_connected.wait(min(0.05, remaining))
        if self._failed is not None:
            self._teardown()
            return False
        try:
            self._configure()
        except LinkError as exc:
            self._failed = str(exc)
            self._teardown()
            return False
        return True

    @property
    def connect_error(self) -> str | None:
        """Why the last :meth:`connect` failed, or None."""
        return self._failed

    @property
    def latency_ms(self) -> float | None:
        """cflib's link latency (95th percentile round trip of its pings), ms; None before
        the first."""
        return self._latency_ms

    def close(self) -> None:
        """End the stream without tripping the watchdog, close the link (idempotent)."""
        self._teardown()

    def __enter__(self) -> CrazyflieLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _teardown(self) -> None:
        cf = self._cf
        if cf is None:
            return
        with self._tx:
            self._control = Control.IDLE
            self._cf = None
            if getattr(cf, "link", None) is not None and self._fully_connected.is_set():
                try:
                    cf.commander.send_notify_setpoint_stop()
                except Exception:  # a dead driver must not stop the close
                    pass
        self._log_configs = []  # the vehicle's log reset at the next connect clears them
        driver = getattr(cf, "link", None)
        cf.link = None  # so close_link sends no zero setpoint after our notify-stop
        if driver is not None:
            driver.close()
        cf.close_link()
        self._fully_connected.clear()

    # -- telemetry --------------------------------------------------------------------

    def telemetry(self) -> Telemetry:
        """The current :class:`links.vehicle.Telemetry` (mapping: :mod:`.telemetry`)."""
        self._finish_landing()
        book = self._setpoints
        with self._lock:
            counters = LinkCounts(0, None, book.sent, book.refused, self._commands)
            control, intent = self._control, self._armed_intent
        tel = self._tracker.snapshot(control, intent, counters, book.last_refusal)
        if self._lost is not None or self._cf is None:
            return dataclasses.replace(tel, connected=False)
        return tel

    @property
    def control(self) -> str:
        """Who the link lets fly the vehicle (:class:`links.crazyflie.telemetry.Control`)."""
        return self._control

    # -- setpoints and mocap ----------------------------------------------------------

    def send_setpoint(
        self,
        thrust_m_s2: float,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        time_boot_ms: int,
    ) -> bool:
        """Check, convert and send one setpoint (module docstring); False when refused."""
        reason = self._setpoints.check(thrust_m_s2, roll_rad, pitch_rad, yaw_rad)
        if reason is None and not (
            isinstance(time_boot_ms, int) and 0 <= time_boot_ms <= UINT32_MAX
        ):
            reason = f"time_boot_ms = {time_boot_ms!r} is not a uint32"
        setpoint: RpytSetpoint | None = None
        if reason is None:
            try:
                setpoint = rpyt_from_flu(
                    thrust_m_s2, roll_rad, pitch_rad, yaw_rad, self.thrust_model
                )
            except ThrustError as exc:
                reason = str(exc)
        sent = False
        if reason is None:
            with self._tx:
                cf = self._cf
                if cf is None or not self._fully_connected.is_set():
                    reason = "no vehicle connected"
                else:
                    try:
                        if self._control == Control.STREAM:
                            if self._unlock_pending:
                                setpoint, self._unlock_pending = ZERO_THRUST, False
                            cf.commander.send_setpoint(
                                setpoint.roll_deg,
                                setpoint.pitch_deg,
                                setpoint.yaw_deg,
                                setpoint.thrust,
                            )
                        else:
                            cf.commander.send_notify_setpoint_stop()
                        sent = True
                    except Exception as exc:  # the driver failed
                        reason = f"cflib could not send: {exc}"
        if sent:
            return self._setpoints.accept()
        return self._setpoints.refuse(str(reason))

    def send_mocap(self, pose: Pose) -> bool:
        """Forward a valid pose as an external pose; False when not sent."""
        if not pose.valid:
            return False
        p, q = pose.position_m, pose.q_wxyz
        values = [float(c) for c in (*p, *q)]
        if not all(math.isfinite(c) for c in values):
            return False
        cf = self._cf
        if cf is None or not self._fully_connected.is_set():
            return False
        w, x, y, z = values[3:]
        try:
            cf.extpos.send_extpose(values[0], values[1], values[2], x, y, z, w)
        except Exception:
            return False
        self._last_pose = pose
        return True

    # -- commands ---------------------------------------------------------------------

    def arm(self) -> CommandResult:
        """Reset the estimator, check it converged, ask the supervisor to arm."""
        if not self._ready():
            return CommandResult(False, "NOT_CONNECTED", 0, "arm")
        with self._command_lock:
            if not self._reset_estimator():
                return CommandResult(False, "ESTIMATOR_NOT_CONVERGED", 0, "arm")
            with self._lock:
                self._armed_intent = True
            result = self._arming_request(True, "arm")
            if not result.accepted:
                with self._lock:
                    self._armed_intent = False
            return result

    def disarm(self) -> CommandResult:
        """Stop streaming (notify-stop) and disarm; DENIED in the air (module docstring)."""
        if not self._ready():
            return CommandResult(False, "NOT_CONNECTED", 0, "disarm")
        z = self._tracker.value("stateEstimate.z")
        motors_run = bool((self._tracker.info or 0) & FLYING)
        if motors_run and (z is None or z > self.disarm_max_height_m):
            return CommandResult(False, "DENIED", 0, "disarm")
        with self._command_lock:
            self._relax(Control.IDLE)
            idle = self._motors_idle()
            result = self._arming_request(False, "disarm") if idle else None
            with self._lock:  # the station sees it disarmed once the vehicle was asked
                self._armed_intent = False
            return result or CommandResult(False, "DENIED", 0, "disarm")

    def kill(self) -> CommandResult:
        """Emergency stop: motors off at once; the vehicle stays locked until rebooted."""
        cf = self._cf
        if cf is None:
            return CommandResult(False, "NOT_CONNECTED", 0, "kill")
        with self._tx:
            self._control = Control.IDLE
            cf.supervisor.send_emergency_stop()
        with self._lock:
            self._commands += 1
            self._armed_intent = False
        # In the air the firmware's supervisor locks the vehicle; on the ground the stop
        # only takes its motors away (pre-flight checks fail): either way it cannot fly.
        bits = self._confirm(lambda b: bool(b & LOCKED) or not b & (ARMED | CAN_FLY))
        return CommandResult(
            bits is not None, "ACCEPTED" if bits is not None else "UNCONFIRMED", 1, "kill"
        )

    def start_offboard(self) -> CommandResult:
        """Take the low-level commander: unlock the thrust, stream from now on."""
        if not self._ready():
            return CommandResult(False, "NOT_CONNECTED", 0, "start_offboard")
        bits = self._confirm(lambda b: bool(b & CAN_FLY) and armed_from(b, self._armed_intent))
        if bits is None:
            return CommandResult(False, "DENIED", 1, "start_offboard")
        with self._tx:
            if self._control != Control.STREAM:
                self._unlock_pending = True
            self._control = Control.STREAM
        return CommandResult(True, "ACCEPTED", 1, "start_offboard")

    def hold(self) -> CommandResult:
        """The high-level commander hovers the vehicle where it is (module docstring)."""
        if not self._ready():
            return CommandResult(False, "NOT_CONNECTED", 0, "hold")
        z = self._tracker.value("stateEstimate.z")
        if z is None:
            return CommandResult(False, "DENIED", 0, "hold")
        with self._command_lock:
            self._relax(Control.HOLD, lambda hl: hl.takeoff(z, self.hold_duration_s, yaw=None))
            return self._hl_result("hold")

    def land(self) -> CommandResult:
        """The high-level commander lands the vehicle below where it is."""
        if not self._ready():
            return CommandResult(False, "NOT_CONNECTED", 0, "land")
        z = self._tracker.value("stateEstimate.z")
        height = max(0.0, z) if z is not None else 1.0
        duration = max(1.0, height / self.land_speed_m_s)
        with self._command_lock:
            self._relax(Control.LAND, lambda hl: hl.land(0.0, duration))
            return self._hl_result("land")

    # -- internals --------------------------------------------------------------------

    def _ready(self) -> bool:
        return self._cf is not None and self._fully_connected.is_set() and self._lost is None

    def _relax(self, control: str, then: Callable[[Any], None] | None = None) -> None:
        """Hand the priority to the high-level commander and give it ``then``'s command,
        with no stream packet in between."""
        cf = self._cf
        if cf is None:
            return
        with self._tx:
            self._control = control
            cf.commander.send_notify_setpoint_stop()
            if then is not None:
                then(cf.high_level_commander)
        with self._lock:
            self._commands += 1 + (then is not None)

    def _hl_result(self, name: str) -> CommandResult:
        bits = self._confirm(lambda b: bool(b & HL_ACTIVE))
        return CommandResult(
            bits is not None, "ACCEPTED" if bits is not None else "UNCONFIRMED", 1, name
        )

    def _finish_landing(self) -> None:
        """After the high-level land, once the vehicle is down: planner off, disarmed."""
        info = self._tracker.info
        if self._control != Control.LAND or info is None or info & FLYING or info & HL_ACTIVE:
            return
        cf = self._cf
        if cf is None:
            return
        with self._tx:
            if self._control != Control.LAND:
                return
            self._control = Control.IDLE
            cf.high_level_commander.stop()
        with self._lock:
            self._commands += 1
            self._armed_intent = False

    def _motors_idle(self) -> bool:
        """Wait until the firmware's "flying" bit (b4) is clear (module docstring,
        ``disarm``); False when it is still set after ``motors_idle_timeout_s``."""
        timeout = self.motors_idle_timeout_s
        deadline = Deadline(self.clock, timeout, wall_timeout_s=5.0 * timeout)
        while (self._tracker.info or 0) & FLYING:
            if deadline.expired():
                return False
            time.sleep(POLL_S)
        return True

    def _count_commands(self, n: int) -> None:
        with self._lock:
            self._commands += n

    def _confirm(self, test: Callable[[int], bool]) -> int | None:
        """The supervisor's bitfield once ``test`` holds, None when the attempts ran out
        (:meth:`links.crazyflie.supervisor_port.SupervisorPort.confirm`)."""
        return self._supervisor.confirm(
            self._cf, test, attempts=self.command_attempts, timeout_s=self.command_timeout_s
        )

    def _arming_request(self, arm: bool, name: str) -> CommandResult:
        return self._supervisor.arming_request(
            self._cf, arm, name, attempts=self.command_attempts, timeout_s=self.command_timeout_s
        )

    def _reset_estimator(self) -> bool:
        """``kalman.resetEstimation`` 1, 0; then wait until the estimate meets the pose."""
        return reset_estimator(
            self._cf,
            self._set_param,
            self._tracker,
            lambda: self._last_pose,
            self.clock,
            tolerance_m=self.estimate_tolerance_m,
            timeout_s=self.estimate_timeout_s,
        )

    def _configure(self) -> None:
        configure_vehicle(
            self._cf,
            self.url,
            connect_parameters(self.ext_pos_std_m, self.ext_quat_std),
            self._set_param,
            self._on_log,
            self.params_set,
            self._log_configs,
        )

    def _set_param(self, name: str, value: float) -> float:
        """Write ``name`` and wait for the vehicle's echo; raises LinkError without one."""
        return set_param(
            self._cf,
            self.url,
            name,
            value,
            attempts=self.command_attempts,
            command_timeout_s=self.command_timeout_s,
            count_commands=self._count_commands,
        )

    # -- cflib callbacks (its receive thread) -----------------------------------------

    def _on_failed(self, uri: str, message: str) -> None:
        self._failed = f"{uri}: {message}"

    def _on_lost(self, uri: str, message: str) -> None:
        self._lost = f"{uri}: {message}"

    def _on_packet(self, packet: Any) -> None:
        self._tracker.on_packet()

    def _on_latency(self, latency_ms: float) -> None:
        self._latency_ms = float(latency_ms)

    def _on_log(self, timestamp: int, data: dict[str, float], conf: Any) -> None:
        self._tracker.on_sample(Sample(int(timestamp), dict(data)))
