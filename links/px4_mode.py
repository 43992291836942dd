"""PX4's flight modes as the HEARTBEAT carries them, and how to ask for one.

PX4 packs its mode into ``HEARTBEAT.custom_mode`` as ``main << 16 | sub << 24``
(PX4 ``src/modules/commander/px4_custom_mode.h``), valid when ``base_mode`` has
``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``.
Names follow PX4's and MAVSDK's: AUTO.LOITER is ``"HOLD"``, AUTO.TAKEOFF ``"TAKEOFF"``.
"""

from __future__ import annotations

from dataclasses import dataclass

MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MODE_FLAG_SAFETY_ARMED = 128

_MAIN = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
    8: "RATTITUDE",
    9: "SIMPLE",
    10: "TERMINATION",
}
_AUTO = {
    1: "READY",
    2: "TAKEOFF",
    3: "HOLD",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
    10: "VTOL_TAKEOFF",
}
AUTO_MAIN = 4


@dataclass(frozen=True)
class Px4Mode:
    """A PX4 mode: ``main`` mode and, for AUTO (4), its ``sub`` mode."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        """``HEARTBEAT.custom_mode`` as PX4 encodes it."""
        return (self.main << 16) | (self.sub << 24)

    @property
    def name(self) -> str:
        """The mode's name (``"OFFBOARD"``, ``"HOLD"``...) or ``"UNKNOWN(main.sub)"``."""
        if self.main == AUTO_MAIN:
            return _AUTO.get(self.sub, f"UNKNOWN({self.main}.{self.sub})")
        return _MAIN.get(self.main, f"UNKNOWN({self.main}.{self.sub})")


def decode_mode(base_mode: int, custom_mode: int) -> str:
    """The mode name of a PX4 HEARTBEAT; ``"UNKNOWN"`` without the custom-mode flag."""
    if not base_mode & MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "UNKNOWN"
    return Px4Mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF).name


def mode_named(name: str) -> Px4Mode:
    """The :class:`Px4Mode` of a name; raises ``ValueError`` naming an unknown one."""
    for main, text in _MAIN.items():
        if text == name:
            return Px4Mode(main)
    for sub, text in _AUTO.items():
        if text == name:
            return Px4Mode(AUTO_MAIN, sub)
    known = sorted({*_MAIN.values(), *_AUTO.values()})
    raise ValueError(f"PX4 mode {name!r} is not one of {known}")


def set_mode_params(mode: Px4Mode, armed: bool) -> tuple[float, float, float]:
    """``MAV_CMD_DO_SET_MODE`` param1..3: base mode (1, or 129 when armed), main, sub."""
    base = MODE_FLAG_CUSTOM_MODE_ENABLED | (MODE_FLAG_SAFETY_ARMED if armed else 0)
    return float(base), float(mode.main), float(mode.sub)
