"""Hostile inputs and the four inbound parsers they are fed to, shared by the fuzz tests
and ``scripts/fuzz_campaign.py``.

Strategies (hypothesis): random bytes; MAVLink 2 frames with a *valid* CRC but hostile
content (every numeric field drawn from NaN, inf, huge, negative-zero and ordinary
values, any target ids, any enums), unknown message ids, truncated and bit-flipped
frames, MAVLink 1, floods of several frames in one datagram; QTM RT client packets;
QTM 6D data packets with hostile floats and wrong sizes.

Targets: each ``feed(data)`` hands one input to the parser the way its socket would,
then asserts the properties (nothing raises, the input is counted, state stays
finite) and that a good message sent right after still gets through.
"""

from __future__ import annotations

import math
import select
import socket
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

HOSTILE_FLOATS = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e38, -1e38, 3.4e38, -0.0, 0.0, 1.0, 1e-45]),
    st.floats(width=32, allow_nan=True, allow_infinity=True),
)
MESSAGES = [
    mavlink.MAVLink_set_attitude_target_message,
    mavlink.MAVLink_command_long_message,
    mavlink.MAVLink_command_int_message,
    mavlink.MAVLink_attitude_message,
    mavlink.MAVLink_local_position_ned_message,
    mavlink.MAVLink_heartbeat_message,
    mavlink.MAVLink_sys_status_message,
    mavlink.MAVLink_extended_sys_state_message,
    mavlink.MAVLink_statustext_message,
    mavlink.MAVLink_command_ack_message,
    mavlink.MAVLink_set_mode_message,
    mavlink.MAVLink_att_pos_mocap_message,
]
INT_RANGES = {
    "int8_t": (-128, 127),
    "uint8_t": (0, 255),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}


def _field(kind: str, length: int) -> st.SearchStrategy:
    if kind == "char":
        return st.binary(max_size=length)
    one = HOSTILE_FLOATS if kind in ("float", "double") else st.integers(*INT_RANGES[kind])
    return st.lists(one, min_size=length, max_size=length) if length else one


@st.composite
def hostile_message(draw: st.DrawFn) -> mavlink.MAVLink_message:
    """A known message with every field hostile (and any target ids)."""
    cls = draw(st.sampled_from(MESSAGES))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    values = [
        draw(_field(kind, lengths[name]))
        for name, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True)
    ]
    return cls(*values)


@st.composite
def hostile_frame(draw: st.DrawFn) -> bytes:
    """One frame with a valid CRC: a hostile message, or an unknown id, v2 or v1."""
    src = draw(st.sampled_from([1, 1, 1, 255, 0, 42]))
    mav = mavlink.MAVLink(None, srcSystem=src, srcComponent=draw(st.sampled_from([1, 190])))
    mav.seq = draw(st.integers(0, 255))
    if draw(st.integers(0, 9)) == 0:  # an id no dialect here knows
        msg_id = draw(st.integers(50_000, 2**24 - 1))
        payload = draw(st.binary(max_size=64))
        header = struct.pack(
            "<BBBBBBBHB", 0xFD, len(payload), 0, 0, mav.seq, src, 1, msg_id & 0xFFFF, msg_id >> 16
        )
        return header + payload + draw(st.binary(min_size=2, max_size=2))
    return bytes(draw(hostile_message()).pack(mav, force_mavlink1=draw(st.booleans())))


@st.composite
def mavlink_datagram(draw: st.DrawFn) -> bytes:
    """What arrives in one UDP datagram: random, hostile frames, mangled frames, floods."""
    kind = draw(
        st.sampled_from(["random", "frame", "frame", "truncated", "badcrc", "flood", "magic"])
    )
    if kind == "random":
        return draw(st.binary(min_size=1, max_size=300))
    if kind == "magic":  # the pitfall: a v2 magic byte, then too little
        return b"\xfd" + draw(st.binary(max_size=20))
    if kind == "flood":
        return b"".join(draw(st.lists(hostile_frame(), min_size=2, max_size=20)))
    frame = draw(hostile_frame())
    if kind == "truncated":
        return frame[: draw(st.integers(1, max(1, len(frame) - 1)))]
    if kind == "badcrc":
        i = draw(st.integers(0, len(frame) - 1))
        return frame[:i] + bytes([frame[i] ^ draw(st.integers(1, 255))]) + frame[i + 1 :]
    return frame


