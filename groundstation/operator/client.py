"""A client of the runtime's control socket (:mod:`groundstation.operator.server`).

:class:`ControlClient` connects, checks the server's protocol version, reads the
server's lines in a thread of its own (so a caller never blocks the server by not
reading), keeps the hello, the latest snapshot, the snapshots not yet taken and the
plot samples of the last seconds, and sends commands, each answered with a
:class:`~groundstation.operator.protocol.CommandReply`. Every message is a typed one of
:mod:`groundstation.operator.protocol`. A line from the server it cannot read is kept
(:meth:`ControlClient.take_errors`), never fatal. The TUI and the tests use it; run as a
module it prints the messages as JSON lines (``python -m groundstation.operator.client
PATH``), or sends one command (``--command land``).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import itertools
import json
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from groundstation.flight.supervisor import Command
from groundstation.operator.codec import Message, ProtocolError, RequestId
from groundstation.operator.protocol import (
    Bye,
    CommandReply,
    CommandRequest,
    Error,
    Hello,
    HelloRequest,
    Sample,
    ServerMessage,
    StateSnapshot,
    VersionMismatch,
    decode_server_message,
    encode_line,
)

PENDING_SNAPSHOTS = 256
"""Snapshots kept for :meth:`ControlClient.snapshots` (the oldest are dropped)."""
ERRORS_KEPT = 64
"""Protocol errors kept for :meth:`ControlClient.take_errors` (the oldest are dropped)."""


class ControlClientError(RuntimeError):
    """No connection, the connection is gone, or the server would not take a request;
    the message says which."""


class ControlClient:
    """One connection to a control socket.

    Parameters
    ----------
    path
        The socket's path (``gs run`` prints it).
    sample_window
        Plot samples kept by :meth:`samples`.
    """

    def __init__(self, path: str | Path, sample_window: int = 4000) -> None:
        self.path = Path(path)
        self._sock: socket.socket | None = None
        self._reader: threading.Thread | None = None
        self._cond = threading.Condition()
        self._hello: Hello | None = None
        self._refused: str | None = None  # why the server's hello was not taken
        self._latest: StateSnapshot | None = None
        self._queue: collections.deque[StateSnapshot] = collections.deque(maxlen=PENDING_SNAPSHOTS)
        self._replies: dict[RequestId, Hello | CommandReply | Error] = {}
        self._errors: collections.deque[str] = collections.deque(maxlen=ERRORS_KEPT)
        self._samples: collections.deque[Sample] = collections.deque(maxlen=sample_window)
        self._ids = itertools.count(1)
        self._send_lock = threading.Lock()
        self.bye: str | None = None
        """The server's reason when it said goodbye."""
        self.closed = False
        """Whether the connection has ended (either side)."""
        self.snapshot_count = 0
        """Snapshots received."""

    # --- connection -------------------------------------------------------------------

    def connect(self, timeout_s: float = 5.0) -> Hello:
        """Connect (retrying while the socket does not exist yet) and return the hello.

        Raises
        ------
        ControlClientError
            Nothing served the path within ``timeout_s``, it sent no hello, or one this
            client cannot take (another protocol version: the message names both).
        """
        deadline = time.monotonic() + timeout_s
        last: OSError | None = None
        while True:
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                sock.connect(str(self.path))
                break
            except OSError as exc:
                sock.close()
                last = exc
            if time.monotonic() >= deadline:
                raise ControlClientError(f"no control socket at {self.path}: {last}")
            time.sleep(0.02)
        self._sock = sock
        self._reader = threading.Thread(target=self._read, name="control-client", daemon=True)
        self._reader.start()
        with self._cond:
            self._cond.wait_for(
                lambda: self._hello is not None or self._refused is not None or self.closed,
                max(0.0, deadline - time.monotonic()) + 1.0,
            )
            hello, refused = self._hello, self._refused
        if hello is None:
            self.close()
            raise ControlClientError(f"{self.path}: {refused or 'no hello from the server'}")
        return hello

    def close(self) -> None:
        """Close the connection (the flight is not affected)."""
        if self._sock is not None:
            try:
                self._sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self._sock.close()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(2.0)

    def __enter__(self) -> ControlClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- requests ---------------------------------------------------------------------

    def send_line(self, line: bytes) -> None:
        """Send one raw line (a newline is added); for tests of the server's checks."""
        if self._sock is None or self.closed:
            raise ControlClientError("not connected")
        with self._send_lock:
            self._sock.sendall(line.rstrip(b"\n") + b"\n")

    def send(self, message: Message) -> None:
        """Send one message (a request; see :meth:`request` to wait for its answer)."""
        self.send_line(encode_line(message))

    def request(
        self, message: HelloRequest | CommandRequest, timeout_s: float = 5.0
    ) -> Hello | CommandReply | Error:
        """Send ``message`` with a fresh ``id`` and return the server's answer to it.

        Raises
        ------
        ControlClientError
            No answer within ``timeout_s`` or the connection ended.
        """
        request_id = next(self._ids)
        self.send(dataclasses.replace(message, id=request_id))
        return self.wait_reply(request_id, timeout_s, message.TYPE or "request")

    def wait_reply(
        self, request_id: RequestId, timeout_s: float = 5.0, what: str = "request"
    ) -> Hello | CommandReply | Error:
        """The answer with this ``id`` (``None``: to a line the server could not read).

        Raises
        ------
        ControlClientError
            No answer within ``timeout_s`` or the connection ended.
        """
        with self._cond:
            ok = self._cond.wait_for(lambda: request_id in self._replies or self.closed, timeout_s)
            if request_id in self._replies:
                return self._replies.pop(request_id)
        why = "the connection closed" if ok else f"no reply within {timeout_s} s"
        raise ControlClientError(f"{what}: {why}")

    def command(self, command: Command, timeout_s: float = 5.0) -> CommandReply:
        """Send an operator command; the supervisor's answer (accepted or not, and why).

        Raises
        ------
        ControlClientError
            No answer, or the server refused the request itself (an :class:`Error`).
        """
        answer = self.request(CommandRequest(command), timeout_s)
        if not isinstance(answer, CommandReply):
            why = answer.reason if isinstance(answer, Error) else f"answered {answer.TYPE}"
            raise ControlClientError(f"{command.value}: the server refused it: {why}")
        return answer

    def hello(self) -> Hello | None:
        """The server's static facts (from the hello on connect)."""
        return self._hello

    def take_errors(self) -> list[str]:
        """The protocol errors since the last call: lines from the server this client
        could not read, and the server's errors that answer no request of ours."""
        with self._cond:
            errors = list(self._errors)
            self._errors.clear()
        return errors

    # --- snapshots --------------------------------------------------------------------

    def latest(self) -> StateSnapshot | None:
        """The latest snapshot received (``None`` before the first)."""
        return self._latest

    def snapshots(self, timeout_s: float | None = None) -> Iterator[StateSnapshot]:
        """Every snapshot from now on, in order; ends when the connection closes (or
        after ``timeout_s`` without one)."""
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._queue or self.closed, timeout_s)
                if not self._queue:
                    return
                snap = self._queue.popleft()
            yield snap

    def wait_for(
        self, predicate: Callable[[StateSnapshot], bool], timeout_s: float
    ) -> StateSnapshot | None:
        """The first new snapshot for which ``predicate`` holds, or ``None`` (timeout,
        connection closed)."""
        deadline = time.monotonic() + timeout_s
        for snap in self.snapshots(timeout_s):
            if predicate(snap):
                return snap
            if time.monotonic() > deadline:
                break
        return None

    def samples(self) -> list[Sample]:
        """The plot samples received, oldest first: ``(t_s, position, reference, u)``."""
        with self._cond:
            return list(self._samples)

    # --- the reader thread ------------------------------------------------------------

    def _read(self) -> None:
        assert self._sock is not None
        buffer = b""
        try:
            while True:
                data = self._sock.recv(65536)
                if not data:
                    break
                buffer += data
                *lines, buffer = buffer.split(b"\n")
                for line in lines:
                    if line.strip():
                        self._receive(line)
        except OSError:
            pass
        finally:
            with self._cond:
                self.closed = True
                self._cond.notify_all()

    def _receive(self, line: bytes) -> None:
        try:
            message = decode_server_message(line)
        except VersionMismatch as exc:
            with self._cond:
                self._refused = exc.reason
                self._errors.append(exc.reason)
                self._cond.notify_all()
            return
        except ProtocolError as exc:  # kept for the caller; the next line may be fine
            with self._cond:
                self._errors.append(f"unreadable line from the server: {exc.reason}")
                self._cond.notify_all()
            return
        self._dispatch(message)

    def _dispatch(self, message: ServerMessage) -> None:
        with self._cond:
            if isinstance(message, StateSnapshot):
                self._latest = message
                self._queue.append(message)
                self.snapshot_count += 1
                self._samples.extend(message.samples.rows())
            elif isinstance(message, CommandReply):
                self._replies[message.id] = message
            elif isinstance(message, Error):
                self._replies[message.id] = message
                if message.id is None:
                    self._errors.append(f"the server: {message.reason}")
            elif isinstance(message, Hello):
                if self._hello is None or message.id is None:
                    self._hello = message
                if message.id is not None:
                    self._replies[message.id] = message
            elif isinstance(message, Bye):
                self.bye = message.reason
            self._cond.notify_all()


