"""PX4's flight modes, arming and failsafes as a pure class: time and inputs in, action out.

Like PX4's commander and its ``failsafe_test.cpp``, :class:`Commander` holds no
sockets, threads or clocks: every call passes ``now_s`` (simulation time), so tests
drive it with a fake clock.

Rules implemented (PX4 v1.14 behaviour, parameters in :class:`CommanderParams`):

- Arming needs the vehicle on the ground (or the force code 21196) and a battery
  above critical; in OFFBOARD it also needs a live setpoint stream. Disarming needs
  the vehicle on the ground, except the forced disarm (param2 = 21196), which is a
  kill: thrust is cut at once, in the air too. Repeated commands are idempotent
  (MAVSDK re-sends up to 4 times).
- Switching to OFFBOARD is DENIED unless a setpoint arrived in the last
  ``offboard_stream_max_age_s``. In OFFBOARD the latest ``SET_ATTITUDE_TARGET``
  drives the vehicle; outside it setpoints are only counted as "streaming".
- Offboard loss: no setpoint for ``offboard_loss_timeout_s`` (``COM_OF_LOSS_T``) while
  armed: failsafe HOLD (level, altitude hold) for ``failsafe_hold_s``, then LAND; each
  step announced by a STATUSTEXT. Disarmed, the mode just falls back to HOLD.
- HOLD (AUTO.LOITER, also POSCTL and ALTCTL with centred sticks): level attitude at
  the held heading, altitude held (see :mod:`sitl.onboard_control`); on the ground the
  motors idle. LAND (AUTO.LAND, MAV_CMD_NAV_LAND): level, sink at ``land_speed_m_s``.
- Land detection: armed, airborne since arming, then on the ground for
  ``disarm_land_s`` (``COM_DISARM_LAND``): disarm. Armed but never airborne for
  ``disarm_preflight_s`` (``COM_DISARM_PRFLT``): disarm.
- Battery: below ``battery_low_fraction`` a warning; below
  ``battery_critical_fraction`` in the air: LAND.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

from sitl import onboard_control as ctl
from sitl import quaternion as quat
from sitl.dynamics import AttitudeTarget, PlantState
from sitl.profiles import GRAVITY

FORCE_MAGIC = 21196
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces arming or disarming (PX4)."""

CMD_NAV_LAND = 21
CMD_DO_SET_MODE = 176
CMD_COMPONENT_ARM_DISARM = 400

MODE_FLAG_CUSTOM_MODE_ENABLED = 1


def param_int(param: float) -> int:
    """A COMMAND_LONG parameter as an integer; NaN ("unused", as MAVSDK sends) is 0."""
    return round(param) if math.isfinite(param) else 0


class MavResult(IntEnum):
    """``MAV_RESULT`` values used in COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class LandedState(IntEnum):
    """``MAV_LANDED_STATE`` values used in EXTENDED_SYS_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Severity(IntEnum):
    """``MAV_SEVERITY`` values used in STATUSTEXT."""

    CRITICAL = 2
    WARNING = 4
    NOTICE = 5
    INFO = 6


@dataclass(frozen=True)
class FlightMode:
    """A PX4 mode: ``main`` (1 MANUAL .. 7 STABILIZED) and, for AUTO, ``sub``."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode as PX4 encodes it: ``main << 16 | sub << 24``."""
        return (self.main << 16) | (self.sub << 24)


OFFBOARD = FlightMode(6)
HOLD = FlightMode(4, 3)  # AUTO.LOITER; MAVSDK calls it HOLD
LAND = FlightMode(4, 6)  # AUTO.LAND
POSCTL = FlightMode(3)
ALTCTL = FlightMode(2)
_ACCEPTED_MODES = (OFFBOARD, HOLD, LAND, POSCTL, ALTCTL)
_HOLD_LIKE = (HOLD, POSCTL, ALTCTL)


