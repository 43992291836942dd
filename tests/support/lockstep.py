"""The input box the link tests fly in, and a lockstep flight driver.

Every wait is bounded and on a condition; nothing paces by sleeping.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from controllers.flatness import GRAVITY
from links.clock import SettableClock
from links.mavlink_link import MavlinkLink
from links.mocap.pose import Pose
from links.mocap.qualisys import QualisysSource
from links.vehicle import SetpointLimits, echo_time_boot_ms
from tests.support.waits import WAIT_S

LIMITS = SetpointLimits(
    thrust_max=2 * GRAVITY, roll_max_rad=math.radians(10), pitch_max_rad=math.radians(10)
)
"""``U`` of the link tests: ``T_max = 2 g`` (the vehicle's, so hover is thrust 0.5), 10 deg."""


Plan = Callable[[float], tuple[float, float, float, float]]
"""Simulation time (s) -> our (T m/s^2, roll, pitch, yaw rad)."""


@dataclass
class LockstepRun:
    """What a lockstep flight saw: every pose it answered."""

    poses: list[Pose]


def fly_lockstep(
    link: MavlinkLink, mocap: QualisysSource, clock: SettableClock, plan: Plan, duration_s: float
) -> LockstepRun:
    """Answer every mocap frame with ``plan(t)`` until ``duration_s`` of simulation time.

    The station's lockstep loop in miniature: wait for the next frame, set the clock
    from its timestamp, send the setpoint echoing the frame time.
    """
    poses: list[Pose] = []
    frame = -1
    while True:
        pose = mocap.wait_next(frame, WAIT_S)
        assert pose is not None, f"no mocap frame after {frame} within {WAIT_S} s"
        frame = pose.frame
        clock.set(pose.t_s)
        poses.append(pose)
        assert link.send_setpoint(*plan(pose.t_s), echo_time_boot_ms(pose.t_s)), (
            link.telemetry().last_refusal
        )
        if pose.t_s >= duration_s:
            return LockstepRun(poses)
