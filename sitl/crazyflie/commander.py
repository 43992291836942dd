"""Which setpoint the controller gets: priorities, the thrust lock and the setpoint's age.

As the firmware's ``src/modules/src/commander.c`` and ``crtp_commander_rpyt.c``:

- Priorities: the CRTP setpoints (3:0 legacy, 7:0 generic) have priority 2, the
  high-level commander 1. A setpoint is taken when its priority is at least the
  current one; taking a priority-2 setpoint stops the high-level planner.
  ``send_notify_setpoint_stop`` (7:1 ``00``) relaxes the priority to the lowest
  (``commanderRelaxPriority``): the high-level commander takes over again and, idle,
  feeds fresh null setpoints (motors off, no watchdog trip).
- The setpoint's timestamp is when it was taken; the supervisor's watchdog reads its
  age. The high-level commander's setpoints are fresh every tick while it has priority.
- Thrust lock (legacy setpoint only): locked at boot; a legacy packet with thrust
  exactly 0 unlocks it, until restart (firmware >= 2023.06 re-locks only while the
  commander priority is DISABLE, i.e. after boot). Locked: thrust 0.
"""

from __future__ import annotations

import struct

from sitl.crazyflie.high_level import HighLevelCommander
from sitl.crazyflie.setpoints import NULL, Setpoint, SetpointError, decode_generic, decode_rpyt
from sitl.crazyflie.thrust_model import ThrustModel

PRIORITY_DISABLE, PRIORITY_HIGHLEVEL, PRIORITY_CRTP = 0, 1, 2
META_NOTIFY_SETPOINT_STOP = 0


class Commander:
    """The current setpoint, its priority and time, and the thrust lock."""

    def __init__(self, model: ThrustModel, high_level: HighLevelCommander) -> None:
        self.model = model
        self.high_level = high_level
        self.priority = PRIORITY_DISABLE
        self.setpoint: Setpoint = NULL
        self.setpoint_time_s = 0.0
        self.thrust_locked = True

    def age_s(self, now_s: float) -> float:
        """How old the current setpoint is, s."""
        return now_s - self.setpoint_time_s

    def _take(self, now_s: float, setpoint: Setpoint, priority: int) -> bool:
        if priority < self.priority:
            return False
        if priority == PRIORITY_CRTP:
            self.high_level.disable()
        self.priority, self.setpoint, self.setpoint_time_s = priority, setpoint, now_s
        return True

    def on_legacy(
        self, now_s: float, data: bytes, roll_angle: bool, pitch_angle: bool, yaw_angle: bool
    ) -> Setpoint:
        """A 3:0 packet; raises :class:`SetpointError` (and changes nothing) when it is
        malformed. A zero thrust gives thrust 0 locked or not, so unlocking after the
        decoding is the firmware's order."""
        setpoint = decode_rpyt(
            data, self.model, roll_angle, pitch_angle, yaw_angle, self.thrust_locked
        )
        if struct.unpack_from("<H", data, 12)[0] == 0:
            self.thrust_locked = False
        self._take(now_s, setpoint, PRIORITY_CRTP)
        return setpoint

    def on_generic(self, now_s: float, data: bytes) -> Setpoint:
        """A 7:0 packet; raises :class:`SetpointError` when it is malformed."""
        setpoint = decode_generic(data)
        self._take(now_s, setpoint, PRIORITY_CRTP)
        return setpoint

    def on_meta(self, now_s: float, data: bytes) -> None:
        """A 7:1 packet: notify-setpoint-stop relaxes the priority."""
        if len(data) != 5 or data[0] != META_NOTIFY_SETPOINT_STOP:
            raise SetpointError(f"meta command {data[:1].hex() or 'empty'} of {len(data)} bytes")
        self.priority = PRIORITY_DISABLE

    def tick(self, now_s: float) -> None:
        """Let the high-level commander feed its setpoint while it may."""
        if self.priority <= PRIORITY_HIGHLEVEL:
            self._take(now_s, self.high_level.setpoint(now_s), PRIORITY_HIGHLEVEL)
