"""The station SIGKILLed mid-flight, its SITL started independently (as a real vehicle).

The test starts ``python -m sitl`` (real time: ``gs run`` flies lockstep only with its
own ``--sitl``), points ``gs run --config FILE`` at it, and SIGKILLs the station while
it tracks. Then: the SITL's offboard-loss failsafe takes over (HOLD; its hold before it
lands is made long, ``--failsafe-hold``, so that the vehicle is still in the air when
the new station comes); the dead station's flight log reads back up to its last flush;
a restarted station (in-process, :func:`groundstation.flight.session.open_flight`) reconnects,
adopts the armed vehicle in the air, lands it on the operator's ``land``, and can arm
and disarm it again once it is down.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from controllers.limits import InputLimits
from groundstation.config import load_config
from groundstation.controller_factory import input_limits
from groundstation.estimation.estimator import StateEstimator
from groundstation.flight.segments import SegmentFactory
from groundstation.flight.session import open_flight
from groundstation.flight.sitl_process import SitlProcess
from groundstation.flight.snapshot import Outcome, Snapshot
from groundstation.flight.supervisor import Command, Event, Phase
from groundstation.logs.reader import read_flight_log
from links.mavlink_link import MavlinkLink
from links.vehicle import SetpointLimits
from tests.reliability.flights import assert_setpoints_safe, waypoints_8s, write
from tests.support.processes import start_station, wait_for_phase

WALL_LIMIT_S = 40.0
FAILSAFE_HOLD_S = 60.0
"""The SITL's hold after the offboard loss before it lands itself: longer than the test."""


@dataclass
class TakeOver:
    """The restarted station's script: land the adopted vehicle, then arm and disarm."""

    killed_at: float
    deadline: float
    timeline: list[tuple[float, str, bool, str]] = field(default_factory=list)
    replies: list[tuple[str, bool, str]] = field(default_factory=list)
    adopted: list[Event] = field(default_factory=list)
    _asked: set[Command] = field(default_factory=set)

    def __call__(self, snap: Snapshot) -> Command | Outcome | None:
        tel = snap.telemetry
        state = (tel.mode, tel.armed, tel.landed_state)
        if not self.timeline or self.timeline[-1][1:] != state:
            self.timeline.append((time.monotonic() - self.killed_at, *state))
        if snap.script_reply is not None and (
            not self.replies or self.replies[-1][0] != snap.script_reply[0].value
        ):
            command, ok, reason = snap.script_reply
            self.replies.append((command.value, ok, reason))
        self.adopted += [e for e in snap.events if "adopted" in e.reason and e not in self.adopted]
        if time.monotonic() > self.deadline:
            return Outcome(False, "test: no end in time")
        if snap.phase is Phase.DISCONNECTED:
            return None
        if tel.armed and tel.landed_state == "IN_AIR":
            return self._once(Command.LAND)
        down = not tel.armed and tel.landed_state == "ON_GROUND"
        if down and Command.ARM not in self._asked and snap.pose_age_s is not None:
            return self._once(Command.ARM)
        if snap.phase is Phase.ARMED and tel.armed:
            return self._once(Command.DISARM)
        if Command.DISARM in self._asked and down and snap.phase is Phase.IDLE:
            return Outcome(True, "armed and disarmed by the restarted station")
        return None

    def _once(self, command: Command) -> Command | None:
        if command in self._asked:
            return None
        self._asked.add(command)
        return command


def test_a_sigkilled_station_leaves_a_vehicle_that_lands_and_a_new_station_controls(
    tmp_path: Path,
) -> None:
    with SitlProcess(["--seed", "0", "--failsafe-hold", str(FAILSAFE_HOLD_S)]) as sitl:
        ep = sitl.endpoints
        assert ep is not None
        config_file = write(
            tmp_path / "station.toml",
            (
                f'[link]\nurl = "{ep.mavlink_url}"\n'
                f'[mocap]\nhost = "{ep.mocap_host}"\nport = {ep.mocap_port}\nlatency_s = 0.004\n'
                "[flight]\nhover_s = 0.5\n"
            ),
        )
        logs = tmp_path / "logs"
        args = ["run", "--config", config_file, "--ref", waypoints_8s(tmp_path), "--quiet"]
        station = start_station([*args, "--control-socket", "off", "--log-dir", logs])
        try:
            flight = wait_for_phase(logs, station, "tracking", 60.0)
            time.sleep(1.0)  # a second of tracking
        finally:
            station.kill()  # SIGKILL: no cleanup code of the station runs
        killed_at = time.monotonic()
        assert sitl.alive(), "the SITL must outlive a station it is not the child of"

        dead = read_flight_log(flight)
        assert dead.n_ticks > 0 and "tracking" in set(dead["phase"])
        assert any("not closed" in w for w in dead.warnings)
        assert_setpoints_safe(dead)

        config = load_config(config_file).replace("log", dir=str(tmp_path / "logs2"))
        factory = SegmentFactory(config, input_limits(config), None)
        # The operator restarts the station once the vehicle's failsafe has begun (a
        # station back within COM_OF_LOSS_T would find it still in OFFBOARD and hover
        # it: tests/reliability/test_adopt_offboard.py).
        wait_for_failsafe(ep.mavlink_url, factory.limits)
        script = TakeOver(killed_at, killed_at + WALL_LIMIT_S)
        with open_flight(config, factory, StateEstimator()) as second:
            outcome = second.runtime.run(script)
            second.finish(outcome)
        assert sitl.alive()

    modes = [m for _, m, _, _ in script.timeline]
    assert outcome.completed, (outcome.reason, script.timeline, script.replies)
    first_failsafe = next(i for i, m in enumerate(modes) if m != "OFFBOARD")
    assert "OFFBOARD" not in modes[first_failsafe:] and modes[first_failsafe] in ("HOLD", "LAND")
    failsafe_s = script.timeline[first_failsafe][0]
    landed = next(t for t, _, armed, ls in script.timeline if not armed and ls == "ON_GROUND")
    replies = {c: (ok, why) for c, ok, why in script.replies}
    assert replies["land"] == (True, "landing: the vehicle lands itself"), replies
    assert replies["arm"][0] and replies["disarm"][0], replies
    [adoption] = script.adopted
    assert adoption.phase_to is Phase.HOVER and "(mode HOLD) in the air" in adoption.reason
    # the failsafe holds for FAILSAFE_HOLD_S: the LAND is the new station's doing
    assert list(dict.fromkeys(modes[first_failsafe:]))[:2] == ["HOLD", "LAND"], script.timeline
    assert landed < FAILSAFE_HOLD_S
    print(
        f"\nstation SIGKILLed while tracking: {dead.n_ticks} ticks read back; the vehicle "
        f"in its failsafe ({modes[first_failsafe]}) {failsafe_s:.1f} s after the kill; the "
        f"restarted station: {adoption.reason!r}, then modes "
        f"{' -> '.join(dict.fromkeys(modes))}; down and disarmed {landed:.1f} s after the "
        f"kill; replies {replies}"
    )


def wait_for_failsafe(url: str, limits: InputLimits) -> None:
    """Return once the vehicle reports a mode other than OFFBOARD (bounded)."""
    box = SetpointLimits(limits.thrust_max, limits.roll_max_rad, limits.pitch_max_rad)
    with MavlinkLink(url, limits=box) as link:
        assert link.connect(10.0), f"no vehicle on {url}"
        deadline = time.monotonic() + 10.0
        while link.telemetry().mode == "OFFBOARD":
            assert time.monotonic() < deadline, "the vehicle's offboard-loss failsafe never began"
            time.sleep(0.05)  # polling another process's state
