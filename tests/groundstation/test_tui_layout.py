"""``gs tui``'s layout, from typed state built here: nothing is cut off, warnings stay in view.

No flight: the panels are shown a snapshot with wide values in every field, at the
smallest and the usual terminal size (the flights by keys: ``test_tui.py``).
"""

from __future__ import annotations

import asyncio
import dataclasses
import time

import pytest

from groundstation.flight.supervisor import Phase
from groundstation.operator.protocol import (
    PROTOCOL_VERSION,
    Battery,
    ControllerState,
    EstimateState,
    EventRecord,
    FleetHello,
    FleetMember,
    FleetSnapshot,
    FleetVehicleState,
    Hello,
    InputLimits,
    LinkState,
    MocapSource,
    MocapState,
    StateSnapshot,
    TimingState,
)
from groundstation.tui.app import GroundStationApp
from groundstation.tui.panels.base import Panel
from groundstation.tui.panels.events import EventLog
from groundstation.tui.panels.fleet import FleetTable

PANELS = ("link", "mocap", "controller", "flight")


def screen_text(app: GroundStationApp) -> str:
    """What the terminal shows, line by line (from the screen's compositor)."""
    return "\n".join(strip.text for strip in app.screen._compositor.render_strips())


BUSY_SNAPSHOT = StateSnapshot(
    seq=1,
    t_s=1234.5,
    phase=Phase.DISCONNECTED,
    segment="tracking",
    segment_time_s=123.4,
    segment_finished=True,
    vehicle_in_control=False,
    ticks=123456,
    error_m=1.234,
    link=LinkState(
        connected=False,
        heartbeat_age_s=123.45,
        mode="POSITION_CONTROL",
        armed=False,
        landed_state="UNDEFINED",
        battery=Battery(voltage_v=16.8, remaining=1.0),
        messages_received=1234567,
        bad_frames=12345,
        setpoints_sent=123456,
        setpoints_refused=12345,
        commands_sent=123,
    ),
    mocap=MocapState(pose_age_s=12.345, poses_rejected=123456),
    estimate=EstimateState(
        position_m=(-9.99, -9.99, -9.99), velocity_m_s=(None, None, None), yaw_rad=-3.14
    ),
    reference_m=None,
    controller=ControllerState(
        name="pwampc",
        input_set="inscribed",
        rate_hz=100.0,
        fallbacks=123456,
        last_status="max_iter",
        u=None,
    ),
    timing=TimingState(
        solve_time_median_s=0.012345,
        solve_time_p99_s=0.123456,
        step_time_p99_s=None,
        tick_late_p99_s=None,
        deadline_misses=123456,
    ),
)
"""Wide values in every field, to see that nothing is cut off."""
HELLO = Hello(
    version=PROTOCOL_VERSION,
    pid=12345,
    reference="ref4",
    controller="pwampc",
    input_set="inscribed",
    backend="daqp",
    rate_hz=100.0,
    lockstep=False,
    limits=InputLimits(19.62, 0.5, 0.5),
    mocap=MocapSource("qualisys", "cf1", "127.0.0.1:22223"),
    snapshot_rate_hz=5.0,
    sample_window_s=10.0,
)
MOCAP_LOST = EventRecord(1.0, Phase.HOVER, Phase.LANDING, "mocap lost", warning=True)


@pytest.mark.parametrize("size", [(80, 24), (120, 40)])
def test_required_panels_fit_the_screen(size) -> None:
    asyncio.run(required_panels_fit_the_screen(size))


FOOTER_WAIT_S = 5.0
"""Bound of the wait for the footer's first render."""


async def footer_text(pilot, app: GroundStationApp) -> str:
    """The screen's last line once the footer has drawn its keys: it renders after the
    bindings are refreshed, a frame or more after the attach on a loaded machine (seen
    blank after one pause under a three-worker suite)."""
    deadline = time.monotonic() + FOOTER_WAIT_S
    footer = screen_text(app).splitlines()[-1]
    while not footer.strip() and time.monotonic() < deadline:
        await pilot.pause(0.02)
        footer = screen_text(app).splitlines()[-1]
    return footer


async def required_panels_fit_the_screen(size) -> None:
    width, height = size
    app = GroundStationApp()
    async with app.run_test(size=size) as pilot:
        for panel in app.query(Panel).results(Panel):
            panel.show(BUSY_SNAPSHOT, HELLO)
        app.query_one(EventLog).add([MOCAP_LOST])
        await pilot.pause()
        for name in (*PANELS, "events", "status"):
            widget = app.query_one(f"#{name}")
            region, content = widget.region, widget.content_region
            assert region.width > 0 and region.height > 0, name
            assert region.right <= width and region.bottom <= height - 1, name  # above the footer
            if isinstance(widget, Panel):
                lines = widget.text.split("\n")
                assert len(lines) <= content.height, (name, len(lines), content.height)
                assert max(line.cell_len for line in lines) <= content.width, name
        shown = screen_text(app)
        for title in ("Link", "Mocap", "Controller", "Flight", "Events"):
            assert f"─ {title}" in shown, title
        footer = await footer_text(pilot, app)
        for label in ("Connect", "Arm", "Take off", "Track", "Stop", "Land", "KILL", "Quit"):
            assert label in footer, (label, footer)
        assert "mocap lost" in shown
        plots = app.query_one("#plots")
        assert plots.display == (width >= 100)
        if plots.display:
            assert plots.region.height >= 10 and plots.region.bottom <= height - 1


