"""The Mocap panel: source and body, frame rate, pose age, dropped and rejected poses."""

from __future__ import annotations

from rich.text import Text

from groundstation.operator.protocol import Hello, StateSnapshot
from groundstation.tui.panels.base import MISSING, Panel, count, number

STALE_S = 0.1
"""A pose older than this is shown as a warning."""
DEG_PER_RAD = 57.29577951308232


class MocapPanel(Panel):
    """The motion-capture feed as the runtime sees it."""

    TITLE = "Mocap"

    def lines(self, snapshot: StateSnapshot | None, hello: Hello | None) -> list[Text]:
        """Source, rate, pose age (red when stale or missing), dropouts, the estimate."""
        source, body = MISSING, MISSING
        if hello is not None:
            source, body = hello.mocap.source, hello.mocap.body
        mocap = None if snapshot is None else snapshot.mocap
        age = None if mocap is None else mocap.pose_age_s
        stale = age is None or age > STALE_S
        estimate = None if snapshot is None else snapshot.estimate
        position = (None, None, None) if estimate is None else estimate.position_m
        return [
            self.row(
                (source, body),
                ("rate", number(None if mocap is None else mocap.rate_hz, 1.0, 0, " Hz")),
            ),
            self.row(("pose age", number(age, 1e3, 0, " ms"), "bold red" if stale else "green")),
            self.row(
                ("dropped", count(None if mocap is None else mocap.dropped)),
                ("rejected", count(None if mocap is None else mocap.poses_rejected)),
            ),
            self.row(*((a, number(p, 1.0, 2)) for a, p in zip("xyz", position, strict=True))),
            self.row(
                (
                    "yaw",
                    number(None if estimate is None else estimate.yaw_rad, DEG_PER_RAD, 1, " deg"),
                )
            ),
        ]
