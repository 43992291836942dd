"""The runtime's control socket: state snapshots out, operator commands in.

The operator UI (``gs tui``) and scripts are processes of their own (docs/architecture.md,
Processes); they talk to the runtime over a local Unix domain socket (file mode 0600,
in a directory only the user can enter) served by one thread of the runtime process,
:class:`ControlServer`. The protocol (newline-delimited JSON: hello, snapshots at a few
hertz, commands answered accepted or refused with the supervisor's reason) is specified
in :mod:`groundstation.operator.protocol`.

The control loop must never wait on this thread. The loop's only call is
:meth:`ControlServer.observe`: one ``deque.append`` per tick (atomic, lock-free, bounded).
Everything else (draining that queue, the samples ring, JSON, the sockets) happens here
at the snapshot rate; command answers are polled (``ticket.reply``), never waited for,
so a command the loop answers late delays nobody. A client whose socket does not drain
misses snapshots (counted in its next one) instead of being buffered without bound;
one that sends nothing but garbage, or stops reading for long, is disconnected.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import math
import os
import selectors
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from groundstation.flight.snapshot import CommandTicket, Snapshot
from groundstation.flight.supervisor import Event
from groundstation.flight.vehicle_session import VehicleSession
from groundstation.operator.codec import Message, ProtocolError
from groundstation.operator.protocol import (
    PROTOCOL_VERSION,
    Bye,
    CommandReply,
    CommandRequest,
    Error,
    EventRecord,
    Hello,
    HelloRequest,
    InputLimits,
    MocapSource,
    Sample,
    StateSnapshot,
    decode_request,
    encode_line,
)
from groundstation.operator.socket_file import (
    ControlSocketError,
    bind_socket,
    default_socket_path,
    socket_path,
)
from groundstation.operator.state import (
    FrameRate,
    event_record,
    sample_of,
    samples_of,
    state_snapshot,
)

DEFAULT_RATE_HZ = 5.0
"""Snapshots per second to each client."""
SAMPLE_WINDOW_S = 10.0
"""Plot samples kept (and sent to a new client) in seconds of flight time."""
FEED_WINDOW_S = 60.0
"""Flight time of snapshots the loop may hand over between two drains by the server's
thread (5 a second) before the oldest are lost (counted): in lockstep a flight runs
tens of times faster than the wall clock, so a stalled drain falls far behind."""
EVENT_HISTORY = 200
"""Supervisor events kept (and sent to a new client)."""
COMMAND_TIMEOUT_S = 5.0
"""A command the loop has not answered in this long is answered refused."""
MAX_LINE_BYTES = 65536
"""A request line longer than this disconnects the client."""
SEND_BUFFER_BYTES = 256 * 1024
"""Unsent bytes above which a client's snapshots are dropped."""
SLOW_CLIENT_BYTES = 4 * 1024 * 1024
"""Unsent bytes above which a client is disconnected (it stopped reading)."""


@dataclass
class Cursor:
    """Where one client is in one vehicle's samples and events (what it has been sent)."""

    next_sample: int = 0
    next_event: int = 0


@dataclass
class _Client:
    sock: socket.socket
    cursors: Any = None  # the server's: what this client has been sent of each feed
    inbuf: bytearray = field(default_factory=bytearray)
    outbuf: bytearray = field(default_factory=bytearray)
    dropped: int = 0


@dataclass
class _Pending:
    """A request's commands in flight; answered once every ticket is (or at the deadline)."""

    client: _Client
    tickets: tuple[CommandTicket, ...]
    answer: Callable[[list[tuple[bool, str]]], Message]
    deadline: float


