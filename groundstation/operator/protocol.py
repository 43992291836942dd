"""The control socket's protocol: its version and every message that crosses it, typed.

Newline-delimited JSON over a local Unix stream socket, one object per line, UTF-8.
Each message below is a frozen dataclass (:class:`~groundstation.operator.codec.Message`)
whose fields are the JSON object's keys, with ``"type"`` its tag; nested parts are
objects without a tag. The dataclasses are the specification: the server, the client and
the TUI build and read these, never dicts. Times are in s, positions in m, angles in
rad, thrust in m/s^2. A number that may be missing is typed ``float | None`` and travels
as ``null``; a non-finite float becomes ``None`` where it is built (JSON has no NaN;
:mod:`groundstation.operator.codec` says how).

server -> client: :class:`Hello` first on connect (and in answer to a client's hello),
then a :class:`StateSnapshot` at ``snapshot_rate_hz``; a :class:`CommandReply` per
command, an :class:`Error` per request it cannot take (bad JSON, unknown type, missing
or mistyped field, unknown command, another protocol version); :class:`Bye` when it
closes.

client -> server: :class:`HelloRequest` and :class:`CommandRequest`, each with the
client's ``version`` (a request of another version is refused, not carried out) and an
optional ``id`` that the answer echoes.

A fleet's server (``gs run --fleet``, :mod:`groundstation.fleet.operator`) speaks the
same protocol with the fleet's messages in their place: :class:`FleetHello` first (a
``hello`` with every vehicle's :class:`Hello`, by name), then :class:`FleetSnapshot`
(every vehicle's :class:`StateSnapshot`, by name, and the fleet supervisor's state: the
e-stop, the separation now); commands are :class:`FleetCommandRequest` (to the vehicles
it names, one or all), answered by one :class:`FleetCommandReply` with every vehicle's
answer, and :class:`EstopRequest`, the fleet's e-stop. A single-vehicle server answers a
fleet request with an :class:`Error` that says it flies one vehicle, and a fleet's
server a single :class:`CommandRequest` with one that says whom to address.

Versions: :data:`PROTOCOL_VERSION` on both sides. The client checks the hello's, the
server each request's; a mismatch is refused with both versions named. Version 2 typed
every message: requests carry their version, errors are ``error`` messages, replies
name their command, events say ``phase_from``/``phase_to``. Version 3 (this one) added
the fleet's messages; a single vehicle's are version 2's unchanged. Why a version bump
and not only new message types: a fleet's hello is a ``hello`` (told from a vehicle's
by its ``vehicles`` field), so a version-2 client attached to a fleet reads its version
before anything else and refuses it at once, naming both versions, where a new type
would have been an unknown message and a hello that never comes.
"""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.flight.supervisor import Command, Phase
from groundstation.operator.codec import (
    Message,
    ProtocolError,
    RequestId,
    decode,
    parse,
    request_id_of,
)

PROTOCOL_VERSION = 3
"""The version of this protocol; both sides refuse another."""

Vector3 = tuple[float | None, float | None, float | None]
"""A 3-vector with each component ``None`` where not finite."""
Sample = tuple[float, Vector3 | None, Vector3 | None, Vector3 | None]
"""One plot sample: ``(t_s, position_m, reference_m, u)``, ``None`` where missing."""


class VersionMismatch(ProtocolError):
    """The other side speaks another version of the protocol (the text names both)."""


# --- the server's static facts --------------------------------------------------------


@dataclass(frozen=True)
class InputLimits(Message):
    """The input constraint ``U``'s bounds: thrust (m/s^2), roll and pitch (rad)."""

    thrust_max_m_s2: float
    roll_max_rad: float
    pitch_max_rad: float


@dataclass(frozen=True)
class MocapSource(Message):
    """Where the poses come from: the adapter, the tracked body, its ``host:port``."""

    source: str
    body: str
    address: str


