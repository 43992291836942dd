"""The safety supervisor: observations and time in, a decision out (PX4's failsafe as model).

A pure class: no sockets, no threads, no clock of its own. The runtime calls
:meth:`Supervisor.update` once per control tick with what it observed and obeys the
returned :class:`Decision`; tests drive it with a fake clock (``now += 0.01``).

Phases of a flight::

    disconnected -> idle -> armed -> takeoff -> hover <-> tracking -> landing -> landed
                                         (any airborne phase) -> kill

Triggers, each checked every tick and recorded with its reason when it fires:

============================ =============================== ===========================
trigger                      when                            decision
============================ =============================== ===========================
operator kill                any time                        ``KILL`` (forced disarm)
vehicle link lost            no message for                  keep streaming, stop
                             ``link_timeout_s`` airborne     tracking (hover); on return
                                                             stay in hover until told
mocap stale                  age > ``pose_timeout_s``        ``LAND_VEHICLE`` (the
                             airborne                        autopilot lands blind)
pose invalid streak          ``invalid_pose_streak`` ticks   ``LAND_VEHICLE``
geofence                     position outside the box        ``LAND_VEHICLE``
solver fallback streak       ``fallback_streak`` ticks       ``LAND_VEHICLE``
setpoint refused streak      ``refused_streak`` ticks        ``LAND_VEHICLE``
vehicle left offboard        mode != OFFBOARD while flying   ``HOLD_OFF``: stop sending
                             (its own failsafe, an RC pilot) commands, keep streaming
vehicle disarmed             not armed while airborne        phase ``landed``
============================ =============================== ===========================

Connecting to a vehicle that is already armed (a station restarted after a crash) adopts
it instead of calling it idle: flying in OFFBOARD, the station hovers it where it is
(phase ``hover``, under its own control, as if it had flown it there); flying in any other
mode (the vehicle's failsafe HOLD or LAND, a pilot), the vehicle stays in control and the
operator may ``land`` it (MAV_CMD_NAV_LAND) or kill it; on the ground, the station
disarms it (phase ``landed``). "Flying" is the vehicle's land detector when it has one,
else the height of the pose; with neither known, the vehicle counts as flying.

Operator commands (``arm``, ``takeoff``, ``track``, ``stop``, ``land``, ``disarm``,
``kill``) are accepted or refused with a reason (:attr:`Decision.reply`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from links.modes import FlightMode


class Phase(enum.Enum):
    """Where the flight is."""

    DISCONNECTED = "disconnected"
    IDLE = "idle"
    ARMED = "armed"
    TAKEOFF = "takeoff"
    HOVER = "hover"
    TRACKING = "tracking"
    LANDING = "landing"
    LANDED = "landed"
    KILLED = "killed"


AIRBORNE = frozenset({Phase.TAKEOFF, Phase.HOVER, Phase.TRACKING, Phase.LANDING})


class Action(enum.Enum):
    """What the runtime must do this tick, beyond flying the phase."""

    NONE = "none"
    ARM = "arm"
    START_OFFBOARD = "start_offboard"
    LAND_VEHICLE = "land_vehicle"
    DISARM = "disarm"
    KILL = "kill"


class Command(enum.Enum):
    """Operator commands (from the TUI, ``gs run`` or the control socket)."""

    ARM = "arm"
    TAKEOFF = "takeoff"
    TRACK = "track"
    STOP = "stop"
    LAND = "land"
    DISARM = "disarm"
    KILL = "kill"


@dataclass(frozen=True)
class Limits:
    """Thresholds of the supervisor, SI units.

    Attributes
    ----------
    link_timeout_s
        Age of the vehicle's last message (any type) after which the link counts as
        lost. Not the HEARTBEAT's age: at 1 Hz one lost heartbeat would be a lost link.
    pose_timeout_s
        Pose age after which the mocap counts as lost while airborne: the estimator
        rides out shorter dropouts on its prediction.
    invalid_pose_streak, fallback_streak, refused_streak
        Consecutive ticks of rejected poses, controller fallbacks, refused setpoints.
    geofence_min_m, geofence_max_m
        The box the vehicle must stay in (our z-up world).
    landed_height_m
        Below this height, with the vehicle reporting landed or disarmed, it is down.
    arm_grace_s
        How long after an accepted arm the vehicle may take to report armed (PX4 sends
        its armed flag in the 1 Hz HEARTBEAT).
    disarm_retry_s
        After touch-down, how often the disarm is asked again while the vehicle still
        reports armed (its land detector may need a moment longer than ours).
    """

    link_timeout_s: float = 1.5
    pose_timeout_s: float = 1.0
    invalid_pose_streak: int = 20
    fallback_streak: int = 10
    refused_streak: int = 3
    geofence_min_m: tuple[float, float, float] = (-2.0, -2.0, -0.2)
    geofence_max_m: tuple[float, float, float] = (2.0, 2.0, 2.5)
    landed_height_m: float = 0.05
    arm_grace_s: float = 3.0
    disarm_retry_s: float = 1.0


@dataclass(frozen=True)
class Observations:
    """What the runtime saw this tick; ages are on the station's clock (s).

    ``failed_action`` reports an :class:`Action` the runtime carried out that the vehicle
    did not accept, with its answer (``(Action.ARM, "arm: DENIED")``); actions run off the
    control thread, so the answer comes some ticks after the decision. ``landed`` and
    ``in_air`` are the vehicle's land detector (both false when it reports none).
    """

    link_age_s: float | None
    armed: bool
    mode: FlightMode
    pose_age_s: float | None
    pose_valid: bool
    position_m: tuple[float, float, float] | None
    fallback: bool = False
    setpoint_refused: bool = False
    landed: bool = False
    in_air: bool = False
    command: Command | None = None
    takeoff_done: bool = False
    landing_done: bool = False
    failed_action: tuple[Action, str] | None = None


@dataclass(frozen=True)
class Event:
    """A recorded transition or trigger."""

    time_s: float
    phase_from: Phase
    phase_to: Phase
    reason: str
    warning: bool = False


@dataclass(frozen=True)
class Decision:
    """The supervisor's answer for one tick.

    Attributes
    ----------
    phase
        The phase to fly now.
    action
        A one-off action to carry out (arm, start offboard, land, disarm, kill).
    stream
        Whether to keep streaming setpoints (true whenever the vehicle may need them).
    reply
        For an operator command: ``(accepted, reason)``; otherwise ``None``.
    events
        The transitions and triggers of this tick, with their reasons.
    """

    phase: Phase
    action: Action = Action.NONE
    stream: bool = False
    reply: tuple[bool, str] | None = None
    events: tuple[Event, ...] = ()


@dataclass
class _Streaks:
    invalid_pose: int = 0
    fallback: int = 0
    refused: int = 0


@dataclass
class Supervisor:
    """The flight's state machine; see the module docstring for the rules."""

    limits: Limits = field(default_factory=Limits)
    phase: Phase = Phase.DISCONNECTED
    link_lost: bool = False
    vehicle_in_control: bool = False
    _streaks: _Streaks = field(default_factory=_Streaks)
    _events: list[Event] = field(default_factory=list)
    _now: float = 0.0
    _armed_seen: bool = False
    _offboard_seen: bool = False
    _arm_time: float = -math.inf
    _disarm_time: float = -math.inf
    _last_armed: bool = False

    def update(self, now: float, obs: Observations) -> Decision:
        """Advance the state machine by one tick at time ``now`` (s)."""
        self._events = []
        self._now = now
        self._last_armed = obs.armed
        action, reply = Action.NONE, None
        self._count_streaks(obs)

        if obs.command is Command.KILL:
            if self.phase in (Phase.DISCONNECTED,):
                reply = (False, "not connected to a vehicle")
            else:
                self._go(Phase.KILLED, "operator kill", warning=True)
                return self._decide(Action.KILL, (True, "killed"))

        connected = obs.link_age_s is not None and obs.link_age_s <= self.limits.link_timeout_s
        if self.phase is Phase.DISCONNECTED:
            if connected:
                action = self._connect(obs)
            elif obs.command is not None:
                reply = (False, "not connected to a vehicle")
            return self._decide(action, reply)

        self._watch_link(connected)
        self._failed_action(obs)
        if not self.link_lost:
            self._armed_seen = self._armed_seen or obs.armed
        airborne = self.phase in AIRBORNE
        if airborne and self._armed_seen and not obs.armed and not self.link_lost:
            warn = self.phase is not Phase.LANDING
            self._go(Phase.LANDED, "vehicle reports disarmed", warning=warn)
            self.vehicle_in_control = False
            return self._decide(Action.NONE, self._refuse_during_failsafe(obs.command))
        if airborne and not self.link_lost and obs.mode is FlightMode.OFFBOARD:
            self._offboard_seen = True
        if airborne and self._offboard_seen and not self.vehicle_in_control:
            if not self.link_lost and obs.mode is not FlightMode.OFFBOARD:
                self.vehicle_in_control = True
                self._event(f"vehicle left offboard (mode {obs.mode}); not fighting it", True)

        if airborne and not self.vehicle_in_control:
            action = self._safety_triggers(obs)
            if action is not Action.NONE:
                return self._decide(action, self._refuse_during_failsafe(obs.command))

        action, reply = self._operator(obs, reply)
        action = self._progress(obs, action)
        return self._decide(action, reply)

    # --- pieces of update -------------------------------------------------------------

    def _count_streaks(self, obs: Observations) -> None:
        s = self._streaks
        s.invalid_pose = s.invalid_pose + 1 if not obs.pose_valid else 0
        s.fallback = s.fallback + 1 if obs.fallback else 0
        s.refused = s.refused + 1 if obs.setpoint_refused else 0

    def _watch_link(self, connected: bool) -> None:
        if not connected and not self.link_lost:
            self.link_lost = True
            silence = self.limits.link_timeout_s
            self._event(f"vehicle link lost (no message for {silence} s); still streaming", True)
            if self.phase is Phase.TRACKING:
                self._go(Phase.HOVER, "link lost: tracking stopped", warning=True)
        elif connected and self.link_lost:
            self.link_lost = False
            self._event("vehicle link back; waiting for the operator", warning=True)

    def _connect(self, obs: Observations) -> Action:
        if not obs.armed:
            self._go(Phase.IDLE, "vehicle link up")
            return Action.NONE
        self._armed_seen = True
        z = obs.position_m[2] if obs.position_m is not None else math.inf
        flying = obs.in_air or (not obs.landed and z > self.limits.landed_height_m)
        adopted = f"vehicle link up: adopted an armed vehicle (mode {obs.mode})"
        if not flying:
            self._go(Phase.LANDED, f"{adopted} on the ground; disarming it", warning=True)
            self._disarm_time = self._now
            return Action.DISARM
        if obs.mode is FlightMode.OFFBOARD:
            self._offboard_seen = True
            self._go(Phase.HOVER, f"{adopted} in the air; hovering it where it is", True)
        else:
            self.vehicle_in_control = True
            phase = Phase.LANDING if obs.mode is FlightMode.LAND else Phase.HOVER
            self._go(phase, f"{adopted} in the air, flying itself; land or kill", True)
        return Action.NONE

    def _failed_action(self, obs: Observations) -> None:
        if obs.failed_action is None:
            return
        action, answer = obs.failed_action
        if action is Action.ARM and self.phase is Phase.ARMED:
            self._go(Phase.IDLE, f"arm refused by the vehicle: {answer}", True)
        elif action is Action.START_OFFBOARD and self.phase is Phase.TAKEOFF:
            self._go(Phase.ARMED, f"offboard refused by the vehicle: {answer}", True)
        else:
            self._event(f"vehicle refused an action: {answer}", True)

    def _safety_triggers(self, obs: Observations) -> Action:
        lim = self.limits
        reason = None
        if obs.pose_age_s is None or obs.pose_age_s > lim.pose_timeout_s:
            age = "never" if obs.pose_age_s is None else f"{obs.pose_age_s:.2f} s"
            reason = f"mocap lost (pose age {age} > {lim.pose_timeout_s} s)"
        elif self._streaks.invalid_pose >= lim.invalid_pose_streak:
            reason = f"{self._streaks.invalid_pose} invalid poses in a row"
        elif obs.position_m is not None and not _inside(
            obs.position_m, lim.geofence_min_m, lim.geofence_max_m
        ):
            where = ", ".join(f"{float(p):.3f}" for p in obs.position_m)
            reason = f"geofence left at ({where}) m"
        elif self._streaks.fallback >= lim.fallback_streak:
            reason = f"controller fallback {self._streaks.fallback} ticks in a row"
        elif self._streaks.refused >= lim.refused_streak:
            reason = f"{self._streaks.refused} setpoints refused at the link in a row"
        if reason is None:
            return Action.NONE
        self.vehicle_in_control = True
        self._go(Phase.LANDING, f"{reason}: vehicle lands itself", warning=True)
        return Action.LAND_VEHICLE

    def _refuse_during_failsafe(self, command: Command | None) -> tuple[bool, str] | None:
        if command is None:
            return None
        return (False, "a failsafe is landing the vehicle")

    def _operator(
        self, obs: Observations, reply: tuple[bool, str] | None
    ) -> tuple[Action, tuple[bool, str] | None]:
        cmd = obs.command
        if cmd is None:
            return Action.NONE, reply
        p = self.phase
        if self.vehicle_in_control and cmd is Command.LAND and p in AIRBORNE:
            self._go(Phase.LANDING, "operator land (the vehicle lands itself)")
            return Action.LAND_VEHICLE, (True, "landing: the vehicle lands itself")
        if self.vehicle_in_control and cmd not in (Command.DISARM,):
            return Action.NONE, (
                False,
                "the vehicle is in control (its own mode); only land, disarm or kill",
            )
        if cmd is Command.ARM:
            if p is not Phase.IDLE and p is not Phase.LANDED:
                return Action.NONE, (False, f"cannot arm in phase {p.value}")
            if self.link_lost:
                return Action.NONE, (False, "vehicle link lost")
            if obs.pose_age_s is None or obs.pose_age_s > self.limits.pose_timeout_s:
                return Action.NONE, (False, "no fresh mocap pose")
            self._go(Phase.ARMED, "operator arm")
            self._arm_time, self._armed_seen, self._offboard_seen = self._now, False, False
            return Action.ARM, (True, "arming")
        if cmd is Command.TAKEOFF:
            if p is not Phase.ARMED:
                return Action.NONE, (False, f"take off needs phase armed, not {p.value}")
            self._go(Phase.TAKEOFF, "operator take off")
            return Action.START_OFFBOARD, (True, "taking off")
        if cmd is Command.TRACK:
            if p is not Phase.HOVER:
                return Action.NONE, (False, f"tracking starts from hover, not {p.value}")
            if self.link_lost:
                return Action.NONE, (False, "vehicle link lost")
            self._go(Phase.TRACKING, "operator track")
            return Action.NONE, (True, "tracking")
        if cmd is Command.STOP:
            if p is not Phase.TRACKING:
                return Action.NONE, (False, f"not tracking (phase {p.value})")
            self._go(Phase.HOVER, "operator stop")
            return Action.NONE, (True, "hovering")
        if cmd is Command.LAND:
            if p not in (Phase.TAKEOFF, Phase.HOVER, Phase.TRACKING):
                return Action.NONE, (False, f"cannot land in phase {p.value}")
            self._go(Phase.LANDING, "operator land")
            return Action.NONE, (True, "landing")
        if cmd is Command.DISARM:
            if p in AIRBORNE and not obs.landed:
                return Action.NONE, (False, "airborne: land first, or kill")
            if p in (Phase.ARMED, Phase.LANDED, Phase.LANDING):
                self._go(Phase.LANDED if p is not Phase.ARMED else Phase.IDLE, "operator disarm")
                return Action.DISARM, (True, "disarming")
            return Action.NONE, (False, f"not armed (phase {p.value})")
        return Action.NONE, (False, f"unknown command {cmd!r}")

    def _progress(self, obs: Observations, action: Action) -> Action:
        p = self.phase
        if p is Phase.TAKEOFF and obs.takeoff_done:
            self._go(Phase.HOVER, "take-off complete")
        elif p is Phase.LANDING and not self.vehicle_in_control and obs.landing_done:
            self._go(Phase.LANDED, "touched down")
            self._disarm_time = self._now
            return Action.DISARM
        elif p is Phase.LANDED and obs.armed and not self.vehicle_in_control:
            if (
                action is Action.NONE
                and self._now - self._disarm_time >= self.limits.disarm_retry_s
            ):
                self._disarm_time = self._now
                return Action.DISARM
        elif p is Phase.LANDED and not obs.armed and self.vehicle_in_control:
            self.vehicle_in_control = False
        elif p is Phase.ARMED and not obs.armed and action is not Action.ARM:
            if self._armed_seen or self._now - self._arm_time > self.limits.arm_grace_s:
                self._go(Phase.IDLE, "vehicle not armed", warning=True)
        return action

    # --- bookkeeping -------------------------------------------------------------------

    def _go(self, phase: Phase, reason: str, warning: bool = False) -> None:
        if phase is not self.phase:
            self._events.append(Event(self._now, self.phase, phase, reason, warning))
            self.phase = phase

    def _event(self, reason: str, warning: bool = False) -> None:
        self._events.append(Event(self._now, self.phase, self.phase, reason, warning))

    def _decide(self, action: Action, reply: tuple[bool, str] | None) -> Decision:
        # Idle thrust keeps streaming on the ground while armed: a link (MAVSDK) or a
        # vehicle that holds the last setpoint would otherwise hover at the floor.
        on_ground_armed = self.phase is Phase.LANDED and self._last_armed
        stream = self.phase in AIRBORNE or self.phase is Phase.ARMED or on_ground_armed
        return Decision(self.phase, action, stream, reply, tuple(self._events))


def _inside(p: tuple[float, ...], lo: tuple[float, ...], hi: tuple[float, ...]) -> bool:
    return all(math.isfinite(x) and a <= x <= b for x, a, b in zip(p, lo, hi, strict=True))


__all__ = [
    "AIRBORNE",
    "Action",
    "Command",
    "Decision",
    "Event",
    "Limits",
    "Observations",
    "Phase",
    "Supervisor",
]
