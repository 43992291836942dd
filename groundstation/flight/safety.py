"""The supervisor's vocabulary (phases, actions, commands) and its thresholds.

:class:`SafetyConfig` is the ``[safety]`` section of the configuration as the supervisor
(:mod:`groundstation.flight.supervisor`) consumes it: one class, its defaults and their
sources declared once (:mod:`groundstation.settings`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from groundstation.settings import (
    SettingError,
    at_least,
    check_settings,
    finite_vector,
    positive,
    setting,
)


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
CONNECTED = frozenset(Phase) - {Phase.DISCONNECTED}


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
class SafetyConfig:
    """The supervisor's thresholds, SI units."""

    link_timeout_s: float = setting(
        1.5,
        unit="s",
        meaning="Age of the vehicle's last message, any type, after which the link counts "
        "as lost. Not the HEARTBEAT's age: at 1 Hz one lost heartbeat would be a lost link.",
        source="ours: choice (PX4's HEARTBEAT is 1 Hz, its telemetry faster)",
        check=positive(),
    )
    pose_timeout_s: float = setting(
        1.0,
        unit="s",
        meaning="Pose age after which the mocap counts as lost while airborne: shorter "
        "dropouts are ridden out on the estimator's prediction.",
        source="ours: choice",
        check=positive(),
    )
    invalid_pose_streak: int = setting(
        20,
        unit="ticks",
        meaning="Consecutive control ticks with a rejected pose that land the vehicle.",
        source="ours: choice",
        check=at_least(1),
    )
    fallback_streak: int = setting(
        10,
        unit="ticks",
        meaning="Consecutive control ticks on the controller's fallback that land the vehicle.",
        source="ours: choice",
        check=at_least(1),
    )
    refused_streak: int = setting(
        3,
        unit="ticks",
        meaning="Consecutive setpoints refused at the link boundary that land the vehicle.",
        source="ours: choice",
        check=at_least(1),
    )
    geofence_min_m: tuple[float, float, float] = setting(
        (-2.0, -2.0, -0.2),
        unit="m",
        meaning="Lower corner of the box the vehicle must stay in (x, y, z, z-up world).",
        source="ours: choice",
        check=finite_vector(3),
    )
    geofence_max_m: tuple[float, float, float] = setting(
        (2.0, 2.0, 2.5),
        unit="m",
        meaning="Upper corner of the geofence box (x, y, z, z-up world).",
        source="ours: choice",
        check=finite_vector(3),
    )
    landed_height_m: float = setting(
        0.05,
        unit="m",
        meaning="An armed vehicle met on connecting counts as flying above this height, "
        "unless its land detector says it is on the ground.",
        source="ours: choice",
        check=positive(),
    )
    arm_grace_s: float = setting(
        3.0,
        unit="s",
        meaning="How long after an accepted arm the vehicle may take to report armed.",
        source="ours: three periods of PX4's 1 Hz HEARTBEAT, which carries the armed flag",
        check=positive(),
    )
    disarm_retry_s: float = setting(
        1.0,
        unit="s",
        meaning="After touch-down, how often the disarm is asked again while the vehicle "
        "still reports armed (its land detector may need a moment longer than ours).",
        source="ours: choice",
        check=positive(),
    )

    def __post_init__(self) -> None:
        check_settings(self)
        lo, hi = self.geofence_min_m, self.geofence_max_m
        if any(a >= b for a, b in zip(lo, hi, strict=True)):
            raise SettingError(
                "SafetyConfig", "geofence_min_m", lo, f"is not below geofence_max_m = {list(hi)}"
            )
