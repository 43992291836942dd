"""Bytes from a transport into MAVLink messages, with what did not parse counted.

:func:`parse_frames` feeds one read of the transport to the link's parser
(:class:`links.signing.SigningMAVLink`) and returns the good messages and the number of
bad frames: BAD_DATA, a parse error, and, on a datagram transport, a frame cut short by
the datagram's end (a datagram holds whole frames, so a partial one is never carried
over to the next). :func:`readable` polls a transport without blocking.

Why apart from the link: framing is a function of the parser's state and the bytes, no
lock and no thread; :class:`links.mavlink_link.MavlinkLink`'s receive thread calls it
and then logs and handles the messages.
"""

from __future__ import annotations

import select

from pymavlink.dialects.v20 import all as mavlink

from links.signing import SigningMAVLink
from links.transport import Transport

__all__ = ["parse_frames", "readable"]


def readable(transport: Transport) -> bool:
    """Whether ``transport`` has bytes waiting (a poll that does not block)."""
    return bool(select.select([transport.fileno()], [], [], 0.0)[0])


def parse_frames(
    parser: SigningMAVLink, data: bytes, datagram: bool
) -> tuple[list[mavlink.MAVLink_message], int]:
    """The good messages in ``data`` and how many frames were bad (module docstring).

    ``datagram``: ``data`` is one datagram, so the parser starts it afresh."""
    p = parser
    if datagram:  # a datagram is whole frames: never carry a partial one over
        p.buf, p.buf_index = bytearray(), 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2
        p.have_prefix_error = False
    bad = 0
    try:
        msgs = p.parse_buffer(data) or []
    except mavlink.MAVError:
        msgs = []
        bad += 1
    bad += sum(1 for m in msgs if m.get_type() == "BAD_DATA")
    if datagram and p.buf_len() > 0:  # a frame cut short by the datagram's end
        bad += 1
    return [msg for msg in msgs if msg.get_type() != "BAD_DATA"], bad
