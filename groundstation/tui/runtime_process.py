"""The runtime child of ``gs tui --sitl``: ``gs run --sitl --manual`` in a process of its own."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

STOP_TIMEOUT_S = 30.0
"""How long :meth:`RuntimeProcess.stop` waits for the run to land and end."""


class RuntimeProcess:
    """``gs run --sitl --manual --control-socket PATH`` started as a child process.

    The child runs in a session of its own, so a Ctrl-C in the UI's terminal (or the
    UI crashing) does not reach it; its output goes to ``runtime.log`` beside the socket.

    Parameters
    ----------
    options
        Extra ``gs run`` options (``--lockstep``, ``--config FILE``, ``--ref REF``, ...).
    """

    def __init__(self, options: list[str]) -> None:
        self.directory = Path(tempfile.mkdtemp(prefix="gs-tui-", dir="/tmp"))  # mode 0700
        self.socket_path = self.directory / "control.sock"
        self.log_path = self.directory / "runtime.log"
        command = [
            sys.executable,
            "-m",
            "groundstation",
            "run",
            "--sitl",
            "--manual",
            "--quiet",
            "--control-socket",
            str(self.socket_path),
            *options,
        ]
        with open(self.log_path, "w") as log:
            self.process = subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )

    def alive(self) -> bool:
        """Whether the runtime still runs."""
        return self.process.poll() is None

    def stop(self, timeout_s: float = STOP_TIMEOUT_S, grace_s: float = 0.0) -> int | None:
        """Ask the run to end (SIGTERM: it lands first) and wait; kill it if it hangs.

        ``grace_s`` first lets a run that is ending by itself (landed and disarmed) end.

        Returns
        -------
        int or None
            The exit code (``None`` if it had to be killed and did not exit).
        """
        if grace_s > 0.0:
            try:
                return self.process.wait(grace_s)
            except subprocess.TimeoutExpired:
                pass
        if self.alive():
            self.process.send_signal(signal.SIGTERM)
        try:
            return self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            try:
                return self.process.wait(5.0)
            except subprocess.TimeoutExpired:
                return None

    def output(self) -> str:
        """What the runtime printed so far."""
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""
