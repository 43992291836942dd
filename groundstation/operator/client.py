"""A client of the runtime's control socket (:mod:`groundstation.operator.server`).

:class:`ControlClient` connects, reads the server's lines in a thread of its own (so a
caller never blocks the server by not reading), keeps the hello, the latest snapshot,
the snapshots not yet taken and the plot samples of the last seconds, and sends
commands, each answered ``(accepted, reason)``. The TUI and the tests use it; run as a
module it prints snapshots (``python -m groundstation.operator.client PATH``), or sends
one command (``--command land``).
"""

from __future__ import annotations

import argparse
import collections
import itertools
import json
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

PENDING_SNAPSHOTS = 256
"""Snapshots kept for :meth:`ControlClient.snapshots` (the oldest are dropped)."""


class ControlClientError(RuntimeError):
    """No connection, or the connection is gone; the message says which."""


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
        self._hello: dict[str, Any] | None = None
        self._latest: dict[str, Any] | None = None
        self._queue: collections.deque[dict[str, Any]] = collections.deque(maxlen=PENDING_SNAPSHOTS)
        self._replies: dict[object, dict[str, Any]] = {}
        self._samples: collections.deque[tuple[float, Any, Any, Any]] = collections.deque(
            maxlen=sample_window
        )
        self._ids = itertools.count(1)
        self._send_lock = threading.Lock()
        self.bye: str | None = None
        """The server's reason when it said goodbye."""
        self.closed = False
        """Whether the connection has ended (either side)."""
        self.snapshot_count = 0
        """Snapshots received."""

    # --- connection -------------------------------------------------------------------

    def connect(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """Connect (retrying while the socket does not exist yet) and return the hello.

        Raises
        ------
        ControlClientError
            Nothing served the path within ``timeout_s``, or it sent no hello.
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
                lambda: self._hello is not None or self.closed,
                max(0.0, deadline - time.monotonic()) + 1.0,
            )
            if self._hello is None:
                raise ControlClientError(f"{self.path}: no hello from the server")
            return self._hello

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

    def request(self, message: dict[str, Any], timeout_s: float = 5.0) -> dict[str, Any]:
        """Send ``message`` with a fresh ``id`` and return the server's reply to it.

        Raises
        ------
        ControlClientError
            No reply within ``timeout_s`` or the connection ended.
        """
        request_id = next(self._ids)
        self.send_line(json.dumps({**message, "id": request_id}).encode())
        return self.wait_reply(request_id, timeout_s, str(message.get("type")))

    def wait_reply(
        self, request_id: object, timeout_s: float = 5.0, what: str = "request"
    ) -> dict[str, Any]:
        """The reply with this ``id`` (``None`` for lines the server could not read).

        Raises
        ------
        ControlClientError
            No reply within ``timeout_s`` or the connection ended.
        """
        with self._cond:
            ok = self._cond.wait_for(lambda: request_id in self._replies or self.closed, timeout_s)
            if request_id in self._replies:
                return self._replies.pop(request_id)
        why = "the connection closed" if ok else f"no reply within {timeout_s} s"
        raise ControlClientError(f"{what}: {why}")

    def command(self, name: str, timeout_s: float = 5.0) -> tuple[bool, str]:
        """Send an operator command; the supervisor's ``(accepted, reason)``."""
        reply = self.request({"type": "command", "command": name}, timeout_s)
        return bool(reply["accepted"]), str(reply["reason"])

    def hello(self) -> dict[str, Any] | None:
        """The server's static facts (from the hello on connect)."""
        return self._hello

    # --- snapshots --------------------------------------------------------------------

    def latest(self) -> dict[str, Any] | None:
        """The latest snapshot received (``None`` before the first)."""
        return self._latest

    def snapshots(self, timeout_s: float | None = None) -> Iterator[dict[str, Any]]:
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
        self, predicate: Callable[[dict[str, Any]], bool], timeout_s: float
    ) -> dict[str, Any] | None:
        """The first new snapshot for which ``predicate`` holds, or ``None`` (timeout,
        connection closed)."""
        deadline = time.monotonic() + timeout_s
        for snap in self.snapshots(timeout_s):
            if predicate(snap):
                return snap
            if time.monotonic() > deadline:
                break
        return None

    def samples(self) -> list[tuple[float, Any, Any, Any]]:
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
                        self._dispatch(json.loads(line))
        except (OSError, ValueError):
            pass
        finally:
            with self._cond:
                self.closed = True
                self._cond.notify_all()

    def _dispatch(self, message: dict[str, Any]) -> None:
        kind = message.get("type")
        with self._cond:
            if kind == "snapshot":
                self._latest = message
                self._queue.append(message)
                self.snapshot_count += 1
                s = message.get("samples") or {}
                self._samples.extend(
                    zip(
                        s.get("t_s", ()),
                        s.get("position_m", ()),
                        s.get("reference_m", ()),
                        s.get("u", ()),
                        strict=False,
                    )
                )
            elif kind == "reply":
                self._replies[message.get("id")] = message
            elif kind == "hello":
                self._hello = message
                if "id" in message:
                    self._replies[message["id"]] = message
            elif kind == "bye":
                self.bye = str(message.get("reason"))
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
            accepted, reason = client.command(args.command)
            print(json.dumps({"accepted": accepted, "reason": reason}))
            return 0 if accepted else 1
        if not args.quiet:
            print(json.dumps(hello), flush=True)
        for n, snap in enumerate(client.snapshots(), start=1):
            if not args.quiet:
                print(json.dumps(snap), flush=True)
            if args.count and n >= args.count:
                break
        print(
            f"{client.snapshot_count} snapshots; {client.bye or 'connection closed'}",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
