"""The parameter service (CRTP port 2): TOC, reads and writes that are echoed back.

Channels (firmware ``src/modules/src/param_logic.c``; cflib ``cflib/crazyflie/param.py``):

- 0 TOC: ``03`` info -> ``03 count(u16) crc(u32)``; ``02 iL iH`` item ->
  ``02 iL iH type group\\0 name\\0``.
- 1 read: ``iL iH`` -> ``iL iH 00 value`` (the value exactly as wide as its type);
  an unknown index -> ``iL iH 02`` (ENOENT).
- 2 write: ``iL iH value`` -> the same bytes back on channel 2 once applied
  (``paramWriteProcess``): cflib takes them as the new value and its write queue waits
  for them. A read-only or unknown parameter is answered with its current value (or
  ENOENT) and counted.

The on-board code reads the values it needs with :meth:`ParamTable.value`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

from sitl.crazyflie.toc import PARAM_FLOAT, PARAM_FORMATS, PARAM_READ_ONLY, PARAM_UINT8, Toc
from sitl.crazyflie.toc import Variable as _Variable

ENOENT = 2
TOC_CMD_ITEM, TOC_CMD_INFO = 2, 3
CH_TOC, CH_READ, CH_WRITE, CH_MISC = 0, 1, 2, 3


@dataclass(frozen=True)
class ParamSpec:
    """A parameter with its default (firmware name and default)."""

    group: str
    name: str
    type_byte: int
    default: float


PARAMETERS: tuple[ParamSpec, ...] = (
    # src/modules/src/estimator/estimator.c, controller/controller.c: 0 = auto
    ParamSpec("stabilizer", "estimator", PARAM_UINT8, 0),
    ParamSpec("stabilizer", "controller", PARAM_UINT8, 0),
    # src/modules/src/supervisor.c: nonzero turns the motors off (an emergency stop)
    ParamSpec("stabilizer", "stop", PARAM_UINT8, 0),
    # src/modules/src/crtp_commander_rpyt.c: 1 ANGLE, 0 RATE (roll, pitch ANGLE; yaw RATE)
    ParamSpec("flightmode", "stabModeRoll", PARAM_UINT8, 1),
    ParamSpec("flightmode", "stabModePitch", PARAM_UINT8, 1),
    ParamSpec("flightmode", "stabModeYaw", PARAM_UINT8, 0),
    # src/modules/src/crtp_localization_service.c
    ParamSpec("locSrv", "extPosStdDev", PARAM_FLOAT, 0.01),
    ParamSpec("locSrv", "extQuatStdDev", PARAM_FLOAT, 4.5e-3),
    # src/modules/src/supervisor.c: tumble check on
    ParamSpec("supervisor", "tmblChckEn", PARAM_UINT8, 1),
    # src/modules/src/estimator/estimator_kalman.c (cflib utils/reset_estimator.py writes it)
    ParamSpec("kalman", "resetEstimation", PARAM_UINT8, 0),
    # src/modules/src/crtp_commander_high_level.c
    ParamSpec("commander", "enHighLevel", PARAM_UINT8, 1),
    # src/hal/src/pm_stm32f4.c (read-only here: the simulated battery decides)
    ParamSpec("pm", "lowVoltage", PARAM_FLOAT | PARAM_READ_ONLY, 3.2),
    ParamSpec("pm", "criticalLowVoltage", PARAM_FLOAT | PARAM_READ_ONLY, 3.0),
)
"""The parameters the simulated firmware has (a subset of the real one's)."""


@dataclass
class ParamCounts:
    """Counters of the parameter service."""

    reads: int = 0
    writes: int = 0
    writes_refused: int = 0
    """Writes to a read-only parameter, or of a non-finite float (answered, not applied)."""
    unknown_index: int = 0
    malformed: int = 0


class ParamTable:
    """The parameters' values and the service that serves them."""

    def __init__(self, specs: Sequence[ParamSpec] = PARAMETERS) -> None:
        self.toc = Toc(
            [_Variable(s.group, s.name, s.type_byte) for s in specs], PARAM_FORMATS, type_mask=0x0F
        )
        self._values = [float(s.default) for s in specs]
        self.stats = ParamCounts()

    def value(self, full_name: str) -> float:
        """The current value of ``group.name``."""
        return self._values[self.toc.index(full_name)]

    def set(self, full_name: str, value: float) -> None:
        """Set a value on board (no reply; cflib is not told)."""
        self._values[self.toc.index(full_name)] = float(value)

    def _packed(self, index: int) -> bytes:
        fmt = self.toc.format(index)
        value = self._values[index]
        return struct.pack(fmt, value if fmt in ("<f", "<d", "<e") else int(value))

    def handle(self, channel: int, data: bytes) -> tuple[int, bytes] | None:
        """The reply ``(channel, data)`` to a request on ``channel``, or None (dropped)."""
        if channel == CH_TOC:
            if data[:1] == bytes([TOC_CMD_INFO]) and len(data) == 1:
                return CH_TOC, bytes([TOC_CMD_INFO]) + self.toc.info()
            if data[:1] == bytes([TOC_CMD_ITEM]) and len(data) == 3:
                index = struct.unpack_from("<H", data, 1)[0]
                if index >= len(self.toc):
                    self.stats.unknown_index += 1
                    return CH_TOC, data + bytes([ENOENT])
                return CH_TOC, bytes([TOC_CMD_ITEM]) + self.toc.item(index)
        elif channel == CH_READ and len(data) == 2:
            self.stats.reads += 1
            index = struct.unpack("<H", data)[0]
            if index >= len(self.toc):
                self.stats.unknown_index += 1
                return CH_READ, data + bytes([ENOENT])
            return CH_READ, data + b"\0" + self._packed(index)
        elif channel == CH_WRITE and len(data) >= 3:
            return self._write(data)
        self.stats.malformed += 1
        return None

    def _write(self, data: bytes) -> tuple[int, bytes] | None:
        index = struct.unpack_from("<H", data)[0]
        if index >= len(self.toc):
            self.stats.unknown_index += 1
            return CH_WRITE, data[:2] + bytes([ENOENT])
        fmt = self.toc.format(index)
        if len(data) != 2 + struct.calcsize(fmt):
            self.stats.malformed += 1
            return None
        value = float(struct.unpack_from(fmt, data, 2)[0])
        if self.toc.variables[index].type_byte & PARAM_READ_ONLY or not math.isfinite(value):
            self.stats.writes_refused += 1
            return CH_WRITE, data[:2] + self._packed(index)
        self.stats.writes += 1
        self._values[index] = value
        return CH_WRITE, bytes(data)
