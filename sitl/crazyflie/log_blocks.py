"""The log service (CRTP port 5): the log TOC and log blocks streamed in simulation time.

Channels (firmware ``src/modules/src/log.c``; cflib ``cflib/crazyflie/log.py``):

- 0 TOC v2: ``03`` info -> ``03 count(u16) crc(u32) 16 128`` (blocks, operations);
  ``02 iL iH`` -> ``02 iL iH type group\\0 name\\0``.
- 1 control, every reply ``cmd block status`` (status an errno): ``06 blk (t iL iH)...``
  create, ``07 blk ...`` append, ``03 blk period`` start (period in 10 ms units),
  ``08 blk ms(u16)`` start (v2), ``04 blk`` stop, ``02 blk`` delete, ``05`` reset. ``t`` is
  ``fetch | stored << 4``; values go out in the fetch type.
- 2 data: ``blk t0 t1 t2 values...``, ``t`` the 24-bit milliseconds since boot
  (here: of simulation time), values little-endian in block order.

Limits as the firmware's: 16 blocks, 128 variables in all, 26 data bytes per block.
Errors: ENOENT 2 (no such block or variable), E2BIG 7 (block too long), ENOEXEC 8
(unknown command or type, zero period), ENOMEM 12 (too many blocks or variables),
EEXIST 17 (block exists).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from sitl.crazyflie.toc import LOG_FORMATS, Toc, Variable, pack_value

ENOENT, E2BIG, ENOEXEC, ENOMEM, EEXIST = 2, 7, 8, 12, 17
CMD_DELETE, CMD_START, CMD_STOP, CMD_RESET, CMD_CREATE, CMD_APPEND, CMD_START_V2 = (
    2,
    3,
    4,
    5,
    6,
    7,
    8,
)
TOC_CMD_ITEM, TOC_CMD_INFO = 2, 3
CH_TOC, CH_CONTROL, CH_DATA = 0, 1, 2
MAX_BLOCKS = 16
MAX_OPERATIONS = 128
MAX_BLOCK_BYTES = 26


@dataclass
class _Block:
    items: list[tuple[int, str]] = field(default_factory=list)  # (TOC index, wire format)
    period_us: int = 0
    next_due_us: int | None = None  # None: stopped

    @property
    def size(self) -> int:
        return sum(struct.calcsize(fmt) for _, fmt in self.items)


@dataclass
class LogCounts:
    """Counters of the log service."""

    control: int = 0
    control_errors: int = 0
    """Control requests answered with a nonzero status."""
    data_packets: int = 0
    malformed: int = 0


class LogBlocks:
    """The log TOC and the blocks a client configured.

    Parameters
    ----------
    variables : sequence of Variable
        The log TOC (``type_byte`` a bare log type code).
    """

    def __init__(self, variables: Sequence[Variable]) -> None:
        self.toc = Toc(variables, LOG_FORMATS)
        self.stats = LogCounts()
        self._blocks: dict[int, _Block] = {}

    @property
    def running(self) -> dict[int, int]:
        """The started blocks and their periods, µs."""
        return {b: blk.period_us for b, blk in self._blocks.items() if blk.next_due_us is not None}

    def handle(self, channel: int, data: bytes, now_us: int) -> tuple[int, bytes] | None:
        """The reply ``(channel, data)`` to a request, or None when it is dropped."""
        if channel == CH_TOC:
            if data == bytes([TOC_CMD_INFO]):
                return CH_TOC, bytes([TOC_CMD_INFO]) + self.toc.info(MAX_BLOCKS, MAX_OPERATIONS)
            if len(data) == 3 and data[0] == TOC_CMD_ITEM:
                index = struct.unpack_from("<H", data, 1)[0]
                if index < len(self.toc):
                    return CH_TOC, bytes([TOC_CMD_ITEM]) + self.toc.item(index)
                return CH_TOC, data + bytes([ENOENT])
        elif channel == CH_CONTROL and data:
            self.stats.control += 1
            status = self._control(data, now_us)
            if status:
                self.stats.control_errors += 1
            return CH_CONTROL, bytes([data[0], data[1] if len(data) > 1 else 0, status])
        self.stats.malformed += 1
        return None

    def _control(self, data: bytes, now_us: int) -> int:
        cmd = data[0]
        if cmd == CMD_RESET:
            self._blocks.clear()
            return 0
        if len(data) < 2:
            return ENOEXEC
        block_id = data[1]
        block = self._blocks.get(block_id)
        if cmd in (CMD_CREATE, CMD_APPEND):
            if cmd == CMD_CREATE and block is not None:
                return EEXIST
            if cmd == CMD_APPEND and block is None:
                return ENOENT
            if cmd == CMD_CREATE and len(self._blocks) >= MAX_BLOCKS:
                return ENOMEM
            return self._add(block_id, data[2:], block)
        if block is None:
            return ENOENT
        if cmd == CMD_START and len(data) == 3:
            return self._start(block, data[2] * 10_000, now_us)
        if cmd == CMD_START_V2 and len(data) == 4:
            return self._start(block, struct.unpack_from("<H", data, 2)[0] * 1000, now_us)
        if cmd == CMD_STOP and len(data) == 2:
            block.next_due_us = None
            return 0
        if cmd == CMD_DELETE and len(data) == 2:
            del self._blocks[block_id]
            return 0
        return ENOEXEC

    def _add(self, block_id: int, spec: bytes, block: _Block | None) -> int:
        if len(spec) % 3:
            return ENOEXEC
        items = []
        for k in range(0, len(spec), 3):
            fetch = spec[k] & 0x0F
            index = struct.unpack_from("<H", spec, k + 1)[0]
            if fetch not in LOG_FORMATS:
                return ENOEXEC
            if index >= len(self.toc):
                return ENOENT
            items.append((index, LOG_FORMATS[fetch]))
        new = _Block(
            list(block.items) if block else [],
            block.period_us if block else 0,
            block.next_due_us if block else None,
        )
        new.items += items
        if new.size > MAX_BLOCK_BYTES:
            return E2BIG
        others = sum(len(b.items) for i, b in self._blocks.items() if i != block_id)
        if others + len(new.items) > MAX_OPERATIONS:
            return ENOMEM
        self._blocks[block_id] = new
        return 0

    @staticmethod
    def _start(block: _Block, period_us: int, now_us: int) -> int:
        if period_us <= 0:
            return ENOEXEC
        block.period_us = period_us
        block.next_due_us = now_us + period_us
        return 0

    # -- streaming ----------------------------------------------------------------------

    def next_due_us(self) -> int | None:
        """Simulation time of the next log packet, or None."""
        due = [b.next_due_us for b in self._blocks.values() if b.next_due_us is not None]
        return min(due) if due else None

    def take_due(self, now_us: int, value: Callable[[str], float]) -> list[bytes]:
        """The data packets (channel 2 payloads) due at ``now_us``, in block order.

        ``value(full_name)`` gives a variable's current value.
        """
        out = []
        for block_id in sorted(self._blocks):
            block = self._blocks[block_id]
            if block.next_due_us is None or block.next_due_us > now_us:
                continue
            nxt = block.next_due_us + block.period_us
            block.next_due_us = nxt if nxt > now_us else now_us + block.period_us
            stamp = (now_us // 1000) & 0xFFFFFF
            payload = (
                bytes([block_id])
                + stamp.to_bytes(3, "little")
                + b"".join(
                    pack_value(fmt, value(self.toc.variables[i].full_name))
                    for i, fmt in block.items
                )
            )
            out.append(payload)
            self.stats.data_packets += 1
        return out
