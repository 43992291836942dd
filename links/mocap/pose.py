"""The one mocap interface: :class:`Pose` samples from a :class:`PoseSource`.

A pose is the position and orientation of one named rigid body in our z-up world
(x forward, y left; docs/architecture.md Conventions), in SI units, stamped with the source's
own time. Every adapter (:mod:`links.mocap.qualisys`, :mod:`links.mocap.libmotioncapture`,
:mod:`links.mocap.replay`) honours :class:`PoseSource`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray


class MocapError(RuntimeError):
    """A mocap source failed in a way the caller must handle (it names the cause)."""


class MocapBodyError(MocapError):
    """The mocap system has no rigid body of the configured name.

    Attributes
    ----------
    body
        The name asked for.
    available
        The names the system has, in its order.
    """

    def __init__(self, message: str, body: str, available: list[str]) -> None:
        super().__init__(message)
        self.body, self.available = body, list(available)


@dataclass(frozen=True, eq=False)
class Pose:
    """One mocap sample of one body.

    Attributes
    ----------
    t_s
        The source's timestamp, s (QTM: its frame timestamp; replay: the log's ``pose_t``).
    frame
        The source's frame number (increasing; gaps are frames not received).
    position_m
        ``(3,)`` position in our z-up world, m (NaN when not tracked).
    q_wxyz
        ``(4,)`` unit quaternion ``(w, x, y, z)``, the body FLU attitude in the world
        (its matrix maps body to world coordinates); NaN when not tracked.
    valid
        False when the body was not tracked in this frame (or the sample is not finite).
    received_s
        When the station's receiver handed the sample over (``time.perf_counter()``, s;
        set by :class:`links.mocap.buffer.PoseBuffer`): where the pose-to-setpoint
        latency starts. NaN from a source that does not say (a replay).
    """

    t_s: float
    frame: int
    position_m: NDArray[np.float64]
    q_wxyz: NDArray[np.float64]
    valid: bool
    received_s: float = math.nan


def received(pose: Pose, received_s: float) -> Pose:
    """``pose`` stamped with its receive time (:attr:`Pose.received_s`); built directly,
    not by ``dataclasses.replace`` (twice its cost, on every frame's receive path)."""
    return Pose(pose.t_s, pose.frame, pose.position_m, pose.q_wxyz, pose.valid, received_s)


@dataclass(frozen=True)
class PoseSourceCounts:
    """Counters of a pose source since :meth:`PoseSource.connect`.

    Attributes
    ----------
    frames
        Samples received (valid or not).
    invalid
        Samples with the body not tracked or not finite.
    dropped
        Frame numbers skipped between received samples.
    last_receive_s
        When the last sample arrived, on the source's clock; None before the first.
    """

    frames: int = 0
    invalid: int = 0
    dropped: int = 0
    last_receive_s: float | None = None


@runtime_checkable
class PoseSource(Protocol):
    """A stream of :class:`Pose` samples of one body; see the module docstring."""

    def connect(self, timeout_s: float) -> bool:
        """Connect and start streaming; False (never blocking forever) on failure."""
        ...

    def close(self) -> None:
        """Stop streaming and release everything (idempotent)."""
        ...

    def latest(self) -> Pose | None:
        """The newest sample, or None before the first."""
        ...

    def wait_next(self, after_frame: int, timeout_s: float) -> Pose | None:
        """Block until a sample with ``frame > after_frame`` exists; None on timeout."""
        ...

    def wait_first_after(self, after_frame: int, timeout_s: float) -> Pose | None:
        """Like :meth:`wait_next`, but the *oldest* sample with ``frame > after_frame``,
        so a reader that passes each sample's frame back reads every one in order (a
        lockstep station fuses every frame the SITL streams); None on timeout."""
        ...

    def stats(self) -> PoseSourceCounts:
        """The counters, as a snapshot."""
        ...
