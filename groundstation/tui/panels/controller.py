"""The Controller panel: name, set, rate, solve times, deadline misses, fallbacks, status."""

from __future__ import annotations

from rich.text import Text

from groundstation.operator.protocol import Hello, StateSnapshot
from groundstation.tui.panels.base import MISSING, Panel, count, number


class ControllerPanel(Panel):
    """The MPC and how it keeps up."""

    TITLE = "Controller"

    def lines(self, snapshot: StateSnapshot | None, hello: Hello | None) -> list[Text]:
        """What flies, how fast it solves, what went wrong."""
        name, cset, rate = MISSING, MISSING, None
        if snapshot is not None:
            c = snapshot.controller
            name, cset, rate = c.name, c.input_set, c.rate_hz
        elif hello is not None:
            name, cset, rate = hello.controller, hello.input_set, hello.rate_hz
        solve_median = solve_p99 = None
        misses = fallbacks = None
        status = MISSING
        if snapshot is not None:
            timing = snapshot.timing
            solve_median, solve_p99 = timing.solve_time_median_s, timing.solve_time_p99_s
            misses, fallbacks = timing.deadline_misses, snapshot.controller.fallbacks
            status = snapshot.controller.last_status or MISSING
        return [
            self.row((name or MISSING, cset or MISSING), ("", number(rate, 1.0, 0, " Hz"))),
            self.row(
                ("solve", number(solve_median, 1e6, 0)),
                ("p99", number(solve_p99, 1e6, 0, " us")),
            ),
            self.row(("misses", count(misses), "bold red" if misses else "")),
            self.row(("fallbacks", count(fallbacks), "bold red" if fallbacks else "")),
            self.row(("status", status)),
        ]
