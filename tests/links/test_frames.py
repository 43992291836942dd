"""Frame conversions at the MAVLink boundary, both ways, and the physical check against h_psi."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from controllers.flatness import GRAVITY, h_psi
from links.frames import (
    DEFAULT_THRUST_MAX,
    FrameError,
    MavlinkAttitudeTarget,
    attitude_target_from_flu,
    attitude_target_to_flu,
    body_flu_to_frd,
    body_frd_to_flu,
    euler_flu_from_quaternion_ned_frd,
    euler_flu_to_ned,
    euler_from_quaternion,
    euler_ned_to_flu,
    flip_floats,
    mocap_pose_to_world,
    pose_ned_frd_to_flu,
    quaternion_from_euler,
    quaternion_ned_frd_from_flu,
    rotation_matrix,
    thrust_from_norm,
    thrust_to_norm,
    world_flu_to_ned,
    world_ned_to_flu,
    yaw_from_quaternion,
)

vectors = st.lists(st.floats(-100, 100), min_size=3, max_size=3).map(np.array)
angle = st.floats(-math.pi, math.pi)
tilt = st.floats(-1.5, 1.5)  # away from gimbal lock at +-pi/2
thrust = st.floats(0.0, DEFAULT_THRUST_MAX)


def _hamilton(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _dcm_ned_to_body(q: np.ndarray) -> np.ndarray:
    """R(q) as the brief states it: NED coordinates -> FRD coordinates, built independently
    of links.frames by the sandwich product v_body = q* v_ned q on the unit vectors."""
    q = q / np.linalg.norm(q)
    conj = q * np.array([1, -1, -1, -1])
    columns = [_hamilton(_hamilton(conj, np.r_[0.0, e]), q)[1:] for e in np.eye(3)]
    return np.stack(columns, axis=1)


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@given(vectors)
def test_vector_conversions_are_involutions_and_flip_y_and_z(v: np.ndarray) -> None:
    ned = world_flu_to_ned(v)
    np.testing.assert_array_equal(ned, [v[0], -v[1], -v[2]])
    np.testing.assert_array_equal(world_ned_to_flu(ned), v)
    np.testing.assert_array_equal(body_frd_to_flu(body_flu_to_frd(v)), v)


@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=3, max_size=3))
def test_the_float_flip_is_the_array_flip_bit_for_bit(v: list[float]) -> None:
    flipped = flip_floats(*v, "v")
    array = world_ned_to_flu(v)
    assert all(type(c) is float for c in flipped)
    assert [c.hex() for c in flipped] == [float(c).hex() for c in array]  # -0.0 too
    assert flip_floats(*flipped, "v") == tuple(v)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_the_float_flip_refuses_what_is_not_finite_and_names_it(bad: float) -> None:
    with pytest.raises(FrameError, match=r"velocity \[1.0, .*\] is not finite"):
        flip_floats(1.0, bad, 2.0, "velocity")


def test_known_directions() -> None:
    np.testing.assert_array_equal(world_flu_to_ned([0, 0, 1.5]), [0, 0, -1.5])  # up is -down
    np.testing.assert_array_equal(world_flu_to_ned([0, 2, 0]), [0, -2, 0])  # left is -east
    np.testing.assert_array_equal(euler_flu_to_ned([0.1, 0.2, 0.3]), [0.1, -0.2, -0.3])
    np.testing.assert_array_equal(euler_ned_to_flu([0.1, -0.2, -0.3]), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(quaternion_ned_frd_from_flu([0, 0, 0]), [1, 0, 0, 0])


def test_yaw_to_the_left_is_a_negative_ned_yaw() -> None:
    # Our yaw +90 deg points the nose along +y (left) = NED -y (west): NED yaw -90 deg.
    q = quaternion_ned_frd_from_flu([0.0, 0.0, math.pi / 2])
    nose_ned = rotation_matrix(q) @ [1.0, 0.0, 0.0]
    np.testing.assert_allclose(nose_ned, [0.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(euler_from_quaternion(q), [0, 0, -math.pi / 2], atol=1e-12)


@settings(max_examples=300)
@given(angle, tilt, angle)
def test_euler_quaternion_round_trip(roll: float, pitch: float, yaw: float) -> None:
    q = quaternion_from_euler([roll, pitch, yaw])
    assert np.linalg.norm(q) == pytest.approx(1.0)
    back = euler_from_quaternion(q)
    for a, b in zip(back, (roll, pitch, yaw), strict=True):
        assert _angle_diff(a, b) < 1e-9
    back = euler_flu_from_quaternion_ned_frd(quaternion_ned_frd_from_flu([roll, pitch, yaw]))
    for a, b in zip(back, (roll, pitch, yaw), strict=True):
        assert _angle_diff(a, b) < 1e-9


@settings(max_examples=200)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1))
@example([0.0, 1.0, 0.0, 1.0])  # pitch -pi/2: gimbal lock
@example([1.0, 0.0, 1.0, 0.0])  # pitch +pi/2
def test_quaternion_euler_round_trip(q: list[float]) -> None:
    q = np.array(q) / np.linalg.norm(q)
    again = quaternion_from_euler(euler_from_quaternion(q))
    # q and -q are one rotation
    assert min(np.linalg.norm(again - q), np.linalg.norm(again + q)) < 1e-6


@settings(max_examples=300)
@given(thrust, angle, tilt, angle)
def test_attitude_target_round_trip(t: float, roll: float, pitch: float, yaw: float) -> None:
    target = attitude_target_from_flu(t, roll, pitch, yaw)
    assert target.q_ned_frd[0] >= 0.0
    assert 0.0 <= target.thrust_norm <= 1.0
    t2, roll2, pitch2, yaw2 = attitude_target_to_flu(target)
    assert t2 == pytest.approx(t, abs=1e-12)
    for a, b in ((roll2, roll), (pitch2, pitch), (yaw2, yaw)):
        assert _angle_diff(a, b) < 1e-9


@settings(max_examples=500)
@given(thrust, st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), angle)
def test_the_ned_vehicle_accelerates_as_h_psi_says(
    t: float, roll: float, pitch: float, yaw: float
) -> None:
    """R(q)^T (0, 0, -T) + (0, 0, g) in NED, back to z-up, equals h_psi((T, roll, pitch), yaw)."""
    target = attitude_target_from_flu(t, roll, pitch, yaw)
    thrust_m_s2 = target.thrust_norm * DEFAULT_THRUST_MAX
    accel_ned = _dcm_ned_to_body(target.q_ned_frd).T @ [0.0, 0.0, -thrust_m_s2] + [0, 0, GRAVITY]
    np.testing.assert_allclose(world_ned_to_flu(accel_ned), h_psi([t, roll, pitch], yaw), atol=1e-9)


def test_positive_pitch_accelerates_forward_and_positive_roll_to_the_right() -> None:
    hover = attitude_target_from_flu(GRAVITY / math.cos(0.1), 0.0, 0.1, 0.0)
    dcm = _dcm_ned_to_body(hover.q_ned_frd)
    accel = dcm.T @ [0, 0, -hover.thrust_norm * DEFAULT_THRUST_MAX] + [0, 0, GRAVITY]
    assert accel[0] > 0.5 and abs(accel[2]) < 1e-9  # NED north = our x forward
    rolled = attitude_target_from_flu(GRAVITY, 0.1, 0.0, 0.0)
    accel = _dcm_ned_to_body(rolled.q_ned_frd).T @ [0, 0, -rolled.thrust_norm * DEFAULT_THRUST_MAX]
    assert accel[1] > 0.5  # NED east = our -y: positive roll goes to -y (docs/architecture.md)


def test_thrust_normalisation() -> None:
    assert thrust_to_norm(GRAVITY) == pytest.approx(0.5)  # hover at 2 g T_max
    assert thrust_to_norm(5.0, thrust_max=10.0) == pytest.approx(0.5)
    assert thrust_from_norm(0.25, thrust_max=20.0) == pytest.approx(5.0)
    assert thrust_to_norm(DEFAULT_THRUST_MAX) == 1.0
    with pytest.raises(FrameError, match="-0.5"):
        thrust_to_norm(-0.5)
    with pytest.raises(FrameError, match="outside"):
        thrust_to_norm(1.01 * DEFAULT_THRUST_MAX)
    with pytest.raises(FrameError, match="outside"):
        thrust_from_norm(1.2)
    with pytest.raises(FrameError, match="thrust_max"):
        thrust_to_norm(1.0, thrust_max=0.0)
    with pytest.raises(FrameError, match="not finite"):
        attitude_target_from_flu(float("nan"), 0.0, 0.0, 0.0)
    with pytest.raises(FrameError, match="not finite"):
        attitude_target_from_flu(GRAVITY, 0.0, float("inf"), 0.0)


def test_bad_quaternions_are_named() -> None:
    with pytest.raises(FrameError, match="zero norm"):
        euler_from_quaternion([0, 0, 0, 0])
    with pytest.raises(FrameError, match="4 components"):
        euler_from_quaternion([1, 0, 0])
    with pytest.raises(FrameError, match="not finite"):
        euler_flu_from_quaternion_ned_frd([1, float("nan"), 0, 0])


def test_vectorised_over_leading_axes() -> None:
    e = np.random.default_rng(0).uniform(-1, 1, size=(5, 7, 3))
    q = quaternion_ned_frd_from_flu(e)
    assert q.shape == (5, 7, 4)
    np.testing.assert_allclose(euler_flu_from_quaternion_ned_frd(q), e, atol=1e-12)


def test_mocap_pose_is_the_identity() -> None:
    q = np.array([0.5, 0.5, 0.5, 0.5])
    position, attitude = mocap_pose_to_world([0.1, -0.2, 0.3], q)
    np.testing.assert_array_equal(position, [0.1, -0.2, 0.3])
    np.testing.assert_allclose(attitude, q)
    with pytest.raises(FrameError, match="mocap position"):
        mocap_pose_to_world([0.0, float("nan"), 0.0], q)


def test_target_is_a_value_object() -> None:
    target = attitude_target_from_flu(GRAVITY, 0.0, 0.0, 0.0)
    assert isinstance(target, MavlinkAttitudeTarget)
    with pytest.raises(AttributeError):
        target.thrust_norm = 0.7  # type: ignore[misc]


quaternions = st.lists(
    st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False), min_size=4, max_size=4
).filter(lambda q: math.sqrt(sum(c * c for c in q)) > 1e-6)


@given(quaternions)
@example([math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0])  # pitch +90 deg: gimbal lock
@example([0.5, 0.5, -0.5, 0.5])  # pitch -90 deg, yawed
@settings(max_examples=300, deadline=None)
def test_scalar_yaw_is_the_yaw_of_euler_from_quaternion(q):
    assert yaw_from_quaternion(*q) == pytest.approx(float(euler_from_quaternion(q)[2]), abs=1e-12)


@pytest.mark.parametrize(
    "q", [[0.0, 0.0, 0.0, 0.0], [math.nan, 0.0, 0.0, 1.0], [1.0, math.inf, 0.0, 0.0]]
)
def test_scalar_yaw_refuses_a_zero_or_non_finite_quaternion(q):
    with pytest.raises(FrameError, match="quaternion"):
        yaw_from_quaternion(*q)


@given(
    st.floats(0.0, 2.0 * GRAVITY),
    st.floats(-1.5, 1.5),
    st.floats(-1.5, 1.5),
    st.floats(-4.0, 4.0),
)
@settings(max_examples=300, deadline=None)
def test_attitude_target_is_the_array_conversion(thrust, roll, pitch, yaw):
    """The setpoint's scalar arithmetic gives the array functions' quaternion and thrust."""
    target = attitude_target_from_flu(thrust, roll, pitch, yaw, thrust_max=2.0 * GRAVITY)
    q = quaternion_ned_frd_from_flu(np.array([roll, pitch, yaw]))
    np.testing.assert_allclose(target.q_ned_frd, q, rtol=0.0, atol=1e-15)
    assert target.thrust_norm == pytest.approx(
        float(thrust_to_norm(thrust, 2.0 * GRAVITY)), abs=1e-16
    )


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((math.nan, 0.0, 0.0, 0.0), "thrust"),
        ((25.0, 0.0, 0.0, 0.0), "outside"),
        ((5.0, math.inf, 0.0, 0.0), "not finite"),
        ((5.0, 0.0, math.nan, 0.0), "not finite"),
    ],
)
def test_attitude_target_names_the_bad_value(args, match):
    with pytest.raises(FrameError, match=match):
        attitude_target_from_flu(*args, thrust_max=2.0 * GRAVITY)


@given(st.lists(st.floats(-10.0, 10.0), min_size=7, max_size=7))
def test_scalar_pose_conversion_is_the_vector_one(values):
    position, q = pose_ned_frd_to_flu(tuple(values[:3]), tuple(values[3:]))
    np.testing.assert_array_equal(position, world_ned_to_flu(values[:3]))
    np.testing.assert_array_equal(q[1:], world_ned_to_flu(values[4:]))
    assert q[0] == values[3]
