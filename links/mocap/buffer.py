"""The newest pose and its counters, shared between a source's receiver and its readers.

Every adapter's receive thread calls :meth:`PoseBuffer.publish`; the control loop
calls :meth:`PoseBuffer.latest` or blocks in :meth:`PoseBuffer.wait_next`, or in
:meth:`PoseBuffer.wait_first_after` to read every pose in order (lockstep, where the SITL
streams the frames between control instants without waiting).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Sequence

from links.clock import Clock
from links.mocap.pose import MocapError, Pose, PoseSourceCounts, received

RECENT_POSES = 1024
"""How many of the newest poses are kept for :meth:`PoseBuffer.wait_first_after`: 10 s
at 100 Hz, far more than a lockstep SITL streams between two control instants."""


class PoseBuffer:
    """The newest :class:`Pose` behind a condition variable, with counters.

    Parameters
    ----------
    clock
        Where ``last_receive_s`` is read.
    """

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        self._cond = threading.Condition()
        self._latest: Pose | None = None
        self._recent: deque[Pose] = deque(maxlen=RECENT_POSES)
        self._evicted_frame = -1  # the newest frame pushed out of _recent
        self._frames = 0
        self._invalid = 0
        self._dropped = 0
        self._last_receive_s: float | None = None
        self._closed = False

    def publish(self, pose: Pose) -> None:
        """Make ``pose`` the newest and count it; wakes every :meth:`wait_next`. The pose
        kept is stamped with the moment it was handed over (:attr:`Pose.received_s`)."""
        self.publish_many((pose,))

    def publish_many(self, poses: Sequence[Pose]) -> None:
        """:meth:`publish` each of ``poses`` in order, under one lock and with one wake-up
        of the waiters: a receiver that read several frames at once (a lockstep SITL's
        control period) hands them over together, so the reader wakes once, not per frame."""
        if not poses:
            return
        now = time.perf_counter()
        with self._cond:
            for pose in poses:
                pose = received(pose, now)
                previous = self._latest
                if previous is not None and pose.frame > previous.frame + 1:
                    self._dropped += pose.frame - previous.frame - 1
                self._latest = pose
                if len(self._recent) == RECENT_POSES:
                    self._evicted_frame = self._recent[0].frame
                self._recent.append(pose)
                self._frames += 1
                if not pose.valid:
                    self._invalid += 1
            self._last_receive_s = self._clock.now()
            self._cond.notify_all()

    def close(self) -> None:
        """Wake every waiter; later waits return at once with what there is."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def reopen(self) -> None:
        """Forget everything (a new connection starts from scratch)."""
        with self._cond:
            self._latest, self._closed = None, False
            self._recent.clear()
            self._evicted_frame = -1
            self._frames = self._invalid = self._dropped = 0
            self._last_receive_s = None

    def latest(self) -> Pose | None:
        """The newest pose, or None."""
        return self._latest

    def wait_next(self, after_frame: int, timeout_s: float) -> Pose | None:
        """The newest pose once its frame exceeds ``after_frame``; None on timeout or close."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._cond:
            while True:
                pose = self._latest
                if pose is not None and pose.frame > after_frame:
                    return pose
                remaining = deadline - time.monotonic()
                if self._closed or remaining <= 0.0:
                    return None
                self._cond.wait(remaining)

    def wait_first_after(self, after_frame: int, timeout_s: float) -> Pose | None:
        """The oldest pose whose frame exceeds ``after_frame`` (so a reader that passes
        each pose's frame back gets every pose, in order); None on timeout or close.
        Raises :class:`MocapError` when poses after ``after_frame`` were already pushed
        out of the :data:`RECENT_POSES` kept (the reader fell that far behind)."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._cond:
            while True:
                pose = self._latest
                if pose is not None and pose.frame > after_frame:
                    if self._evicted_frame > after_frame:
                        raise MocapError(
                            f"poses after frame {after_frame} were lost: only the newest "
                            f"{RECENT_POSES} are kept (frames {self._recent[0].frame} to "
                            f"{pose.frame})"
                        )
                    first = pose  # from the newest back: a reader keeping up looks at one
                    for older in reversed(self._recent):
                        if older.frame <= after_frame:
                            break
                        first = older
                    return first
                remaining = deadline - time.monotonic()
                if self._closed or remaining <= 0.0:
                    return None
                self._cond.wait(remaining)

    def stats(self) -> PoseSourceCounts:
        """The counters, as a snapshot."""
        with self._cond:
            return PoseSourceCounts(
                self._frames, self._invalid, self._dropped, self._last_receive_s
            )


class BufferedSource:
    """The reading half of a pose source whose receiver publishes into ``self._buffer``.

    A source that receives on a thread of its own (Qualisys, libmotioncapture) inherits
    its readers from here and implements ``connect`` and ``close``.
    """

    _buffer: PoseBuffer

    def latest(self) -> Pose | None:
        """The newest pose, or None."""
        return self._buffer.latest()

    def wait_next(self, after_frame: int, timeout_s: float) -> Pose | None:
        """The newest pose once its frame exceeds ``after_frame``; None on timeout."""
        return self._buffer.wait_next(after_frame, timeout_s)

    def wait_first_after(self, after_frame: int, timeout_s: float) -> Pose | None:
        """The oldest pose with ``frame > after_frame`` (every pose, in order)."""
        return self._buffer.wait_first_after(after_frame, timeout_s)

    def stats(self) -> PoseSourceCounts:
        """Frames, invalid and dropped counts, last receive time."""
        return self._buffer.stats()
