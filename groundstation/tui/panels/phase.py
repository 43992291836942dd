"""The Flight panel: phase, reference, segment and time into it, tracking error."""

from __future__ import annotations

from rich.text import Text

from groundstation.tui.panels.base import Message, Panel, number

PHASE_STYLES = {
    "disconnected": "bold red",
    "idle": "",
    "armed": "bold yellow",
    "takeoff": "bold cyan",
    "hover": "bold cyan",
    "tracking": "bold green",
    "landing": "bold cyan",
    "landed": "green",
    "killed": "bold white on red",
}


class FlightPanel(Panel):
    """Where the flight is."""

    TITLE = "Flight"

    def lines(self, snapshot: Message, hello: Message) -> list[Text]:
        """Phase, reference, segment, time into it and the tracking error."""
        phase = snapshot.get("phase") or "-"
        segment = snapshot.get("segment") or "-"
        if snapshot.get("segment_finished"):
            segment += " (done)"
        return [
            self.row(("phase", phase.upper(), PHASE_STYLES.get(phase, ""))),
            self.row(("ref", str(hello.get("reference") or "-"))),
            self.row(("segment", segment)),
            self.row(
                ("t", number(snapshot.get("segment_time_s"), 1.0, 1, " s")),
                ("err", number(snapshot.get("error_m"), 1e3, 0, " mm")),
            ),
            self.row(("time", number(snapshot.get("t_s"), 1.0, 1, " s"))),
        ]
