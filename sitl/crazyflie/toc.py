"""Typed variables and their tables of contents (TOC v2), for the log and the parameters.

A TOC item on the wire is ``index (u16 LE), type byte, group NUL, name NUL``
(firmware ``src/modules/src/log.c`` ``logTOCProcess`` and ``param_logic.c``; cflib
``cflib/crazyflie/toc.py``, ``log.py`` ``LogTocElement``, ``param.py``
``ParamTocElement``). The info reply carries the item count and a CRC that cflib only
uses as the key of its TOC cache (``TocCache``): ours is the CRC-32 of every item,
so it changes whenever the table does and is the same from run to run.

Log type codes (``LOG_UINT8`` ...): 1 u8, 2 u16, 3 u32, 4 i8, 5 i16, 6 i32, 7 float,
8 FP16; the TOC carries the bare code. Parameter type bytes (``PARAM_UINT8`` ...):
0x08 u8, 0x09 u16, 0x0A u32, 0x0B u64, 0x00 i8, 0x01 i16, 0x02 i32, 0x03 i64, 0x05 FP16,
0x06 float, 0x07 double; 0x40 marks read-only (0x10 "extended" is never set here: it
would make cflib ask for extended types).
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

LOG_FORMATS = {1: "<B", 2: "<H", 3: "<I", 4: "<b", 5: "<h", 6: "<i", 7: "<f", 8: "<e"}
"""struct format of each log type code."""

PARAM_FORMATS = {
    0x08: "<B",
    0x09: "<H",
    0x0A: "<I",
    0x0B: "<Q",
    0x00: "<b",
    0x01: "<h",
    0x02: "<i",
    0x03: "<q",
    0x05: "<e",
    0x06: "<f",
    0x07: "<d",
}
"""struct format of each parameter type (the low nibble of the type byte)."""

PARAM_READ_ONLY = 0x40
MAX_NAME_CHARS = 24
"""Group plus name, at most (the firmware asserts ``2 + len(group) + len(name) <= 26``)."""

LOG_UINT8, LOG_UINT16, LOG_UINT32, LOG_INT8, LOG_INT16, LOG_INT32, LOG_FLOAT = 1, 2, 3, 4, 5, 6, 7
PARAM_UINT8, PARAM_FLOAT = 0x08, 0x06


@dataclass(frozen=True)
class Variable:
    """One TOC entry: ``group.name`` of wire type ``type_byte``."""

    group: str
    name: str
    type_byte: int

    @property
    def full_name(self) -> str:
        """``group.name``."""
        return f"{self.group}.{self.name}"


def pack_value(fmt: str, value: float) -> bytes:
    """``value`` packed as ``fmt``, saturated to the type's range (integers rounded)."""
    if fmt in ("<f", "<d", "<e"):
        if fmt == "<e" and math.isfinite(value):
            value = max(-65504.0, min(65504.0, value))
        return struct.pack(fmt, value)
    bits = struct.calcsize(fmt) * 8
    low, high = (
        (0, (1 << bits) - 1) if fmt[1].isupper() else (-(1 << (bits - 1)), (1 << (bits - 1)) - 1)
    )
    number = round(value) if math.isfinite(value) else 0
    return struct.pack(fmt, min(high, max(low, number)))


class Toc:
    """An ordered table of :class:`Variable`; the index on the wire is the position."""

    def __init__(
        self, variables: Sequence[Variable], formats: dict[int, str], type_mask: int = 0xFF
    ) -> None:
        names = [v.full_name for v in variables]
        if len(set(names)) != len(names):
            raise ValueError("duplicate TOC names")
        for v in variables:
            if len(v.group) + len(v.name) > MAX_NAME_CHARS:
                raise ValueError(f"TOC name {v.full_name!r} is longer than the firmware allows")
            if v.type_byte & type_mask not in formats:
                raise ValueError(f"TOC type {v.type_byte:#x} of {v.full_name!r} is unknown")
        self.variables = tuple(variables)
        self._formats = formats
        self._type_mask = type_mask
        self._index = {name: i for i, name in enumerate(names)}
        self.crc = zlib.crc32(b"".join(self.item(i) for i in range(len(self.variables))))

    def __len__(self) -> int:
        return len(self.variables)

    def index(self, full_name: str) -> int:
        """The index of ``group.name``; ``KeyError`` when absent."""
        return self._index[full_name]

    def format(self, index: int) -> str:
        """The struct format of entry ``index``."""
        return self._formats[self.variables[index].type_byte & self._type_mask]

    def item(self, index: int) -> bytes:
        """The TOC item's bytes after the command byte: ``iL iH type group\\0 name\\0``."""
        v = self.variables[index]
        return (
            struct.pack("<HB", index, v.type_byte)
            + v.group.encode()
            + b"\0"
            + v.name.encode()
            + b"\0"
        )

    def info(self, max_blocks: int | None = None, max_operations: int | None = None) -> bytes:
        """The v2 info reply after the command byte: count u16, CRC u32 (and log limits)."""
        out = struct.pack("<HI", len(self.variables), self.crc)
        if max_blocks is not None and max_operations is not None:
            out += bytes([max_blocks, max_operations])
        return out
