"""The operator protocol: every message round-trips, and what does not fit is answered.

Round trips are property tests over strategies drawn from each message's own type
hints (the schema), NaN and infinity included where a number may be missing. The
error cases run over a real Unix socket: a :class:`ControlServer` of a stand-in
runtime (no flight: its config, limits, ``submit`` and pose counters are all the
server reads), and a stand-in server for what the client must survive.
"""

from __future__ import annotations

import asyncio
import dataclasses
import enum
import functools
import json
import math
import socket
import subprocess
import sys
import tempfile
import threading
import time
import types
import typing
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.estimation.estimator import Estimate
from groundstation.flight.snapshot import CommandTicket, Snapshot
from groundstation.flight.supervisor import Command, Event, Phase
from groundstation.operator import protocol
from groundstation.operator.client import ControlClient, ControlClientError
from groundstation.operator.codec import Message, ProtocolError, schema
from groundstation.operator.protocol import (
    CLIENT_MESSAGES,
    PROTOCOL_VERSION,
    SERVER_MESSAGES,
    Bye,
    CommandReply,
    CommandRequest,
    Error,
    EventRecord,
    FleetCommandRequest,
    FleetHello,
    FleetMember,
    FleetSnapshot,
    Hello,
    HelloRequest,
    InputLimits,
    MocapSource,
    Samples,
    StateSnapshot,
    VersionMismatch,
    decode_request,
    decode_server_message,
    message_types,
)
from groundstation.operator.server import ControlServer
from links.mocap.pose import PoseSourceCounts
from links.vehicle import Telemetry

WAIT_S = 10.0
"""Bound of every wait on a socket."""

# --- strategies from the schema -------------------------------------------------------


def strategy(hint: Any, optional: bool = False) -> st.SearchStrategy[Any]:
    """Values of a field typed ``hint``; NaN and infinity only where ``None`` may be."""
    origin = typing.get_origin(hint)
    if origin is typing.Union or origin is types.UnionType:
        args = typing.get_args(hint)
        optional = type(None) in args
        options = [strategy(a, optional) for a in args if a is not type(None)]
        return st.one_of(*options, *([st.none()] if optional else []))
    if hint is float:
        return st.floats(allow_nan=optional, allow_infinity=optional)
    if hint is bool:
        return st.booleans()
    if hint is int:
        return st.integers()
    if hint is str:
        return st.text(max_size=20)
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(strategy(args[0]), max_size=4).map(tuple)
        return st.tuples(*(strategy(a) for a in args))
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return st.sampled_from(hint)
    if hint is Samples:
        return samples()
    if hint in (FleetHello, FleetSnapshot, FleetCommandRequest):
        return named_vehicles(hint)
    if isinstance(hint, type) and issubclass(hint, Message):
        return st.builds(hint, **{name: strategy(h) for name, h in schema(hint)})
    raise TypeError(f"no strategy for {hint!r}")


VEHICLE_NAMES = st.text(min_size=1, max_size=8)
"""A vehicle's name (never empty)."""


def named_vehicles(cls: type[Message]) -> st.SearchStrategy[Message]:
    """A fleet message whose vehicles have names, each its own (the message requires it)."""
    fields = {name: strategy(h) for name, h in schema(cls)}
    item = typing.get_args(dict(schema(cls))["vehicles"])[0]
    if item is str:
        vehicles = st.lists(VEHICLE_NAMES, min_size=1, max_size=3, unique=True)
    else:
        parts = {name: strategy(h) for name, h in schema(item)}
        one = st.builds(item, **{**parts, "name": VEHICLE_NAMES})
        vehicles = st.lists(one, min_size=1, max_size=3, unique_by=lambda v: v.name)
    return st.builds(cls, **{**fields, "vehicles": vehicles.map(tuple)})