@dataclass(frozen=True)
class Hello(Message):
    """The server's static facts: first on connect, and the answer to a hello (``id``).

    ``commands`` and ``phases`` are the supervisor's enums, so a client learns what it
    may send and what it will see from the server it talks to.
    """

    TYPE = "hello"
    version: int
    pid: int
    reference: str
    controller: str
    input_set: str
    backend: str
    rate_hz: float
    lockstep: bool
    limits: InputLimits
    mocap: MocapSource
    snapshot_rate_hz: float
    sample_window_s: float
    commands: tuple[Command, ...] = tuple(Command)
    phases: tuple[Phase, ...] = tuple(Phase)
    preset: str | None = None
    log_dir: str | None = None
    id: RequestId = None


# --- the state snapshot and its parts -------------------------------------------------


@dataclass(frozen=True)
class Battery(Message):
    """Battery voltage (V) and charge left (0..1), ``None`` when unknown."""

    voltage_v: float | None
    remaining: float | None


@dataclass(frozen=True)
class StatusText(Message):
    """One STATUSTEXT of the vehicle: MAV_SEVERITY and text."""

    severity: int
    text: str


@dataclass(frozen=True)
class LinkState(Message):
    """The vehicle link: health, the vehicle's mode and flags, the link's counters.

    A counter is ``None`` where the link's backend cannot count it.
    """

    connected: bool
    heartbeat_age_s: float | None
    mode: str
    armed: bool
    landed_state: str
    battery: Battery | None
    messages_received: int | None
    bad_frames: int | None
    setpoints_sent: int
    setpoints_refused: int
    commands_sent: int | None
    status_texts: tuple[StatusText, ...] = ()


@dataclass(frozen=True)
class MocapState(Message):
    """The pose feed: age of the fused pose, poses rejected, the source's counters."""

    pose_age_s: float | None
    poses_rejected: int
    frames: int = 0
    dropped: int = 0
    invalid: int = 0
    rate_hz: float | None = None


@dataclass(frozen=True)
class EstimateState(Message):
    """The state estimate: position (m), velocity (m/s), yaw (rad)."""

    position_m: Vector3
    velocity_m_s: Vector3
    yaw_rad: float | None


@dataclass(frozen=True)
class ControllerState(Message):
    """What flies and its last step: name, input set, rate, fallbacks, status, ``u``.

    ``u`` is ``(T, roll, pitch)`` (m/s^2, rad, rad); ``None`` before the first step.
    """

    name: str
    input_set: str
    rate_hz: float
    fallbacks: int
    last_status: str | None
    u: Vector3 | None


@dataclass(frozen=True)
class TimingState(Message):
    """How the loop keeps up: solve and step times, lateness, deadlines missed (s)."""

    solve_time_median_s: float | None
    solve_time_p99_s: float | None
    step_time_p99_s: float | None
    tick_late_p99_s: float | None
    deadline_misses: int


@dataclass(frozen=True)
class EventRecord(Message):
    """One supervisor event: a transition (or a note, ``phase_from == phase_to``)."""

    t_s: float
    phase_from: Phase
    phase_to: Phase
    reason: str
    warning: bool = False


@dataclass(frozen=True)
class CommandOutcome(Message):
    """The supervisor's answer to a command, as the runtime last gave it."""

    command: Command
    accepted: bool
    reason: str


@dataclass(frozen=True)
class Samples(Message):
    """Plot samples as columns; sample ``i`` has sequence number ``first_seq + i``.

    A client that sees a gap between two snapshots knows the ring dropped samples.
    """

    first_seq: int
    t_s: tuple[float, ...] = ()
    position_m: tuple[Vector3 | None, ...] = ()
    reference_m: tuple[Vector3 | None, ...] = ()
    u: tuple[Vector3 | None, ...] = ()

    def rows(self) -> list[Sample]:
        """The samples as ``(t_s, position_m, reference_m, u)`` rows."""
        return list(zip(self.t_s, self.position_m, self.reference_m, self.u, strict=True))

    def check(self, path: str) -> None:
        """The columns have one length."""
        lengths = {len(self.t_s), len(self.position_m), len(self.reference_m), len(self.u)}
        if len(lengths) > 1:
            raise ProtocolError(f"{path}: columns of different lengths {sorted(lengths)}")


