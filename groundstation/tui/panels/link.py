"""The Link panel: connected, heartbeat age, mode, armed, battery, MAVLink counters."""

from __future__ import annotations

from rich.text import Text

from groundstation.tui.panels.base import Message, Panel, number


class LinkPanel(Panel):
    """The vehicle link as the runtime sees it."""

    TITLE = "Link"

    def lines(self, snapshot: Message, hello: Message) -> list[Text]:
        """Connection and heartbeat, mode and armed, battery, counters."""
        link = snapshot.get("link") or {}
        up = link.get("connected")
        battery = link.get("battery") or {}
        remaining = battery.get("remaining")
        armed = link.get("armed")
        return [
            self.row(
                (
                    "link",
                    "up" if up else "DOWN" if up is False else "-",
                    "green" if up else "bold red",
                ),
                ("hb", number(link.get("heartbeat_age_s"), 1.0, 2, " s")),
            ),
            self.row(("mode", str(link.get("mode") or "-"))),
            self.row(
                ("", "ARMED" if armed else "disarmed", "bold yellow" if armed else "green"),
                ("", str(link.get("landed_state") or "-")),
            ),
            self.row(
                ("batt", number(battery.get("voltage_v"), 1.0, 1, " V")),
                ("", number(remaining, 100.0, 0, "%")),
                ("cmd", str(link.get("commands_sent", "-"))),
            ),
            self.row(
                ("rx", str(link.get("messages_received", "-"))),
                ("bad", str(link.get("bad_frames", "-"))),
            ),
            self.row(
                ("sp", str(link.get("setpoints_sent", "-"))),
                ("refused", str(link.get("setpoints_refused", "-"))),
            ),
        ]
