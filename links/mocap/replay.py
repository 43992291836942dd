"""Replay the mocap poses of a recorded flight log (CSV, one row per control tick).

The columns read are ``pose_t, pose_x, pose_y, pose_z, pose_qw, pose_qx, pose_qy,
pose_qz`` (s, m, unit quaternion body FLU -> world, as the station's recorder writes
them); other columns are ignored. Empty or non-finite values make the row's pose
invalid. A row whose ``pose_t`` repeats the previous row's (the tick saw no new
pose) is the same pose and is not replayed twice.

Two pacings:

- consumer-paced (``clock=None``): each :meth:`ReplaySource.wait_next` hands out the
  next pose at once, so a lockstep loop replays as fast as it runs;
  :meth:`ReplaySource.latest` is the last pose handed out; ``wait_first_after`` is the
  same as ``wait_next``.
- clock-paced: a pose becomes current when ``clock.now() - clock_at_connect`` reaches
  its ``pose_t - first pose_t``; ``latest`` and ``wait_next`` follow the clock.

Frame numbers are the poses' indices from 0.
"""

from __future__ import annotations

import csv
import math
import threading
import time
from pathlib import Path

import numpy as np

from links.clock import Clock
from links.mocap.pose import MocapError, Pose, PoseSourceCounts

COLUMNS = ("pose_t", "pose_x", "pose_y", "pose_z", "pose_qw", "pose_qx", "pose_qy", "pose_qz")
_POLL_S = 0.001


def _number(text: str | None) -> float:
    if text is None or text.strip() == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        return math.nan


def read_poses(path: str | Path) -> list[Pose]:
    """The poses of a flight-log CSV; raises :class:`MocapError` naming a missing column
    or a non-finite or decreasing ``pose_t``."""
    path = Path(path)
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise MocapError(f"flight log {path}: no column(s) {missing!r}")
            poses: list[Pose] = []
            for line, row in enumerate(reader, start=2):
                values = [_number(row[c]) for c in COLUMNS]
                t_s = values[0]
                if not math.isfinite(t_s):
                    continue  # a tick before the first pose
                if poses and t_s < poses[-1].t_s:
                    raise MocapError(
                        f"flight log {path} line {line}: pose_t = {t_s!r} goes "
                        f"back from {poses[-1].t_s!r}"
                    )
                if poses and t_s == poses[-1].t_s:
                    continue
                position, q = np.array(values[1:4]), np.array(values[4:8])
                norm = float(np.linalg.norm(q)) if np.all(np.isfinite(q)) else math.nan
                valid = bool(np.all(np.isfinite(position)) and math.isfinite(norm) and norm > 0.5)
                poses.append(Pose(t_s, len(poses), position, q / norm if valid else q, valid))
    except OSError as exc:
        raise MocapError(f"flight log {path}: {exc.strerror or exc}") from exc
    return poses


class ReplaySource:
    """A :class:`links.mocap.pose.PoseSource` over a flight log; see the module docstring.

    Parameters
    ----------
    path
        The flight-log CSV.
    clock
        Pace by this clock; None: consumer-paced.
    """

    def __init__(self, path: str | Path, *, clock: Clock | None = None) -> None:
        self.path = Path(path)
        self._clock = clock
        self._poses: list[Pose] = []
        self._next = 0
        self._lock = threading.Lock()
        self._start_s = 0.0
        self._frames = self._invalid = 0
        self._last_receive_s: float | None = None

    def connect(self, timeout_s: float) -> bool:
        """Load the file (``timeout_s`` is not needed: reading a file does not hang).

        Returns False for a log without poses; raises :class:`MocapError` for a
        missing file or column."""
        self._poses = read_poses(self.path)
        self._next, self._frames, self._invalid = 0, 0, 0
        if self._clock is not None:
            self._start_s = self._clock.now()
        return bool(self._poses)

    def close(self) -> None:
        """Forget the poses (idempotent)."""
        with self._lock:
            self._poses, self._next = [], 0

    @property
    def exhausted(self) -> bool:
        """True once every pose has been handed out."""
        return self._next >= len(self._poses)

    def latest(self) -> Pose | None:
        """The current pose (clock-paced) or the last one handed out; None before any."""
        with self._lock:
            if self._clock is not None:
                self._advance_to_clock()
            return self._poses[self._next - 1] if self._next > 0 else None

    def wait_next(self, after_frame: int, timeout_s: float) -> Pose | None:
        """The first pose with ``frame > after_frame``: at once when consumer-paced (None
        at the end of the log), when the clock reaches it when clock-paced."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            with self._lock:
                if self._clock is None:
                    self._next = max(self._next, after_frame + 1)
                    if self._next >= len(self._poses):
                        return None
                    pose = self._poses[self._next]
                    self._count(pose)
                    self._next += 1
                    return pose
                self._advance_to_clock()
                if self._next > 0 and self._poses[self._next - 1].frame > after_frame:
                    return self._poses[self._next - 1]
                if self._next >= len(self._poses):
                    return None
            if time.monotonic() >= deadline:
                return None
            time.sleep(_POLL_S)  # clock-paced: the clock moves in another thread

    def wait_first_after(self, after_frame: int, timeout_s: float) -> Pose | None:
        """The first pose with ``frame > after_frame``: at once when consumer-paced (as
        :meth:`wait_next`), once the clock reaches it when clock-paced."""
        if self._clock is None:
            return self.wait_next(after_frame, timeout_s)
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            with self._lock:
                self._advance_to_clock()
                index = max(0, after_frame + 1)  # frames are the poses' indices
                if index < self._next:
                    return self._poses[index]
                if index >= len(self._poses):
                    return None
            if time.monotonic() >= deadline:
                return None
            time.sleep(_POLL_S)  # clock-paced: the clock moves in another thread

    def stats(self) -> PoseSourceCounts:
        """Poses handed out, invalid ones among them (``dropped`` is always 0)."""
        with self._lock:
            return PoseSourceCounts(self._frames, self._invalid, 0, self._last_receive_s)

    def _advance_to_clock(self) -> None:
        elapsed = self._clock.now() - self._start_s
        t0 = self._poses[0].t_s if self._poses else 0.0
        while self._next < len(self._poses) and self._poses[self._next].t_s - t0 <= elapsed:
            self._count(self._poses[self._next])
            self._next += 1

    def _count(self, pose: Pose) -> None:
        self._frames += 1
        self._invalid += 0 if pose.valid else 1
        self._last_receive_s = None if self._clock is None else self._clock.now()