@dataclass(frozen=True)
class StateSnapshot(Message):
    """The runtime's state after its latest tick, plus what is new for this client.

    ``events`` are the supervisor's events since this client's last snapshot (the first
    snapshot carries the history), the first numbered ``event_seq``; ``samples`` the
    plot samples since then (the first carries the last ``sample_window_s``);
    ``snapshots_dropped`` the snapshots this client missed: because it did not read, or
    (for every client) because the server's thread fell behind the loop by more than
    ``groundstation.operator.server.FEED_WINDOW_S`` of flight.
    """

    TYPE = "snapshot"
    seq: int
    t_s: float
    phase: Phase
    segment: str | None
    segment_time_s: float | None
    segment_finished: bool
    vehicle_in_control: bool
    ticks: int
    link: LinkState
    mocap: MocapState
    estimate: EstimateState | None
    reference_m: Vector3 | None
    error_m: float | None
    controller: ControllerState
    timing: TimingState
    last_reply: CommandOutcome | None = None
    script_reply: CommandOutcome | None = None
    events: tuple[EventRecord, ...] = ()
    event_seq: int = 0
    samples: Samples = Samples(0)
    snapshots_dropped: int = 0


# --- answers and the end --------------------------------------------------------------


@dataclass(frozen=True)
class CommandReply(Message):
    """The answer to a :class:`CommandRequest`: the supervisor's accepted and why."""

    TYPE = "reply"
    id: RequestId
    command: Command
    accepted: bool
    reason: str


@dataclass(frozen=True)
class Error(Message):
    """A request the server could not take, and why (``id`` ``None``: unreadable)."""

    TYPE = "error"
    id: RequestId
    reason: str


@dataclass(frozen=True)
class Bye(Message):
    """The server closes (the flight is over)."""

    TYPE = "bye"
    reason: str


# --- the client's requests ------------------------------------------------------------


@dataclass(frozen=True)
class HelloRequest(Message):
    """Ask for the :class:`Hello` again (answered with this ``id``)."""

    TYPE = "hello"
    version: int = PROTOCOL_VERSION
    id: RequestId = None


@dataclass(frozen=True)
class CommandRequest(Message):
    """An operator command for the supervisor, answered by a :class:`CommandReply`."""

    TYPE = "command"
    command: Command
    version: int = PROTOCOL_VERSION
    id: RequestId = None


# --- a fleet ---------------------------------------------------------------------------


def _check_names(names: tuple[str, ...], path: str, what: str) -> None:
    """``names`` are some, none empty, none twice."""
    if not names:
        raise ProtocolError(f"{path}: no {what}")
    for name in names:
        if not name:
            raise ProtocolError(f"{path}: a {what[:-1]} without a name")
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise ProtocolError(f"{path}: {what[:-1]} {name!r} twice")
        seen.add(name)


@dataclass(frozen=True)
class FleetMember(Message):
    """One vehicle of a fleet's hello: its name and its own static facts."""

    name: str
    hello: Hello


@dataclass(frozen=True)
class FleetHello(Message):
    """A fleet's static facts: first on connect, and the answer to a hello (``id``).

    ``vehicles`` in the fleet file's order (its priority order); ``min_separation_m``
    the fleet supervisor's threshold (m).
    """

    TYPE = "hello"  # a hello, so that every client checks its version first
    version: int
    pid: int
    vehicles: tuple[FleetMember, ...]
    rate_hz: float
    lockstep: bool
    snapshot_rate_hz: float
    sample_window_s: float
    min_separation_m: float
    separation: str
    commands: tuple[Command, ...] = tuple(Command)
    phases: tuple[Phase, ...] = tuple(Phase)
    log_dir: str | None = None
    id: RequestId = None

    def check(self, path: str) -> None:
        """The vehicles have names, each its own."""
        _check_names(self.names, f"{path}.vehicles", "vehicles")

    @property
    def names(self) -> tuple[str, ...]:
        """The vehicles' names, in the fleet's order."""
        return tuple(m.name for m in self.vehicles)

    def hello_of(self, name: str) -> Hello:
        """Vehicle ``name``'s own facts; :class:`KeyError` naming it if not in the fleet."""
        for m in self.vehicles:
            if m.name == name:
                return m.hello
        raise KeyError(f"no vehicle {name!r} in the fleet ({', '.join(self.names)})")


