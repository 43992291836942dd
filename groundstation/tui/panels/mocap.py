"""The Mocap panel: source and body, frame rate, pose age, dropped and rejected poses."""

from __future__ import annotations

from rich.text import Text

from groundstation.tui.panels.base import Message, Panel, number

STALE_S = 0.1
"""A pose older than this is shown as a warning."""


class MocapPanel(Panel):
    """The motion-capture feed as the runtime sees it."""

    TITLE = "Mocap"

    def lines(self, snapshot: Message, hello: Message) -> list[Text]:
        """Source, rate, pose age (red when stale or missing), dropouts, the estimate."""
        mocap = snapshot.get("mocap") or {}
        source = hello.get("mocap") or {}
        age = mocap.get("pose_age_s")
        stale = age is None or age > STALE_S
        estimate = snapshot.get("estimate") or {}
        position = estimate.get("position_m") or [None] * 3
        return [
            self.row(
                (str(source.get("source", "-")), str(source.get("body", "-"))),
                ("rate", number(mocap.get("rate_hz"), 1.0, 0, " Hz")),
            ),
            self.row(("pose age", number(age, 1e3, 0, " ms"), "bold red" if stale else "green")),
            self.row(
                ("dropped", str(mocap.get("dropped", "-"))),
                ("rejected", str(mocap.get("poses_rejected", "-"))),
            ),
            self.row(*((a, number(p, 1.0, 2)) for a, p in zip("xyz", position, strict=False))),
            self.row(("yaw", number(estimate.get("yaw_rad"), 57.29577951308232, 1, " deg"))),
        ]
