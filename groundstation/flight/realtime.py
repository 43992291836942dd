"""A real-time scheduling priority for the station's process (``gs run --rt-priority N``).

Why: on a loaded machine the control loop's thread, and the mocap and link receivers
that hand it poses and telemetry, wait for the CPU behind other processes; under
``SCHED_FIFO`` the kernel runs them as soon as they are ready, ahead of every ordinary
process. It is an operator's explicit choice, never a default, and never silently
skipped: when the operating system refuses, :class:`RealtimePriorityError` says why and
how to allow it.

Which threads: the one that calls :func:`set_realtime_priority` (``gs run``'s main
thread, which runs the loop) and, on Linux, every thread and child process it starts
afterwards, since they inherit the policy: the mocap and link receivers, the writer
threads of the logs, the control socket's server, and a SITL started with ``--sitl``
(it stands for another computer, unaffected by this one's load). All threads of the
interpreter get the same priority on purpose: they share the GIL, and a thread left at
ordinary priority holding it while other processes run would stall the loop behind
them (a priority inversion). The ``SCHED_RESET_ON_FORK`` flag is not used: it resets
new threads too, not only child processes.

The kernel keeps the share of CPU time real-time threads may take below
``/proc/sys/kernel/sched_rt_runtime_us`` (95 % by default), so a runaway loop cannot
lock the machine.
"""

from __future__ import annotations

import errno
import os
import resource
import sys


class RealtimePriorityError(RuntimeError):
    """The real-time priority cannot be had; the message says why and how to allow it."""


def priority_range() -> tuple[int, int]:
    """The ``SCHED_FIFO`` priorities this system accepts, lowest and highest (1 and 99
    on Linux).

    Raises
    ------
    RealtimePriorityError
        The platform has no ``SCHED_FIFO`` (not Linux or another POSIX system with it).
    """
    if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_FIFO"):
        raise RealtimePriorityError(
            f"a real-time priority needs SCHED_FIFO, which {sys.platform} does not offer "
            "to Python (os.sched_setscheduler)"
        )
    return os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)


def set_realtime_priority(priority: int) -> None:
    """Run the calling thread, and the threads and processes it starts afterwards, under
    ``SCHED_FIFO`` at ``priority`` (module docstring).

    Raises
    ------
    ValueError
        ``priority`` outside :func:`priority_range`.
    RealtimePriorityError
        The platform has no ``SCHED_FIFO``, or the operating system refused it: the
        message gives the reason and the ways to allow it.
    """
    low, high = priority_range()
    if isinstance(priority, bool) or not isinstance(priority, int) or not low <= priority <= high:
        raise ValueError(f"real-time priority {priority!r} is not an integer in {low}..{high}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        raise RealtimePriorityError(refusal_message(priority, exc)) from exc


def refusal_message(priority: int, exc: OSError) -> str:
    """Why ``SCHED_FIFO`` at ``priority`` was refused with ``exc``, and how to allow it."""
    soft, hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    head = (
        f"SCHED_FIFO priority {priority} refused by the operating system "
        f"({errno.errorcode.get(exc.errno or 0, exc.errno)}: {exc.strerror})"
    )
    if exc.errno != errno.EPERM:
        return f"{head}; the real-time priority is not set"
    return (
        f"{head}: the process needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at least "
        f"{priority} (it has soft {_limit(soft)}, hard {_limit(hard)}). To allow it: "
        f"raise the limit for your user (a line '<user> - rtprio {priority}' in "
        f"/etc/security/limits.conf, then log in again, or 'ulimit -r {priority}' "
        "in a shell whose hard limit allows it), or give the interpreter the capability "
        "('sudo setcap cap_sys_nice+ep <python>'), or in a container run it with "
        "--cap-add SYS_NICE; where the kernel's real-time group scheduling gives this "
        "process's cgroup no real-time time (cpu.rt_runtime_us = 0) even root is "
        "refused. Or fly without --rt-priority"
    )


def _limit(value: int) -> str:
    return "unlimited" if value == resource.RLIM_INFINITY else str(value)


__all__ = [
    "RealtimePriorityError",
    "priority_range",
    "refusal_message",
    "set_realtime_priority",
]
