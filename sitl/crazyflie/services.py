"""The simulated firmware's CRTP services: each request packet to its replies.

Served (firmware ``src/modules/src/``; cflib module in brackets):

- 15 link (``crtpservice.c``): 15:0 echo (cflib's latency pings), 15:1 the source
  name ``Bitcraze Crazyflie`` zero-padded to 30 bytes (``platformservice.py``); the null
  packet 15:3 is the endpoint's (it answers scan probes).
- 13 platform (``platformservice.c``): 13:1 ``00`` -> protocol version 12 (int32 LE
  after the command byte); 13:0 ``01 arm`` the legacy arming request.
- 4 memory: ``01`` -> no memories (``mem/__init__.py``).
- 2 parameters (:mod:`sitl.crazyflie.params`), 5 log (:mod:`sitl.crazyflie.log_blocks`).
- 3:0, 7:0, 7:1 commander (:mod:`sitl.crazyflie.commander`), 8:0 high-level commander
  (:mod:`sitl.crazyflie.high_level`).
- 6 localization (``crtp_localization_service.c``; ``localization.py``): 6:0 ``<fff``
  external position; 6:1 type 8 ``<fffffff`` external pose (position, quaternion x, y,
  z, w: validated, the position used), type 3 emergency stop, type 4 its watchdog.
- 9 supervisor (``crtp_supervisor.c``; ``supervisor.py``): 9:0 ``0C`` -> ``8C`` +
  ``supervisor.info`` (u16); 9:1 ``01 arm`` -> ``81 success armed``, ``02`` ->
  ``82 success recovered``, ``03`` emergency stop, ``04`` emergency-stop watchdog.

Everything else is counted (``packets_unknown``) and dropped; a known packet with a
wrong size or a non-finite value is counted (``packets_rejected``) and dropped. Every
commander setpoint is also reported to :mod:`sitl.boundary` (the process's witness).
"""

from __future__ import annotations

import math
import struct

from sitl import boundary
from sitl.crazyflie.crtp import Packet, Port
from sitl.crazyflie.endpoint import CrtpCounts
from sitl.crazyflie.firmware import Firmware
from sitl.crazyflie.setpoints import SetpointError
from sitl.dynamics import PlantState

PROTOCOL_VERSION = 12
"""CRTP protocol version of firmware 2026.04 / 2026.08 (``crtp.h``)."""
SOURCE_NAME = b"Bitcraze Crazyflie"
LOC_EMERGENCY_STOP, LOC_EMERGENCY_STOP_WATCHDOG, LOC_EXT_POSE = 3, 4, 8
SUP_GET_INFO = 0x0C
SUP_ARM, SUP_RECOVER, SUP_EMERGENCY_STOP, SUP_EMERGENCY_STOP_WATCHDOG = 1, 2, 3, 4
_EXT_POSE = struct.Struct("<fffffff")
_EXT_POS = struct.Struct("<fff")


def releases_lockstep(packet: Packet) -> bool:
    """Whether ``packet`` is a setpoint packet that answers a lockstep frame (its size right)."""
    port, ch, n = packet.port, packet.channel, len(packet.data)
    return (
        (port == Port.COMMANDER and ch == 0 and n == 14)
        or (port == Port.GENERIC_COMMANDER and ch == 0 and n >= 1)
        or (port == Port.GENERIC_COMMANDER and ch == 1 and n == 5)
        or (port == Port.HIGH_LEVEL and ch == 0 and n >= 2)
    )


