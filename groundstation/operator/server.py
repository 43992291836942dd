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
import json
import math
import os
import selectors
import socket
import stat
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from groundstation.flight.snapshot import Snapshot
from groundstation.flight.supervisor import Command, Event, Phase
from groundstation.flight.vehicle_session import VehicleSession
from groundstation.operator.protocol import (
    COMMANDS,
    PROTOCOL_VERSION,
    Sample,
    event_fields,
    reply,
    sample_columns,
    sample_of,
    snapshot_fields,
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


class ControlSocketError(RuntimeError):
    """The control socket cannot be served at that path; the message says why."""


def default_socket_path(pid: int | None = None) -> Path:
    """A per-run path: ``$XDG_RUNTIME_DIR/fbmpc-gs/run-PID.sock``, else under ``/tmp``.

    The directory is made private (0700) when created here; ``gs tui --attach`` can
    find a running flight by globbing ``run-*.sock`` in it.
    """
    base = os.environ.get("XDG_RUNTIME_DIR")
    directory = Path(base) / "fbmpc-gs" if base else Path("/tmp") / f"fbmpc-gs-{os.getuid()}"
    return directory / f"run-{os.getpid() if pid is None else pid}.sock"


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
    request_id: object
    ticket: Any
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
        Static facts for the hello message (reference, log directory, ...), merged
        over what the runtime knows.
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
        self._events: collections.deque[dict[str, Any]] = collections.deque(maxlen=EVENT_HISTORY)
        self._event_seq = 0
        self._last_event: Event | None = None
        self._latest: Snapshot | None = None
        self._snapshot_seq = 0
        cfg = runtime.config
        lim = runtime.limits
        self._controller = {
            "name": cfg.controller.name,
            "set": cfg.controller.set,
            "rate_hz": 1.0 / runtime.ts,
        }
        self.info: dict[str, Any] = {
            "type": "hello",
            "version": PROTOCOL_VERSION,
            "pid": os.getpid(),
            "reference": cfg.reference.name,
            "controller": cfg.controller.name,
            "set": cfg.controller.set,
            "backend": cfg.controller.backend,
            "rate_hz": 1.0 / runtime.ts,
            "lockstep": runtime.lockstep,
            "limits": {
                "thrust_max_m_s2": lim.thrust_max,
                "roll_max_rad": lim.roll_max_rad,
                "pitch_max_rad": lim.pitch_max_rad,
            },
            "snapshot_rate_hz": rate_hz,
            "sample_window_s": SAMPLE_WINDOW_S,
            "commands": list(COMMANDS),
            "phases": [p.value for p in Phase],
            "mocap": {
                "source": cfg.mocap.source,
                "body": cfg.mocap.body,
                "address": f"{cfg.mocap.host}:{cfg.mocap.port}",
            },
            **(info or {}),
        }
        self._mocap_rate = _FrameRate()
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
        self._listener = _bind(self.path)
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

    @property
    def client_count(self) -> int:
        """Clients connected now."""
        return len(self._clients)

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
            self._broadcast()
            for client in list(self._clients.values()):
                self._queue(client, {"type": "bye", "reason": self._bye_reason})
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
        self._queue(client, self.info)
        self._drain_feed()
        if self._latest is not None:  # a new client sees the state now, not in 200 ms
            self._queue(client, self._snapshot_message(client, self._base_fields()))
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
            self._queue(client, reply(None, False, f"line longer than {MAX_LINE_BYTES} bytes"))
            self._flush(client)
            self._drop(client)
            return
        self._flush(client)

    def _request(self, client: _Client, line: bytes) -> None:
        try:
            message = json.loads(line)
        except (ValueError, UnicodeDecodeError) as exc:
            self._queue(client, reply(None, False, f"malformed JSON: {exc}"))
            return
        if not isinstance(message, dict):
            self._queue(client, reply(None, False, "a request is a JSON object"))
            return
        request_id = message.get("id")
        if not isinstance(request_id, (int, str)) or isinstance(request_id, bool):
            request_id = None
        kind = message.get("type")
        if kind == "hello":
            self._queue(
                client, self.info if request_id is None else {**self.info, "id": request_id}
            )
        elif kind == "command":
            name = message.get("command")
            try:
                command = Command(name)
            except ValueError:
                why = f"unknown command {name!r} (one of {', '.join(COMMANDS)})"
                self._queue(client, reply(request_id, False, why))
                return
            ticket = self.runtime.submit(command)
            deadline = time.monotonic() + COMMAND_TIMEOUT_S
            self._pending.append(_Pending(client, request_id, ticket, deadline))
        else:
            why = f"unknown message type {kind!r} (hello or command)"
            self._queue(client, reply(request_id, False, why))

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
                self._queue(p.client, reply(p.request_id, bool(answer[0]), str(answer[1])))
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
            self._events.append(event_fields(e))
            self._event_seq += 1
        if events:
            self._last_event = events[-1]

    def _base_fields(self) -> dict[str, Any]:
        assert self._latest is not None
        fields = snapshot_fields(self._latest, self._controller)
        # The pose source's counters have their own lock, never the loop's: read here.
        stats = self.runtime.mocap.stats()
        fields["mocap"].update(
            frames=stats.frames,
            dropped=stats.dropped,
            invalid=stats.invalid,
            rate_hz=self._mocap_rate.update(stats.frames, time.monotonic()),
        )
        return fields

    def _broadcast(self) -> None:
        self._drain_feed()
        if self._latest is None or not self._clients:
            return
        self._snapshot_seq += 1
        base = self._base_fields()
        for client in list(self._clients.values()):
            if len(client.outbuf) > SEND_BUFFER_BYTES:
                client.dropped += 1  # the client is not reading: skip, do not buffer
            else:
                self._queue(client, self._snapshot_message(client, base))
            self._flush(client)
            time.sleep(0)

    def _snapshot_message(self, client: _Client, base: dict[str, Any]) -> dict[str, Any]:
        first_kept = self._sample_seq - len(self._samples)
        first = max(client.next_sample, first_kept)
        samples = list(self._samples)[first - first_kept :]
        client.next_sample = self._sample_seq
        first_event = self._event_seq - len(self._events)
        start = max(client.next_event, first_event)
        events = list(self._events)[start - first_event :]
        client.next_event = self._event_seq
        message = {
            "type": "snapshot",
            "seq": self._snapshot_seq,
            **base,
            "events": events,
            "event_seq": start,
            "samples": sample_columns(first, samples),
            "snapshots_dropped": client.dropped,
        }
        return message

    def _queue(self, client: _Client, message: dict[str, Any]) -> None:
        client.outbuf += json.dumps(message, separators=(",", ":")).encode() + b"\n"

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


def _bind(path: Path) -> socket.socket:
    """A listening Unix socket at ``path``, mode 0600, its directory private if new."""
    if len(os.fsencode(path)) >= 104:  # sun_path is 104 bytes on macOS, 108 on Linux
        raise ControlSocketError(f"control socket path too long ({path})")
    directory = path.parent
    if not directory.exists():
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    mode = directory.stat().st_mode
    if mode & 0o002 and not mode & stat.S_ISVTX:
        raise ControlSocketError(f"{directory} is writable by anyone: not for a socket")
    if path.exists() or path.is_symlink():
        if not stat.S_ISSOCK(path.lstat().st_mode):
            raise ControlSocketError(f"{path} exists and is not a socket")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        probe.settimeout(0.5)
        try:
            probe.connect(str(path))
        except OSError:
            path.unlink()  # stale: nobody serves it
        else:
            raise ControlSocketError(f"{path} is served by another process")
        finally:
            probe.close()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.bind(str(path))
        os.chmod(path, 0o600)
        sock.listen(8)
    except OSError as exc:
        sock.close()
        raise ControlSocketError(f"cannot serve the control socket at {path}: {exc}") from exc
    return sock


__all__ = ["DEFAULT_RATE_HZ", "ControlServer", "ControlSocketError", "default_socket_path"]


class _FrameRate:
    """Frames per second of wall time between two reads of a frame counter."""

    def __init__(self) -> None:
        self._last: tuple[int, float] | None = None
        self.rate_hz: float | None = None

    def update(self, frames: int, wall_s: float) -> float | None:
        if self._last is not None and wall_s > self._last[1]:
            self.rate_hz = (frames - self._last[0]) / (wall_s - self._last[1])
        self._last = (frames, wall_s)
        return self.rate_hz
