"""The reference trajectories: way-points, derivatives, nominal inputs in U, bad files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.flatness import GRAVITY
from controllers.limits import InputLimits
from controllers.references import (
    Reference,
    UnknownReferenceError,
    WaypointFileError,
    get_reference,
    load_waypoints,
    minimum_energy_spline,
    nominal_inputs,
    reference_names,
    reference_within_limits,
    suite_names,
    within_limits,
)
from controllers.references.paper import (
    REF1_TIMES_S,
    REF1_WAYPOINTS_M,
    REF3_RATE_RAD_S,
    REF4_RATE_RAD_S,
)
from controllers.references.spline import spline_energy

ALL = reference_names()


def _finite_difference_error(reference: Reference, h: float = 1e-4) -> tuple[float, float]:
    """Largest |central difference - analytic| of velocity and acceleration inside the span."""
    t = np.linspace(0.05, reference.duration_s - 0.05, 997)
    lo, mid, hi = reference.sample(t - h), reference.sample(t), reference.sample(t + h)
    velocity = (hi.position - lo.position) / (2 * h)
    acceleration = (hi.velocity - lo.velocity) / (2 * h)
    return (
        float(np.max(np.abs(velocity - mid.velocity))),
        float(np.max(np.abs(acceleration - mid.acceleration))),
    )


@pytest.mark.parametrize("name", ALL)
def test_every_reference_honours_the_interface(name: str) -> None:
    reference = get_reference(name)
    assert isinstance(reference, Reference)
    assert reference.name == name
    sample = reference.sample(np.array([0.0, 1.0, 2.5]))
    for array in (sample.position, sample.velocity, sample.acceleration):
        assert array.shape == (3, 3)
        assert np.all(np.isfinite(array))
    assert sample.xi.shape == (3, 6)
    assert reference.sample(1.0).position.shape == (1, 3)


@pytest.mark.parametrize("name", ["ref1", "ref3", "ref4"])
def test_derivatives_match_finite_differences(name: str) -> None:
    velocity_error, acceleration_error = _finite_difference_error(get_reference(name))
    assert velocity_error < 1e-6
    assert acceleration_error < 1e-6


@pytest.mark.parametrize("name", ALL)
def test_holds_a_hover_outside_its_span(name: str) -> None:
    reference = get_reference(name)
    before = reference.sample([-5.0, -0.1])
    after = reference.sample([reference.duration_s + 0.1, reference.duration_s + 9.0])
    start = reference.sample(0.0).position[0]
    end = reference.sample(reference.duration_s).position[0]
    np.testing.assert_allclose(before.position, [start, start], atol=1e-12)
    np.testing.assert_allclose(after.position, [end, end], atol=1e-12)
    for sample in (before, after):
        assert np.all(sample.velocity == 0.0) and np.all(sample.acceleration == 0.0)


def test_ref1_passes_through_the_papers_way_points() -> None:
    reference = get_reference("ref1")
    np.testing.assert_allclose(
        reference.sample(REF1_TIMES_S).position, REF1_WAYPOINTS_M, atol=1e-12
    )
    assert reference.duration_s == pytest.approx(30.0)
    np.testing.assert_allclose(REF1_TIMES_S, [(k - 1) * 30 / 8 for k in range(1, 10)])
    # the printed values are x 10 cm
    np.testing.assert_allclose(REF1_WAYPOINTS_M[2], [0.6, 0.0, 0.75])


def test_ref1_is_degree_7_and_starts_and_ends_in_hover() -> None:
    reference = get_reference("ref1")
    assert reference.position.k == 7  # "order 8" = degree 7
    ends = reference.sample([0.0, reference.duration_s])
    np.testing.assert_allclose(ends.velocity, 0.0, atol=1e-12)
    np.testing.assert_allclose(ends.acceleration, 0.0, atol=1e-12)
    np.testing.assert_allclose(
        nominal_inputs(reference, [0.0, 30.0]), [[GRAVITY, 0, 0]] * 2, atol=1e-9
    )


def test_ref1_is_smooth_to_the_sixth_derivative_at_the_way_points() -> None:
    spline = get_reference("ref1").position
    for order in range(1, 7):
        d = spline.derivative(order)
        for t_k in REF1_TIMES_S[1:-1]:
            left, right = d(t_k - 1e-9), d(t_k + 1e-9)
            scale = max(1.0, float(np.max(np.abs(d(REF1_TIMES_S)))))
            assert np.max(np.abs(left - right)) < 1e-5 * scale, (order, t_k)


def test_ref1_minimises_the_snap_energy() -> None:
    """Any admissible perturbation (vanishing at the constraints) raises the energy."""
    spline = get_reference("ref1").position
    knots, k = spline.t, spline.k
    n_coef = knots.size - k - 1
    from scipy.interpolate import BSpline

    basis = BSpline(knots, np.eye(n_coef), k)
    rows = [basis(REF1_TIMES_S)] + [basis.derivative(m)(REF1_TIMES_S[[0, -1]]) for m in (1, 2)]
    A = np.vstack(rows)
    null = np.linalg.svd(A)[2][A.shape[0] :].T  # coefficient directions keeping every constraint
    assert null.shape[1] == 2  # n + 6 coefficients, n + 4 constraints
    best = spline_energy(spline)
    rng = np.random.default_rng(3)
    for _ in range(20):
        delta = null @ rng.normal(size=(null.shape[1], 3)) * 1e-2
        other = BSpline(knots, spline.c + delta, k)
        np.testing.assert_allclose(other(REF1_TIMES_S), REF1_WAYPOINTS_M, atol=1e-9)
        assert spline_energy(other) > best


def test_ref1_inputs_respect_U() -> None:
    limits = InputLimits()
    reference = get_reference("ref1")
    assert reference_within_limits(reference, limits, step_s=0.005)
    u = nominal_inputs(reference, np.linspace(0.0, 30.0, 6001))
    # with a wide margin: the curve is gentle (tilt well under a degree)
    assert np.max(np.abs(u[:, 1:])) < 0.2 * limits.tilt_max_rad
    assert 0.9 * GRAVITY < np.min(u[:, 0]) and np.max(u[:, 0]) < 1.1 * GRAVITY


@pytest.mark.parametrize("yaw_rad", [0.0, 0.7, -2.0])
@pytest.mark.parametrize("name", ALL)
def test_every_papers_reference_has_nominal_inputs_in_U(name: str, yaw_rad: float) -> None:
    assert reference_within_limits(get_reference(name), InputLimits(), step_s=0.01, yaw_rad=yaw_rad)


def test_ref2_is_steps_through_ref1s_points_with_zero_derivatives() -> None:
    reference = get_reference("ref2")
    sample = reference.sample(REF1_TIMES_S + 1e-6)
    np.testing.assert_allclose(sample.position, REF1_WAYPOINTS_M)
    np.testing.assert_allclose(
        reference.sample(REF1_TIMES_S[1:] - 1e-6).position, REF1_WAYPOINTS_M[:-1]
    )
    t = np.linspace(-1, reference.duration_s + 1, 500)
    assert np.all(reference.sample(t).velocity == 0) and np.all(
        reference.sample(t).acceleration == 0
    )
    assert reference.duration_s == pytest.approx(30 + 30 / 8)


def test_ref3_is_the_papers_circle() -> None:
    reference = get_reference("ref3")
    t = np.linspace(0.0, reference.duration_s, 101)
    w = REF3_RATE_RAD_S
    expected = np.stack([0.5 * np.cos(w * t), 0.5 * np.sin(w * t), np.full_like(t, 0.3)], axis=1)
    np.testing.assert_allclose(reference.sample(t).position, expected, atol=1e-12)
    assert w == pytest.approx(0.3 * math.pi)
    acc = reference.sample(t).acceleration
    np.testing.assert_allclose(np.linalg.norm(acc, axis=1), 0.5 * w**2)


def test_ref4_is_the_papers_sinusoid() -> None:
    reference = get_reference("ref4")
    t = np.linspace(0.0, reference.duration_s, 101)
    w = REF4_RATE_RAD_S
    expected = np.stack(
        [0.5 * np.cos(w * t), 0.5 * np.sin(w * t), 0.5 * np.sin(0.5 * w * t) + 0.5], axis=1
    )
    np.testing.assert_allclose(reference.sample(t).position, expected, atol=1e-12)
    assert reference.duration_s == pytest.approx(30.0)  # one lap; stays above 0.5 m
    assert np.min(expected[:, 2]) >= 0.5 - 1e-12


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(2, 7),
    seed=st.integers(0, 2**16),
)
def test_random_way_points_are_interpolated_with_hover_ends(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.5, 5.0, size=n)) - 0.5
    points = rng.uniform(-1.0, 1.0, size=(n, 3))
    spline = minimum_energy_spline(times, points)
    np.testing.assert_allclose(spline(times), points, atol=1e-8)
    for m in (1, 2):
        np.testing.assert_allclose(spline.derivative(m)(times[[0, -1]]), 0.0, atol=1e-7)


def test_unknown_reference_name_is_a_clear_error() -> None:
    with pytest.raises(UnknownReferenceError, match=r"'ref5'.*ref1, ref2, ref3, ref4"):
        get_reference("ref5")
    with pytest.raises(UnknownReferenceError, match="does not exist"):
        get_reference("/nonexistent/points.csv")
    assert get_reference("REF3").name == "ref3"


# ----- way-point files -------------------------------------------------------------------------


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_csv_file_gives_the_same_smoothing_as_ref1(tmp_path: Path) -> None:
    lines = ["# Ref. 1 as a file", "t, x, y, z"]
    lines += [
        f"{t}, {x}, {y}, {z}" for t, (x, y, z) in zip(REF1_TIMES_S, REF1_WAYPOINTS_M, strict=True)
    ]
    path = _write(tmp_path, "mine.csv", "\n".join(lines) + "\n\n")
    reference = get_reference(path)
    assert reference.name == "mine"
    t = np.linspace(0, 30, 301)
    np.testing.assert_allclose(
        reference.sample(t).position, get_reference("ref1").sample(t).position, atol=1e-12
    )


def test_toml_file(tmp_path: Path) -> None:
    text = "\n".join(
        f"[[waypoint]]\nt = {t}\nposition = [{x}, {y}, {z}]\n"
        for t, (x, y, z) in [(0.0, (0, 0, 0.5)), (4, (0.5, 0.3, 0.6)), (9.5, (0.0, 0.0, 0.5))]
    )
    path = _write(tmp_path, "loop.toml", text)
    waypoints = load_waypoints(path)
    np.testing.assert_allclose(waypoints.times_s, [0, 4, 9.5])
    reference = get_reference(str(path))
    np.testing.assert_allclose(
        reference.sample([0, 4, 9.5]).position, waypoints.points_m, atol=1e-12
    )
    assert reference.duration_s == 9.5


@pytest.mark.parametrize(
    ("text", "line", "problem"),
    [
        ("t,x,y,z\n0,0,0,0.5\n2,0.1,0.1,0.5\n2,0.2,0,0.5\n", 4, "does not increase"),
        ("0,0,0,0.5\n3,0.1,0.1,0.5\n1,0.2,0,0.5\n", 3, "does not increase"),
        ("0,0,0,0.5\n# comment\n2,0.1,0.1\n", 3, "expected 4 columns"),
        ("0,0,0,0.5\n2,0.1,zero,0.5\n", 2, r"y = 'zero' is not a number"),
        ("0,0,0,0.5\n2,0.1,nan,0.5\n", 2, "not finite"),
        ("-1,0,0,0.5\n2,0.1,0,0.5\n", 1, "negative"),
    ],
)
def test_bad_csv_names_the_line_and_the_problem(
    tmp_path: Path, text: str, line: int, problem: str
) -> None:
    path = _write(tmp_path, "bad.csv", text)
    with pytest.raises(WaypointFileError, match=problem) as info:
        get_reference(path)
    assert info.value.line == line
    assert f"bad.csv:{line}:" in str(info.value)


def test_too_few_points_and_empty_files(tmp_path: Path) -> None:
    for text in ("t,x,y,z\n0,0,0,0.5\n", "", "# nothing\n"):
        with pytest.raises(WaypointFileError, match="too few way-points"):
            load_waypoints(_write(tmp_path, "few.csv", text))
    with pytest.raises(WaypointFileError, match="too few way-points"):
        load_waypoints(_write(tmp_path, "few.toml", "[[waypoint]]\nt = 0\nposition = [0, 0, 1]\n"))


FIRST = "[[waypoint]]\nt = 0\nposition = [0, 0, 1]\n"


@pytest.mark.parametrize(
    ("text", "line", "problem"),
    [
        (
            FIRST + "\n[[waypoint]]\nt = 0\nposition = [1, 0, 1]\n",
            5,
            "does not increase",
        ),
        ("[[waypoint]]\nt = 0\nposition = [0, 0]\n", 1, "must be a list"),
        (
            FIRST + "[[waypoint]]\nt = 1\nposition = [0, 'a', 1]\n",
            4,
            "y = 'a' is not a number",
        ),
        (
            FIRST + "[[waypoint]]\ntime = 1\nposition = [0, 0, 1]\n",
            4,
            "needs exactly",
        ),
        ("[[waypoint]]\nt = 0\nposition = [0, 0, 1]\n[[waypoint]]\nt = = 1\n", 5, "not valid TOML"),
    ],
)
def test_bad_toml_names_the_line_and_the_problem(
    tmp_path: Path, text: str, line: int, problem: str
) -> None:
    with pytest.raises(WaypointFileError, match=problem) as info:
        load_waypoints(_write(tmp_path, "bad.toml", text))
    assert info.value.line == line


def test_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(WaypointFileError, match="unknown suffix"):
        load_waypoints(_write(tmp_path, "points.txt", "0,0,0,0\n1,0,0,0\n"))


def test_within_limits_checks_each_bound() -> None:
    limits = InputLimits()
    r = limits.roll_max_rad
    u = np.array(
        [
            [GRAVITY, 0, 0],
            [-0.1, 0, 0],
            [limits.thrust_max + 0.1, 0, 0],
            [GRAVITY, 1.01 * r, 0],
            [GRAVITY, 0, -1.01 * r],
        ]
    )
    assert within_limits(u, limits).tolist() == [True, False, False, False, False]


# ----- the aggressive suite -------------------------------------------------------------------


@pytest.mark.parametrize("name", ["fig8-slow", "fig8-medium", "fig8-fast", "circle-fast", "zigzag"])
def test_aggressive_references_peak_at_their_share_of_the_tilt_limit(name) -> None:
    from controllers.references.aggressive import FIG8_SHARES, TILT_ACCEL_M_S2

    ref = get_reference(name)
    s = ref.sample(np.linspace(0.0, ref.duration_s, 20001))
    peak = float(np.max(np.linalg.norm(s.acceleration[:, :2], axis=1)))
    share = FIG8_SHARES.get(name, 0.95)
    assert peak == pytest.approx(share * TILT_ACCEL_M_S2, rel=0.01)
    assert TILT_ACCEL_M_S2 == pytest.approx(1.7298, abs=1e-4)


@pytest.mark.parametrize("name", suite_names("aggressive"))
def test_aggressive_references_start_and_end_in_a_smooth_hover(name) -> None:
    ref = get_reference(name)
    t = np.arange(-0.5, ref.duration_s + 0.5, 0.001)
    s = ref.sample(t)
    for end in (0, -1):
        assert np.allclose(s.velocity[end], 0.0) and np.allclose(s.acceleration[end], 0.0)
    # derivatives are those of the position (no jumps anywhere: the ramps are smooth)
    np.testing.assert_allclose(np.gradient(s.position, t, axis=0), s.velocity, atol=2e-3)
    np.testing.assert_allclose(np.gradient(s.velocity, t, axis=0), s.acceleration, atol=2e-2)
    assert np.max(np.abs(np.diff(s.acceleration, axis=0))) < 0.03  # per ms: jerk < 30 m/s^3
    assert np.all(s.position[:, 2] >= 0.5) and np.all(np.abs(s.position[:, :2]) <= 1.5)


def test_the_suites_are_named() -> None:
    assert suite_names("paper") == ("ref1", "ref2", "ref3", "ref4")
    assert suite_names("aggressive")[0] == "fig8-slow"
    with pytest.raises(UnknownReferenceError, match="suite"):
        suite_names("acrobatic")