@dataclass(frozen=True)
class CommanderParams:
    """The autopilot's parameters (PX4 name and default where one exists)."""

    offboard_loss_timeout_s: float = 1.0  # COM_OF_LOSS_T, s
    offboard_stream_max_age_s: float = 0.5  # s, newest setpoint age that counts as streaming
    failsafe_hold_s: float = 1.0  # s, level hold before the failsafe lands
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED, m/s
    disarm_land_s: float = 2.0  # COM_DISARM_LAND, s
    disarm_preflight_s: float = 10.0  # COM_DISARM_PRFLT, s; 0 disables
    battery_low_fraction: float = 0.15  # BAT_LOW_THR
    battery_critical_fraction: float = 0.07  # BAT_CRIT_THR
    thrust_max: float = 2.0 * GRAVITY  # m/s^2, the vehicle's nominal T_max (hover = g / T_max)
    g: float = GRAVITY  # m/s^2

    def __post_init__(self) -> None:
        for name in (
            "offboard_loss_timeout_s",
            "offboard_stream_max_age_s",
            "land_speed_m_s",
            "thrust_max",
            "g",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"CommanderParams.{name} = {getattr(self, name)!r} must be > 0")
        for name in ("failsafe_hold_s", "disarm_land_s", "disarm_preflight_s"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"CommanderParams.{name} = {getattr(self, name)!r} must be >= 0")


@dataclass(frozen=True)
class Setpoint:
    """One SET_ATTITUDE_TARGET with the ignored fields as None (type_mask applied)."""

    q_ned_frd: quat.Quaternion | None
    body_rates_rad_s: tuple[float, float, float] | None
    thrust: float | None


@dataclass
class _Memory:
    armed: bool = False
    mode: FlightMode = HOLD
    armed_at_s: float = 0.0
    airborne_since_arm: bool = False
    on_ground_since_s: float | None = None
    last_setpoint_s: float | None = None
    setpoint_count: int = 0
    sp_q: quat.Quaternion = quat.IDENTITY
    sp_rates: tuple[float, float, float] | None = None
    sp_thrust: float = 0.0
    failsafe_land_at_s: float | None = None
    hold_z_ned: float = 0.0
    hold_yaw_rad: float = 0.0
    last_update_s: float | None = None
    battery_warned: bool = False
    battery_critical: bool = False
    events: list[tuple[Severity, str]] = field(default_factory=list)


