"""``gs tui`` attached to a fleet flown in lockstep: the table, the selection, all, the e-stop.

The fleet is three vehicles of ``gs run --fleet --manual`` (every vehicle waiting for the
operator's commands) on the fleet SITL (``python -m sitl --vehicles 3 --lockstep``), flown
in this process on a thread of its own with its control socket served
(:mod:`groundstation.fleet.operator`); the real app attaches to that socket and is driven
by its pilot, only by the keys an operator would press. Waits are bounded waits on
conditions; the flight, its socket and the SITL are stopped at the end whatever happened.
"""

from __future__ import annotations

import asyncio
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from groundstation.fleet.operator import manual_flights, serve_fleet
from groundstation.fleet.runtime import FleetRuntime
from groundstation.fleet.session import FleetFlight, open_fleet
from groundstation.flight.session import SitlRequest
from groundstation.flight.snapshot import Outcome
from groundstation.flight.supervisor import Phase
from groundstation.operator.protocol import FleetSnapshot
from groundstation.tui.app import GroundStationApp
from groundstation.tui.choice import ChoiceScreen
from groundstation.tui.panels.fleet import FleetTable
from tests.groundstation.fleet_flights import write_fleet
from tests.groundstation.test_tui import (
    NO_PREFLIGHT_DISARM,
    panel_text,
    press_and_confirm,
    screen_text,
    until,
)

NAMES = ("v1", "v2", "v3")
FLEET = """
[[vehicle]]
name = "v1"

[[vehicle]]
name = "v2"
offset_m = [1.2, 0.0, 0.0]

[[vehicle]]
name = "v3"
offset_m = [0.0, 1.2, 0.0]
"""
WALL_LIMIT_S = 240.0
"""The fleet's run is ended (not completed) after this long, whatever the test does."""


@dataclass
class ServedFleet:
    """A fleet flying on a thread, its control socket served."""

    path: Path
    flight: FleetFlight
    outcome: list[Outcome] = field(default_factory=list)
    thread: threading.Thread | None = None


@pytest.fixture
def served_fleet(tmp_path: Path) -> Iterator[ServedFleet]:
    """Three manual vehicles in lockstep, the socket served; stopped at the end."""
    sitl_config = tmp_path / "sitl.toml"
    sitl_config.write_text(NO_PREFLIGHT_DISARM)
    fleet = write_fleet(tmp_path, FLEET)
    scripts = manual_flights(list(fleet.vehicles))
    request = SitlRequest(seed=0, lockstep=True, extra_options=(f"--config={sitl_config}",))
    stop = threading.Event()
    deadline = time.monotonic() + WALL_LIMIT_S
    # a short path: sun_path holds 104-108 bytes, pytest's tmp_path can be long
    with (
        tempfile.TemporaryDirectory(prefix="gs-fleet-", dir="/tmp") as socket_dir,
        open_fleet(fleet, lambda v, _k: scripts[v.name], request) as flight,
        serve_fleet(flight.runtime, f"{socket_dir}/control.sock", flight.log.directory) as control,
    ):
        assert control is not None
        served = ServedFleet(control.path, flight)

        def observe(runtime: FleetRuntime, now: float) -> Outcome | None:
            control.observe(runtime, now)
            if stop.is_set() or time.monotonic() > deadline:
                return Outcome(False, "test: the test ended")
            return None

        def fly() -> None:
            try:
                served.outcome.append(flight.runtime.run(observe))
            finally:  # the last snapshot and bye, as gs run's socket at the flight's end
                control.close("the fleet's flight is over")

        served.thread = threading.Thread(target=fly, name="fleet", daemon=True)
        served.thread.start()
        try:
            yield served
        finally:
            stop.set()
            served.thread.join(60.0)
        assert not served.thread.is_alive(), "the fleet's run did not end"
        assert control.error is None, control.error


def phases(app: GroundStationApp) -> dict[str, Phase]:
    """Every vehicle's phase in the app's latest fleet snapshot."""
    snap = app.fleet_latest
    return {} if snap is None else {v.name: v.state.phase for v in snap.vehicles}


def every(app: GroundStationApp, phase: Phase) -> bool:
    """Whether every vehicle of the fleet is in ``phase``."""
    return phases(app) == dict.fromkeys(NAMES, phase)


async def until_attached_and_idle(pilot, app: GroundStationApp) -> None:
    """Wait until the app is attached to the fleet, every vehicle idle with a pose."""
    await until(
        pilot,
        lambda: (
            every(app, Phase.IDLE)
            and all(v.state.mocap.pose_age_s is not None for v in app.fleet_latest.vehicles)
        ),
        "attached to the fleet, every vehicle idle with a pose",
    )


def test_the_fleet_is_flown_by_keys_one_vehicle_then_all_then_the_e_stop(served_fleet) -> None:
    asyncio.run(fleet_by_keys(served_fleet))