def finite(values) -> bool:
    """Every number in a (nested) value is finite; None counts as finite (absent)."""
    if values is None:
        return True
    return bool(np.all(np.isfinite(np.asarray(values, dtype=float))))


# -- QTM RT --------------------------------------------------------------------------

QTM_WORDS = [
    "version",
    "1.25",
    "getparameters",
    "6d",
    "all",
    "streamframes",
    "allframes",
    "frequency:",
    "frequencydivisor:",
    "stop",
    "getcurrentframe",
    "getstate",
    "takecontrol",
    "qtmversion",
    "byteorder",
    "nan",
    "inf",
    "-1",
    "0",
    "1e-320",
    "1e308",
    "<x>",
    "&",
    "\0",
    "\xff",
]


@st.composite
def qtm_client_bytes(draw: st.DrawFn) -> bytes:
    """A QTM RT client's bytes: commands from its words, random packets, bad sizes."""
    kind = draw(st.sampled_from(["command", "command", "random", "badsize", "oversized", "type"]))
    if kind == "random":
        return draw(st.binary(min_size=1, max_size=200))
    words = draw(st.lists(st.sampled_from(QTM_WORDS), max_size=5))
    text = " ".join(words).replace(": ", ":").encode("latin-1") + b"\0"
    if kind == "badsize":
        return struct.pack("<II", draw(st.integers(0, 7)), 1) + text
    if kind == "oversized":
        return struct.pack("<II", draw(st.integers(4097, 2**32 - 1)), 1) + text
    ptype = draw(st.integers(0, 2**32 - 1)) if kind == "type" else 1
    return struct.pack("<II", 8 + len(text), ptype) + text


@st.composite
def qtm_data_payload(draw: st.DrawFn) -> bytes:
    """A QTM data packet's payload (after the 8-byte header) with hostile 6D bodies."""
    bodies = draw(st.integers(0, 3))
    body_bytes = b"".join(
        struct.pack("<12f", *draw(st.lists(HOSTILE_FLOATS, min_size=12, max_size=12)))
        for _ in range(bodies)
    )
    declared = draw(st.sampled_from([bodies, bodies, 0, 5, -1, 2**31 - 1]))
    component = struct.pack("<ihh", declared, 0, 0) + body_bytes
    size = draw(st.sampled_from([8 + len(component)] * 3 + [0, 7, 9, 2**32 - 1]))
    ctype = draw(st.sampled_from([5, 5, 5, 1, 99, 0]))
    count = draw(st.sampled_from([1, 1, 0, 2, 2**32 - 1]))
    payload = (
        struct.pack(
            "<qII", draw(st.integers(-(2**63), 2**63 - 1)), draw(st.integers(0, 2**32 - 1)), count
        )
        + struct.pack("<II", size, ctype)
        + component
    )
    if draw(st.booleans()):
        payload = payload[: draw(st.integers(0, len(payload)))]
    return payload


def drain(sock: socket.socket) -> None:
    """Read whatever a socket has waiting (non-blocking)."""
    while select.select([sock], [], [], 0)[0]:
        try:
            if not sock.recv(1 << 20):
                return
        except (BlockingIOError, ConnectionError):
            return


FUZZ = settings(
    max_examples=200,
    deadline=None,
    database=None,
    phases=[Phase.generate],
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
"""The suite's bound: 200 examples, no shrinking (a hang must show as a hang)."""


def fuzz(
    target: Any, inputs: st.SearchStrategy, prop: Callable[[Any, Any], None] | None = None
) -> None:
    """Check ``prop(target, x)`` (default: ``target.feed(x)``) for :data:`FUZZ` examples of
    ``inputs``, then close ``target`` whatever happened."""
    check = prop or (lambda t, x: t.feed(x))

    @FUZZ
    @given(inputs)
    def run(x: Any) -> None:
        check(target, x)

    try:
        run()
    finally:
        target.close()
