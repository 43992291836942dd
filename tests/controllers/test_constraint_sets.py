"""Every set we build is sound: phi_psi maps it into U for every yaw; ours beat the paper's."""

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.constraint_sets import SET_NAMES, build_constraint_set
from controllers.errors import ParameterError
from controllers.flatness import phi_psi
from controllers.input_sets import in_u, in_v_tilde, v_tilde_volume
from controllers.inscribed import in_yaw_set, inscribed_v_tilde, yaw_set_volume
from controllers.limits import InputLimits

LIMITS = InputLimits()


@functools.cache
def constraint_set(name):
    return build_constraint_set(name, LIMITS)


def _sample(poly, n, rng):
    lo, hi = poly.vertices.min(axis=0), poly.vertices.max(axis=0)
    points = rng.uniform(lo, hi, size=(20 * n, 3))
    inside = points[poly.contains(points, tol=0.0)]
    return np.vstack([inside[:n], poly.vertices])  # the vertices are the extreme cases


def _rotate_z(a, yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * a[..., 0] - s * a[..., 1], s * a[..., 0] + c * a[..., 1], a[..., 2]], -1)


@pytest.mark.parametrize("name", SET_NAMES)
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), yaw=st.floats(-math.pi, math.pi))
def test_every_point_of_every_set_maps_into_u_for_every_yaw(name, seed, yaw):
    poly = constraint_set(name)
    points = _sample(poly, 300, np.random.default_rng(seed))
    if name == "yaw":
        points = _rotate_z(points, yaw)  # the set lives in the yaw frame
    else:
        assert np.all(in_v_tilde(points, LIMITS, tol=1e-9))
    assert np.all(in_u(phi_psi(points, yaw), LIMITS, tol=1e-9))


def test_the_inscribed_set_is_far_larger_than_sv_for_the_same_inequalities():
    ours, paper = constraint_set("inscribed"), constraint_set("sv")
    assert ours.n_inequalities <= 20
    assert ours.volume > 200.0
    assert ours.volume > 1.8 * paper.volume
    assert ours.volume < v_tilde_volume(LIMITS)


def test_the_inscribed_set_respects_any_facet_budget():
    for budget in (6, 10, 14):
        poly = inscribed_v_tilde(LIMITS, budget)
        assert poly.n_inequalities <= budget
        assert np.all(in_v_tilde(poly.vertices, LIMITS))


def test_the_yaw_set_is_larger_than_v_tilde_and_inside_its_exact_set():
    poly = constraint_set("yaw")
    assert np.all(in_yaw_set(poly.vertices, LIMITS))
    assert poly.volume > v_tilde_volume(LIMITS)
    assert poly.volume <= yaw_set_volume(LIMITS) * 1.005
    assert poly.n_inequalities <= 20


def test_the_yaw_set_uses_each_limit_separately():
    wide = InputLimits(roll_max_rad=math.radians(20.0), pitch_max_rad=math.radians(10.0))
    poly = build_constraint_set("yaw", wide)
    assert np.ptp(poly.vertices[:, 1]) > 1.8 * np.ptp(poly.vertices[:, 0])
    assert np.all(in_yaw_set(poly.vertices, wide))


def test_unknown_set_is_an_error_naming_it():
    with pytest.raises(ParameterError, match="'nope'"):
        build_constraint_set("nope", LIMITS)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), yaw=st.floats(-math.pi, math.pi))
def test_the_default_set_is_sound_at_every_yaw(seed, yaw):
    """The set flown by default (gs eval, gs run, RunSpec): every sampled point, rotated
    into the world by the measured yaw as FB-MPC does, maps into U."""
    from controllers.constraint_sets import DEFAULT_SET, YAW_FRAME_SETS
    from controllers.fbmpc import rotation_z

    poly = constraint_set(DEFAULT_SET)
    points = _sample(poly, 500, np.random.default_rng(seed))
    if DEFAULT_SET in YAW_FRAME_SETS:
        points = points @ rotation_z(yaw).T  # v = Rz(psi) a
    assert np.all(in_u(phi_psi(points, yaw), LIMITS, tol=1e-9))


def test_the_default_set_is_the_one_every_entry_point_flies():
    from controllers.constraint_sets import DEFAULT_SET
    from groundstation.config import ControllerConfig
    from groundstation.evaluation.closed_loop import RunSpec

    assert DEFAULT_SET == "yaw"
    assert ControllerConfig().set == DEFAULT_SET
    assert RunSpec("ref1").constraint_set == DEFAULT_SET
