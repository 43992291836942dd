"""The SITL as a child process on free loopback ports, and a lockstep flight driver.

Every wait is bounded and on a condition; nothing paces by sleeping.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from links.clock import SettableClock
from links.mavlink_link import MavlinkLink
from links.mocap.pose import Pose
from links.mocap.qualisys import QualisysSource
from links.vehicle import SetpointLimits, echo_time_boot_ms

ROOT = Path(__file__).resolve().parents[2]
WAIT_S = 10.0
G = 9.81
LIMITS = SetpointLimits(thrust_max=2 * G, roll_max_rad=math.radians(10),
                        pitch_max_rad=math.radians(10))


@dataclass
class SitlProcess:
    """A running ``python -m sitl``: its READY fields and the process."""

    proc: subprocess.Popen
    fields: dict[str, str]

    @property
    def mavlink(self) -> str:
        """The first MAVLink URI it bound (``udp:HOST:PORT`` or ``udpout:...``)."""
        return self.fields["mavlink"].split(",")[0]

    @property
    def vehicle_port(self) -> int:
        return int(self.mavlink.rsplit(":", 1)[1])

    @property
    def mocap_port(self) -> int:
        return int(self.fields["mocap"].rsplit(":", 1)[1])

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=WAIT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()


def start_sitl(*args: str) -> SitlProcess:
    """Start the SITL with ``args`` and wait for its READY line."""
    proc = subprocess.Popen([sys.executable, "-m", "sitl", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    line = proc.stdout.readline()
    if not line.startswith("SITL READY "):
        proc.kill()
        err = proc.stderr.read()
        proc.wait()
        raise AssertionError(f"SITL did not start: {line!r} {err!r}")
    fields = dict(f.split("=", 1) for f in line.split()[2:])
    return SitlProcess(proc, fields)


Plan = Callable[[float], tuple[float, float, float, float]]
"""Simulation time (s) -> our (T m/s^2, roll, pitch, yaw rad)."""


@dataclass
class LockstepRun:
    """What a lockstep flight saw: every pose answered, telemetry after each."""

    poses: list[Pose]
    positions_by_ms: dict[int, tuple[float, float, float]]


def fly_lockstep(link: MavlinkLink, mocap: QualisysSource, clock: SettableClock, plan: Plan,
                 duration_s: float) -> LockstepRun:
    """Answer every mocap frame with ``plan(t)`` until ``duration_s`` of simulation time.

    The station's lockstep loop in miniature: wait for the next frame, set the clock
    from its timestamp, send the setpoint echoing the frame time.
    """
    poses: list[Pose] = []
    positions: dict[int, tuple[float, float, float]] = {}
    frame = -1
    while True:
        pose = mocap.wait_next(frame, WAIT_S)
        assert pose is not None, f"no mocap frame after {frame} within {WAIT_S} s"
        frame = pose.frame
        clock.set(pose.t_s)
        poses.append(pose)
        tel = link.telemetry()
        if tel.position_m is not None:
            positions[tel.position_time_ms] = tel.position_m
        assert link.send_setpoint(*plan(pose.t_s), echo_time_boot_ms(pose.t_s)), \
            link.telemetry().last_refusal
        if pose.t_s >= duration_s:
            return LockstepRun(poses, positions)