def vehicle_hello(runtime: VehicleSession, rate_hz: float) -> Hello:
    """A vehicle session's static facts, as its :class:`Hello` says them."""
    cfg = runtime.config
    lim = runtime.limits
    return Hello(
        version=PROTOCOL_VERSION,
        pid=os.getpid(),
        reference=cfg.reference.name,
        controller=cfg.controller.name,
        input_set=cfg.controller.set,
        backend=cfg.controller.backend,
        rate_hz=1.0 / runtime.ts,
        lockstep=runtime.lockstep,
        limits=InputLimits(lim.thrust_max, lim.roll_max_rad, lim.pitch_max_rad),
        mocap=MocapSource(cfg.mocap.source, cfg.mocap.body, f"{cfg.mocap.host}:{cfg.mocap.port}"),
        snapshot_rate_hz=rate_hz,
        sample_window_s=SAMPLE_WINDOW_S,
    )


class VehicleFeed:
    """One vehicle's side of the socket: the loop's snapshots handed over, the plot
    samples of the last :data:`SAMPLE_WINDOW_S`, the supervisor's event history.

    The loop calls :meth:`observe` (one ``deque.append``); everything else runs on the
    server's thread.
    """

    def __init__(self, runtime: VehicleSession) -> None:
        self.runtime = runtime
        self._window = max(1, int(math.ceil(SAMPLE_WINDOW_S / runtime.ts)) + 1)
        feed = max(self._window, int(math.ceil(FEED_WINDOW_S / runtime.ts)) + 1)
        self._feed: collections.deque[Snapshot] = collections.deque(maxlen=feed)
        self.overflowed = 0
        """Snapshots the loop handed over that fell out of the feed before a drain: every
        client misses their samples (added to each client's ``snapshots_dropped``)."""
        # as long as the feed: one drain may bring more than a new client's window, and a
        # connected client must still get each of them
        self._samples: collections.deque[Sample] = collections.deque(maxlen=feed)
        self._sample_seq = 0  # sequence number of the next sample
        self._events: collections.deque[EventRecord] = collections.deque(maxlen=EVENT_HISTORY)
        self._event_seq = 0
        self._last_event: Event | None = None
        self.latest: Snapshot | None = None
        """The latest snapshot drained (``None`` before the first)."""
        cfg = runtime.config
        self._controller = (cfg.controller.name, cfg.controller.set, 1.0 / runtime.ts)
        self._mocap_rate = FrameRate()

    def observe(self, snap: Snapshot) -> None:
        """Hand one tick's snapshot over (called by the loop; never blocks)."""
        if len(self._feed) == self._feed.maxlen:  # the oldest goes: counted, not silent
            self.overflowed += 1
        self._feed.append(snap)

    def cursor(self) -> Cursor:
        """A new client's place: it is sent the last :data:`SAMPLE_WINDOW_S` of samples
        and the events still kept."""
        first = self._sample_seq - min(len(self._samples), self._window)
        return Cursor(first, self._event_seq - len(self._events))

    def drain(self) -> None:
        """Move the loop's snapshots into the samples ring and the event history."""
        while True:
            try:
                snap = self._feed.popleft()
            except IndexError:
                break
            self._samples.append(sample_of(snap))
            self._sample_seq += 1
            self._collect_events(snap.events)
            self.latest = snap

    def _collect_events(self, events: tuple[Event, ...]) -> None:
        start = 0
        if self._last_event is not None:
            for i in range(len(events) - 1, -1, -1):
                if events[i] is self._last_event:
                    start = i + 1
                    break
        for e in events[start:]:
            self._events.append(event_record(e))
            self._event_seq += 1
        if events:
            self._last_event = events[-1]

    def base_state(self, seq: int) -> StateSnapshot:
        """The latest tick's state; the per-client parts are filled in by :meth:`for_client`."""
        snap = self.latest
        assert snap is not None
        # The pose source's counters have their own lock, never the loop's: read here.
        stats = self.runtime.mocap.stats()
        rate_hz = self._mocap_rate.update(stats.frames, time.monotonic())
        return state_snapshot(snap, seq, self._controller, stats, rate_hz)

    def for_client(self, cursor: Cursor, base: StateSnapshot) -> StateSnapshot:
        """``base`` with the samples and events ``cursor`` has not had; moves it on."""
        first_kept = self._sample_seq - len(self._samples)
        first = max(cursor.next_sample, first_kept)
        # the new ones are at the end of a ring of up to FEED_WINDOW_S: take only those
        samples = list(itertools.islice(reversed(self._samples), self._sample_seq - first))
        samples.reverse()
        cursor.next_sample = self._sample_seq
        first_event = self._event_seq - len(self._events)
        start = max(cursor.next_event, first_event)
        events = tuple(self._events)[start - first_event :]
        cursor.next_event = self._event_seq
        return dataclasses.replace(
            base, events=events, event_seq=start, samples=samples_of(first, samples)
        )


