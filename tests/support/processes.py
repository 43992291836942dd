"""The suite's child processes, through the station's own wrapper.

Every child here is a :class:`groundstation.child_process.ChildProcess` (output in
files, a bounded READY read whose error carries stderr, SIGTERM then SIGKILL), so the
tests stop their children the way the station stops its own. A station under test is
stopped by :data:`STATION_STOP`: SIGTERM (it lands first), 20 s, then SIGKILL of its
process group; its SITL follows it (``--exit-with-parent``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from groundstation.child_process import ChildProcess, StopPolicy
from groundstation.flight.sitl_process import SitlProcess

STATION_STOP = StopPolicy(timeout_s=20.0, kill_group=True)


def start_sitl(*args: str) -> SitlProcess:
    """Start ``python -m sitl`` with ``args`` (the station's own launcher), ready."""
    sitl = SitlProcess(args)
    sitl.start()
    return sitl


def gs_command(*args: str | Path) -> list[str]:
    """``python -m groundstation ARGS`` with this interpreter."""
    return [sys.executable, "-m", "groundstation", *(str(a) for a in args)]


def start_station(
    args: Sequence[str | Path],
    *,
    name: str = "gs run",
    env: Mapping[str, str] | None = None,
    stdout_path: str | Path | None = None,
) -> ChildProcess:
    """Start ``python -m groundstation ARGS`` (``args`` start with the subcommand)."""
    return ChildProcess(
        gs_command(*args), name=name, policy=STATION_STOP, env=env, stdout_path=stdout_path
    ).start()


def finish(child: ChildProcess, timeout_s: float) -> tuple[int | None, bool]:
    """Wait at most ``timeout_s`` for ``child`` to end by itself, else stop it.

    Returns
    -------
    (int or None, bool)
        The exit code, and whether the child had to be stopped.
    """
    code = child.wait(timeout_s)
    if code is not None:
        return code, False
    return child.stop(), True


def wait_for_phase(log_dir: Path, station: ChildProcess, phase: str, timeout_s: float) -> Path:
    """The flight directory ``station`` writes under ``log_dir``, once its events say it
    entered ``phase`` (a supervisor phase: ``"tracking"``); fails, with what the station
    printed, when it ends first or ``timeout_s`` passes."""
    marker = f'"phase_to": "{phase}"'

    def entered() -> Path | None:
        for events in (f / "events.jsonl" for f in log_dir.glob("flight-*")):
            if events.exists() and marker in events.read_text():
                return events.parent
        return None

    deadline = time.monotonic() + timeout_s
    while (flight := entered()) is None:
        if not station.alive() or time.monotonic() > deadline:
            why = f"ended (code {station.returncode})" if not station.alive() else "timed out"
            raise AssertionError(
                f"{station.name} never reached {phase} ({why}): {station.stderr_tail(3000)}"
            )
        time.sleep(0.05)  # polling a file another process writes
    return flight
