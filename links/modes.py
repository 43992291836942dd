"""The vehicle's flight modes and landed states, as the station names them, and PX4's codes.

:class:`FlightMode` and :class:`LandedState` are what :class:`links.vehicle.Telemetry`
carries, whichever backend filled it; they are ``str`` enums, so a log line or the
control socket's JSON shows the same words as before (``"OFFBOARD"``, ``"ON_GROUND"``).
Names follow PX4's and MAVSDK's: AUTO.LOITER is ``HOLD``, AUTO.TAKEOFF ``TAKEOFF``.

PX4 packs its mode into ``HEARTBEAT.custom_mode`` as ``main << 16 | sub << 24``, valid
when ``base_mode`` has ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``; ``EXTENDED_SYS_STATE
.landed_state`` is MAV_LANDED_STATE (0..4). This module is the station's side; the
SITL keeps its own, independent, model of PX4's commander (``sitl/px4_modes.py``).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MODE_FLAG_SAFETY_ARMED = 128
AUTO_MAIN = 4


class FlightMode(enum.StrEnum):
    """A vehicle's mode as the station names it: PX4's, and a Crazyflie's states (``CF_*``,
    :mod:`links.crazyflie.telemetry`; its link reports ``OFFBOARD``, ``LAND`` and ``HOLD``
    with PX4's meaning); ``UNKNOWN`` when the vehicle's mode has no name here."""

    UNKNOWN = "UNKNOWN"
    MANUAL = "MANUAL"
    ALTCTL = "ALTCTL"
    POSCTL = "POSCTL"
    ACRO = "ACRO"
    OFFBOARD = "OFFBOARD"
    STABILIZED = "STABILIZED"
    RATTITUDE = "RATTITUDE"
    SIMPLE = "SIMPLE"
    TERMINATION = "TERMINATION"
    READY = "READY"
    TAKEOFF = "TAKEOFF"
    HOLD = "HOLD"
    MISSION = "MISSION"
    RTL = "RTL"
    LAND = "LAND"
    FOLLOW_TARGET = "FOLLOW_TARGET"
    PRECLAND = "PRECLAND"
    VTOL_TAKEOFF = "VTOL_TAKEOFF"
    CF_LOCKED = "CF_LOCKED"
    CF_CRASHED = "CF_CRASHED"
    CF_TUMBLED = "CF_TUMBLED"
    CF_HL = "CF_HL"
    CF_IDLE = "CF_IDLE"


class LandedState(enum.StrEnum):
    """The vehicle's land detector (MAV_LANDED_STATE); ``UNDEFINED`` when it has none."""

    UNDEFINED = "UNDEFINED"
    ON_GROUND = "ON_GROUND"
    IN_AIR = "IN_AIR"
    TAKEOFF = "TAKEOFF"
    LANDING = "LANDING"

    @property
    def flying(self) -> bool:
        """In the air, taking off or landing (the detector says it is not on the ground)."""
        return self in (LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING)


MAV_LANDED_STATE = {
    0: LandedState.UNDEFINED,
    1: LandedState.ON_GROUND,
    2: LandedState.IN_AIR,
    3: LandedState.TAKEOFF,
    4: LandedState.LANDING,
}
"""MAV_LANDED_STATE's values; any other reads as ``UNDEFINED``."""


@dataclass(frozen=True)
class Px4Mode:
    """A PX4 mode's numbers: ``main`` mode and, for AUTO (4), its ``sub`` mode."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        """``HEARTBEAT.custom_mode`` as PX4 encodes it."""
        return (self.main << 16) | (self.sub << 24)

    @property
    def mode(self) -> FlightMode:
        """The :class:`FlightMode` these numbers stand for (``UNKNOWN`` if none)."""
        key = (self.main, self.sub if self.main == AUTO_MAIN else 0)
        return _MODE_OF.get(key, FlightMode.UNKNOWN)


_PX4_NUMBERS = {
    FlightMode.MANUAL: Px4Mode(1),
    FlightMode.ALTCTL: Px4Mode(2),
    FlightMode.POSCTL: Px4Mode(3),
    FlightMode.ACRO: Px4Mode(5),
    FlightMode.OFFBOARD: Px4Mode(6),
    FlightMode.STABILIZED: Px4Mode(7),
    FlightMode.RATTITUDE: Px4Mode(8),
    FlightMode.SIMPLE: Px4Mode(9),
    FlightMode.TERMINATION: Px4Mode(10),
    FlightMode.READY: Px4Mode(AUTO_MAIN, 1),
    FlightMode.TAKEOFF: Px4Mode(AUTO_MAIN, 2),
    FlightMode.HOLD: Px4Mode(AUTO_MAIN, 3),
    FlightMode.MISSION: Px4Mode(AUTO_MAIN, 4),
    FlightMode.RTL: Px4Mode(AUTO_MAIN, 5),
    FlightMode.LAND: Px4Mode(AUTO_MAIN, 6),
    FlightMode.FOLLOW_TARGET: Px4Mode(AUTO_MAIN, 8),
    FlightMode.PRECLAND: Px4Mode(AUTO_MAIN, 9),
    FlightMode.VTOL_TAKEOFF: Px4Mode(AUTO_MAIN, 10),
}
_MODE_OF = {(n.main, n.sub): mode for mode, n in _PX4_NUMBERS.items()}


def decode_mode(base_mode: int, custom_mode: int) -> FlightMode:
    """The mode of a PX4 HEARTBEAT; ``UNKNOWN`` without the custom-mode flag."""
    if not base_mode & MODE_FLAG_CUSTOM_MODE_ENABLED:
        return FlightMode.UNKNOWN
    return Px4Mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF).mode


def px4_mode(mode: FlightMode | str) -> Px4Mode:
    """PX4's numbers for a mode (or its name); ``ValueError`` names one PX4 cannot be asked."""
    try:
        return _PX4_NUMBERS[FlightMode(mode)]
    except (ValueError, KeyError):
        known = sorted(m.value for m in _PX4_NUMBERS)
        raise ValueError(f"PX4 mode {str(mode)!r} is not one of {known}") from None


def set_mode_params(mode: Px4Mode, armed: bool) -> tuple[float, float, float]:
    """``MAV_CMD_DO_SET_MODE`` param1..3: base mode (1, or 129 when armed), main, sub."""
    base = MODE_FLAG_CUSTOM_MODE_ENABLED | (MODE_FLAG_SAFETY_ARMED if armed else 0)
    return float(base), float(mode.main), float(mode.sub)
