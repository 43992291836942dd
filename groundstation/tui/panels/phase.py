"""The Flight panel: phase, reference, segment and time into it, tracking error."""

from __future__ import annotations

from rich.text import Text

from groundstation.flight.supervisor import Phase
from groundstation.operator.protocol import Hello, StateSnapshot
from groundstation.tui.panels.base import MISSING, Panel, number

PHASE_STYLES = {
    Phase.DISCONNECTED: "bold red",
    Phase.IDLE: "",
    Phase.ARMED: "bold yellow",
    Phase.TAKEOFF: "bold cyan",
    Phase.HOVER: "bold cyan",
    Phase.TRACKING: "bold green",
    Phase.LANDING: "bold cyan",
    Phase.LANDED: "green",
    Phase.KILLED: "bold white on red",
}


class FlightPanel(Panel):
    """Where the flight is."""

    TITLE = "Flight"

    def lines(self, snapshot: StateSnapshot | None, hello: Hello | None) -> list[Text]:
        """Phase, reference, segment, time into it and the tracking error."""
        reference = (hello.reference if hello is not None else None) or MISSING
        if snapshot is None:
            phase, style, segment = MISSING, "", MISSING
            segment_time_s = error_m = t_s = None
        else:
            phase, style = snapshot.phase.value.upper(), PHASE_STYLES[snapshot.phase]
            segment = snapshot.segment or MISSING
            if snapshot.segment_finished:
                segment += " (done)"
            segment_time_s, error_m, t_s = snapshot.segment_time_s, snapshot.error_m, snapshot.t_s
        return [
            self.row(("phase", phase, style)),
            self.row(("ref", reference)),
            self.row(("segment", segment)),
            self.row(
                ("t", number(segment_time_s, 1.0, 1, " s")),
                ("err", number(error_m, 1e3, 0, " mm")),
            ),
            self.row(("time", number(t_s, 1.0, 1, " s"))),
        ]