@st.composite
def samples(draw: st.DrawFn) -> Samples:
    """Samples with columns of one length (the message requires it)."""
    n = draw(st.integers(0, 4))
    columns = {
        name: draw(st.lists(strategy(typing.get_args(h)[0]), min_size=n, max_size=n))
        for name, h in schema(Samples)
        if name != "first_seq"
    }
    return Samples(draw(st.integers()), **{k: tuple(v) for k, v in columns.items()})


def no_nan(value: Any) -> bool:
    """Whether a built message holds no non-finite float anywhere."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, tuple):
        return all(no_nan(v) for v in value)
    if isinstance(value, Message):
        return all(no_nan(getattr(value, name)) for name, _ in schema(type(value)))
    return True


@functools.cache
def message_strategy(cls: type[Message]) -> st.SearchStrategy[Message]:
    """The strategy of a message type, built once (building it is most of a draw's cost)."""
    return strategy(cls)


@pytest.mark.parametrize("cls", message_types(), ids=lambda c: c.__name__)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_every_message_round_trips_through_json(cls: type[Message], data: st.DataObject) -> None:
    message = data.draw(message_strategy(cls))
    text = message.to_json()
    assert cls.from_json(text) == message
    assert no_nan(message)  # a NaN given to a `float | None` field is held as None
    json.loads(text, parse_constant=refuse)  # strict JSON: no NaN, no Infinity
    if cls in (*SERVER_MESSAGES.values(), FleetHello, *CLIENT_MESSAGES.values()):
        if hasattr(message, "version"):  # the decoders refuse other versions (tested below)
            message = dataclasses.replace(message, version=PROTOCOL_VERSION)
        to_client = cls in SERVER_MESSAGES.values() or cls is FleetHello
        decode = decode_server_message if to_client else decode_request
        assert decode(message.to_json()) == message


def refuse(name: str) -> None:
    raise AssertionError(f"{name} in the JSON")


def test_samples_with_columns_of_different_lengths_do_not_decode() -> None:
    line = '{"first_seq": 0, "t_s": [1.0], "position_m": [], "reference_m": [], "u": []}'
    with pytest.raises(ProtocolError, match="columns of different lengths"):
        Samples.from_json(line)


def test_non_finite_floats_travel_as_null_or_are_refused_where_built() -> None:
    limits = InputLimits(19.6, 0.5, 0.5)
    assert EventRecord(1.0, Phase.HOVER, Phase.LANDING, "x").to_dict()["phase_to"] == "landing"
    timing_like = Samples(0, (1.0,), ((math.nan, 1.0, math.inf),), (None,), (None,))
    assert timing_like.position_m == ((None, 1.0, None),)
    assert json.loads(timing_like.to_json())["position_m"] == [[None, 1.0, None]]
    with pytest.raises(ProtocolError, match="InputLimits.thrust_max_m_s2: nan is not finite"):
        dataclasses.replace(limits, thrust_max_m_s2=math.nan)
    with pytest.raises(ProtocolError, match="t_s"):
        Samples(0, (math.inf,), (None,), (None,), (None,))
    with pytest.raises(ProtocolError, match="NaN is not JSON"):
        InputLimits.from_json('{"thrust_max_m_s2": NaN, "roll_max_rad": 1, "pitch_max_rad": 1}')
    assert InputLimits.from_json(
        '{"thrust_max_m_s2": 20, "roll_max_rad": 1, "pitch_max_rad": 1}'
    ) == InputLimits(20.0, 1.0, 1.0)  # a JSON integer is a number where a float is due


# --- a control server over a real socket, without a flight ----------------------------


class StandInRuntime:
    """What :class:`ControlServer` reads of a runtime; commands answered at once."""

    ts = 0.01
    lockstep = True

    def __init__(self) -> None:
        self.config = SimpleNamespace(
            controller=SimpleNamespace(name="fbmpc", set="paper", backend="daqp"),
            reference=SimpleNamespace(name="ref3"),
            mocap=SimpleNamespace(source="qualisys", body="cf1", host="127.0.0.1", port=22223),
        )
        self.limits = SimpleNamespace(thrust_max=19.62, roll_max_rad=0.5, pitch_max_rad=0.5)
        self.mocap = SimpleNamespace(stats=lambda: PoseSourceCounts(12, 1, 0, None))
        self.submitted: list[Command] = []

    def submit(self, command: Command) -> CommandTicket:
        self.submitted.append(command)
        ticket = CommandTicket(command)
        ticket.resolve((command is not Command.DISARM, f"stand-in {command.value}"))
        return ticket


def snapshot(t_s: float = 1.0) -> Snapshot:
    """A tick's snapshot with NaN where the runtime has no number yet."""
    nan3 = np.full(3, math.nan)
    estimate = Estimate(t_s, np.array([0.1, 0.2, 0.3]), nan3, nan3, math.nan, t_s, True, nan3)
    return Snapshot(
        t_s=t_s,
        phase=Phase.HOVER,
        telemetry=Telemetry(connected=True, armed=True, mode="OFFBOARD"),
        estimate=estimate,
        reference_position=None,
        segment="hover",
        segment_time_s=math.nan,
        segment_finished=False,
        last_result=None,
        solve_time_median_s=math.nan,
        solve_time_p99_s=math.inf,
        step_time_p99_s=0.001,
        tick_late_p99_s=0.0,
        deadline_misses=0,
        fallbacks=0,
        setpoints_refused=0,
        pose_age_s=0.004,
        poses_rejected=0,
        vehicle_in_control=False,
        events=(Event(0.5, Phase.TAKEOFF, Phase.HOVER, "at height"),),
        ticks=100,
        last_reply=(Command.TAKEOFF, True, "taking off"),
    )


@pytest.fixture
def socket_dir() -> Iterator[Path]:
    # a short path: sun_path holds 104-108 bytes, pytest's tmp_path can be long
    with tempfile.TemporaryDirectory(prefix="gs-op-", dir="/tmp") as d:
        yield Path(d)


@pytest.fixture
def served(socket_dir: Path) -> Iterator[tuple[ControlServer, StandInRuntime]]:
    runtime = StandInRuntime()
    server = ControlServer(runtime, socket_dir / "s.sock", {"log_dir": "/tmp/x"}, rate_hz=20.0)
    server.observe(snapshot())
    with server:
        yield server, runtime
    assert server.error is None, server.error


def test_a_client_reads_typed_state_with_nan_as_none(served) -> None:
    server, runtime = served
    with ControlClient(server.path) as client:
        hello = client.connect(WAIT_S)
        assert hello.version == PROTOCOL_VERSION and hello.log_dir == "/tmp/x"
        assert hello.commands == tuple(Command) and hello.phases == tuple(Phase)
        state = client.wait_for(lambda s: s.phase is Phase.HOVER, WAIT_S)
        assert state is not None and state.link.armed and state.link.mode == "OFFBOARD"
        assert state.error_m is None and state.timing.solve_time_p99_s is None  # NaN, inf
        assert state.estimate is not None and state.estimate.yaw_rad is None
        assert state.estimate.position_m == (0.1, 0.2, 0.3)
        assert state.mocap.frames == 12 and state.last_reply is not None
        assert [e.phase_to for e in state.events] == [Phase.HOVER]
        reply = client.command(Command.TAKEOFF)
        assert reply == CommandReply(reply.id, Command.TAKEOFF, True, "stand-in takeoff")
        assert isinstance(client.request(HelloRequest()), Hello)
        assert client.take_errors() == []


UNUSABLE = [
    (b'{"type": "command", "id": 7, "command": ', None, "malformed JSON"),
    (b"[1, 2]", None, "a message is a JSON object"),
    (b'{"type": "command", "version": 3, "command": NaN}', None, "NaN is not JSON"),
    (b"[" * 50000, None, "malformed JSON"),
    (b'{"type": "dance", "version": 3, "id": 1}', 1, "unknown message type 'dance'"),
    (b'{"version": 3, "id": 2}', 2, "unknown message type None"),
    (b'{"type": "command", "version": 3, "id": 3}', 3, "missing field 'command'"),
    (b'{"type": "command", "version": 3, "id": "a", "command": 5}', "a", "unknown command 5"),
    (b'{"type": "command", "version": 3, "id": 4, "command": "loop"}', 4, "unknown command 'loop'"),
    (b'{"type": "command", "version": 3, "id": 5, "command": "arm", "x": 1}', 5, "unknown field"),
    (b'{"type": "hello", "version": "3", "id": 6}', 6, "version '3', this server version 3"),
    (b'{"type": "command", "id": 7, "command": "arm"}', 7, "has no protocol version"),
    (
        b'{"type": "command", "version": 2, "id": 8, "command": "arm"}',
        8,
        "version 2, this server version 3",
    ),
    (
        b'{"type": "fleet_command", "version": 3, "id": 9, "command": "land", "vehicles": ["v1"]}',
        9,
        "fleet_command: this server flies one vehicle",
    ),
    (b'{"type": "estop", "version": 3, "id": 10}', 10, "estop: this server flies one vehicle"),
    (
        b'{"type": "fleet_command", "version": 3, "id": 11, "command": "land", "vehicles": []}',
        11,
        "fleet_command.vehicles: no vehicles",
    ),
    (
        b'{"type": "fleet_command", "version": 3, "id": 12, "command": "land", '
        b'"vehicles": ["v1", "v1"]}',
        12,
        "fleet_command.vehicles: vehicle 'v1' twice",
    ),
]


@pytest.mark.parametrize(("line", "request_id", "why"), UNUSABLE)
def test_an_unusable_request_is_answered_and_the_server_carries_on(
    served, line: bytes, request_id: object, why: str
) -> None:
    server, runtime = served
    with ControlClient(server.path) as client, ControlClient(server.path) as other:
        client.connect(WAIT_S)
        client.send_line(line)
        answer = client.wait_reply(request_id, WAIT_S)
        assert isinstance(answer, Error) and why in answer.reason, answer
        assert runtime.submitted == []  # nothing of it reached the supervisor
        assert client.command(Command.ARM).accepted  # this client carries on,
        other.connect(WAIT_S)  # and others are served
        assert other.command(Command.DISARM).reason == "stand-in disarm"
        assert client.wait_for(lambda s: True, WAIT_S) is not None


def test_a_client_gets_the_servers_refusal_of_a_command_as_an_error(served) -> None:
    server, runtime = served
    with ControlClient(server.path) as client:
        client.connect(WAIT_S)
        client.send(CommandRequest(Command.LAND, version=PROTOCOL_VERSION + 1, id=99))
        answer = client.wait_reply(99, WAIT_S)
        assert isinstance(answer, Error) and f"version {PROTOCOL_VERSION + 1}" in answer.reason
        assert runtime.submitted == []


def test_a_fleet_hello_is_a_hello_that_an_older_client_refuses_naming_both(monkeypatch) -> None:
    fleet = FleetHello(
        version=PROTOCOL_VERSION,
        pid=1,
        vehicles=(FleetMember("v1", HELLO), FleetMember("v2", HELLO)),
        rate_hz=100.0,
        lockstep=True,
        snapshot_rate_hz=5.0,
        sample_window_s=10.0,
        min_separation_m=0.5,
        separation="plans",
    )
    assert decode_server_message(fleet.to_json()) == fleet and fleet.names == ("v1", "v2")
    assert decode_server_message(HELLO.to_json()) == HELLO  # no vehicles: one vehicle's
    # A client of the version before reads it with the same check, its own version then:
    monkeypatch.setattr(protocol, "PROTOCOL_VERSION", PROTOCOL_VERSION - 1)
    with pytest.raises(VersionMismatch) as refused:
        decode_server_message(fleet.to_json())
    assert refused.value.reason == (
        f"the server speaks operator protocol version {PROTOCOL_VERSION}, "
        f"this client version {PROTOCOL_VERSION - 1}"
    )
    with pytest.raises(ProtocolError, match="FleetHello.vehicles: vehicle 'v1' twice"):
        dataclasses.replace(fleet, vehicles=(FleetMember("v1", HELLO),) * 2)
    with pytest.raises(KeyError, match="no vehicle 'v3' in the fleet \\(v1, v2\\)"):
        fleet.hello_of("v3")


def test_a_single_vehicle_server_refuses_the_fleets_requests(served) -> None:
    server, runtime = served
    with ControlClient(server.path) as client:
        client.connect(WAIT_S)
        with pytest.raises(ControlClientError, match="this server flies one vehicle"):
            client.estop()
        with pytest.raises(ControlClientError, match="this server flies one vehicle"):
            client.fleet_command(Command.LAND, ("v1",))
        assert runtime.submitted == []
        assert client.command(Command.LAND).accepted  # and it carries on


# --- a stand-in server: what the client must survive ----------------------------------


def serve_lines(path: Path, lines: list[bytes]) -> threading.Thread:
    """Serve one connection at ``path``: send ``lines``, then close."""
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(str(path))
    listener.listen(1)

    def serve() -> None:
        with listener:
            conn, _ = listener.accept()
            with conn:
                for line in lines:
                    conn.sendall(line + b"\n")
                conn.shutdown(socket.SHUT_WR)
                conn.recv(1)  # until the client closes

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return thread


HELLO = Hello(
    version=PROTOCOL_VERSION,
    pid=1,
    reference="ref3",
    controller="fbmpc",
    input_set="paper",
    backend="daqp",
    rate_hz=100.0,
    lockstep=True,
    limits=InputLimits(19.62, 0.5, 0.5),
    mocap=MocapSource("qualisys", "cf1", "127.0.0.1:22223"),
    snapshot_rate_hz=5.0,
    sample_window_s=10.0,
)


def test_the_client_refuses_a_server_of_another_version_naming_both(socket_dir) -> None:
    newer = {**HELLO.to_dict(), "version": PROTOCOL_VERSION + 1, "field_of_v3": 1}
    thread = serve_lines(socket_dir / "v.sock", [json.dumps(newer).encode()])
    client = ControlClient(socket_dir / "v.sock")
    with pytest.raises(ControlClientError) as refused:
        client.connect(WAIT_S)
    assert f"version {PROTOCOL_VERSION + 1}, this client version {PROTOCOL_VERSION}" in str(
        refused.value
    )
    thread.join(WAIT_S)


def unreadable_server_lines() -> list[tuple[bytes, str]]:
    """Lines a client cannot read, each with what its error must say."""
    good = StateSnapshot.from_json(state_line()).to_dict()
    missing = json.loads(json.dumps(good))
    del missing["link"]["armed"]
    mistyped = json.loads(json.dumps(good))
    mistyped["link"]["armed"] = "yes"
    reply = {"type": "reply", "id": 1, "command": "loop", "accepted": True, "reason": "?"}
    return [
        (b"not json", "malformed JSON"),
        (b'{"type": "weather", "rain": true}', "unknown message type 'weather'"),
        (json.dumps(missing).encode(), "snapshot.link: missing field 'armed'"),
        (json.dumps(mistyped).encode(), "snapshot.link.armed: expected true or false, got 'yes'"),
        (json.dumps(reply).encode(), "reply.command: unknown command 'loop'"),
    ]


def test_the_client_surfaces_what_it_cannot_read_and_reads_on(socket_dir) -> None:
    bad = unreadable_server_lines()
    lines = [
        HELLO.to_json().encode(),
        *(line for line, _ in bad),
        state_line(),
        Error(None, "malformed JSON: whatever").to_json().encode(),
        Bye("the flight is over").to_json().encode(),
    ]
    thread = serve_lines(socket_dir / "g.sock", lines)
    with ControlClient(socket_dir / "g.sock") as client:
        assert client.connect(WAIT_S) == HELLO
        assert [s.seq for s in client.snapshots(WAIT_S)] == [7]  # the good one only
        errors = client.take_errors()
        assert len(errors) == len(bad) + 1, errors
        for error, (_, why) in zip(errors, bad, strict=False):
            assert why in error, (why, error)
        assert errors[-1] == "the server: malformed JSON: whatever"
        assert client.bye == "the flight is over" and client.take_errors() == []
    thread.join(WAIT_S)


def test_the_tui_shows_a_protocol_error_and_the_state_it_could_read(socket_dir) -> None:
    asyncio.run(tui_shows_a_protocol_error(socket_dir))


async def tui_shows_a_protocol_error(socket_dir: Path) -> None:
    from groundstation.tui.app import GroundStationApp
    from groundstation.tui.panels.base import Panel

    lines = [HELLO.to_json().encode(), state_line(), b'{"type": "weather"}']
    thread = serve_lines(socket_dir / "t.sock", lines)
    app = GroundStationApp(attach=socket_dir / "t.sock")
    async with app.run_test(size=(120, 40)) as pilot:
        deadline = time.monotonic() + WAIT_S
        while not app.message.startswith("protocol error") and time.monotonic() < deadline:
            await pilot.pause(0.05)
        assert "unknown message type 'weather'" in app.message, app.message
        assert app.latest is not None and app.latest.seq == 7 and app.phase is Phase.HOVER
        assert "HOVER" in app.query_one("#flight", Panel).text.plain
    app.shutdown()
    thread.join(WAIT_S)


def state_line() -> bytes:
    """A good snapshot line (seq 7), as the server would send it."""
    from groundstation.operator.state import state_snapshot

    stats = PoseSourceCounts(1, 0, 0, None)
    state = state_snapshot(snapshot(), 7, ("fbmpc", "paper", 100.0), stats, None)
    return state.to_json().encode()


def test_the_client_module_sends_one_command(served) -> None:
    server, runtime = served
    run = [sys.executable, "-m", "groundstation.operator.client", str(server.path)]
    done = subprocess.run([*run, "--command", "land"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == {"accepted": True, "reason": "stand-in land"}
    done = subprocess.run([*run, "--command", "loop"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "unknown command 'loop'" in done.stderr
    assert runtime.submitted == [Command.LAND]


def test_a_feed_the_server_did_not_drain_in_time_counts_what_it_lost_and_keeps_the_rest() -> None:
    """The loop never waits on the server: past ``FEED_WINDOW_S`` of flight undrained the
    oldest snapshots go, counted (every client's ``snapshots_dropped``), and the drain
    still ends on the newest."""
    from groundstation.operator.server import FEED_WINDOW_S, SAMPLE_WINDOW_S, VehicleFeed

    controller = SimpleNamespace(name="fbmpc", set="sv")
    feed = VehicleFeed(SimpleNamespace(ts=0.2, config=SimpleNamespace(controller=controller)))
    kept = round(FEED_WINDOW_S / 0.2) + 1
    for k in range(kept):  # a whole feed: nothing lost yet
        feed.observe(snapshot(0.2 * k))
    assert feed.overflowed == 0
    for k in range(kept, kept + 7):
        feed.observe(snapshot(0.2 * k))
    assert feed.overflowed == 7
    feed.drain()
    assert feed.latest is not None and feed.latest.t_s == pytest.approx(0.2 * (kept + 6))
    # every snapshot the feed kept is a sample a connected client is still to be sent
    # (one drain brought more than a new client's window); a new client starts
    # SAMPLE_WINDOW_S back
    window = round(SAMPLE_WINDOW_S / 0.2) + 1
    assert feed._sample_seq == len(feed._samples) == kept
    assert feed.cursor().next_sample == kept - window
