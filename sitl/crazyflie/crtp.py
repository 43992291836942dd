"""CRTP packets over UDP: the codec, written from the protocol.

One UDP datagram carries one CRTP packet: a header byte, then 0 to 30 data bytes,
with no length, checksum or other framing (cflib >= 0.1.32 ``cflib/crtp/udpdriver.py``;
``CRTP_MAX_DATA_SIZE`` in the firmware's ``src/modules/interface/crtp.h``).

Header: bits 7-4 the port, bits 3-2 reserved, bits 1-0 the channel. cflib sets the
reserved bits (``CRTPPacket._update_header``, kept for the bootloader), the firmware
leaves them 0 (``CRTP_HEADER``); we decode either and send them as the firmware does.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

MAX_DATA = 30
"""Data bytes after the header, at most (``CRTP_MAX_DATA_SIZE``)."""


class Port(IntEnum):
    """CRTP ports (firmware ``crtp.h``, cflib ``CRTPPort``)."""

    CONSOLE = 0
    PARAM = 2
    COMMANDER = 3
    MEM = 4
    LOG = 5
    LOCALIZATION = 6
    GENERIC_COMMANDER = 7
    HIGH_LEVEL = 8
    SUPERVISOR = 9
    PLATFORM = 13
    LINK = 15


class CrtpError(ValueError):
    """A datagram that is no CRTP packet (empty or too long)."""


@dataclass(frozen=True)
class Packet:
    """One CRTP packet: ``port`` 0..15, ``channel`` 0..3 and its data bytes."""

    port: int
    channel: int
    data: bytes = b""

    def __post_init__(self) -> None:
        if not (0 <= self.port <= 15 and 0 <= self.channel <= 3):
            raise CrtpError(f"CRTP port {self.port!r} / channel {self.channel!r} out of range")
        if len(self.data) > MAX_DATA:
            raise CrtpError(f"CRTP data of {len(self.data)} bytes exceeds {MAX_DATA}")

    @property
    def address(self) -> tuple[int, int]:
        """``(port, channel)``."""
        return (self.port, self.channel)


def decode(datagram: bytes) -> Packet:
    """The packet in one datagram; raises :class:`CrtpError` when there is none."""
    if not datagram:
        raise CrtpError("empty datagram: no CRTP header")
    if len(datagram) > 1 + MAX_DATA:
        raise CrtpError(
            f"datagram of {len(datagram)} bytes: a CRTP packet has at most {1 + MAX_DATA}"
        )
    header = datagram[0]
    return Packet(header >> 4, header & 0x03, bytes(datagram[1:]))


def encode(packet: Packet) -> bytes:
    """The datagram of ``packet`` (reserved header bits 0, as the firmware sends)."""
    return bytes([(packet.port << 4) | packet.channel]) + packet.data
