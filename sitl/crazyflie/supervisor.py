"""The Crazyflie's supervisor: arming, flying, the commander watchdog, locking, as a pure class.

A state machine on condition bits, like the firmware's (``src/modules/src/
supervisor.c`` and ``supervisor_state_machine.c``, 2026.08); time in, state out:

==========================  =============================================================
state                       leaves for
==========================  =============================================================
PreFlChecksNotPassed        PreFlChecksPassed unless tumbled or emergency stop
PreFlChecksPassed           NotPassed on tumbled/e-stop; ReadyToFly once armed (a brushed
                            Crazyflie 2.1 arms itself here: ``AUTO_ARMING``)
ReadyToFly                  NotPassed on tumbled/e-stop/disarmed; Flying once flying
Flying                      ExceptFreeFall on watchdog timeout/e-stop/disarmed; Crashed
                            on tumbled; WarningLevelOut on watchdog warning; Landed when
                            no longer flying
WarningLevelOut             the same exits; Flying once the warning is gone
Landed                      Flying when flying again; Reset after ``LANDING_TIMEOUT_S``
Reset                       PreFlChecksNotPassed
ExceptFreeFall              Locked
Locked                      nothing: "reboot required" (here: restart the SITL)
Crashed                     PreFlChecksNotPassed after a crash-recovery request, upright
==========================  =============================================================

Conditions: *flying* = the motors above idle within the last 2 s
(``IS_FLYING_HYSTERESIS_THRESHOLD``); the commander watchdog warns when the setpoint is
older than 0.5 s (``COMMANDER_WDT_TIMEOUT_STABILIZE``) and times out after 2 s
(``COMMANDER_WDT_TIMEOUT_SHUTDOWN``); *tumbled* = body z tilted more than 60 degrees for
1 s or upside down for 0.1 s (``SUPERVISOR_TUMBLE_CHECK_*``, off with
``supervisor.tmblChckEn`` = 0); the emergency stop (CRTP request or ``stabilizer.stop``)
is latched until restart. The motors may run in ReadyToFly, Flying, WarningLevelOut
and Landed; WarningLevelOut flies roll = pitch = 0, yaw rate 0, thrust and z kept
(``supervisorOverrideSetpoint``); every other state gets the null setpoint.

The "landed, then reset after 3 s" timing and "landed, then flying again" exit are
inferred from the firmware's docs, not run on a Crazyflie.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import Enum

from sitl.crazyflie.setpoints import NULL, Mode, Setpoint

WDT_WARNING_S = 0.5
WDT_TIMEOUT_S = 2.0
FLYING_HYSTERESIS_S = 2.0
LANDING_TIMEOUT_S = 3.0
TILT_TIME_S = 1.0
UPSIDE_DOWN_TIME_S = 0.1
TILT_UP_Z = 0.5
"""Body z's up-component below which the vehicle is tilted (60 degrees)."""
UPSIDE_DOWN_UP_Z = -0.2


class State(Enum):
    """``supervisorState_t``."""

    PRE_FLIGHT_CHECKS_NOT_PASSED = "PreFlChecksNotPassed"
    PRE_FLIGHT_CHECKS_PASSED = "PreFlChecksPassed"
    READY_TO_FLY = "ReadyToFly"
    FLYING = "Flying"
    LANDED = "Landed"
    RESET = "Reset"
    WARNING_LEVEL_OUT = "WarningLevelOut"
    EXCEPT_FREE_FALL = "ExceptFreeFall"
    LOCKED = "Locked"
    CRASHED = "Crashed"


MOTORS_ALLOWED = frozenset(
    {State.READY_TO_FLY, State.FLYING, State.WARNING_LEVEL_OUT, State.LANDED}
)


@dataclass(frozen=True)
class Conditions:
    """What the supervisor looks at in one update."""

    motors_above_idle: bool
    setpoint_age_s: float
    body_z_up: float
    """The up-component of the body's z axis in the world (1 level, -1 upside down)."""
    stop_param: bool = False
    tumble_check: bool = True