class Services:
    """Dispatches packets to the firmware; :meth:`handle` returns the replies."""

    def __init__(self, firmware: Firmware, stats: CrtpCounts) -> None:
        self.firmware = firmware
        self.stats = stats
        self.estop_watchdog_s: float | None = None

    def handle(self, packet: Packet, now_s: float, state: PlantState) -> tuple[list[Packet], bool]:
        """``(replies, commands)``: the reply packets, and whether the motors' command may
        have changed (the firmware should decide again now)."""
        self.stats.packets_in += 1
        try:
            return self._dispatch(packet, now_s, state)
        except SetpointError:
            self.stats.packets_rejected += 1
            return [], False

    def _dispatch(self, p: Packet, now_s: float, state: PlantState) -> tuple[list[Packet], bool]:
        fw, d = self.firmware, p.data
        if p.port == Port.LINK:
            if p.channel == 0:
                self.stats.pings += 1
                return [Packet(Port.LINK, 0, d)], False
            if p.channel == 1:
                return [Packet(Port.LINK, 1, SOURCE_NAME.ljust(30, b"\0"))], False
            if p.channel == 3:
                return [], False
        elif p.port == Port.PLATFORM:
            if p.channel == 1 and d == b"\x00":
                return [
                    Packet(Port.PLATFORM, 1, b"\x00" + struct.pack("<i", PROTOCOL_VERSION))
                ], False
            if p.channel == 0 and len(d) == 2 and d[0] == SUP_ARM:
                fw.supervisor.request_arming(bool(d[1]))
                return [], True
        elif p.port == Port.MEM and p.channel == 0 and d == b"\x01":
            return [Packet(Port.MEM, 0, b"\x01\x00")], False
        elif p.port == Port.PARAM:
            return self._reply(Port.PARAM, fw.params.handle(p.channel, d)), True
        elif p.port == Port.LOG:
            return self._reply(Port.LOG, fw.log.handle(p.channel, d, round(now_s * 1e6))), False
        elif p.port in (Port.COMMANDER, Port.GENERIC_COMMANDER, Port.HIGH_LEVEL):
            return self._commander(p, now_s, state)
        elif p.port == Port.LOCALIZATION:
            return self._localization(p, now_s, state)
        elif p.port == Port.SUPERVISOR:
            return self._supervisor(p, now_s)
        self.stats.packets_unknown += 1
        return [], False

    def _reply(self, port: int, reply: tuple[int, bytes] | None) -> list[Packet]:
        if reply is None:
            self.stats.packets_rejected += 1
            return []
        return [Packet(port, reply[0], reply[1])]

    def _commander(self, p: Packet, now_s: float, state: PlantState) -> tuple[list[Packet], bool]:
        fw, d = self.firmware, p.data
        if p.port == Port.COMMANDER and p.channel == 0:
            params = fw.params
            self._witness(
                lambda: fw.commander.on_legacy(
                    now_s,
                    d,
                    params.value("flightmode.stabModeRoll") != 0,
                    params.value("flightmode.stabModePitch") != 0,
                    params.value("flightmode.stabModeYaw") != 0,
                )
            )
            return [], True
        if p.port == Port.GENERIC_COMMANDER and p.channel == 0:
            self._witness(lambda: fw.commander.on_generic(now_s, d))
            return [], True
        if p.port == Port.GENERIC_COMMANDER and p.channel == 1:
            fw.commander.on_meta(now_s, d)
            self.stats.notify_setpoint_stops += 1
            return [], True
        if p.port == Port.HIGH_LEVEL and p.channel == 0:
            est = fw.estimate(state)
            fw.high_level.handle(d, now_s, est.position, est.yaw_deg, fw.supervisor.can_fly)
            self.stats.high_level_commands += 1
            return [], True
        self.stats.packets_unknown += 1
        return [], False

    def _witness(self, take) -> None:
        try:
            take()
        except SetpointError as exc:
            if "non-finite" in str(exc):  # a setpoint, but a bad one; a short packet is none
                self.stats.setpoints_non_finite += 1
                boundary.record(boundary.SetpointFault.NON_FINITE)
            raise
        self.stats.setpoints += 1
        boundary.record(None)

    def _localization(
        self, p: Packet, now_s: float, state: PlantState
    ) -> tuple[list[Packet], bool]:
        d = p.data
        if p.channel == 0:
            if len(d) != _EXT_POS.size:
                raise SetpointError(f"external position of {len(d)} bytes")
            self._external(_EXT_POS.unpack(d), None, state)
            return [], False
        if p.channel == 1 and d[:1] == bytes([LOC_EXT_POSE]):
            if len(d) != 1 + _EXT_POSE.size:
                raise SetpointError(f"external pose of {len(d)} bytes")
            values = _EXT_POSE.unpack_from(d, 1)
            self._external(values[:3], values[3:], state)
            return [], False
        if p.channel == 1 and d == bytes([LOC_EMERGENCY_STOP]):
            return self._emergency_stop()
        if p.channel == 1 and d == bytes([LOC_EMERGENCY_STOP_WATCHDOG]):
            self.estop_watchdog_s = now_s
            return [], False
        self.stats.packets_unknown += 1
        return [], False

    def _external(self, position, quaternion_xyzw, state: PlantState) -> None:
        values = tuple(position) + tuple(quaternion_xyzw or ())
        if not all(math.isfinite(v) for v in values):
            raise SetpointError("non-finite external pose")
        if quaternion_xyzw is not None and abs(sum(c * c for c in quaternion_xyzw) - 1) > 0.01:
            raise SetpointError("external pose quaternion is not of unit norm")
        self.firmware.on_external_position(tuple(position), state)
        self.stats.external_poses += 1

    def _emergency_stop(self) -> tuple[list[Packet], bool]:
        self.firmware.supervisor.request_emergency_stop()
        self.stats.emergency_stops += 1
        return [], True

    def _supervisor(self, p: Packet, now_s: float) -> tuple[list[Packet], bool]:
        sup, d = self.firmware.supervisor, p.data
        if p.channel == 0 and d == bytes([SUP_GET_INFO]):
            info = self.firmware.supervisor_info(now_s)
            return [
                Packet(Port.SUPERVISOR, 0, bytes([0x80 | SUP_GET_INFO]) + struct.pack("<H", info))
            ], False
        if p.channel == 1 and len(d) == 2 and d[0] == SUP_ARM:
            ok = sup.request_arming(bool(d[1]))
            return [Packet(Port.SUPERVISOR, 1, bytes([0x80 | SUP_ARM, ok, sup.armed]))], True
        if p.channel == 1 and d == bytes([SUP_RECOVER]):
            ok = sup.request_crash_recovery()
            return [Packet(Port.SUPERVISOR, 1, bytes([0x80 | SUP_RECOVER, ok, ok]))], True
        if p.channel == 1 and d == bytes([SUP_EMERGENCY_STOP]):
            return self._emergency_stop()
        if p.channel == 1 and d == bytes([SUP_EMERGENCY_STOP_WATCHDOG]):
            self.estop_watchdog_s = now_s
            return [], False
        self.stats.packets_unknown += 1
        return [], False

    def check_estop_watchdog(self, now_s: float) -> bool:
        """Stop the motors when the emergency-stop watchdog (once fed) starves for 1 s."""
        if self.estop_watchdog_s is not None and now_s > self.estop_watchdog_s + 1.0:
            self.estop_watchdog_s = None
            self._emergency_stop()
            return True
        return False
