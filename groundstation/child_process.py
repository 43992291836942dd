"""One child process, started, read, and always stopped: the station's and the tests' wrapper.

:class:`ChildProcess` is what every child of the station (the SITL of ``gs run --sitl``,
the runtime of ``gs tui --sitl``) and every child of the test suite (``gs run``,
``python -m sitl``) is started through:

- the output goes to files, never to pipes: a child that writes more than a pipe holds
  while nobody reads it would block (and a blocked SITL stops the flight);
- :meth:`ChildProcess.read_line` waits, with a bound, for the first line the child
  prints (a READY line); when the child dies or the bound passes, the error carries the
  tail of what it wrote to standard error;
- :meth:`ChildProcess.stop` asks politely (the :class:`StopPolicy`'s signal, SIGTERM),
  waits, then SIGKILLs (the child alone or its whole process group); it is idempotent,
  and the context manager calls it whatever happened.

Kill semantics, chosen per user (each spelled as a :class:`StopPolicy`):

- the SITL of ``gs run --sitl`` (:mod:`groundstation.flight.sitl_process`): its own
  session, so a Ctrl-C at the terminal reaches the station only (which lands, then stops
  the SITL); SIGTERM, 5 s, then SIGKILL of the SITL alone. It never outlives the
  station: it is started with ``--exit-with-parent`` and ends, as on SIGTERM, within
  half a second of its parent's death, a SIGKILL of the station included.
- the runtime of ``gs tui --sitl`` (:mod:`groundstation.tui.runtime_process`): its own
  session, and it outlives the UI on purpose (a crashed or closed UI leaves the vehicle
  flying, re-attachable); stopping it is SIGTERM (the run lands first), up to 30 s,
  then SIGKILL of its process group. Its SITL, in a session of its own, follows it by
  ``--exit-with-parent``.
- the test suite's stations (``tests/support/processes.py``): SIGTERM (they land),
  20 s, then SIGKILL of the process group; a test that means to SIGKILL a station calls
  :meth:`ChildProcess.kill`.

Why not ``prctl(PR_SET_PDEATHSIG)`` for "never outlive the parent": it needs a
``preexec_fn``, which is unsafe in a process with threads (the station and the UI have
several), and it is Linux-only; the SITL's own parent watch works everywhere.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

READ_POLL_S = 0.005
"""How often :meth:`ChildProcess.read_line` looks at the child's output file (s); the
child's death ends the wait at once (:func:`wait_for_exit`)."""


class ChildError(RuntimeError):
    """A child did not start or did not get ready; the message carries its last output."""


@dataclass(frozen=True)
class StopPolicy:
    """How :meth:`ChildProcess.stop` ends a child.

    Attributes
    ----------
    signal
        The polite request (SIGTERM: every child of ours ends cleanly on it).
    timeout_s
        How long the child has to end after it, s.
    kill_group
        SIGKILL the child's whole process group (the child and whatever it started in
        it) rather than the child alone. Only meaningful with ``new_session``.
    """

    signal: int = signal.SIGTERM
    timeout_s: float = 5.0
    kill_group: bool = False


