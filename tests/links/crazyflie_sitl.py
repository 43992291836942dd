"""The bundled SITL as a Crazyflie (``--vehicle crazyflie``), a cflib link to it, and a
lockstep driver that answers every mocap frame the way the station's runtime does:
the pose as an external pose first, then exactly one setpoint (the SITL's CRTP lockstep
contract, ``sitl/crazyflie/__init__.py``). Commands run on a worker thread meanwhile,
as :mod:`groundstation.flight.actions` runs them, because a blocked loop freezes the simulation.
"""

from __future__ import annotations

import concurrent.futures
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from groundstation.child_process import read_written
from links.clock import SettableClock
from links.crazyflie.link import CrazyflieLink
from links.mocap.pose import Pose
from links.mocap.qualisys import QualisysSource
from links.vehicle import CommandResult, SetpointLimits, Telemetry, echo_time_boot_ms

WAIT_S = 10.0
LIMITS = SetpointLimits(
    thrust_max=15.0, roll_max_rad=math.radians(10), pitch_max_rad=math.radians(10)
)


class CrazyflieSitl:
    """``python -m sitl --vehicle crazyflie`` on free loopback ports; :meth:`stop` ends it."""

    def __init__(self, *options: str) -> None:
        self._out = tempfile.TemporaryFile()
        self._err = tempfile.TemporaryFile()
        args = [
            sys.executable,
            "-m",
            "sitl",
            "--exit-with-parent",
            "--vehicle",
            "crazyflie",
            "--crtp-port",
            "0",
            "--mocap-port",
            "0",
            *options,
        ]
        self.process = subprocess.Popen(
            args,
            stdin=subprocess.DEVNULL,
            stdout=self._out,
            stderr=self._err,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        line = self._ready_line()
        fields = dict(f.split("=", 1) for f in line.split()[2:] if "=" in f)
        self.uri = fields["crtp"]
        host, port = fields["mocap"].rsplit(":", 1)
        self.mocap_host, self.mocap_port = host, int(port)

    def _ready_line(self) -> str:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            text = read_written(self._out)
            if "\n" in text:
                line = text.split("\n", 1)[0]
                assert line.startswith("SITL READY"), line
                return line
            if self.process.poll() is not None:
                break
            time.sleep(0.02)  # polling the child's first line
        self.stop()
        raise AssertionError(f"no SITL READY line: {read_written(self._err)[-2000:]}")

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(5.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5.0)


Plan = Callable[[float], tuple[float, float, float, float]]
"""Simulation time (s) -> our (T m/s^2, roll, pitch, yaw rad)."""


@dataclass
class Flight:
    """A lockstep flight: the link, the mocap, the shared clock, what was seen."""

    link: CrazyflieLink
    mocap: QualisysSource
    clock: SettableClock
    frame: int = -1
    poses: list[Pose] = field(default_factory=list)
    telemetry: list[tuple[float, Telemetry]] = field(default_factory=list)
    _pool: concurrent.futures.ThreadPoolExecutor = field(
        default_factory=lambda: concurrent.futures.ThreadPoolExecutor(1)
    )

    def step(self, setpoint: tuple[float, float, float, float]) -> Pose:
        """Answer the next mocap frame: its pose to the vehicle, then ``setpoint``."""
        pose = self.mocap.wait_next(self.frame, WAIT_S)
        assert pose is not None, f"no mocap frame after {self.frame} within {WAIT_S} s"
        self.frame = pose.frame
        self.clock.set(max(self.clock.now(), pose.t_s))
        self.poses.append(pose)
        self.link.send_mocap(pose)
        assert self.link.send_setpoint(*setpoint, echo_time_boot_ms(pose.t_s)), (
            self.link.telemetry().last_refusal
        )
        self.telemetry.append((pose.t_s, self.link.telemetry()))
        return pose

    def fly(self, plan: Plan, duration_s: float) -> Pose:
        """Answer frames with ``plan(t)`` for ``duration_s`` of simulation time."""
        start = self.clock.now()
        pose = self.step(plan(start))
        while pose.t_s < start + duration_s:
            pose = self.step(plan(pose.t_s))
        return pose

    def command(
        self,
        call: Callable[[], CommandResult],
        setpoint: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    ) -> CommandResult:
        """Run ``call`` on the worker thread while answering frames with ``setpoint``."""
        future = self._pool.submit(call)
        deadline = time.monotonic() + WAIT_S
        while not future.done():
            assert time.monotonic() < deadline, "command did not end"
            self.step(setpoint)
        return future.result()

    def until(
        self,
        predicate: Callable[[Telemetry], bool],
        setpoint,
        timeout_s: float,
    ) -> Telemetry:
        """Answer frames with ``setpoint`` until ``predicate(telemetry)`` (sim time bound)."""
        start = self.clock.now()
        while self.clock.now() < start + timeout_s:
            self.step(setpoint)
            tel = self.link.telemetry()
            if predicate(tel):
                return tel
        raise AssertionError(f"not within {timeout_s} s of simulation: {self.link.telemetry()}")

    def close(self) -> None:
        self._pool.shutdown(wait=True)
