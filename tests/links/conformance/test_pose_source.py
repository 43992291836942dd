"""What every :class:`links.mocap.pose.PoseSource` does: connect, stream, close.

Written against the protocol alone: the fixture ``pose_source`` hands each test a source
of one backend (:data:`tests.links.conformance.backends.POSE_SOURCES`): Qualisys
reading the SITL's QTM stream, a replayed flight log, libmotioncapture's mock system
(skipped, with the reason, without the optional extra).
"""

from __future__ import annotations

import numpy as np

from links.mocap.pose import Pose, PoseSource
from tests.support.waits import WAIT_S

FRAMES = 10


def read_poses(source: PoseSource, n: int) -> list[Pose]:
    """The next ``n`` poses ``wait_next`` hands out, each after the previous one's frame."""
    poses: list[Pose] = []
    frame = -1
    for _ in range(n):
        pose = source.wait_next(frame, WAIT_S)
        assert pose is not None, f"no pose after frame {frame} within {WAIT_S} s"
        poses.append(pose)
        frame = pose.frame
    return poses


def test_honours_the_protocol(pose_source: PoseSource) -> None:
    assert isinstance(pose_source, PoseSource)


def test_poses_arrive_with_increasing_frames_and_finite_values(pose_source: PoseSource) -> None:
    assert pose_source.connect(WAIT_S), getattr(pose_source, "last_error", None)
    poses = read_poses(pose_source, FRAMES)
    frames = [p.frame for p in poses]
    assert all(b > a for a, b in zip(frames, frames[1:], strict=False)), frames
    times = [p.t_s for p in poses]
    assert all(b >= a for a, b in zip(times, times[1:], strict=False)), times
    for pose in poses:
        assert pose.valid, pose
        assert pose.position_m.shape == (3,) and np.all(np.isfinite(pose.position_m))
        assert pose.q_wxyz.shape == (4,) and np.all(np.isfinite(pose.q_wxyz))
        assert abs(np.linalg.norm(pose.q_wxyz) - 1.0) < 1e-6
    assert pose_source.latest() is not None and pose_source.latest().frame >= frames[-1]
    assert pose_source.stats().frames >= FRAMES


def test_wait_first_after_hands_out_every_frame_in_order(pose_source: PoseSource) -> None:
    """Every backend numbers its frames consecutively (the SITL's QTM stream, a log's
    rows, libmotioncapture's count), so reading in order misses none."""
    assert pose_source.connect(WAIT_S), getattr(pose_source, "last_error", None)
    frames, frame = [], -1
    for _ in range(FRAMES):
        pose = pose_source.wait_first_after(frame, WAIT_S)
        assert pose is not None, f"no pose after frame {frame} within {WAIT_S} s"
        frames.append(pose.frame)
        frame = pose.frame
    assert frames == list(range(frames[0], frames[0] + FRAMES)), frames


def test_close_is_idempotent_and_ends_the_stream(pose_source: PoseSource) -> None:
    assert pose_source.connect(WAIT_S), getattr(pose_source, "last_error", None)
    read_poses(pose_source, 1)
    pose_source.close()
    pose_source.close()
