"""What the control loop hands out: a command's ticket, the state after a tick, the end.

The values that cross from :class:`groundstation.flight.runtime.Runtime` (its own thread) to
its clients: the control socket, ``gs run``'s flight scripts, the TUI through the socket.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np

from controllers.interface import ControlResult
from groundstation.estimation.estimator import Estimate
from groundstation.flight.supervisor import Command, Event, Phase
from links.vehicle import Telemetry


@dataclass
class CommandTicket:
    """An operator command in flight: ``wait()`` returns ``(accepted, reason)``."""

    command: Command
    _done: threading.Event = field(default_factory=threading.Event)
    reply: tuple[bool, str] | None = None

    def resolve(self, reply: tuple[bool, str]) -> None:
        self.reply = reply
        self._done.set()

    def wait(self, timeout_s: float | None = None) -> tuple[bool, str] | None:
        """The supervisor's answer, or ``None`` if none came within ``timeout_s``."""
        self._done.wait(timeout_s)
        return self.reply


@dataclass(frozen=True)
class Snapshot:
    """The runtime's state after a tick, for the status line, the UI and scripts."""

    t_s: float
    phase: Phase
    telemetry: Telemetry
    estimate: Estimate | None
    reference_position: tuple[float, float, float] | None
    segment: str | None
    segment_time_s: float
    segment_finished: bool
    last_result: ControlResult | None
    solve_time_median_s: float
    solve_time_p99_s: float
    step_time_p99_s: float
    tick_late_p99_s: float
    deadline_misses: int
    fallbacks: int
    setpoints_refused: int
    pose_age_s: float | None
    poses_rejected: int
    vehicle_in_control: bool
    events: tuple[Event, ...]
    ticks: int
    last_reply: tuple[Command, bool, str] | None = None
    script_reply: tuple[Command, bool, str] | None = None

    @property
    def error_m(self) -> float:
        """Distance from the estimate to the reference (NaN when either is missing)."""
        if self.estimate is None or self.reference_position is None:
            return math.nan
        return float(np.linalg.norm(np.asarray(self.reference_position) - self.estimate.position))


@dataclass(frozen=True)
class Outcome:
    """How a run ended."""

    completed: bool
    reason: str


__all__ = ["CommandTicket", "Outcome", "Snapshot"]
