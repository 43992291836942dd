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
from groundstation.flight.supervisor import Command, Event
from groundstation.flight.vehicle_session import VehicleSession
from groundstation.operator.codec import Message, ProtocolError, RequestId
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
class _Client:
    sock: socket.socket
    inbuf: bytearray = field(default_factory=bytearray)
    outbuf: bytearray = field(default_factory=bytearray)
    next_sample: int = 0
    next_event: int = 0
    dropped: int = 0


@dataclass
class _Pending:
    client: _Client
    request_id: RequestId
    command: Command
    ticket: CommandTicket
    deadline: float


class ControlServer:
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
        self.path = Path(path)
        self.runtime = runtime
        self.period_s = 1.0 / rate_hz
        window = max(1, int(math.ceil(SAMPLE_WINDOW_S / runtime.ts)) + 1)
        self._feed: collections.deque[Snapshot] = collections.deque(maxlen=window)
        self._samples: collections.deque[Sample] = collections.deque(maxlen=window)
        self._sample_seq = 0  # sequence number of the next sample
        self._events: collections.deque[EventRecord] = collections.deque(maxlen=EVENT_HISTORY)
        self._event_seq = 0
        self._last_event: Event | None = None
        self._latest: Snapshot | None = None
        self._snapshot_seq = 0
        cfg = runtime.config
        lim = runtime.limits
        self._controller = (cfg.controller.name, cfg.controller.set, 1.0 / runtime.ts)
        hello = Hello(
            version=PROTOCOL_VERSION,
            pid=os.getpid(),
            reference=cfg.reference.name,
            controller=cfg.controller.name,
            input_set=cfg.controller.set,
            backend=cfg.controller.backend,
            rate_hz=1.0 / runtime.ts,
            lockstep=runtime.lockstep,
            limits=InputLimits(lim.thrust_max, lim.roll_max_rad, lim.pitch_max_rad),
            mocap=MocapSource(
                cfg.mocap.source, cfg.mocap.body, f"{cfg.mocap.host}:{cfg.mocap.port}"
            ),
            snapshot_rate_hz=rate_hz,
            sample_window_s=SAMPLE_WINDOW_S,
        )
        self.hello: Hello = dataclasses.replace(hello, **(info or {}))
        """The server's static facts, sent first to every client."""
        self._mocap_rate = FrameRate()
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

    # --- the control loop's side: one append per tick ----------------------------------

    def observe(self, snap: Snapshot) -> None:
        """Hand one tick's snapshot to the server (called by the loop; never blocks)."""
        self._feed.append(snap)

    def wrap(self, script: Callable[[Snapshot], Any]) -> Callable[[Snapshot], Any]:
        """``script`` with :meth:`observe` called first, for :meth:`Runtime.run`."""

        def observed(snap: Snapshot) -> Any:
            self._feed.append(snap)
            return script(snap)

        return observed

    # --- life cycle ----------------------------------------------------------------------

    def start(self) -> ControlServer:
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

    def __enter__(self) -> ControlServer:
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
        client = _Client(
            sock,
            next_sample=self._sample_seq - len(self._samples),
            next_event=self._event_seq - len(self._events),
        )
        self._clients[id(client)] = client
        self._selector.register(sock, selectors.EVENT_READ, client)
        self._queue(client, self.hello)
        self._drain_feed()
        if self._latest is not None:  # a new client sees the state now, not in 200 ms
            self._queue(client, self._snapshot_message(client, self._base_state()))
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
        elif isinstance(request, CommandRequest):
            ticket = self.runtime.submit(request.command)
            deadline = time.monotonic() + COMMAND_TIMEOUT_S
            self._pending.append(_Pending(client, request.id, request.command, ticket, deadline))

    def _answer_pending(self, now: float) -> None:
        still = []
        for p in self._pending:
            answer = p.ticket.reply  # set by the loop; read without waiting on it
            if answer is None and now < p.deadline:
                still.append(p)
                continue
            if answer is None:
                answer = (False, f"no answer from the control loop within {COMMAND_TIMEOUT_S} s")
            if self._clients.get(id(p.client)) is p.client:
                answer_message = CommandReply(
                    p.request_id, p.command, bool(answer[0]), str(answer[1])
                )
                self._queue(p.client, answer_message)
                self._flush(p.client)
        self._pending = still

    def _drain_feed(self) -> None:
        """Move the loop's snapshots into the samples ring and the event history."""
        while True:
            try:
                snap = self._feed.popleft()
            except IndexError:
                break
            self._samples.append(sample_of(snap))
            self._sample_seq += 1
            self._collect_events(snap.events)
            self._latest = snap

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

    def _base_state(self) -> StateSnapshot:
        """The latest tick's state; the per-client parts are filled in for each."""
        snap = self._latest
        assert snap is not None
        # The pose source's counters have their own lock, never the loop's: read here.
        stats = self.runtime.mocap.stats()
        rate_hz = self._mocap_rate.update(stats.frames, time.monotonic())
        return state_snapshot(snap, self._snapshot_seq, self._controller, stats, rate_hz)

    def _broadcast(self, final: bool = False) -> None:
        """A snapshot to every client; a slow client's is skipped, but never the ``final``
        one: the state a flight ended in (on the floor, disarmed) is what a UI shows last."""
        self._drain_feed()
        if self._latest is None or not self._clients:
            return
        self._snapshot_seq += 1
        base = self._base_state()
        for client in list(self._clients.values()):
            if len(client.outbuf) > SEND_BUFFER_BYTES and not final:
                client.dropped += 1  # the client is not reading: skip, do not buffer
            else:
                self._queue(client, self._snapshot_message(client, base))
            self._flush(client)
            time.sleep(0)

    def _snapshot_message(self, client: _Client, base: StateSnapshot) -> StateSnapshot:
        first_kept = self._sample_seq - len(self._samples)
        first = max(client.next_sample, first_kept)
        samples = list(self._samples)[first - first_kept :]
        client.next_sample = self._sample_seq
        first_event = self._event_seq - len(self._events)
        start = max(client.next_event, first_event)
        events = tuple(self._events)[start - first_event :]
        client.next_event = self._event_seq
        return dataclasses.replace(
            base,
            events=events,
            event_seq=start,
            samples=samples_of(first, samples),
            snapshots_dropped=client.dropped,
        )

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


__all__ = ["DEFAULT_RATE_HZ", "ControlServer", "ControlSocketError", "default_socket_path"]
