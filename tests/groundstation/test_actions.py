"""The action runner: commands off the control thread, in order, a kill ahead of all."""

from __future__ import annotations

import threading

import pytest

from groundstation.flight.actions import ActionRunner
from groundstation.flight.supervisor import Action
from links.vehicle import CommandResult

BOUND_S = 5.0
"""Wall-clock bound on any wait of these tests (they end in milliseconds)."""


class GatedLink:
    """A link whose commands wait until the test opens their gate."""

    def __init__(self) -> None:
        self.gates = {
            name: threading.Event() for name in ("arm", "start_offboard", "land", "disarm", "kill")
        }
        self.started: list[str] = []
        self.cond = threading.Condition()
        self.fail: set[str] = set()

    def _command(self, name: str) -> CommandResult:
        with self.cond:
            self.started.append(name)
            self.cond.notify_all()
        assert self.gates[name].wait(BOUND_S), f"{name}: gate never opened"
        if name in self.fail:
            raise RuntimeError(f"{name} broke")
        return CommandResult(True, "ACCEPTED", 1, name)

    def wait_started(self, name: str) -> None:
        with self.cond:
            assert self.cond.wait_for(lambda: name in self.started, BOUND_S), self.started

    def arm(self) -> CommandResult:
        return self._command("arm")

    def start_offboard(self) -> CommandResult:
        return self._command("start_offboard")

    def land(self) -> CommandResult:
        return self._command("land")

    def disarm(self) -> CommandResult:
        return self._command("disarm")

    def kill(self) -> CommandResult:
        return self._command("kill")


def done_within(runner: ActionRunner, n: int) -> list:
    """The next ``n`` ended actions (bounded wait on the runner's condition)."""
    done: list = []
    with runner._cond:
        runner._cond.wait_for(lambda: len(runner._done) >= n, BOUND_S)
    done += runner.take_done()
    assert len(done) >= n, done
    return done


@pytest.fixture
def link_and_runner():
    link = GatedLink()
    runner = ActionRunner(link)
    yield link, runner
    for gate in link.gates.values():
        gate.set()
    runner.close()


def test_submit_returns_while_the_command_waits_for_its_ack(link_and_runner):
    link, runner = link_and_runner
    assert runner.submit(Action.ARM)
    link.wait_started("arm")
    assert runner.pending == (Action.ARM,) and runner.take_done() == []
    link.gates["arm"].set()
    [done] = done_within(runner, 1)
    assert done.action is Action.ARM and done.result.accepted
    assert runner.pending == ()


def test_actions_run_in_order_and_are_not_queued_twice(link_and_runner):
    link, runner = link_and_runner
    assert runner.submit(Action.LAND_VEHICLE)
    link.wait_started("land")
    assert runner.submit(Action.DISARM)
    assert not runner.submit(Action.DISARM)  # the disarm retry while one waits
    assert not runner.submit(Action.LAND_VEHICLE)  # running
    assert runner.pending == (Action.LAND_VEHICLE, Action.DISARM)
    link.gates["disarm"].set()  # opened first, but it must not overtake the land
    link.gates["land"].set()
    assert [d.action for d in done_within(runner, 2)] == [Action.LAND_VEHICLE, Action.DISARM]
    assert link.started == ["land", "disarm"]


def test_a_kill_does_not_wait_and_drops_what_was_waiting(link_and_runner):
    link, runner = link_and_runner
    runner.submit(Action.ARM)
    link.wait_started("arm")
    runner.submit(Action.START_OFFBOARD)  # waiting behind the arm
    assert runner.submit(Action.KILL)
    link.wait_started("kill")  # while the arm still waits for its ack
    link.gates["kill"].set()
    [done] = done_within(runner, 1)
    assert done.action is Action.KILL
    link.gates["arm"].set()
    link.gates["start_offboard"].set()
    assert [d.action for d in done_within(runner, 1)] == [Action.ARM]
    runner.close()
    assert "start_offboard" not in link.started, "an action asked before the kill ran after it"


def test_a_backend_that_raises_is_a_refused_action_and_the_runner_goes_on(link_and_runner):
    link, runner = link_and_runner
    link.fail.add("arm")
    link.gates["arm"].set()
    link.gates["disarm"].set()
    runner.submit(Action.ARM)
    runner.submit(Action.DISARM)
    failed, ok = done_within(runner, 2)
    assert not failed.result.accepted and failed.result.result == "ERROR RuntimeError: arm broke"
    assert ok.action is Action.DISARM and ok.result.accepted


def test_close_runs_what_is_waiting_then_refuses_more(link_and_runner):
    link, runner = link_and_runner
    for gate in link.gates.values():
        gate.set()
    runner.submit(Action.LAND_VEHICLE)
    runner.submit(Action.DISARM)
    runner.close()
    assert link.started == ["land", "disarm"]
    assert not runner.submit(Action.ARM)
    with pytest.raises(ValueError, match="NONE"):
        runner.submit(Action.NONE)


def test_settle_returns_once_the_running_action_took_its_answer():
    """Lockstep: a tick after the answer arrived sees the action ended, whatever the
    threads' timing; while the answer has not come, settle does not wait for it."""
    link = GatedLink()
    runner = ActionRunner(link)
    answered = threading.Event()
    runner.submit(Action.ARM)
    link.wait_started("arm")
    # the command is out and its answer has not come: nothing to wait for
    assert runner.settle(lambda: not answered.is_set(), BOUND_S)
    assert runner.take_done() == []
    # the answer has come (the link no longer awaits it): settle waits for the action to end
    answered.set()
    threading.Timer(0.05, link.gates["arm"].set).start()
    assert runner.settle(lambda: not answered.is_set(), BOUND_S)
    assert [d.action for d in runner.take_done()] == [Action.ARM]
    runner.close()


def test_settle_gives_up_after_its_timeout_and_says_so():
    link = GatedLink()
    runner = ActionRunner(link)
    runner.submit(Action.ARM)
    link.wait_started("arm")
    assert not runner.settle(lambda: False, 0.05)
    link.gates["arm"].set()
    runner.close()