def main(argv: list[str] | None = None) -> int:
    """``python -m groundstation.operator.client PATH [--command NAME] [--count N]``."""
    parser = argparse.ArgumentParser(prog="python -m groundstation.operator.client")
    parser.add_argument("path", help="the control socket (gs run prints it)")
    parser.add_argument("--command", help="send this command, print the reply, exit")
    parser.add_argument("--count", type=int, default=0, help="stop after N snapshots")
    parser.add_argument("--timeout", type=float, default=10.0, help="connect timeout (s)")
    parser.add_argument("--quiet", action="store_true", help="count snapshots, print none")
    args = parser.parse_args(argv)
    client = ControlClient(args.path)
    try:
        hello = client.connect(args.timeout)
    except ControlClientError as exc:
        print(exc, file=sys.stderr)
        return 1
    with client:
        if args.command:
            try:
                reply = client.command(Command(args.command))
            except ValueError:
                names = ", ".join(c.value for c in Command)
                print(f"unknown command {args.command!r} (one of {names})", file=sys.stderr)
                return 2
            except ControlClientError as exc:
                print(exc, file=sys.stderr)
                return 1
            print(json.dumps({"accepted": reply.accepted, "reason": reply.reason}))
            return 0 if reply.accepted else 1
        if not args.quiet:
            print(hello.to_json(), flush=True)
        unreadable = 0
        for n, snap in enumerate(client.snapshots(), start=1):
            if not args.quiet:
                print(snap.to_json(), flush=True)
            for error in client.take_errors():
                unreadable += 1
                if not args.quiet:
                    print(f"protocol error: {error}", file=sys.stderr)
            if args.count and n >= args.count:
                break
        unreadable += len(client.take_errors())
        errors = f"; {unreadable} protocol errors" if unreadable else ""
        print(  # the first word is the count (benchmarks/loop.py reads it)
            f"{client.snapshot_count} snapshots{errors}; {client.bye or 'connection closed'}",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