@dataclass(frozen=True)
class FleetVehicleState(Message):
    """One vehicle of a :class:`FleetSnapshot`: its state and what the fleet made of it.

    ``fleet`` is why the fleet supervisor flies it now (held, landed, killed by the
    e-stop), ``failed`` why its session stopped; ``None`` when not.
    """

    name: str
    state: StateSnapshot
    fleet: str | None = None
    failed: str | None = None


@dataclass(frozen=True)
class FleetSnapshot(Message):
    """The fleet after its latest tick: every vehicle's state and the fleet supervisor's.

    Each vehicle's ``state`` carries, as a single vehicle's snapshot does, its events and
    plot samples since this client's last snapshot. ``estop`` is the e-stop's reason
    once asked (``None`` before); ``min_separation_m`` the least distance between two
    airborne vehicles' estimates now, ``min_separation_flight_m`` the least so far
    (``None`` while fewer than two fly).
    """

    TYPE = "fleet_snapshot"
    seq: int
    t_s: float
    ticks: int
    vehicles: tuple[FleetVehicleState, ...]
    estop: str | None = None
    min_separation_m: float | None = None
    min_separation_flight_m: float | None = None
    snapshots_dropped: int = 0

    def check(self, path: str) -> None:
        """The vehicles have names, each its own."""
        _check_names(tuple(v.name for v in self.vehicles), f"{path}.vehicles", "vehicles")

    def vehicle(self, name: str) -> FleetVehicleState:
        """Vehicle ``name``'s entry; :class:`KeyError` naming it if not in the fleet."""
        for v in self.vehicles:
            if v.name == name:
                return v
        names = ", ".join(v.name for v in self.vehicles)
        raise KeyError(f"no vehicle {name!r} in the fleet snapshot ({names})")


@dataclass(frozen=True)
class VehicleReply(Message):
    """One vehicle's supervisor's answer to a fleet command."""

    vehicle: str
    accepted: bool
    reason: str


@dataclass(frozen=True)
class FleetCommandReply(Message):
    """The answer to a :class:`FleetCommandRequest` or an :class:`EstopRequest`: every
    addressed vehicle's answer, in the request's order."""

    TYPE = "fleet_reply"
    id: RequestId
    command: Command
    replies: tuple[VehicleReply, ...]

    @property
    def accepted(self) -> bool:
        """Whether every vehicle accepted it."""
        return all(r.accepted for r in self.replies)


@dataclass(frozen=True)
class FleetCommandRequest(Message):
    """An operator command for the supervisors of ``vehicles`` (one, some or all, by
    name), answered by one :class:`FleetCommandReply`."""

    TYPE = "fleet_command"
    command: Command
    vehicles: tuple[str, ...]
    version: int = PROTOCOL_VERSION
    id: RequestId = None

    def check(self, path: str) -> None:
        """It names some vehicles, each once."""
        _check_names(self.vehicles, f"{path}.vehicles", "vehicles")


@dataclass(frozen=True)
class EstopRequest(Message):
    """The fleet's e-stop: every vehicle killed on the fleet's next tick, no question."""

    TYPE = "estop"
    reason: str = "operator e-stop"
    version: int = PROTOCOL_VERSION
    id: RequestId = None


ServerMessage = (
    Hello
    | StateSnapshot
    | CommandReply
    | Error
    | Bye
    | FleetHello
    | FleetSnapshot
    | FleetCommandReply
)
"""What the server sends (a fleet's server its fleet messages in place of the first three)."""
ClientMessage = HelloRequest | CommandRequest | FleetCommandRequest | EstopRequest
"""What a client sends."""
SERVER_MESSAGES: dict[str, type[Message]] = {
    m.TYPE: m
    for m in (Hello, StateSnapshot, CommandReply, Error, Bye, FleetSnapshot, FleetCommandReply)
    if m.TYPE
}
"""What the server sends, by ``"type"`` (a ``hello`` with ``vehicles`` is a :class:`FleetHello`)."""
FLEET_HELLO_FIELD = "vehicles"
"""The field that tells a fleet's hello from a vehicle's."""
CLIENT_MESSAGES: dict[str, type[Message]] = {
    m.TYPE: m for m in (HelloRequest, CommandRequest, FleetCommandRequest, EstopRequest) if m.TYPE
}