def test_the_latest_warning_stays_in_view() -> None:
    asyncio.run(latest_warning_stays_in_view())


async def latest_warning_stays_in_view() -> None:
    app = GroundStationApp()
    async with app.run_test(size=(80, 24)) as pilot:
        log = app.query_one(EventLog)
        calm = [EventRecord(2.0 + i, Phase.LANDED, Phase.LANDED, f"note {i}") for i in range(20)]
        log.add([MOCAP_LOST, *calm])
        await pilot.pause()
        first = log.text.split("\n")[0]
        assert first.plain.startswith("! ") and "mocap lost" in first.plain  # pinned
        assert any("red" in str(span.style) for span in first.spans)  # coloured
        assert "mocap lost" in screen_text(app)
        assert "note 19" in log.text.plain.splitlines()[1]  # then newest first


# --- a fleet's screen ------------------------------------------------------------------

FLEET_NAMES = ("v1", "v2", "v3")
FLEET_HELLO = FleetHello(
    version=PROTOCOL_VERSION,
    pid=12345,
    vehicles=tuple(
        FleetMember(n, dataclasses.replace(HELLO, mocap=MocapSource("qualisys", n, "-")))
        for n in FLEET_NAMES
    ),
    rate_hz=100.0,
    lockstep=False,
    snapshot_rate_hz=5.0,
    sample_window_s=10.0,
    min_separation_m=0.5,
    separation="plans",
)
FLEET_SNAPSHOT = FleetSnapshot(
    seq=1,
    t_s=12.5,
    ticks=1250,
    vehicles=tuple(
        FleetVehicleState(
            n,
            dataclasses.replace(BUSY_SNAPSHOT, phase=phase),
            fleet="held: v1 and v3 0.412 m apart" if n != "v2" else None,
        )
        for n, phase in zip(FLEET_NAMES, (Phase.HOVER, Phase.TRACKING, Phase.HOVER), strict=True)
    ),
    min_separation_m=0.412,
)


class StandInFleetClient:
    """What the app reads of a client attached to a fleet: one snapshot, then nothing."""

    closed = False
    bye = None

    def __init__(self) -> None:
        self.pending = [FLEET_SNAPSHOT]

    def snapshots(self, timeout_s: float | None = None):
        pending, self.pending = self.pending, []
        yield from pending

    def take_errors(self) -> list[str]:
        return []

    def samples(self, vehicle: str | None = None) -> list:
        return []

    def close(self) -> None:
        pass


@pytest.mark.parametrize("size", [(80, 24), (120, 40)])
def test_the_fleet_table_shows_every_vehicle_and_a_click_selects_one(size) -> None:
    asyncio.run(fleet_table_shows_every_vehicle_and_a_click_selects_one(size))


async def fleet_table_shows_every_vehicle_and_a_click_selects_one(size) -> None:
    width, height = size
    app = GroundStationApp()
    async with app.run_test(size=size) as pilot:
        app.attached(StandInFleetClient(), FLEET_HELLO)
        await pilot.pause()
        table = app.query_one(FleetTable)
        assert table.display and table.names == FLEET_NAMES
        region = table.region
        assert table.content_region.height >= len(FLEET_NAMES) + 1, region  # header, rows
        assert region.bottom <= height - 1
        shown = screen_text(app)
        for name in FLEET_NAMES:
            assert f"│ {name}" in shown or f"{name} " in shown, name
        assert table.cell_text("v2", "phase") == "TRACKING"
        assert table.cell_text("v1", "fleet").startswith("held")
        assert app.selected == "v1" and "qualisys v1" in app.query_one("#mocap", Panel).text.plain
        footer = await footer_text(pilot, app)
        assert "One/all" in footer and "KILL" in footer, footer
        # a click on v3's row (the third, under the border if any and the header)
        top = table.content_region.y - region.y
        await pilot.click(FleetTable, offset=(4, top + 1 + 2))
        await pilot.pause()
        assert app.selected == "v3", app.selected
        assert "qualisys v3" in app.query_one("#mocap", Panel).text.plain
        assert app.latest is FLEET_SNAPSHOT.vehicle("v3").state
        for name in ("link", "flight", "status"):
            widget = app.query_one(f"#{name}")
            assert widget.region.height > 0 and widget.region.bottom <= height - 1, name
