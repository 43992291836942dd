"""The Controller panel: name, set, rate, solve times, deadline misses, fallbacks, status."""

from __future__ import annotations

from rich.text import Text

from groundstation.tui.panels.base import Message, Panel, number


class ControllerPanel(Panel):
    """The MPC and how it keeps up."""

    TITLE = "Controller"

    def lines(self, snapshot: Message, hello: Message) -> list[Text]:
        """What flies, how fast it solves, what went wrong."""
        c = snapshot.get("controller") or {}
        name = c.get("name") or hello.get("controller") or "-"
        cset = c.get("set") or hello.get("set") or "-"
        rate = c.get("rate_hz") or hello.get("rate_hz")
        misses = c.get("deadline_misses")
        fallbacks = c.get("fallbacks")
        status = c.get("last_status") or "-"
        return [
            self.row((str(name), str(cset)), ("", number(rate, 1.0, 0, " Hz"))),
            self.row(
                ("solve", number(c.get("solve_time_median_s"), 1e6, 0)),
                ("p99", number(c.get("solve_time_p99_s"), 1e6, 0, " us")),
            ),
            self.row(
                ("misses", str(misses if misses is not None else "-"), "bold red" if misses else "")
            ),
            self.row(
                (
                    "fallbacks",
                    str(fallbacks if fallbacks is not None else "-"),
                    "bold red" if fallbacks else "",
                )
            ),
            self.row(("status", str(status))),
        ]
