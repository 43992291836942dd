"""The real-time priority option: taken when allowed, refused with the reason and the fix,
bad values named; ``gs run --rt-priority`` stops before flying when it cannot be had."""

from __future__ import annotations

import errno
import os
import threading

import pytest

from groundstation.cli.main import main
from groundstation.flight import realtime
from groundstation.flight.realtime import (
    RealtimePriorityError,
    priority_range,
    set_realtime_priority,
)

linux_fifo = pytest.mark.skipif(
    not hasattr(os, "SCHED_FIFO"), reason="no SCHED_FIFO on this platform"
)


def _refuse(code: int):
    def sched_setscheduler(pid: int, policy: int, param: object) -> None:
        raise OSError(code, os.strerror(code))

    return sched_setscheduler


@linux_fifo
def test_a_refusal_says_why_and_how_to_allow_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(realtime.os, "sched_setscheduler", _refuse(errno.EPERM))
    with pytest.raises(RealtimePriorityError) as caught:
        set_realtime_priority(20)
    message = str(caught.value)
    assert "SCHED_FIFO priority 20 refused by the operating system (EPERM" in message
    assert "CAP_SYS_NICE" in message and "RLIMIT_RTPRIO of at least 20" in message
    assert "rtprio 20" in message and "ulimit -r 20" in message and "SYS_NICE" in message
    assert "it has soft " in message  # the limits it has now


@linux_fifo
def test_another_refusal_names_its_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(realtime.os, "sched_setscheduler", _refuse(errno.EINVAL))
    with pytest.raises(RealtimePriorityError, match=r"priority 3 refused .*EINVAL"):
        set_realtime_priority(3)


@linux_fifo
@pytest.mark.parametrize("bad", [0, 100, -1, 2.5, True])
def test_a_priority_outside_the_range_is_named(bad: object) -> None:
    with pytest.raises(
        ValueError, match=rf"real-time priority {bad!r} is not an integer in 1\.\.99"
    ):
        set_realtime_priority(bad)  # type: ignore[arg-type]


def test_no_sched_fifo_is_an_error_not_a_silent_skip(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(realtime.os, "sched_setscheduler", raising=False)
    with pytest.raises(RealtimePriorityError, match="needs SCHED_FIFO"):
        priority_range()


@linux_fifo
def test_when_allowed_the_thread_and_the_threads_it_starts_run_under_fifo() -> None:
    """In a thread of its own, which ends: the test process's policy is untouched."""
    seen: dict[str, object] = {}

    def child() -> None:
        seen["child"] = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)

    def take() -> None:
        try:
            set_realtime_priority(2)
        except RealtimePriorityError as exc:
            seen["refused"] = str(exc)
            return
        seen["self"] = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        started = threading.Thread(target=child)
        started.start()
        started.join()

    before = os.sched_getscheduler(0)
    thread = threading.Thread(target=take)
    thread.start()
    thread.join()
    assert os.sched_getscheduler(0) == before
    if "refused" in seen:
        pytest.skip(f"this machine refuses SCHED_FIFO: {seen['refused']}")
    assert seen["self"] == (os.SCHED_FIFO, 2)
    assert seen["child"] == (os.SCHED_FIFO, 2)


@linux_fifo
def test_gs_run_stops_before_flying_when_refused(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(realtime.os, "sched_setscheduler", _refuse(errno.EPERM))
    assert main(["run", "--sitl", "--rt-priority", "10"]) == 1
    err = capsys.readouterr().err
    assert "gs run: error: --rt-priority: SCHED_FIFO priority 10 refused" in err
    assert "flight log" not in err  # nothing was opened


@linux_fifo
def test_gs_run_names_a_bad_priority(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--sitl", "--rt-priority", "0"]) == 2
    assert (
        "--rt-priority: real-time priority 0 is not an integer in 1..99" in capsys.readouterr().err
    )
