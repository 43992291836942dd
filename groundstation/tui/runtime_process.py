"""The runtime child of ``gs tui --sitl``: ``gs run --sitl --manual`` in a process of its own.

Kill semantics (:mod:`groundstation.child_process`): a session of its own, so a Ctrl-C
in the UI's terminal (or the UI crashing) does not reach it and it outlives the UI on
purpose; :meth:`RuntimeProcess.stop` sends SIGTERM (the run lands first), waits up to
:data:`STOP_TIMEOUT_S`, then SIGKILLs its process group.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from groundstation.child_process import ChildProcess, StopPolicy

STOP_TIMEOUT_S = 30.0
"""How long :meth:`RuntimeProcess.stop` waits for the run to land and end."""

RUNTIME_STOP = StopPolicy(timeout_s=STOP_TIMEOUT_S, kill_group=True)


class RuntimeProcess:
    """``gs run --sitl --manual --control-socket PATH`` started as a child process.

    Its output (standard output and error) goes to ``runtime.log`` beside the socket.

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
        self.child = ChildProcess(
            command,
            name="the runtime",
            policy=RUNTIME_STOP,
            stdout_path=self.log_path,
            merge_stderr=True,
        ).start()
        self.process = self.child.process

    def alive(self) -> bool:
        """Whether the runtime still runs."""
        return self.child.alive()

    def stop(self, timeout_s: float = STOP_TIMEOUT_S, grace_s: float = 0.0) -> int | None:
        """Ask the run to end (SIGTERM: it lands first) and wait; kill it if it hangs.

        ``grace_s`` first lets a run that is ending by itself (landed and disarmed) end.

        Returns
        -------
        int or None
            The exit code (``None`` if it had to be killed and did not exit).
        """
        return self.child.stop(timeout_s=timeout_s, grace_s=grace_s)

    def output(self) -> str:
        """What the runtime printed so far."""
        return self.child.stdout()
