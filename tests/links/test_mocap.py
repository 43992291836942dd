"""Mocap adapters: Qualisys against the SITL's QTM stream, replay, libmotioncapture."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from links import frames
from links.clock import SettableClock
from links.mocap.buffer import RECENT_POSES, PoseBuffer
from links.mocap.pose import MocapError, Pose, PoseSource, received
from links.mocap.qualisys import QualisysSource, body_names, pose_from_qtm
from links.mocap.replay import COLUMNS, ReplaySource
from links.mocap.rotation import quaternion_from_matrix
from tests.support.ports import closed_tcp_port
from tests.support.waits import WAIT_S

SITL_ARGS = (
    "--lockstep",
    "--profile",
    "ideal",
    "--mavlink",
    "udp:127.0.0.1:0",
    "--mocap-port",
    "0",
    "--mocap-body",
    "drone7",
)


def test_adapters_honour_the_interface(tmp_path):
    assert isinstance(QualisysSource("127.0.0.1"), PoseSource)
    assert isinstance(ReplaySource(tmp_path / "x.csv"), PoseSource)


def test_qualisys_streams_the_sitl_body_by_name(sitl, closing):
    s = sitl(*SITL_ARGS, "--lockstep-timeout", "0.01")
    source = closing(QualisysSource("127.0.0.1", s.endpoints.mocap_port, "drone7"))
    assert source.connect(WAIT_S), source.last_error
    first = source.wait_next(-1, WAIT_S)
    later = source.wait_next(first.frame + 5, WAIT_S)  # nobody answers: 10 ms timeouts
    assert first.valid and later.frame > first.frame + 5
    assert later.t_s == pytest.approx(later.frame * 0.01)
    np.testing.assert_allclose(later.position_m, [0, 0, 0], atol=1e-6)  # on the ground
    np.testing.assert_allclose(later.q_wxyz, [1, 0, 0, 0], atol=1e-6)
    assert source.stats().frames >= 2 and source.stats().last_receive_s is not None


def test_qualisys_unknown_body_is_named(sitl, closing):
    s = sitl(*SITL_ARGS)
    source = closing(QualisysSource("127.0.0.1", s.endpoints.mocap_port, "cf1"))
    with pytest.raises(MocapError, match=r"'cf1'.*'drone7'"):
        source.connect(WAIT_S)


def test_qualisys_connect_fails_without_blocking():
    source = QualisysSource("127.0.0.1", closed_tcp_port(), "cf1")
    try:
        assert not source.connect(1.0)
        assert "127.0.0.1" in source.last_error
    finally:
        source.close()


def test_qtm_body_conversion_and_untracked_bodies():
    euler = np.array([0.3, -0.2, 1.1])
    q = frames.quaternion_from_euler(euler)
    R = frames.rotation_matrix(q)
    column_major = R.T.reshape(-1)  # QTM sends the matrix column by column
    pose = pose_from_qtm(1.5, 150, (1000.0, -2000.0, 500.0), column_major)
    assert pose.valid and pose.frame == 150 and pose.t_s == 1.5
    np.testing.assert_allclose(pose.position_m, [1.0, -2.0, 0.5])
    np.testing.assert_allclose(frames.euler_from_quaternion(pose.q_wxyz), euler, atol=1e-12)
    lost = pose_from_qtm(1.6, 151, (math.nan,) * 3, (math.nan,) * 9)
    assert not lost.valid
    xml = (
        "<QTM_Parameters_Ver_1.25><The_6D><Body><Name>a</Name></Body><Body><Name>b</Name>"
        "</Body></The_6D></QTM_Parameters_Ver_1.25>"
    )
    assert body_names(xml) == ["a", "b"]


@pytest.mark.parametrize("seed", range(20))
def test_matrix_to_quaternion_inverts_rotation_matrix(seed):
    q = np.random.default_rng(seed).normal(size=4)
    q = q / np.linalg.norm(q)
    q = -q if q[0] < 0 else q
    np.testing.assert_allclose(quaternion_from_matrix(frames.rotation_matrix(q)), q, atol=1e-12)
    with pytest.raises(ValueError, match="nan"):
        quaternion_from_matrix(np.full((3, 3), np.nan))


@pytest.mark.parametrize("axis", range(4))
def test_qtm_pose_inverts_each_pivot_of_the_matrix(axis):
    """Each of Shepperd's four pivots (the largest of w, x, y, z) gives the quaternion
    back from QTM's float32 column-major matrix, to float32's precision."""
    q = np.full(4, 0.2)
    q[axis] = 0.9
    q /= np.linalg.norm(q)
    column_major = frames.rotation_matrix(q).T.reshape(-1).astype(np.float32)
    pose = pose_from_qtm(0.5, 1, (1.0, 2.0, 3.0), column_major)
    assert pose.valid
    np.testing.assert_allclose(pose.q_wxyz, q, atol=1e-6)
    assert np.linalg.norm(pose.q_wxyz) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize(
    "spoil",
    [
        lambda R: -R,  # a reflection: det -1
        lambda R: 1.01 * R,  # not orthonormal
        lambda R: R + np.array([[0, 0.01, 0], [0, 0, 0], [0, 0, 0]]),  # sheared
        lambda R: np.where(np.eye(3) > 0, np.inf, R),  # not finite
    ],
)
def test_qtm_pose_of_a_matrix_that_is_no_rotation_is_invalid(spoil):
    R = spoil(frames.rotation_matrix(frames.quaternion_from_euler(np.array([0.3, -0.2, 1.1]))))
    pose = pose_from_qtm(0.5, 1, (1.0, 2.0, 3.0), R.T.reshape(-1))
    assert not pose.valid and np.all(np.isnan(pose.position_m))
    assert pose_from_qtm(0.5, 1, (1.0, math.inf, 3.0), np.eye(3).reshape(-1)).valid is False


def test_publishing_poses_together_is_publishing_them_in_turn():
    """``publish_many`` keeps, counts and hands out the poses as one ``publish`` each."""
    p, q = np.zeros(3), np.array([1.0, 0, 0, 0])
    poses = [Pose(0.01 * n, n, p, q, n != 4) for n in (1, 2, 4, 5, 9)]
    one, many = PoseBuffer(SettableClock()), PoseBuffer(SettableClock())
    for pose in poses:
        one.publish(pose)
    many.publish_many(poses[:2])
    many.publish_many([])
    many.publish_many(poses[2:])
    assert one.stats() == many.stats() and many.stats().dropped == 4
    for buffer in (one, many):
        read, frame = [], 0
        while (pose := buffer.wait_first_after(frame, 0.0)) is not None:
            read.append((pose.frame, pose.valid))
            frame = pose.frame
        assert read == [(n.frame, n.valid) for n in poses]


def test_buffer_counts_gaps_and_wakes_waiters():
    buffer = PoseBuffer(SettableClock())
    p = np.zeros(3)
    q = np.array([1.0, 0, 0, 0])
    buffer.publish(Pose(0.0, 1, p, q, True))
    buffer.publish(Pose(0.03, 4, p, q, False))
    assert buffer.wait_next(1, 0.0).frame == 4
    assert buffer.wait_next(4, 0.01) is None
    stats = buffer.stats()
    assert (stats.frames, stats.invalid, stats.dropped) == (2, 1, 2)


def test_buffer_hands_out_every_pose_in_order_and_says_when_some_were_lost():
    buffer = PoseBuffer(SettableClock())
    p, q = np.zeros(3), np.array([1.0, 0, 0, 0])
    for frame in (3, 4, 7):
        buffer.publish(Pose(frame * 0.01, frame, p, q, True))
    assert buffer.wait_next(-1, 0.0).frame == 7  # the newest
    order, frame = [], -1
    while (pose := buffer.wait_first_after(frame, 0.0)) is not None:
        order.append(pose.frame)
        frame = pose.frame
    assert order == [3, 4, 7]
    for frame in range(8, 8 + RECENT_POSES):
        buffer.publish(Pose(frame * 0.01, frame, p, q, True))
    assert buffer.wait_first_after(8, 0.0).frame == 9  # 3, 4 and 7 pushed out, but read
    with pytest.raises(MocapError, match="poses after frame 6 were lost"):
        buffer.wait_first_after(6, 0.0)
    buffer.reopen()
    assert buffer.wait_first_after(-1, 0.0) is None


def _write_log(path, rows):
    with open(path, "w") as f:
        f.write("t,state_x," + ",".join(COLUMNS) + "\n")
        for row in rows:
            f.write(",".join(str(v) for v in row) + "\n")


def test_replay_consumer_paced(tmp_path):
    path = tmp_path / "flight.csv"
    _write_log(
        path,
        [
            (0.000, 9, "", "", "", "", "", "", "", ""),  # a tick before the first pose
            (0.005, 9, 0.005, 0.00, 0.0, 1.0, 1, 0, 0, 0),
            (0.010, 9, 0.005, 0.00, 0.0, 1.0, 1, 0, 0, 0),  # that pose again (no new frame)
            (0.015, 9, 0.015, 0.01, 0.0, 1.0, 2, 0, 0, 0),  # not normalised in the file
            (0.020, 9, 0.020, "nan", 0.0, 1.0, 1, 0, 0, 0),
        ],
    )
    source = ReplaySource(path)
    assert source.connect(1.0) and source.latest() is None
    poses = []
    frame = -1
    while (pose := source.wait_next(frame, 0.0)) is not None:
        poses.append(pose)
        frame = pose.frame
    assert [p.frame for p in poses] == [0, 1, 2]
    assert [p.t_s for p in poses] == [0.005, 0.015, 0.020]
    assert [p.valid for p in poses] == [True, True, False]
    np.testing.assert_allclose(poses[1].q_wxyz, [1, 0, 0, 0])
    assert source.latest() is poses[-1] and source.exhausted
    assert (source.stats().frames, source.stats().invalid) == (3, 1)


def test_replay_clock_paced_and_bad_logs(tmp_path):
    path = tmp_path / "flight.csv"
    _write_log(path, [(i, 0, 10.0 + 0.01 * i, i, 0, 1, 1, 0, 0, 0) for i in range(5)])
    clock = SettableClock(100.0)
    source = ReplaySource(path, clock=clock)
    assert source.connect(1.0)
    assert source.latest().frame == 0
    clock.set(100.025)
    assert source.latest().frame == 2
    assert source.wait_next(2, 0.0) is None  # frame 3 is not due yet
    clock.set(100.03)
    assert source.wait_next(2, 0.0).frame == 3
    bad = tmp_path / "bad.csv"
    bad.write_text("pose_t,pose_x\n0,0\n")
    with pytest.raises(MocapError, match="pose_y"):
        ReplaySource(bad).connect(1.0)


def test_libmotioncapture_mock_backend():
    pytest.importorskip(
        "motioncapture",
        reason="the optional 'motioncapture' extra is not installed (pip install motioncapture)",
    )
    from links.mocap.libmotioncapture import MotionCaptureSource

    source = MotionCaptureSource(
        "mock", "cf1", {"rate": "100", "rigid_bodies": "cf1(1,2,3,1,0,0,0)"}
    )
    other = MotionCaptureSource("mock", "cf9", {"rigid_bodies": "cf1(1,2,3,1,0,0,0)"})
    try:
        assert isinstance(source, PoseSource)
        assert source.connect(WAIT_S), source.last_error
        pose = source.wait_next(0, WAIT_S)
        assert pose.valid and pose.frame >= 1
        np.testing.assert_allclose(pose.position_m, [1, 2, 3])
        np.testing.assert_allclose(pose.q_wxyz, [1, 0, 0, 0])
        assert other.connect(WAIT_S)
        assert not other.wait_next(0, WAIT_S).valid  # no body of that name
    finally:
        source.close()
        other.close()


def test_a_received_pose_is_the_pose_with_only_its_receive_time_set():
    pose = Pose(1.5, 7, np.array([1.0, 2.0, 3.0]), np.array([1.0, 0.0, 0.0, 0.0]), False)
    stamped = received(pose, 42.0)
    expected = dataclasses.replace(pose, received_s=42.0)
    for field in dataclasses.fields(Pose):  # a field added to Pose must be carried over
        assert getattr(stamped, field.name) is getattr(expected, field.name), field.name
    assert math.isnan(pose.received_s)