class Supervisor:
    """The state machine above; :meth:`update` once per control tick."""

    def __init__(self, auto_arm: bool = True) -> None:
        self.auto_arm = auto_arm
        self.state = State.PRE_FLIGHT_CHECKS_NOT_PASSED
        self.armed = False
        self.emergency_stop = False
        self.tumbled = False
        self.transitions: list[tuple[float, State, State]] = []
        self._last_thrust_s: float | None = None
        self._tilt_since_s: float | None = None
        self._landed_at_s = 0.0
        self._recovery_requested = False

    # -- requests (CRTP port 9) ---------------------------------------------------------

    def request_arming(self, arm: bool) -> bool:
        """Arm or disarm; False when arming is not possible now (``supervisorRequestArming``)."""
        if arm == self.armed:
            return True
        if arm and self.state != State.PRE_FLIGHT_CHECKS_PASSED:
            return False
        self.armed = arm
        return True

    def request_crash_recovery(self) -> bool:
        """Ask to leave Crashed; True when it will (upright)."""
        if self.state != State.CRASHED:
            return True
        if self.tumbled:
            return False
        self._recovery_requested = True
        return True

    def request_emergency_stop(self) -> None:
        """Stop the motors; latched until restart."""
        self.emergency_stop = True

    # -- the machine --------------------------------------------------------------------

    @property
    def can_fly(self) -> bool:
        """Whether the motors may run."""
        return self.state in MOTORS_ALLOWED

    @property
    def is_flying(self) -> bool:
        """Flying or levelling out."""
        return self.state in (State.FLYING, State.WARNING_LEVEL_OUT)

    def update(self, now_s: float, c: Conditions) -> State:
        """Advance the machine at ``now_s`` and return the new state."""
        if c.motors_above_idle:
            self._last_thrust_s = now_s
        flying = self._last_thrust_s is not None and now_s - self._last_thrust_s < (
            FLYING_HYSTERESIS_S
        )
        self.tumbled = self._tumble(now_s, c) and c.tumble_check
        stop = self.emergency_stop or c.stop_param
        warning, timeout = c.setpoint_age_s > WDT_WARNING_S, c.setpoint_age_s > WDT_TIMEOUT_S
        old = self.state
        new = self._next(old, now_s, flying, stop, warning, timeout)
        if new != old:
            self.state = new
            self.transitions.append((now_s, old, new))
            self._after(old, new, now_s)
        return self.state

    def _next(
        self, s: State, now_s: float, flying: bool, stop: bool, warning: bool, timeout: bool
    ) -> State:
        bad = self.tumbled or stop
        if s == State.PRE_FLIGHT_CHECKS_NOT_PASSED:
            return s if bad else State.PRE_FLIGHT_CHECKS_PASSED
        if s == State.PRE_FLIGHT_CHECKS_PASSED:
            if bad:
                return State.PRE_FLIGHT_CHECKS_NOT_PASSED
            return State.READY_TO_FLY if self.armed else s
        if s == State.READY_TO_FLY:
            if bad or not self.armed:
                return State.PRE_FLIGHT_CHECKS_NOT_PASSED
            return State.FLYING if flying else s
        if s in (State.FLYING, State.WARNING_LEVEL_OUT):
            if timeout or stop or not self.armed:
                return State.EXCEPT_FREE_FALL
            if self.tumbled:
                return State.CRASHED
            if s == State.FLYING and warning:
                return State.WARNING_LEVEL_OUT
            if s == State.WARNING_LEVEL_OUT:
                return s if warning else State.FLYING
            return s if flying else State.LANDED
        if s == State.LANDED:
            if flying and not bad:
                return State.FLYING
            return State.RESET if now_s - self._landed_at_s >= LANDING_TIMEOUT_S else s
        if s == State.RESET:
            return State.PRE_FLIGHT_CHECKS_NOT_PASSED
        if s == State.EXCEPT_FREE_FALL:
            return State.LOCKED
        if s == State.CRASHED and self._recovery_requested and not self.tumbled:
            self._recovery_requested = False
            return State.PRE_FLIGHT_CHECKS_NOT_PASSED
        return s

    def _after(self, old: State, new: State, now_s: float) -> None:
        if new == State.LANDED:
            self._landed_at_s = now_s
        if new not in MOTORS_ALLOWED:
            self.armed = False
        if new == State.PRE_FLIGHT_CHECKS_PASSED and self.auto_arm:
            self.armed = True

    def _tumble(self, now_s: float, c: Conditions) -> bool:
        if c.body_z_up >= TILT_UP_Z:
            self._tilt_since_s = None
            return False
        if self._tilt_since_s is None:
            self._tilt_since_s = now_s
        tilted_s = now_s - self._tilt_since_s
        return tilted_s > TILT_TIME_S or (
            c.body_z_up < UPSIDE_DOWN_UP_Z and tilted_s > UPSIDE_DOWN_TIME_S
        )

    def override(self, setpoint: Setpoint) -> Setpoint:
        """The setpoint the controller gets in this state (``supervisorOverrideSetpoint``)."""
        if self.state in (State.READY_TO_FLY, State.FLYING, State.LANDED):
            return setpoint
        if self.state == State.WARNING_LEVEL_OUT:
            return dataclasses.replace(
                setpoint,
                mode_x=Mode.DISABLE,
                mode_y=Mode.DISABLE,
                mode_roll=Mode.ABS,
                mode_pitch=Mode.ABS,
                mode_yaw=Mode.VELOCITY,
                roll=0.0,
                pitch=0.0,
                yaw_rate=0.0,
            )
        return NULL

    def info(
        self, hl_active: bool = False, hl_finished: bool = True, hl_disabled: bool = False
    ) -> int:
        """``supervisor.info``: the bitfield cflib's ``Supervisor`` decodes."""
        bits = [
            self.state == State.PRE_FLIGHT_CHECKS_PASSED,
            self.armed,
            self.auto_arm,
            self.can_fly,
            self.is_flying,
            self.tumbled,
            self.state == State.LOCKED,
            self.state == State.CRASHED,
            hl_active,
            hl_finished,
            hl_disabled,
        ]
        return sum(1 << i for i, b in enumerate(bits) if b)
