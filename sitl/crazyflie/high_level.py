"""The high-level commander (CRTP port 8): take-off, land, go-to and stop, planned on board.

Packets (cflib ``cflib/crazyflie/high_level_commander.py``; firmware
``src/modules/src/crtp_commander_high_level.c``), group mask second, 0 = all groups:
``03 grp`` stop; ``07 grp <f height m> <f yaw rad> <? use current yaw> <f duration s>``
take-off; ``08 grp`` the same layout for land; ``0C grp relative linear <f x y z yaw_rad
duration>`` go-to (``04 grp relative <fffff>`` the older one). Others (trajectories,
spirals) are counted and ignored.

The planner starts from the current position estimate and moves to the goal along a
smooth (quintic, zero end velocity and acceleration) path in ``duration`` seconds; it
outputs absolute position setpoints with velocity and acceleration feed-forward. After a landing it
goes idle, and an idle planner gives the null setpoint (motors off), as the firmware's
does. Motion commands are refused while the supervisor does not let the motors run
(``EBUSY`` in the firmware; here counted).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import Enum

from sitl.crazyflie.setpoints import NULL, Mode, Setpoint, SetpointError

CMD_STOP, CMD_GO_TO, CMD_TAKEOFF, CMD_LAND, CMD_GO_TO_2 = 3, 4, 7, 8, 12
_TAKEOFF = struct.Struct("<Bff?f")
_GO_TO = struct.Struct("<BBfffff")
_GO_TO_2 = struct.Struct("<BBBfffff")


Vector3 = tuple[float, float, float]


class PlannerState(Enum):
    """``enum trajectory_state``."""

    IDLE = 0
    FLYING = 1
    LANDING = 2
    DISABLED = 3


@dataclass(frozen=True)
class _Segment:
    start_s: float
    duration_s: float
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    yaw_start_deg: float
    yaw_goal_deg: float


def _smooth(tau: float) -> tuple[float, float, float]:
    """Quintic 0 -> 1 with its first and second derivatives per unit ``tau`` (zero velocity
    and acceleration at both ends)."""
    tau = min(1.0, max(0.0, tau))
    return (
        tau**3 * (10 - 15 * tau + 6 * tau * tau),
        30 * tau * tau * (1 - tau) ** 2,
        60 * tau * (1 - tau) * (1 - 2 * tau),
    )


class HighLevelCommander:
    """The planner; :meth:`handle` takes a packet, :meth:`setpoint` is polled each tick."""

    def __init__(self) -> None:
        self.state = PlannerState.IDLE
        self.refused = 0
        self.ignored = 0
        self._segment: _Segment | None = None
        self._hold: tuple[tuple[float, float, float], float] | None = None

    @property
    def active(self) -> bool:
        """Flying or landing (``supervisor.info`` bit 8)."""
        return self.state in (PlannerState.FLYING, PlannerState.LANDING)

    def finished(self, now_s: float) -> bool:
        """True with no trajectory or one that has reached its end (bit 9)."""
        seg = self._segment
        return seg is None or now_s >= seg.start_s + seg.duration_s

    def disable(self) -> None:
        """A low-level setpoint took over (``crtpCommanderHighLevelStop`` via the commander)."""
        self.state, self._segment, self._hold = PlannerState.DISABLED, None, None

    def handle(
        self,
        data: bytes,
        now_s: float,
        position: tuple[float, float, float],
        yaw_deg: float,
        can_fly: bool,
    ) -> None:
        """Apply one 8:0 packet; ``position`` (m) and ``yaw_deg`` are the current estimate."""
        if len(data) < 2:
            raise SetpointError("high-level command without a group mask")
        cmd = data[0]
        if cmd == CMD_STOP:
            self.state, self._segment, self._hold = PlannerState.IDLE, None, None
            return
        if cmd in (CMD_TAKEOFF, CMD_LAND):
            if len(data) != 1 + _TAKEOFF.size:
                raise SetpointError(f"take-off/land: {len(data)} bytes")
            _, height, yaw_rad, use_current, duration = _TAKEOFF.unpack(data[1:])
            self._finite(height, yaw_rad, duration)
            goal = (position[0], position[1], height)
            yaw_goal = yaw_deg if use_current else math.degrees(yaw_rad)
            state = PlannerState.FLYING if cmd == CMD_TAKEOFF else PlannerState.LANDING
        elif cmd in (CMD_GO_TO, CMD_GO_TO_2):
            layout = _GO_TO if cmd == CMD_GO_TO else _GO_TO_2
            if len(data) != 1 + layout.size:
                raise SetpointError(f"go-to: {len(data)} bytes")
            fields = layout.unpack(data[1:])
            relative, (x, y, z, yaw_rad, duration) = fields[1], fields[-5:]
            self._finite(x, y, z, yaw_rad, duration)
            base = self._reference(now_s)[0] if self._hold or self._segment else position
            goal = (base[0] + x, base[1] + y, base[2] + z) if relative else (x, y, z)
            yaw_goal = (yaw_deg + math.degrees(yaw_rad)) if relative else math.degrees(yaw_rad)
            state = PlannerState.FLYING
        else:
            self.ignored += 1
            return
        if (
            not can_fly
            or duration < 0
            or (cmd in (CMD_GO_TO, CMD_GO_TO_2) and self.state != PlannerState.FLYING)
        ):
            self.refused += 1
            return
        start = self._reference(now_s)[0] if self.active else position
        self._segment = _Segment(now_s, max(duration, 1e-3), tuple(start), goal, yaw_deg, yaw_goal)
        self._hold = None
        self.state = state

    @staticmethod
    def _finite(*values: float) -> None:
        if not all(math.isfinite(v) for v in values):
            raise SetpointError(f"non-finite high-level command value in {values!r}")

    def _reference(self, now_s: float) -> tuple[Vector3, Vector3, Vector3, float]:
        """Position, velocity, acceleration (z-up world) and yaw (degrees) planned now."""
        if self._segment is None:
            assert self._hold is not None
            return self._hold[0], (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self._hold[1]
        seg = self._segment
        s, ds, dds = _smooth((now_s - seg.start_s) / seg.duration_s)
        moving = now_s < seg.start_s + seg.duration_s
        k1, k2 = (ds / seg.duration_s, dds / seg.duration_s**2) if moving else (0.0, 0.0)
        span = tuple(b - a for a, b in zip(seg.start, seg.goal, strict=True))
        pos = tuple(a + s * d for a, d in zip(seg.start, span, strict=True))
        yaw = seg.yaw_start_deg + s * (seg.yaw_goal_deg - seg.yaw_start_deg)
        return pos, tuple(k1 * d for d in span), tuple(k2 * d for d in span), yaw

    def setpoint(self, now_s: float) -> Setpoint:
        """The planner's setpoint now: a position with feed-forward, or the null one."""
        if not self.active:
            return NULL
        pos, vel, acc, yaw = self._reference(now_s)
        if self._segment is not None and self.finished(now_s):
            if self.state == PlannerState.LANDING:
                self.state, self._segment = PlannerState.IDLE, None
                return NULL
            self._hold, self._segment = (pos, yaw), None
        return Setpoint(
            position=pos,
            velocity=vel,
            acceleration=acc,
            yaw=yaw,
            mode_x=Mode.ABS,
            mode_y=Mode.ABS,
            mode_z=Mode.ABS,
            mode_yaw=Mode.ABS,
        )