class ChildProcess:
    """A child process whose output is kept in files; see the module docstring.

    Parameters
    ----------
    command
        The argv.
    name
        What the child is, for messages (``"the SITL"``, ``"gs run"``).
    policy
        How :meth:`stop` ends it.
    env
        Variables added to this process's environment (``PYTHONUNBUFFERED=1`` always).
    new_session
        Start it in a session of its own: a Ctrl-C at the terminal does not reach it.
    stdout_path
        Where its standard output goes; None: an anonymous temporary file.
    merge_stderr
        Send standard error to the same file as standard output.
    """

    def __init__(
        self,
        command: Sequence[str],
        *,
        name: str,
        policy: StopPolicy = StopPolicy(),
        env: Mapping[str, str] | None = None,
        new_session: bool = True,
        stdout_path: str | Path | None = None,
        merge_stderr: bool = False,
    ) -> None:
        self.command = [str(c) for c in command]
        self.name = name
        self.policy = policy
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.new_session = new_session
        self.stdout_path = None if stdout_path is None else Path(stdout_path)
        self.merge_stderr = merge_stderr
        self.process: subprocess.Popen[bytes] | None = None
        self._stdout: IO[bytes] | None = None
        self._stderr: IO[bytes] | None = None

    def __enter__(self) -> ChildProcess:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # -- lifecycle --------------------------------------------------------------------

    def start(self) -> ChildProcess:
        """Start the child (raises :class:`ChildError` when it cannot be executed)."""
        assert self.process is None, f"{self.name} was started already"
        if self.stdout_path is None:
            self._stdout = tempfile.TemporaryFile()
        else:
            self._stdout = open(self.stdout_path, "w+b")  # kept open: read back while it runs
        self._stderr = self._stdout if self.merge_stderr else tempfile.TemporaryFile()
        try:
            self.process = subprocess.Popen(
                self.command,
                stdin=subprocess.DEVNULL,
                stdout=self._stdout,
                stderr=self._stderr,
                start_new_session=self.new_session,
                env=self.env,
            )
        except OSError as exc:
            raise ChildError(f"cannot start {self.name} ({self.command[0]}): {exc}") from exc
        return self

    @property
    def pid(self) -> int:
        """The child's process id."""
        assert self.process is not None, f"{self.name} was not started"
        return self.process.pid

    @property
    def returncode(self) -> int | None:
        """Its exit code once it has ended (negative: the signal that ended it)."""
        return None if self.process is None else self.process.poll()

    def alive(self) -> bool:
        """Whether the child is still running."""
        return self.process is not None and self.process.poll() is None

    def wait(self, timeout_s: float) -> int | None:
        """Wait at most ``timeout_s`` for the child to end; its exit code, or None."""
        assert self.process is not None, f"{self.name} was not started"
        return wait_for_exit(self.process, timeout_s)

    def send_signal(self, signum: int) -> None:
        """Send ``signum`` to the child (nothing when it has ended)."""
        if self.alive():
            self.process.send_signal(signum)

    def stop(self, timeout_s: float | None = None, grace_s: float = 0.0) -> int | None:
        """End the child by its :class:`StopPolicy`; idempotent.

        Parameters
        ----------
        timeout_s
            How long it has after the polite signal (default: the policy's).
        grace_s
            First let a child that is ending by itself end, this long, unasked.

        Returns
        -------
        int or None
            The exit code; None when it was never started, or did not end even on SIGKILL.
        """
        if self.process is None:
            return None
        if grace_s > 0.0 and (code := self.wait(grace_s)) is not None:
            return code
        if self.alive():
            self.process.send_signal(self.policy.signal)
        code = self.wait(self.policy.timeout_s if timeout_s is None else timeout_s)
        if code is not None:
            return code
        return self.kill()

    def kill(self) -> int | None:
        """SIGKILL now (its process group with ``kill_group``); the exit code, or None."""
        if self.process is None:
            return None
        if self.alive():
            if self.policy.kill_group and self.new_session:
                try:
                    os.killpg(self.process.pid, signal.SIGKILL)
                except ProcessLookupError:  # ended between the poll and the kill
                    pass
            else:
                self.process.kill()
        return self.wait(5.0)

    # -- output -----------------------------------------------------------------------

    def read_line(self, timeout_s: float) -> str:
        """The first line of the child's standard output, once it is complete.

        Raises :class:`ChildError` (and stops the child) when the child ends first or
        ``timeout_s`` passes; the message carries the tail of its standard error.
        """
        assert self.process is not None, f"{self.name} was not started"
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            text = self.stdout()
            if "\n" in text:
                return text.split("\n", 1)[0]
            if self.process.poll() is not None:
                code = self.process.returncode
                self.stop()
                raise ChildError(
                    f"{self.name} exited (code {code}) before it was ready: "
                    f"{self.stderr_tail().strip()}"
                )
            # polling the file for the child's first line; its death wakes this at once
            wait_for_exit(self.process, min(READ_POLL_S, max(0.0, deadline - time.monotonic())))
        self.stop()
        raise ChildError(
            f"{self.name} did not get ready within {timeout_s} s: {self.stderr_tail().strip()}"
        )

    def stdout(self) -> str:
        """Everything the child wrote to standard output so far."""
        return read_written(self._stdout)

    def stderr(self) -> str:
        """Everything the child wrote to standard error so far."""
        return read_written(self._stderr)

    def stderr_tail(self, size: int = 2000) -> str:
        """The last ``size`` characters of :meth:`stderr`."""
        return self.stderr()[-size:]


def read_written(file: IO[bytes] | None) -> str:
    """What a child wrote so far to ``file``, read at offset 0 without moving the offset
    the child writes through (a seek would make it write over its own output)."""
    if file is None or file.closed:
        return ""
    file.flush()
    return os.pread(file.fileno(), os.fstat(file.fileno()).st_size, 0).decode(errors="replace")


def wait_for_exit(process: subprocess.Popen, timeout_s: float) -> int | None:
    """Wait at most ``timeout_s`` for ``process`` to end; its exit code, or None.

    On Linux (5.3 and later) the wait is a ``select`` on the child's pidfd, so it returns
    the moment the child ends. :meth:`subprocess.Popen.wait` with a timeout sleeps and
    polls instead, the sleeps doubling up to 50 ms: a child that ends after 70 ms is
    seen after 110. Where there is no pidfd, that is the wait.
    """
    code = process.poll()
    if code is not None or timeout_s <= 0.0:
        return code
    try:
        pidfd = os.pidfd_open(process.pid)
    except (AttributeError, OSError):  # not Linux, or a kernel before 5.3
        try:
            return process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None
    try:
        select.select([pidfd], [], [], timeout_s)  # readable once the child has ended
    finally:
        os.close(pidfd)
    return process.poll()
