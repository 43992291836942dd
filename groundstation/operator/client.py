"""A client of the runtime's control socket (:mod:`groundstation.operator.server`).

:class:`ControlClient` connects, checks the server's protocol version, reads the
server's lines in a thread of its own (so a caller never blocks the server by not
reading), keeps the hello, the latest snapshot, the snapshots not yet taken and the
plot samples of the last seconds, and sends commands, each answered with a
:class:`~groundstation.operator.protocol.CommandReply`. Every message is a typed one of
:mod:`groundstation.operator.protocol`. A line from the server it cannot read is kept
(:meth:`ControlClient.take_errors`), never fatal. The TUI and the tests use it; run as a
module it prints the messages as JSON lines (``python -m groundstation.operator.client
PATH``), or sends one command (``--command land``; to a fleet's vehicles with
``--vehicle NAME`` or ``--all``, or the fleet's e-stop with ``--estop``).

Attached to a fleet (``gs run --fleet``), the hello is a
:class:`~groundstation.operator.protocol.FleetHello`, the snapshots
:class:`~groundstation.operator.protocol.FleetSnapshot`, the samples kept per vehicle
(:meth:`ControlClient.samples` with the vehicle's name); :meth:`ControlClient.fleet_command`
and :meth:`ControlClient.estop` send the fleet's requests.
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
from typing import Any

from groundstation.flight.supervisor import Command
from groundstation.operator.codec import Message, ProtocolError, RequestId
from groundstation.operator.protocol import (
    Bye,
    CommandReply,
    CommandRequest,
    Error,
    EstopRequest,
    FleetCommandReply,
    FleetCommandRequest,
    FleetHello,
    FleetSnapshot,
    Hello,
    HelloRequest,
    Sample,
    ServerMessage,
    StateSnapshot,
    VersionMismatch,
    decode_server_message,
    encode_line,
)

AnyHello = Hello | FleetHello
"""A server's hello: one vehicle's, or a fleet's."""
AnySnapshot = StateSnapshot | FleetSnapshot
"""A server's snapshot: one vehicle's, or a fleet's."""
Answer = Hello | FleetHello | CommandReply | FleetCommandReply | Error
"""What answers a request."""
Request = HelloRequest | CommandRequest | FleetCommandRequest | EstopRequest
"""What a client asks."""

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
        self._hello: AnyHello | None = None
        self._refused: str | None = None  # why the server's hello was not taken
        self._latest: AnySnapshot | None = None
        self._queue: collections.deque[AnySnapshot] = collections.deque(maxlen=PENDING_SNAPSHOTS)
        self._replies: dict[RequestId, Answer] = {}
        self._errors: collections.deque[str] = collections.deque(maxlen=ERRORS_KEPT)
        self._sample_window = sample_window
        self._samples: collections.deque[Sample] = collections.deque(maxlen=sample_window)
        self._fleet_samples: dict[str, collections.deque[Sample]] = {}
        self._ids = itertools.count(1)
        self._send_lock = threading.Lock()
        self.bye: str | None = None
        """The server's reason when it said goodbye."""
        self.closed = False
        """Whether the connection has ended (either side)."""
        self.snapshot_count = 0
        """Snapshots received."""

    # --- connection -------------------------------------------------------------------

    def connect(self, timeout_s: float = 5.0) -> AnyHello:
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

    def request(self, message: Request, timeout_s: float = 5.0) -> Answer:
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
    ) -> Answer:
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

    def fleet_command(
        self, command: Command, vehicles: tuple[str, ...], timeout_s: float = 5.0
    ) -> FleetCommandReply:
        """Send an operator command to a fleet's ``vehicles``; every one's answer.

        Raises
        ------
        ControlClientError
            No answer, or the server refused the request itself (an unknown vehicle, a
            server that flies one vehicle).
        """
        answer = self.request(FleetCommandRequest(command, tuple(vehicles)), timeout_s)
        if not isinstance(answer, FleetCommandReply):
            why = answer.reason if isinstance(answer, Error) else f"answered {answer.TYPE}"
            raise ControlClientError(f"{command.value}: the server refused it: {why}")
        return answer

    def estop(self, reason: str = "operator e-stop", timeout_s: float = 5.0) -> FleetCommandReply:
        """The fleet's e-stop: every vehicle killed on the fleet's next tick.

        Raises
        ------
        ControlClientError
            No answer, or the server refused it (it flies one vehicle: send ``kill``).
        """
        answer = self.request(EstopRequest(reason), timeout_s)
        if not isinstance(answer, FleetCommandReply):
            why = answer.reason if isinstance(answer, Error) else f"answered {answer.TYPE}"
            raise ControlClientError(f"e-stop: the server refused it: {why}")
        return answer

    def hello(self) -> AnyHello | None:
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

    def latest(self) -> AnySnapshot | None:
        """The latest snapshot received (``None`` before the first)."""
        return self._latest

    def snapshots(self, timeout_s: float | None = None) -> Iterator[AnySnapshot]:
        """Every snapshot from now on, in order; ends when the connection closes (or
        after ``timeout_s`` without one)."""
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._queue or self.closed, timeout_s)
                if not self._queue:
                    return
                snap = self._queue.popleft()
            yield snap

    def wait_for(self, predicate: Callable[[Any], bool], timeout_s: float) -> AnySnapshot | None:
        """The first new snapshot for which ``predicate`` holds, or ``None`` (timeout,
        connection closed)."""
        deadline = time.monotonic() + timeout_s
        for snap in self.snapshots(timeout_s):
            if predicate(snap):
                return snap
            if time.monotonic() > deadline:
                break
        return None

    def samples(self, vehicle: str | None = None) -> list[Sample]:
        """The plot samples received, oldest first: ``(t_s, position, reference, u)``;
        of a fleet's ``vehicle`` (by name) when attached to a fleet."""
        with self._cond:
            if vehicle is None:
                return list(self._samples)
            return list(self._fleet_samples.get(vehicle, ()))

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
            elif isinstance(message, FleetSnapshot):
                self._latest = message
                self._queue.append(message)
                self.snapshot_count += 1
                for v in message.vehicles:
                    ring = self._fleet_samples.get(v.name)
                    if ring is None:
                        ring = collections.deque(maxlen=self._sample_window)
                        self._fleet_samples[v.name] = ring
                    ring.extend(v.state.samples.rows())
            elif isinstance(message, CommandReply | FleetCommandReply):
                self._replies[message.id] = message
            elif isinstance(message, Error):
                self._replies[message.id] = message
                if message.id is None:
                    self._errors.append(f"the server: {message.reason}")
            elif isinstance(message, Hello | FleetHello):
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
    parser.add_argument(
        "--vehicle",
        action="append",
        default=[],
        metavar="NAME",
        help="a fleet: send --command to this vehicle (repeatable)",
    )
    parser.add_argument("--all", action="store_true", help="a fleet: send --command to all")
    parser.add_argument(
        "--estop", action="store_true", help="a fleet: its e-stop (kill every vehicle), exit"
    )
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
        if isinstance(hello, FleetHello) and (args.command or args.estop):
            return _fleet_request(client, hello, args)
        if args.estop or args.vehicle or args.all:
            print(
                "--estop, --vehicle and --all are for a fleet; this server flies one vehicle",
                file=sys.stderr,
            )
            return 2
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


def _fleet_request(client: ControlClient, hello: FleetHello, args: argparse.Namespace) -> int:
    """``--estop``, or ``--command`` to ``--vehicle``s or ``--all``, on a fleet."""
    try:
        if args.estop:
            reply = client.estop()
        else:
            if bool(args.vehicle) == args.all:
                names = ", ".join(hello.names)
                print(f"a fleet ({names}): give --vehicle NAME or --all", file=sys.stderr)
                return 2
            try:
                command = Command(args.command)
            except ValueError:
                names = ", ".join(c.value for c in Command)
                print(f"unknown command {args.command!r} (one of {names})", file=sys.stderr)
                return 2
            vehicles = hello.names if args.all else tuple(args.vehicle)
            reply = client.fleet_command(command, vehicles)
    except ControlClientError as exc:
        print(exc, file=sys.stderr)
        return 1
    answers = {r.vehicle: {"accepted": r.accepted, "reason": r.reason} for r in reply.replies}
    print(json.dumps(answers))
    return 0 if reply.accepted else 1


if __name__ == "__main__":
    sys.exit(main())
