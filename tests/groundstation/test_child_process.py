"""The one child-process wrapper: a bounded READY read, polite stop then SIGKILL, output
kept in files, and errors that carry what the child wrote to standard error."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.child_process import ChildError, ChildProcess, StopPolicy, wait_for_exit
from groundstation.flight.sitl_process import SitlProcess
from tests.support.waits import WAIT_S, wait_until


def python(code: str) -> list[str]:
    return [sys.executable, "-c", code]


READY_THEN_WAIT = "import time; print('READY x=1', flush=True); time.sleep(60)"
IGNORES_SIGTERM = (
    "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
    "print('READY', flush=True); time.sleep(60)"
)


def test_reads_the_ready_line_and_stops_politely() -> None:
    with ChildProcess(python(READY_THEN_WAIT), name="the sleeper") as child:
        assert child.read_line(WAIT_S) == "READY x=1"
        assert child.alive()
    assert child.returncode == -signal.SIGTERM  # ended by the polite signal
    assert child.stop() == -signal.SIGTERM  # idempotent


def test_a_child_that_ignores_sigterm_is_killed_after_the_timeout() -> None:
    child = ChildProcess(
        python(IGNORES_SIGTERM), name="the stubborn", policy=StopPolicy(timeout_s=0.5)
    ).start()
    child.read_line(WAIT_S)
    assert child.stop() == -signal.SIGKILL


def test_a_child_that_dies_before_ready_says_why() -> None:
    child = ChildProcess(
        python("import sys; sys.stderr.write('no such option --frobnicate'); sys.exit(2)"),
        name="the broken",
    ).start()
    with pytest.raises(ChildError, match=r"the broken exited \(code 2\).*--frobnicate"):
        child.read_line(WAIT_S)


def test_a_child_that_never_gets_ready_is_stopped() -> None:
    child = ChildProcess(python("import time; time.sleep(60)"), name="the mute").start()
    with pytest.raises(ChildError, match=r"the mute did not get ready within 0.3 s"):
        child.read_line(0.3)
    assert not child.alive()


def test_kill_group_reaches_what_the_child_started(tmp_path: Path) -> None:
    pid_file = tmp_path / "grandchild.pid"
    code = (
        "import subprocess, sys, time; "
        "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
        f"open({str(pid_file)!r}, 'w').write(str(p.pid)); "
        "print('READY', flush=True); time.sleep(60)"
    )
    child = ChildProcess(
        python(code), name="the parent", policy=StopPolicy(kill_group=True)
    ).start()
    child.read_line(WAIT_S)
    grandchild = int(pid_file.read_text())
    assert child.kill() == -signal.SIGKILL

    def gone() -> bool:
        try:
            os.kill(grandchild, 0)
        except ProcessLookupError:
            return True
        try:  # killed, not yet reaped by its new parent: a zombie is gone too
            return Path(f"/proc/{grandchild}/stat").read_text().split()[2] == "Z"
        except FileNotFoundError:
            return True

    wait_until(gone, WAIT_S, "the grandchild gone")


def test_output_to_a_file_with_stderr_merged(tmp_path: Path) -> None:
    log = tmp_path / "child.log"
    code = "import sys; print('out', flush=True); sys.stderr.write('err\\n')"
    child = ChildProcess(python(code), name="the talker", stdout_path=log, merge_stderr=True)
    child.start()
    assert child.wait(WAIT_S) == 0
    assert log.read_text().split() == ["out", "err"] == child.stdout().split()


@pytest.mark.parametrize("pidfd", [True, False], ids=["pidfd", "popen-wait"])
def test_wait_for_exit_gives_the_code_once_ended_and_none_while_running(pidfd, monkeypatch):
    if not pidfd:  # a platform without pidfds: Popen's own wait

        def no_pidfd(pid: int) -> int:
            raise OSError("no pidfd here")

        monkeypatch.setattr(os, "pidfd_open", no_pidfd, raising=False)
    elif not hasattr(os, "pidfd_open"):
        pytest.skip("os.pidfd_open needs Linux 5.3 and Python 3.9")
    sleeper = subprocess.Popen(python("import time; time.sleep(60)"))
    try:
        assert wait_for_exit(sleeper, 0.05) is None
        assert sleeper.poll() is None  # still running: the wait did not end it
    finally:
        sleeper.kill()
        sleeper.wait()
    quitter = subprocess.Popen(python("import sys; sys.exit(3)"))
    assert wait_for_exit(quitter, WAIT_S) == 3
    assert wait_for_exit(quitter, 0.0) == 3  # ended: the code again, without a wait


def test_a_launched_sitl_is_the_one_whose_ready_line_start_reads() -> None:
    """``launch`` starts the child, ``start`` then only waits for its READY line (the
    station imports its link meanwhile): one child, its endpoints, a clean stop."""
    sitl = SitlProcess(["--profile", "ideal", "--lockstep"])
    try:
        sitl.launch()
        pid = sitl.process.pid
        endpoints = sitl.start()
        assert sitl.process.pid == pid  # no second child
        assert endpoints.mavlink_url.startswith("udpout:127.0.0.1:")
        assert endpoints.fields["clock"] == "lockstep"
    finally:
        code = sitl.stop()
    assert code == 0  # SIGTERM ends it cleanly
