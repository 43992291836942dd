"""The fleet's control socket over a real Unix socket, without a flight: a stand-in fleet.

:class:`~groundstation.fleet.operator.FleetControlServer` reads of a fleet runtime only
its members (name, session, last snapshot, failure), its supervisor's e-stop and
overrides, and its separation; commands to its sessions are answered at once by the
stand-in sessions of ``test_operator_protocol.py``. The flights by keys against a real
fleet are ``test_fleet_tui.py``'s.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import pytest

from groundstation.cli.main import main as main_gs
from groundstation.fleet.operator import FleetControlServer
from groundstation.flight.supervisor import Command, Phase
from groundstation.operator.client import ControlClient, ControlClientError, main
from groundstation.operator.protocol import (
    PROTOCOL_VERSION,
    CommandRequest,
    Error,
    FleetCommandReply,
    FleetHello,
    FleetSnapshot,
    VehicleReply,
)
from tests.groundstation.fleet_flights import write_fleet
from tests.groundstation.test_operator_protocol import (
    WAIT_S,
    StandInRuntime,
    snapshot,
    socket_dir,  # noqa: F401 (a fixture)
)
from tests.groundstation.test_tui import NO_PREFLIGHT_DISARM

NAMES = ("v1", "v2", "v3")


class StandInFleet:
    """What :class:`FleetControlServer` reads of a fleet runtime."""

    def __init__(self) -> None:
        self.members = [
            SimpleNamespace(name=n, session=StandInRuntime(), last=snapshot(), failed=None)
            for n in NAMES
        ]
        for m in self.members:
            m.live = True
        overrides: dict[str, str] = {}
        self.overrides = overrides
        self.supervisor = SimpleNamespace(
            config=SimpleNamespace(min_separation_m=0.5, separation="plans"),
            estop_reason=None,
            override_reason=overrides.get,
        )
        self.pacer = SimpleNamespace(ts=0.01)
        self.ticks = 100
        self.last_decision = SimpleNamespace(min_distance_m=1.25)
        self.min_distance_m = 1.0
        self.estops: list[str] = []

    def estop(self, reason: str) -> None:
        self.estops.append(reason)
        self.supervisor.estop_reason = reason


@pytest.fixture
def served(socket_dir: Path) -> Iterator[tuple[FleetControlServer, StandInFleet]]:  # noqa: F811
    fleet = StandInFleet()
    server = FleetControlServer(fleet, socket_dir / "f.sock", {"log_dir": "/tmp/f"}, rate_hz=20.0)
    server.observe(fleet, 1.0)
    with server:
        yield server, fleet
    assert server.error is None, server.error


def test_a_client_reads_the_fleets_hello_and_every_vehicles_state(served) -> None:
    server, fleet = served
    with ControlClient(server.path) as client:
        hello = client.connect(WAIT_S)
        assert isinstance(hello, FleetHello) and hello.version == PROTOCOL_VERSION
        assert hello.names == NAMES and hello.log_dir == "/tmp/f"
        assert hello.min_separation_m == 0.5 and hello.separation == "plans"
        assert hello.hello_of("v2").reference == "ref3" and hello.rate_hz == 100.0
        snap = client.wait_for(lambda s: isinstance(s, FleetSnapshot), WAIT_S)
        assert isinstance(snap, FleetSnapshot)
        assert [v.name for v in snap.vehicles] == list(NAMES)
        assert snap.min_separation_m == 1.25 and snap.min_separation_flight_m == 1.0
        assert snap.estop is None and snap.ticks == 100
        for v in snap.vehicles:  # each with its own events and samples, as one vehicle's
            assert v.state.phase is Phase.HOVER and v.fleet is None and v.failed is None
            assert [e.phase_to for e in v.state.events] == [Phase.HOVER]
            assert len(client.samples(v.name)) == 1
        assert client.samples("v9") == [] and client.take_errors() == []


def test_a_command_reaches_the_vehicles_it_names_and_each_answers(served) -> None:
    server, fleet = served
    with ControlClient(server.path) as client:
        client.connect(WAIT_S)
        reply = client.fleet_command(Command.LAND, ("v3", "v1"))
        assert reply == FleetCommandReply(
            reply.id,
            Command.LAND,
            (VehicleReply("v3", True, "stand-in land"), VehicleReply("v1", True, "stand-in land")),
        )
        submitted = {m.name: m.session.submitted for m in fleet.members}
        assert submitted == {"v1": [Command.LAND], "v2": [], "v3": [Command.LAND]}
        reply = client.fleet_command(Command.DISARM, NAMES)  # the stand-in refuses disarm
        assert not reply.accepted and [r.vehicle for r in reply.replies] == list(NAMES)


def test_what_a_fleet_cannot_take_is_refused_naming_the_vehicles(served) -> None:
    server, fleet = served
    fleet.members[1].live, fleet.members[1].failed = False, "RuntimeError: boom"
    with ControlClient(server.path) as client:
        client.connect(WAIT_S)
        with pytest.raises(
            ControlClientError, match=r"no vehicle 'v9' in the fleet \(v1, v2, v3\)"
        ):
            client.fleet_command(Command.LAND, ("v1", "v9"))
        answer = client.request(CommandRequest(Command.LAND))
        assert isinstance(answer, Error)
        assert "this server flies a fleet (v1, v2, v3)" in answer.reason
        reply = client.fleet_command(Command.LAND, ("v2",))  # no tick will answer it
        assert reply.replies == (
            VehicleReply("v2", False, "its session stopped: RuntimeError: boom"),
        )
        assert all(m.session.submitted == [] for m in fleet.members)


def test_the_e_stop_asks_the_fleet_and_the_next_snapshot_says_so(served) -> None:
    server, fleet = served
    with ControlClient(server.path) as client:
        client.connect(WAIT_S)
        reply = client.estop()
        assert fleet.estops == ["operator e-stop"]
        assert reply.command is Command.KILL and [r.vehicle for r in reply.replies] == list(NAMES)
        for name in NAMES:
            fleet.overrides[name] = "fleet e-stop: operator e-stop"
        server.observe(fleet, 1.01)  # the fleet's next tick
        snap = client.wait_for(lambda s: s.estop is not None, WAIT_S)
        assert snap is not None and snap.estop == "operator e-stop"
        assert all(v.fleet == "fleet e-stop: operator e-stop" for v in snap.vehicles)


def test_the_client_module_commands_all_of_a_fleet(served, capsys) -> None:
    server, fleet = served
    assert main([str(server.path), "--command", "land", "--all"]) == 0
    answers = json.loads(capsys.readouterr().out)
    assert answers == {n: {"accepted": True, "reason": "stand-in land"} for n in NAMES}
    assert main([str(server.path), "--command", "land"]) == 2  # neither --vehicle nor --all
    assert "give --vehicle NAME or --all" in capsys.readouterr().err
    assert main([str(server.path), "--estop"]) == 0 and fleet.estops == ["operator e-stop"]


def test_gs_run_fleet_manual_needs_the_control_socket(tmp_path, capsys) -> None:
    write_fleet(tmp_path, '[[vehicle]]\nname = "v1"\n')
    path = str(tmp_path / "fleet.toml")
    assert main_gs(["run", "--fleet", path, "--sitl", "--manual", "--control-socket", "off"]) == 2
    assert "--fleet --manual needs the control socket" in capsys.readouterr().err


def test_gs_run_fleet_manual_is_armed_and_e_stopped_over_its_socket(tmp_path) -> None:
    """The CLI's wiring: ``gs run --fleet --manual`` serves the socket, its commands reach
    every vehicle of the fleet SITL, the e-stop kills them all and ends the run."""
    sitl_config = tmp_path / "sitl.toml"
    sitl_config.write_text(NO_PREFLIGHT_DISARM)
    write_fleet(
        tmp_path,
        '[[vehicle]]\nname = "v1"\n\n[[vehicle]]\nname = "v2"\noffset_m = [1.2, 0.0, 0.0]\n',
    )
    with tempfile.TemporaryDirectory(prefix="gs-fleet-", dir="/tmp") as d:
        path = Path(d) / "control.sock"
        command = [
            sys.executable, "-m", "groundstation", "run", "--fleet", str(tmp_path / "fleet.toml"),
            "--sitl", "--lockstep", "--manual", "--quiet", "--control-socket", str(path),
            f"--sitl-option=--config={sitl_config}",
        ]  # fmt: skip
        proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            with ControlClient(path) as client:
                hello = client.connect(60.0)
                assert isinstance(hello, FleetHello) and hello.names == ("v1", "v2")

                def every(phase: Phase):
                    def holds(s) -> bool:
                        return isinstance(s, FleetSnapshot) and all(
                            v.state.phase is phase for v in s.vehicles
                        )

                    return holds

                assert client.wait_for(every(Phase.IDLE), 60.0) is not None
                reply = client.fleet_command(Command.ARM, hello.names)
                assert reply.accepted, reply
                assert client.wait_for(every(Phase.ARMED), 60.0) is not None
                assert client.estop().command is Command.KILL
                last = client.wait_for(
                    lambda s: (
                        every(Phase.KILLED)(s) and not any(v.state.link.armed for v in s.vehicles)
                    ),
                    60.0,
                )
                assert last is not None and last.estop == "operator e-stop"
            out, err = proc.communicate(timeout=60.0)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert proc.returncode == 1, err  # killed: not completed
    assert f"gs run: control socket {path}" in err
    assert "fleet flight NOT completed" in err and "killed" in err
