"""The flat mapping: eq:drone_dyna and its inverse eq:linearization."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.errors import FlatnessDomainError
from controllers.flatness import GRAVITY, h_psi, phi_psi, phi_psi_scalar

g = GRAVITY
finite = st.floats(-30.0, 30.0, allow_nan=False)
yaws = st.floats(-4 * math.pi, 4 * math.pi, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(v1=finite, v2=finite, w=st.floats(1e-6, 40.0), yaw=yaws)
def test_h_of_phi_is_identity_on_the_domain(v1, v2, w, yaw):
    v = np.array([v1, v2, w - g])
    assert np.allclose(h_psi(phi_psi(v, yaw), yaw), v, atol=1e-9 * (1 + np.abs(v).max()))


@settings(max_examples=300, deadline=None)
@given(
    thrust=st.floats(1e-3, 40.0),
    roll=st.floats(-1.5, 1.5),
    pitch=st.floats(-1.5, 1.5),
    yaw=yaws,
)
def test_phi_of_h_is_identity_for_tilts_below_90_degrees(thrust, roll, pitch, yaw):
    u = np.array([thrust, roll, pitch])
    assert np.allclose(phi_psi(h_psi(u, yaw), yaw), u, atol=1e-8)


def test_hover_and_the_frame_conventions():
    assert np.allclose(h_psi([g, 0.0, 0.0]), 0.0)
    # docs/architecture.md: positive pitch accelerates towards +x, positive roll towards -y
    # (z-up world).
    ax, ay, _ = h_psi([g, 0.0, 0.1])
    assert ax > 0 and abs(ay) < 1e-12
    ax, ay, _ = h_psi([g, 0.1, 0.0])
    assert ay < 0 and abs(ax) < 1e-12
    # At yaw 90 deg the nose points along +y: positive pitch accelerates towards +y.
    ax, ay, _ = h_psi([g, 0.0, 0.1], math.pi / 2)
    assert ay > 0 and abs(ax) < 1e-12


def test_free_fall_point_is_defined_as_level_zero_thrust():
    u = phi_psi([0.0, 0.0, -g], 0.7)
    assert np.array_equal(u, [0.0, 0.0, 0.0])


def test_pure_sideways_acceleration_at_zero_vertical_thrust_is_finite():
    u = phi_psi([1.0, 0.0, -g])
    assert np.all(np.isfinite(u))
    assert u[2] == pytest.approx(math.pi / 2)
    assert np.allclose(h_psi(u), [1.0, 0.0, -g], atol=1e-12)


def test_downward_beyond_free_fall_is_an_error_naming_the_value():
    with pytest.raises(FlatnessDomainError, match="-10.5"):
        phi_psi([[0.0, 0.0, 0.0], [0.0, 0.0, -10.5]])


def test_non_finite_input_is_an_error():
    with pytest.raises(FlatnessDomainError, match="not finite"):
        phi_psi([np.nan, 0.0, 0.0])


def test_vectorised_over_inputs_and_yaws():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(4, 5, 3))
    yaw = rng.uniform(-3, 3, size=(4, 5))
    u = phi_psi(v, yaw)
    assert u.shape == (4, 5, 3)
    for i in range(4):
        for j in range(5):
            assert np.allclose(u[i, j], phi_psi(v[i, j], yaw[i, j]))


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-30, 30), min_size=2, max_size=2),
    st.floats(-g, 30),
    st.floats(-10, 10),
)
def test_scalar_phi_psi_equals_phi_psi(v12, v3, yaw):
    v = np.array([*v12, v3])
    np.testing.assert_allclose(phi_psi_scalar(*v, yaw, g), phi_psi(v, yaw), atol=1e-12)


def test_scalar_phi_psi_at_free_fall_and_outside_the_domain():
    assert phi_psi_scalar(0.0, 0.0, -g, 0.3, g) == (0.0, 0.0, 0.0)
    assert phi_psi_scalar(0.0, 0.0, -g - 1.0, 0.3, g) is None
    assert phi_psi_scalar(np.nan, 0.0, 0.0, 0.3, g) is None
