"""The supervisor's one-off actions (arm, offboard, land, disarm, kill), off the control thread.

A vehicle command waits for its COMMAND_ACK: milliseconds on a good link, up to
``attempts x timeout`` (1.5 s by default) on a lossy one. The control loop must not
stand still meanwhile: it would stop computing setpoints and let its pose age past the
mocap failsafe. So the runtime hands every action to an :class:`ActionRunner` and
reads the results on a later tick (:meth:`ActionRunner.take_done`).

Order: actions run one at a time, in the order they were given (arm before offboard,
land before disarm), and an action already waiting or running is not queued again (the
supervisor's disarm retry on a slow land detector). A kill does not queue: it runs at
once on its own thread, and the actions still waiting are dropped, so nothing asked
before a kill can run after it. (The pymavlink link also puts a kill on the wire before
an earlier command's ack wait ends.)
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from groundstation.flight.supervisor import Action
from links.vehicle import CommandResult, VehicleLink

SETTLE_POLL_S = 0.001
"""How often :meth:`ActionRunner.settle` looks at the link again (s): an answer reaches
the action's thread through the link's own condition, not this one."""


@dataclass(frozen=True)
class ActionDone:
    """An action that ended, with the vehicle's answer."""

    action: Action
    result: CommandResult


class ActionRunner:
    """Carries out actions on a worker thread; see the module docstring.

    Parameters
    ----------
    link
        The vehicle link whose commands carry the actions out.
    """

    def __init__(self, link: VehicleLink) -> None:
        self._calls: dict[Action, Callable[[], CommandResult]] = {
            Action.ARM: link.arm,
            Action.START_OFFBOARD: link.start_offboard,
            Action.LAND_VEHICLE: link.land,
            Action.DISARM: link.disarm,
            Action.KILL: link.kill,
        }
        self._cond = threading.Condition()
        self._waiting: collections.deque[Action] = collections.deque()
        self._running: list[Action] = []
        self._done: list[ActionDone] = []
        self._closed = False
        self._threads: list[threading.Thread] = []
        self._start(self._work, "actions")

    def submit(self, action: Action) -> bool:
        """Queue ``action`` (a kill runs at once); False when it is already waiting or
        running, or the runner is closed."""
        if action is Action.NONE:
            raise ValueError("Action.NONE is nothing to carry out")
        with self._cond:
            if self._closed:
                return False
            if action is Action.KILL:
                self._waiting.clear()
                self._running.append(action)
            elif action in self._waiting or action in self._running:
                return False
            else:
                self._waiting.append(action)
                self._cond.notify_all()
                return True
        self._start(lambda: self._run(Action.KILL), "kill")
        return True

    def take_done(self) -> list[ActionDone]:
        """The actions that ended since the last call, in the order they ended."""
        with self._cond:
            done, self._done = self._done, []
        return done

    @property
    def pending(self) -> tuple[Action, ...]:
        """The actions running or waiting, running first."""
        with self._cond:
            return (*self._running, *self._waiting)

    def settle(self, awaiting_answer: Callable[[], bool], timeout_s: float) -> bool:
        """Lockstep: wait until the running action has ended or waits for an answer that
        has not come (``awaiting_answer``, the link's), so a tick takes an answer that is
        there in every run (:meth:`take_done`); False after ``timeout_s`` of wall clock.

        Only the running action matters: one waiting behind it has sent nothing yet.
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._running and not awaiting_answer():
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return False
                self._cond.wait(min(remaining, SETTLE_POLL_S))
        return True

    def close(self, timeout_s: float = 5.0) -> None:
        """Run what is waiting, then stop; waits at most ``timeout_s`` for the threads."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        for thread in self._threads:
            thread.join(timeout_s)

    # --- on the worker threads ------------------------------------------------------------

    def _start(self, target: Callable[[], None], name: str) -> None:
        thread = threading.Thread(target=target, name=name, daemon=True)
        self._threads = [t for t in self._threads if t.is_alive()] + [thread]
        thread.start()

    def _work(self) -> None:
        while True:
            with self._cond:
                while not self._waiting and not self._closed:
                    self._cond.wait()
                if not self._waiting:
                    return
                action = self._waiting.popleft()
                self._running.append(action)
            self._run(action)

    def _run(self, action: Action) -> None:
        try:
            result = self._calls[action]()
        except Exception as exc:  # a backend bug must not end the worker
            result = CommandResult(False, f"ERROR {type(exc).__name__}: {exc}", 0, action.value)
        with self._cond:
            self._running.remove(action)
            self._done.append(ActionDone(action, result))
            self._cond.notify_all()


__all__ = ["ActionDone", "ActionRunner"]
