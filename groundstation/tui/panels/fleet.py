"""The fleet table: one row per vehicle, the row of the vehicle the panels show selected.

Columns: the vehicle, its supervisor's phase, its link (up or down, and the vehicle's
mode), armed, pose age, tracking error, median solve time, and what the fleet made of it
(held, landed or killed by the fleet supervisor; its session failed). The arrow keys and
a click move the selection (:class:`~textual.widgets.DataTable`'s row cursor).
"""

from __future__ import annotations

from rich.text import Text
from textual.widgets import DataTable

from groundstation.operator.protocol import FleetSnapshot, FleetVehicleState
from groundstation.tui.panels.base import MISSING, number
from groundstation.tui.panels.mocap import STALE_S
from groundstation.tui.panels.phase import PHASE_STYLES

COLUMNS = (
    ("vehicle", "vehicle"),
    ("phase", "phase"),
    ("link", "link"),
    ("mode", "mode"),
    ("armed", "armed"),
    ("pose_age", "pose age"),
    ("error", "error"),
    ("solve", "solve"),
    ("fleet", "fleet"),
)
"""``(key, label)`` of each column, in order."""


def row_cells(v: FleetVehicleState) -> dict[str, Text]:
    """One vehicle's cells, by column key."""
    s = v.state
    link = s.link
    age = s.mocap.pose_age_s
    stale = age is None or age > STALE_S
    fleet = v.failed and f"session failed: {v.failed}" or v.fleet or ""
    return {
        "vehicle": Text(v.name, style="bold"),
        "phase": Text(s.phase.value.upper(), style=PHASE_STYLES[s.phase]),
        "link": Text("up", style="green") if link.connected else Text("DOWN", style="bold red"),
        "mode": Text(link.mode or MISSING),
        "armed": Text("ARMED", style="bold yellow") if link.armed else Text("disarmed"),
        "pose_age": Text(number(age, 1e3, 0, " ms"), style="bold red" if stale else "green"),
        "error": Text(number(s.error_m, 1e3, 0, " mm")),
        "solve": Text(number(s.timing.solve_time_median_s, 1e6, 0, " us")),
        "fleet": Text(fleet, style="bold red" if v.failed else "yellow"),
    }


class FleetTable(DataTable):
    """The fleet's vehicles, one row each (module docstring); rows keyed by name."""

    def __init__(self, *, id: str | None = None) -> None:  # `id` is Textual's own keyword
        super().__init__(id=id, cursor_type="row", zebra_stripes=True)
        self.names: tuple[str, ...] = ()
        """The vehicles shown, in the fleet's order."""

    def on_mount(self) -> None:
        """Title the border and lay out the columns."""
        self.border_title = "Fleet"
        for key, label in COLUMNS:
            self.add_column(label, key=key)

    def show(self, snapshot: FleetSnapshot) -> None:
        """Redraw the rows from a fleet snapshot (a row per vehicle it holds)."""
        for v in snapshot.vehicles:
            cells = row_cells(v)
            if v.name not in self.names:
                self.add_row(*(cells[key] for key, _ in COLUMNS), key=v.name)
                self.names = (*self.names, v.name)
                continue
            for key, _ in COLUMNS:
                self.update_cell(v.name, key, cells[key])

    def cell_text(self, name: str, column: str) -> str:
        """What the table shows of vehicle ``name`` in ``column`` (plain text)."""
        value = self.get_cell(name, column)
        return value.plain if isinstance(value, Text) else str(value)

    @property
    def selected(self) -> str | None:
        """The name of the vehicle on the cursor's row (``None``: no rows yet)."""
        if not self.names or not 0 <= self.cursor_row < len(self.names):
            return None
        return self.names[self.cursor_row]