class Commander:
    """PX4's arming, modes and failsafes; see the module docstring for the rules."""

    def __init__(self, params: CommanderParams | None = None) -> None:
        self.params = params or CommanderParams()
        self._m = _Memory()

    # -- what the vehicle reports ---------------------------------------------------

    @property
    def armed(self) -> bool:
        """True while the motors are armed."""
        return self._m.armed

    @property
    def mode(self) -> FlightMode:
        """The current PX4 flight mode."""
        return self._m.mode

    @property
    def setpoint_count(self) -> int:
        """SET_ATTITUDE_TARGET messages accepted so far (any mode)."""
        return self._m.setpoint_count

    def landed_state(self, state: PlantState) -> LandedState:
        """EXTENDED_SYS_STATE.landed_state for the true state ``state``."""
        if state.on_ground:
            return LandedState.ON_GROUND
        if self._m.armed and self._m.mode == LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def drain_events(self) -> list[tuple[Severity, str]]:
        """The STATUSTEXT events since the last call, oldest first."""
        events, self._m.events = self._m.events, []
        return events

    # -- inputs ---------------------------------------------------------------------

    def on_setpoint(self, now_s: float, setpoint: Setpoint) -> None:
        """Record a SET_ATTITUDE_TARGET received at ``now_s``."""
        m = self._m
        m.last_setpoint_s = now_s
        m.setpoint_count += 1
        if setpoint.q_ned_frd is not None:
            m.sp_q, m.sp_rates = quat.normalize(setpoint.q_ned_frd), None
        elif setpoint.body_rates_rad_s is not None:
            m.sp_rates = setpoint.body_rates_rad_s
        if setpoint.thrust is not None:
            m.sp_thrust = min(1.0, max(0.0, setpoint.thrust))

    def on_command(
        self, now_s: float, command: int, params: tuple[float, ...], state: PlantState
    ) -> MavResult | None:
        """Handle a COMMAND_LONG; None when it is not a flight command (not ours)."""
        if command == CMD_COMPONENT_ARM_DISARM:
            forced = param_int(params[1]) == FORCE_MAGIC
            return (
                self._arm(now_s, state, forced)
                if param_int(params[0]) == 1
                else (self._disarm(state, forced))
            )
        if command == CMD_DO_SET_MODE:
            if not param_int(params[0]) & MODE_FLAG_CUSTOM_MODE_ENABLED:
                self._say(Severity.WARNING, f"Mode change denied: base mode {params[0]:g}")
                return MavResult.DENIED
            main = param_int(params[1])
            sub = param_int(params[2]) if main == 4 else 0
            return self._switch(now_s, FlightMode(main, sub), state)
        if command == CMD_NAV_LAND:
            return self._switch(now_s, LAND, state)
        return None

    # -- the decision ---------------------------------------------------------------

    def update(
        self, now_s: float, state: PlantState, battery_fraction: float = 1.0
    ) -> AttitudeTarget:
        """Run the timers and failsafes at ``now_s`` and return what the motors get."""
        m, p = self._m, self.params
        dt = 0.0 if m.last_update_s is None else max(0.0, now_s - m.last_update_s)
        m.last_update_s = now_s
        self._track_ground(now_s, state)
        self._check_battery(now_s, state, battery_fraction)
        if m.mode == OFFBOARD and not self._streaming(now_s, p.offboard_loss_timeout_s):
            if m.armed:
                self._say(Severity.CRITICAL, "Failsafe: offboard signal lost, holding level")
                self._enter_hold(state)
                m.failsafe_land_at_s = now_s + p.failsafe_hold_s
            else:
                self._say(Severity.WARNING, "Offboard signal lost: switching to Hold")
                self._enter_hold(state)
        if m.failsafe_land_at_s is not None and now_s >= m.failsafe_land_at_s:
            m.failsafe_land_at_s = None
            if m.armed:
                self._say(Severity.CRITICAL, "Failsafe: landing")
                self._enter(LAND, state)
        self._auto_disarm(now_s, state)

        yaw = m.hold_yaw_rad
        if not m.armed:
            return ctl.idle_target(ctl.heading_rad(state.q_ned_frd))
        if m.mode == OFFBOARD:
            if m.sp_rates is not None and dt > 0.0:
                m.sp_q = ctl.integrate_body_rates(m.sp_q, m.sp_rates, dt)
            return AttitudeTarget(m.sp_q, m.sp_thrust)
        if state.on_ground:
            return ctl.idle_target(yaw)  # HOLD and LAND idle the motors on the ground
        if m.mode == LAND:
            return ctl.descend_target(state, p.land_speed_m_s, yaw, p.g, p.thrust_max)
        return ctl.hold_target(state, m.hold_z_ned, yaw, p.g, p.thrust_max)

    # -- helpers --------------------------------------------------------------------

    def _say(self, severity: Severity, text: str) -> None:
        self._m.events.append((severity, text))

    def _streaming(self, now_s: float, max_age_s: float) -> bool:
        last = self._m.last_setpoint_s
        return last is not None and now_s - last <= max_age_s

    def _arm(self, now_s: float, state: PlantState, forced: bool) -> MavResult:
        m = self._m
        if m.armed:
            return MavResult.ACCEPTED
        if not forced:
            if not state.on_ground:
                self._say(Severity.CRITICAL, "Arming denied: vehicle not landed")
                return MavResult.DENIED
            if m.battery_critical:
                self._say(Severity.CRITICAL, "Arming denied: battery critical")
                return MavResult.DENIED
            if m.mode == OFFBOARD and not self._streaming(
                now_s, self.params.offboard_stream_max_age_s
            ):
                self._say(Severity.CRITICAL, "Arming denied: no offboard signal")
                return MavResult.DENIED
        m.armed, m.armed_at_s = True, now_s
        m.airborne_since_arm = not state.on_ground
        m.on_ground_since_s = now_s if state.on_ground else None
        m.hold_z_ned = float(state.position_ned[2])
        m.hold_yaw_rad = ctl.heading_rad(state.q_ned_frd)
        self._say(Severity.INFO, "Armed by external command")
        return MavResult.ACCEPTED

    def _disarm(self, state: PlantState, forced: bool) -> MavResult:
        m = self._m
        if not m.armed:
            return MavResult.ACCEPTED
        if not forced and not state.on_ground:
            self._say(Severity.CRITICAL, "Disarming denied: not landed")
            return MavResult.DENIED
        m.armed, m.failsafe_land_at_s = False, None
        if forced and not state.on_ground:
            self._say(Severity.CRITICAL, "Kill: forced disarm in the air, motors off")
        else:
            self._say(Severity.INFO, "Disarmed by external command")
        return MavResult.ACCEPTED

    def _switch(self, now_s: float, mode: FlightMode, state: PlantState) -> MavResult:
        m = self._m
        if mode not in _ACCEPTED_MODES:
            self._say(
                Severity.WARNING, f"Mode change denied: mode {mode.main}.{mode.sub} not supported"
            )
            return MavResult.DENIED
        if mode == m.mode and m.failsafe_land_at_s is None:
            return MavResult.ACCEPTED  # idempotent under re-sends
        if mode == OFFBOARD and not self._streaming(now_s, self.params.offboard_stream_max_age_s):
            self._say(Severity.CRITICAL, "Switching to Offboard denied: no setpoint stream")
            return MavResult.DENIED
        m.failsafe_land_at_s = None
        self._enter(mode, state)
        return MavResult.ACCEPTED

    def _enter(self, mode: FlightMode, state: PlantState) -> None:
        m = self._m
        if mode in _HOLD_LIKE:
            self._enter_hold(state, mode)
            return
        m.mode = mode
        m.hold_yaw_rad = ctl.heading_rad(state.q_ned_frd)
        self._say(Severity.INFO, {OFFBOARD: "Mode: Offboard", LAND: "Mode: Land"}[mode])

    def _enter_hold(self, state: PlantState, mode: FlightMode = HOLD) -> None:
        m = self._m
        m.mode = mode
        m.hold_z_ned = float(state.position_ned[2])
        m.hold_yaw_rad = ctl.heading_rad(state.q_ned_frd)
        self._say(Severity.INFO, "Mode: Hold")

    def _track_ground(self, now_s: float, state: PlantState) -> None:
        m = self._m
        if not state.on_ground:
            m.on_ground_since_s = None
            if m.armed:
                m.airborne_since_arm = True
        elif m.on_ground_since_s is None:
            m.on_ground_since_s = now_s

    def _auto_disarm(self, now_s: float, state: PlantState) -> None:
        m, p = self._m, self.params
        if not m.armed or m.on_ground_since_s is None:
            return
        grounded_s = now_s - m.on_ground_since_s
        if m.airborne_since_arm and grounded_s >= p.disarm_land_s:
            m.armed = False
            self._say(Severity.INFO, "Landing detected: disarmed")
        elif (
            not m.airborne_since_arm
            and p.disarm_preflight_s > 0.0
            and now_s - m.armed_at_s >= p.disarm_preflight_s
        ):
            m.armed = False
            self._say(Severity.INFO, "Disarmed: no takeoff after arming")

    def _check_battery(self, now_s: float, state: PlantState, fraction: float) -> None:
        m, p = self._m, self.params
        if not math.isfinite(fraction):
            return
        if fraction < p.battery_low_fraction and not m.battery_warned:
            m.battery_warned = True
            self._say(Severity.WARNING, f"Low battery: {fraction:.0%} remaining")
        if fraction < p.battery_critical_fraction and not m.battery_critical:
            m.battery_critical = True
            self._say(Severity.CRITICAL, "Failsafe: battery critical, landing")
            if m.armed and not state.on_ground:
                m.failsafe_land_at_s = None
                self._enter(LAND, state)