async def fleet_by_keys(served: ServedFleet) -> None:
    app = GroundStationApp(attach=served.path)
    async with app.run_test(size=(120, 40)) as pilot:
        await until_attached_and_idle(pilot, app)
        assert app.fleet is not None and app.fleet.names == NAMES
        table = app.query_one(FleetTable)
        await until(pilot, lambda: table.row_count == 3, "three rows")
        assert table.names == NAMES
        for name in NAMES:
            assert table.cell_text(name, "phase") == "IDLE"
            assert table.cell_text(name, "link") == "up"
            assert table.cell_text(name, "armed") == "disarmed"
            assert table.cell_text(name, "pose_age").endswith(" ms")
        await pilot.pause()
        shown = screen_text(app)
        assert "Fleet" in shown and all(f"│ {name}" in shown for name in NAMES), shown

        # The panels show the selected vehicle; the arrow key selects the next row.
        assert app.selected == "v1" and "qualisys v1" in panel_text(app, "mocap")
        await pilot.press("down")
        await until(pilot, lambda: app.selected == "v2", "v2 selected")
        assert "qualisys v2" in panel_text(app, "mocap")
        snap = app.fleet_latest
        assert isinstance(snap, FleetSnapshot) and app.latest is snap.vehicle("v2").state
        x_v2 = app.latest.estimate.position_m[0]
        assert x_v2 is not None and abs(x_v2 - 1.2) < 0.1  # v2's own estimate, not v1's

        # A command goes to the selected vehicle only.
        await press_and_confirm(pilot, app, "a")
        await until(pilot, lambda: phases(app).get("v2") is Phase.ARMED, "v2 armed")
        assert phases(app) == {"v1": Phase.IDLE, "v2": Phase.ARMED, "v3": Phase.IDLE}
        assert [r.vehicle for r in app.fleet_replies[-1].replies] == ["v2"]

        # To all: asked first, naming them; answered by every vehicle's supervisor.
        await pilot.press("g")
        assert app.to_all and "ALL 3 vehicles" in screen_text(app).splitlines()[0]
        await pilot.press("a")
        await until(pilot, lambda: isinstance(app.screen, ChoiceScreen), "asked")
        assert "ALL 3 vehicles (v1, v2, v3)" in app.screen.question
        await pilot.press("y")
        await until(pilot, lambda: every(app, Phase.ARMED), "every vehicle armed")
        reply = app.fleet_replies[-1]
        assert [r.vehicle for r in reply.replies] == list(NAMES)
        assert reply.replies[0].accepted and reply.replies[2].accepted
        await press_and_confirm(pilot, app, "t")
        await until(pilot, lambda: every(app, Phase.HOVER), "every vehicle hovering")
        for name in NAMES:
            assert table.cell_text(name, "phase") == "HOVER"
            assert table.cell_text(name, "armed") == "ARMED"

        # The e-stop: one key, no question, every vehicle killed and disarmed.
        await pilot.press("k")
        assert not isinstance(app.screen, ChoiceScreen)
        await until(
            pilot,
            lambda: (
                every(app, Phase.KILLED)
                and not any(v.state.link.armed for v in app.fleet_latest.vehicles)
            ),
            "every vehicle killed and disarmed",
        )
        last = app.fleet_latest
        assert last.estop == "operator e-stop"
        for v in last.vehicles:
            assert v.fleet is not None and v.fleet.startswith("fleet e-stop")
            assert table.cell_text(v.name, "phase") == "KILLED"
        assert "E-STOP" in screen_text(app).splitlines()[0]
        await until(pilot, lambda: app.flight_over is not None, "the fleet's run over")
    app.shutdown()
    served.thread.join(60.0)
    assert served.outcome and not served.outcome[0].completed
    outcomes = {m.name: m.outcome for m in served.flight.runtime.members}
    assert all(o is not None and o.reason.startswith("killed") for o in outcomes.values())


def test_quitting_while_the_fleet_flies_lands_every_vehicle_first(served_fleet) -> None:
    asyncio.run(quit_while_the_fleet_flies(served_fleet))


async def quit_while_the_fleet_flies(served: ServedFleet) -> None:
    app = GroundStationApp(attach=served.path)
    async with app.run_test(size=(120, 40)) as pilot:
        await until_attached_and_idle(pilot, app)
        await pilot.press("g")
        await press_and_confirm(pilot, app, "a")
        await until(pilot, lambda: every(app, Phase.ARMED), "every vehicle armed")
        await press_and_confirm(pilot, app, "t")
        await until(pilot, lambda: every(app, Phase.HOVER), "every vehicle hovering")
        await pilot.press("q")
        await until(pilot, lambda: isinstance(app.screen, ChoiceScreen), "asked to quit")
        assert "A vehicle of the fleet is flying." in app.screen.question
        await pilot.press("enter")  # the default: land, then quit
        await until(pilot, lambda: app.return_code is not None, "quit after every landing")
    app.shutdown()
    assert every(app, Phase.LANDED) and app.on_the_floor()
    assert [r.vehicle for r in app.fleet_replies[-1].replies] == list(NAMES)
    assert app.fleet_replies[-1].accepted
