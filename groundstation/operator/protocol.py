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

Versions: :data:`PROTOCOL_VERSION` on both sides. The client checks the hello's, the
server each request's; a mismatch is refused with both versions named. Version 2 (this
one) typed every message: requests carry their version, errors are ``error`` messages,
replies name their command, events say ``phase_from``/``phase_to``.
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

PROTOCOL_VERSION = 2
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
    ``snapshots_dropped`` the snapshots this client missed because it did not read.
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


ServerMessage = Hello | StateSnapshot | CommandReply | Error | Bye
"""What the server sends."""
ClientMessage = HelloRequest | CommandRequest
"""What a client sends."""
SERVER_MESSAGES: dict[str, type[Message]] = {
    m.TYPE: m for m in (Hello, StateSnapshot, CommandReply, Error, Bye) if m.TYPE
}
CLIENT_MESSAGES: dict[str, type[Message]] = {
    m.TYPE: m for m in (HelloRequest, CommandRequest) if m.TYPE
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
    assert isinstance(message, HelloRequest | CommandRequest)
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
    message = decode(line, SERVER_MESSAGES, data)
    assert isinstance(message, Hello | StateSnapshot | CommandReply | Error | Bye)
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
    )


__all__ = [
    "CLIENT_MESSAGES",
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
    "EventRecord",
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
    "VersionMismatch",
    "decode_request",
    "decode_server_message",
    "encode_line",
    "message_types",
]
