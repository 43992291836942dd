"""The Link panel: connected, heartbeat age, mode, armed, battery, MAVLink counters."""

from __future__ import annotations

from rich.text import Text

from groundstation.operator.protocol import Hello, StateSnapshot
from groundstation.tui.panels.base import MISSING, Panel, count, number


class LinkPanel(Panel):
    """The vehicle link as the runtime sees it."""

    TITLE = "Link"

    def lines(self, snapshot: StateSnapshot | None, hello: Hello | None) -> list[Text]:
        """Connection and heartbeat, mode and armed, battery, counters."""
        if snapshot is None:
            return self.rows(MISSING, None, MISSING, False, MISSING, None, None, (None,) * 5)
        link = snapshot.link
        battery = link.battery
        return self.rows(
            "up" if link.connected else "DOWN",
            link.heartbeat_age_s,
            link.mode or MISSING,
            link.armed,
            link.landed_state or MISSING,
            None if battery is None else battery.voltage_v,
            None if battery is None else battery.remaining,
            (
                link.commands_sent,
                link.messages_received,
                link.bad_frames,
                link.setpoints_sent,
                link.setpoints_refused,
            ),
        )

    def rows(
        self,
        up: str,
        heartbeat_age_s: float | None,
        mode: str,
        armed: bool,
        landed_state: str,
        voltage_v: float | None,
        remaining: float | None,
        counters: tuple[int | None, ...],
    ) -> list[Text]:
        """The lines of these values (``-`` where missing)."""
        commands, received, bad, sent, refused = counters
        return [
            self.row(
                ("link", up, "green" if up == "up" else "bold red"),
                ("hb", number(heartbeat_age_s, 1.0, 2, " s")),
            ),
            self.row(("mode", mode)),
            self.row(
                ("", "ARMED" if armed else "disarmed", "bold yellow" if armed else "green"),
                ("", landed_state),
            ),
            self.row(
                ("batt", number(voltage_v, 1.0, 1, " V")),
                ("", number(remaining, 100.0, 0, "%")),
                ("cmd", count(commands)),
            ),
            self.row(("rx", count(received)), ("bad", count(bad))),
            self.row(("sp", count(sent)), ("refused", count(refused))),
        ]