def decode_request(line: str | bytes) -> ClientMessage:
    """A client's request; :class:`ProtocolError` (with the request's id) when unusable.

    The version is checked first: a request of another version is refused whatever
    else it holds.
    """
    data = parse(line)
    version = data.get("version")
    if version != PROTOCOL_VERSION:
        rid = request_id_of(data)
        if version is None:
            why = f"the request has no protocol version; this server speaks {PROTOCOL_VERSION}"
        else:
            why = (
                f"the client speaks operator protocol version {version!r}, "
                f"this server version {PROTOCOL_VERSION}"
            )
        raise VersionMismatch(why, rid)
    message = decode(line, CLIENT_MESSAGES, data)
    assert isinstance(message, HelloRequest | CommandRequest | FleetCommandRequest | EstopRequest)
    return message


def decode_server_message(line: str | bytes) -> ServerMessage:
    """One line from the server; :class:`ProtocolError` when it cannot be read.

    A hello of another version is a :class:`VersionMismatch`, checked before its
    fields (another version may have other fields).
    """
    data = parse(line)
    if data.get("type") == Hello.TYPE and data.get("version") != PROTOCOL_VERSION:
        raise VersionMismatch(
            f"the server speaks operator protocol version {data.get('version')!r}, "
            f"this client version {PROTOCOL_VERSION}"
        )
    kinds = SERVER_MESSAGES
    if data.get("type") == Hello.TYPE and FLEET_HELLO_FIELD in data:
        kinds = {**SERVER_MESSAGES, Hello.TYPE: FleetHello}
    message = decode(line, kinds, data)
    assert isinstance(
        message,
        Hello
        | StateSnapshot
        | CommandReply
        | Error
        | Bye
        | FleetHello
        | FleetSnapshot
        | FleetCommandReply,
    )
    return message


def encode_line(message: Message) -> bytes:
    """One message as a line of the socket (UTF-8 JSON and a newline)."""
    return message.to_json().encode() + b"\n"


def message_types() -> tuple[type[Message], ...]:
    """Every message and part of the protocol (for tests that hold them all to a law)."""
    return (
        InputLimits,
        MocapSource,
        Hello,
        Battery,
        StatusText,
        LinkState,
        MocapState,
        EstimateState,
        ControllerState,
        TimingState,
        EventRecord,
        CommandOutcome,
        Samples,
        StateSnapshot,
        CommandReply,
        Error,
        Bye,
        HelloRequest,
        CommandRequest,
        FleetMember,
        FleetHello,
        FleetVehicleState,
        FleetSnapshot,
        VehicleReply,
        FleetCommandReply,
        FleetCommandRequest,
        EstopRequest,
    )


__all__ = [
    "CLIENT_MESSAGES",
    "FLEET_HELLO_FIELD",
    "PROTOCOL_VERSION",
    "SERVER_MESSAGES",
    "Battery",
    "Bye",
    "ClientMessage",
    "CommandOutcome",
    "CommandReply",
    "CommandRequest",
    "ControllerState",
    "Error",
    "EstimateState",
    "EstopRequest",
    "EventRecord",
    "FleetCommandReply",
    "FleetCommandRequest",
    "FleetHello",
    "FleetMember",
    "FleetSnapshot",
    "FleetVehicleState",
    "Hello",
    "HelloRequest",
    "InputLimits",
    "LinkState",
    "MocapSource",
    "MocapState",
    "ProtocolError",
    "Sample",
    "Samples",
    "ServerMessage",
    "StateSnapshot",
    "StatusText",
    "TimingState",
    "Vector3",
    "VehicleReply",
    "VersionMismatch",
    "decode_request",
    "decode_server_message",
    "encode_line",
    "message_types",
]