class OperatorServer:
    """The socket's side of a control server: one thread, its clients, answers polled.

    Subclasses say what is served: :attr:`hello`, the state (:meth:`_drain`,
    :meth:`_base`, :meth:`_state_for`), each client's place in it (:meth:`_cursors`)
    and the commands (:meth:`_command`).
    """

    def __init__(self, path: str | os.PathLike[str], hello: Message, rate_hz: float) -> None:
        assert rate_hz > 0.0, f"snapshot rate must be positive, got {rate_hz}"
        self.path = Path(path)
        self.period_s = 1.0 / rate_hz
        self.hello: Message = hello
        """The server's static facts, sent first to every client."""
        self._snapshot_seq = 0
        self._clients: dict[int, _Client] = {}
        self._pending: list[_Pending] = []
        self._stop = threading.Event()
        self._bye_reason = "the flight is over"
        self._thread: threading.Thread | None = None
        self.error: str | None = None
        """Why the server thread stopped early (``None`` while it serves)."""
        self._listener: socket.socket | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._selector = selectors.DefaultSelector()

    # --- what is served (the subclass's) -------------------------------------------------

    def _drain(self) -> bool:
        """Take the loop's snapshots; whether there is a state to send."""
        raise NotImplementedError

    def _cursors(self) -> Any:
        """A new client's place in the state's history."""
        raise NotImplementedError

    def _base(self) -> Message:
        """The state now (numbered ``self._snapshot_seq``), before the per-client parts."""
        raise NotImplementedError

    def _state_for(self, client: _Client, base: Message) -> Message:
        """``base`` as ``client`` is sent it (what is new for it)."""
        raise NotImplementedError

    def _command(self, client: _Client, request: Message) -> None:
        """Take a request other than a hello (queue its answer, or :meth:`_expect` one)."""
        raise NotImplementedError

    def _expect(
        self,
        client: _Client,
        tickets: tuple[CommandTicket, ...],
        answer: Callable[[list[tuple[bool, str]]], Message],
    ) -> None:
        """Answer ``client`` with ``answer(replies)`` once the loop answered ``tickets``."""
        deadline = time.monotonic() + COMMAND_TIMEOUT_S
        self._pending.append(_Pending(client, tickets, answer, deadline))

    # --- life cycle ----------------------------------------------------------------------

    def start(self) -> OperatorServer:
        """Bind the socket (0600) and start serving; raises :class:`ControlSocketError`."""
        self._listener = bind_socket(self.path)
        self._listener.setblocking(False)
        self._selector.register(self._listener, selectors.EVENT_READ, "listen")
        self._selector.register(self._wake_r, selectors.EVENT_READ, "wake")
        self._thread = threading.Thread(target=self._serve, name="control-socket", daemon=True)
        self._thread.start()
        return self

    def close(self, reason: str = "the flight is over") -> None:
        """Send a last snapshot and ``bye``, close every client, remove the socket."""
        if self._thread is None:
            return
        self._bye_reason = reason
        self._stop.set()
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        self._thread.join(5.0)
        self._thread = None
        for sock in (self._wake_r, self._wake_w):
            sock.close()
        self._selector.close()

    def __enter__(self) -> OperatorServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the server thread ---------------------------------------------------------------

    def _serve(self) -> None:
        next_snapshot = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now >= next_snapshot:
                    self._broadcast()
                    next_snapshot = max(next_snapshot + self.period_s, now)
                self._answer_pending(now)
                timeout = next_snapshot - time.monotonic()
                if self._pending:
                    timeout = min(timeout, 0.005)
                for key, mask in self._selector.select(max(timeout, 0.0)):
                    self._ready(key, mask)
                    time.sleep(0)  # let the control loop have the GIL between clients
            self._answer_pending(math.inf)  # the last tick's answers, or refusals
            self._broadcast(final=True)
            for client in list(self._clients.values()):
                self._queue(client, Bye(self._bye_reason))
                self._flush(client)
        except Exception as exc:  # a bug here must not pass unseen, nor touch the flight
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            for client in list(self._clients.values()):
                self._drop(client)
            if self._listener is not None:
                self._selector.unregister(self._listener)
                self._listener.close()
                self._listener = None
            try:
                self.path.unlink()
            except OSError:
                pass

    def _ready(self, key: selectors.SelectorKey, mask: int) -> None:
        if key.data == "wake":
            self._wake_r.recv(64)
        elif key.data == "listen":
            self._accept()
        else:
            client: _Client = key.data
            if mask & selectors.EVENT_READ:
                self._read(client)
            if mask & selectors.EVENT_WRITE and self._clients.get(id(client)) is client:
                self._flush(client)

    def _accept(self) -> None:
        assert self._listener is not None
        try:
            sock, _ = self._listener.accept()
        except OSError:
            return
        sock.setblocking(False)
        client = _Client(sock, self._cursors())
        self._clients[id(client)] = client
        self._selector.register(sock, selectors.EVENT_READ, client)
        self._queue(client, self.hello)
        if self._drain():  # a new client sees the state now, not in 200 ms
            self._queue(client, self._state_for(client, self._base()))
        self._flush(client)

    def _read(self, client: _Client) -> None:
        try:
            data = client.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop(client)
            return
        client.inbuf += data
        while b"\n" in client.inbuf:
            line, _, rest = bytes(client.inbuf).partition(b"\n")
            client.inbuf = bytearray(rest)
            if line.strip():
                self._request(client, line)
        if len(client.inbuf) > MAX_LINE_BYTES:
            self._queue(client, Error(None, f"line longer than {MAX_LINE_BYTES} bytes"))
            self._flush(client)
            self._drop(client)
            return
        self._flush(client)

    def _request(self, client: _Client, line: bytes) -> None:
        try:
            request = decode_request(line)
        except ProtocolError as exc:  # answered, and the client may carry on
            self._queue(client, Error(exc.request_id, exc.reason))
            return
        if isinstance(request, HelloRequest):
            rid = request.id
            self._queue(
                client, self.hello if rid is None else dataclasses.replace(self.hello, id=rid)
            )
        else:
            self._command(client, request)

    def _answer_pending(self, now: float) -> None:
        still = []
        for p in self._pending:
            answers = [t.reply for t in p.tickets]  # set by the loop; read without waiting
            if any(a is None for a in answers) and now < p.deadline:
                still.append(p)
                continue
            late = (False, f"no answer from the control loop within {COMMAND_TIMEOUT_S} s")
            replies = [late if a is None else (bool(a[0]), str(a[1])) for a in answers]
            if self._clients.get(id(p.client)) is p.client:
                self._queue(p.client, p.answer(replies))
                self._flush(p.client)
        self._pending = still

    def _broadcast(self, final: bool = False) -> None:
        """A snapshot to every client; a slow client's is skipped, but never the ``final``
        one: the state a flight ended in (on the floor, disarmed) is what a UI shows last."""
        if not self._drain() or not self._clients:
            return
        self._snapshot_seq += 1
        base = self._base()
        for client in list(self._clients.values()):
            if len(client.outbuf) > SEND_BUFFER_BYTES and not final:
                client.dropped += 1  # the client is not reading: skip, do not buffer
            else:
                self._queue(client, self._state_for(client, base))
            self._flush(client)
            time.sleep(0)

    def _queue(self, client: _Client, message: Message) -> None:
        client.outbuf += encode_line(message)

    def _flush(self, client: _Client) -> None:
        if self._clients.get(id(client)) is not client:
            return
        try:
            while client.outbuf:
                sent = client.sock.send(client.outbuf)
                del client.outbuf[:sent]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._drop(client)
            return
        if len(client.outbuf) > SLOW_CLIENT_BYTES:
            self._drop(client)
            return
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if client.outbuf else 0)
        self._selector.modify(client.sock, events, client)

    def _drop(self, client: _Client) -> None:
        if self._clients.pop(id(client), None) is None:
            return
        try:
            self._selector.unregister(client.sock)
        except (KeyError, ValueError):
            pass
        client.sock.close()


