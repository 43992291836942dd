"""COMMAND_LONG as :class:`links.mavlink_link.MavlinkLink` sends it: the vocabulary and the
bookkeeping of one command waiting for its COMMAND_ACK.

What is here: the constants a command is built from (:data:`FORCE_MAGIC`, the kill's
param2), the names of the MAV_RESULT codes an answer carries (:func:`result_name`), the
seven parameters of a COMMAND_LONG (:func:`command_long_params`), the check of the
``stream_intervals_us`` a link requests at first contact
(:func:`check_stream_intervals`), and :class:`PendingCommand`, the one command in flight
that the receive thread matches a COMMAND_ACK against.

Why apart from the link: these are plain values and pure functions, read without the
link's threads and locks. The waiting itself (the attempts, the two clocks, the
condition the receive thread notifies) stays in :meth:`MavlinkLink.command_long`: it
holds the link's locks and its transport.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from pymavlink.dialects.v20 import all as mavlink

__all__ = [
    "ACK_POLL_S",
    "FORCE_MAGIC",
    "RESULT_NAMES",
    "PendingCommand",
    "check_stream_intervals",
    "command_long_params",
    "result_name",
]

FORCE_MAGIC = 21196
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces it (PX4's kill)."""

ACK_POLL_S = 0.005
"""How often a command waiting for its ack looks at the station's clock (s)."""

RESULT_NAMES = {
    r: mavlink.enums["MAV_RESULT"][r].name.removeprefix("MAV_RESULT_")
    for r in mavlink.enums["MAV_RESULT"]
    if r < mavlink.MAV_RESULT_ENUM_END
}
"""MAV_RESULT code -> its name without the prefix (``"ACCEPTED"``, ``"DENIED"`` ...)."""


def result_name(result: int) -> str:
    """The name of the MAV_RESULT ``result`` (``"RESULT_<n>"`` for a code MAVLink lacks)."""
    return RESULT_NAMES.get(result, f"RESULT_{result}")


def command_long_params(params: tuple[float, ...]) -> list[float]:
    """``params`` as the 7 floats of a COMMAND_LONG, the missing ones 0."""
    return [float(x) for x in params] + [0.0] * (7 - len(params))


def check_stream_intervals(stream_intervals_us: Mapping[int, float] | None) -> dict[int, float]:
    """``stream_intervals_us`` (message id -> interval in µs; -1 off, 0 the vehicle's
    default) as a dict; raises ``ValueError`` naming the first entry that is no MAVLink
    message id or no such interval."""
    intervals = dict(stream_intervals_us or {})
    for message_id, interval_us in intervals.items():
        if message_id not in mavlink.mavlink_map or not (
            math.isfinite(interval_us) and (interval_us >= 0 or interval_us == -1)
        ):
            raise ValueError(
                f"stream_intervals_us[{message_id!r}] = {interval_us!r}: expected a "
                "MAVLink message id and an interval in µs (>= 0, or -1 for off)"
            )
    return intervals


class PendingCommand:
    """The command in flight: its id, the answer once a COMMAND_ACK for it arrives, and
    the end of the current attempt on the station's clock (read by
    :meth:`MavlinkLink.awaiting_answer`). Guarded by the link's ack condition."""

    def __init__(self, command: int) -> None:
        self.command = command
        self.result: int | None = None
        self.station_deadline = math.inf  # the current attempt's end on the station clock
