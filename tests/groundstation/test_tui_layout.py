"""``gs tui``'s layout, from typed state built here: nothing is cut off, warnings stay in view.

No flight: the panels are shown a snapshot with wide values in every field, at the
smallest and the usual terminal size (the flights by keys: ``test_tui.py``).
"""

from __future__ import annotations

import asyncio

import pytest

from groundstation.flight.supervisor import Phase
from groundstation.operator.protocol import (
    PROTOCOL_VERSION,
    Battery,
    ControllerState,
    EstimateState,
    EventRecord,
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
        footer = shown.splitlines()[-1]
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