class ControlServer(OperatorServer):
    """Serves the control socket of one vehicle session (its ``submit``, ``snapshot``).

    Parameters
    ----------
    runtime
        The flight's runtime (commands go to its ``submit``).
    path
        The socket's path; a stale socket there is replaced, a live one is an error.
    info
        Fields of the :class:`~groundstation.operator.protocol.Hello` (``log_dir``,
        ``preset``, ...) over what the runtime knows.
    rate_hz
        Snapshots per second to each client.

    Use it as a context manager (or :meth:`start` / :meth:`close`) and call
    :meth:`observe` with every tick's snapshot (:meth:`wrap` does that for a script).
    """

    def __init__(
        self,
        runtime: VehicleSession,
        path: str | os.PathLike[str],
        info: dict[str, Any] | None = None,
        rate_hz: float = DEFAULT_RATE_HZ,
    ) -> None:
        assert rate_hz > 0.0, f"snapshot rate must be positive, got {rate_hz}"
        hello = dataclasses.replace(vehicle_hello(runtime, rate_hz), **(info or {}))
        super().__init__(path, hello, rate_hz)
        self.runtime = runtime
        self.feed = VehicleFeed(runtime)

    # --- the control loop's side: one append per tick ----------------------------------

    def observe(self, snap: Snapshot) -> None:
        """Hand one tick's snapshot to the server (called by the loop; never blocks)."""
        self.feed.observe(snap)

    def wrap(self, script: Callable[[Snapshot], Any]) -> Callable[[Snapshot], Any]:
        """``script`` with :meth:`observe` called first, for :meth:`Runtime.run`."""
        feed = self.feed

        def observed(snap: Snapshot) -> Any:
            feed.observe(snap)
            return script(snap)

        return observed

    def __enter__(self) -> ControlServer:
        self.start()
        return self

    # --- what is served ----------------------------------------------------------------

    def _drain(self) -> bool:
        self.feed.drain()
        return self.feed.latest is not None

    def _cursors(self) -> Cursor:
        return self.feed.cursor()

    def _base(self) -> StateSnapshot:
        return self.feed.base_state(self._snapshot_seq)

    def _state_for(self, client: _Client, base: Message) -> StateSnapshot:
        assert isinstance(base, StateSnapshot)
        state = self.feed.for_client(client.cursors, base)
        return dataclasses.replace(state, snapshots_dropped=client.dropped + self.feed.overflowed)

    def _command(self, client: _Client, request: Message) -> None:
        if not isinstance(request, CommandRequest):
            why = (
                f"{request.TYPE}: this server flies one vehicle; send a command "
                f"({CommandRequest.TYPE!r}) to it"
            )
            self._queue(client, Error(getattr(request, "id", None), why))
            return
        ticket = self.runtime.submit(request.command)

        def answer(replies: list[tuple[bool, str]]) -> CommandReply:
            ((accepted, reason),) = replies
            return CommandReply(request.id, request.command, accepted, reason)

        self._expect(client, (ticket,), answer)


__all__ = [
    "DEFAULT_RATE_HZ",
    "ControlServer",
    "ControlSocketError",
    "Cursor",
    "OperatorServer",
    "VehicleFeed",
    "default_socket_path",
    "socket_path",
    "vehicle_hello",
]
