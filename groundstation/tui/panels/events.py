"""The supervisor's event log: every transition with its reason, newest first."""

from __future__ import annotations

from rich.text import Text
from textual.widgets import Static

from groundstation.operator.protocol import EventRecord

KEPT = 200
"""Events kept (the oldest are dropped)."""
PINNED_ROWS = 4
"""Rows assumed visible before the first layout."""


class EventLog(Static):
    """Supervisor events, newest first; warnings in red, the latest always in view."""

    def __init__(self, *, id: str | None = None) -> None:  # `id` is Textual's own keyword
        super().__init__(id=id)
        self.events: list[EventRecord] = []
        """Every event received, oldest first (at most :data:`KEPT`)."""
        self.text = Text()
        """What the log shows."""

    def on_mount(self) -> None:
        """Title the border."""
        self.border_title = "Events (newest first)"
        self.update(Text("no events yet", style="dim"))

    def add(self, events: list[EventRecord]) -> None:
        """Append new events and redraw."""
        if not events:
            return
        self.events = (self.events + events)[-KEPT:]
        self.redraw()

    def replace(self, events: list[EventRecord]) -> None:
        """Show ``events`` instead (a fleet: another vehicle's) and redraw."""
        self.events = list(events[-KEPT:])
        if self.events:
            self.redraw()
        else:
            self.text = Text("no events yet", style="dim")
            self.update(self.text)

    def redraw(self) -> None:
        """Newest first; the latest warning, if scrolled out of view, pinned on top."""
        newest_first = list(reversed(self.events))
        lines = [self.line(e) for e in newest_first]
        rows = self.content_size.height or PINNED_ROWS
        warning = next((i for i, e in enumerate(newest_first) if e.warning), None)
        if warning is not None and warning >= rows - 1:
            lines.insert(0, Text("! ", style="bold red") + lines[warning])
        self.text = Text("\n").join(lines)
        self.update(self.text)

    def on_resize(self) -> None:
        """Pin the latest warning for the new height."""
        if self.events:
            self.redraw()

    @staticmethod
    def line(event: EventRecord) -> Text:
        """One event: time, transition, reason (a warning in bold red)."""
        text = Text(f"{event.t_s:8.2f} ", style="dim")
        style = "bold red" if event.warning else ""
        src, dst = event.phase_from.value, event.phase_to.value
        text.append(f"{src} -> {dst}" if src != dst else f"{dst}", style=style or "bold")
        text.append(f"  {event.reason}", style=style)
        return text
