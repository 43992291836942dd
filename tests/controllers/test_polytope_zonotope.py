"""Polytopes in H- and V-form, zonotopes (eq:zono_def, eq:list_ver, eq:vol)."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from controllers.errors import GeometryError
from controllers.polytope import Polytope
from controllers.zonotope import Zonotope, zonotope_volume


def test_box_has_six_facets_and_eight_vertices():
    box = Polytope.box([-1, -2, -3], [1, 2, 3])
    assert (box.n_inequalities, box.n_vertices) == (6, 8)
    assert box.volume == pytest.approx(48.0)
    assert np.allclose(np.linalg.norm(box.A, axis=1), 1.0)


def test_coplanar_facets_are_merged_and_points_on_faces_are_not_vertices():
    grid = np.array(list(itertools.product(np.linspace(-1, 1, 5), repeat=3)))
    cube = Polytope.from_vertices(grid)
    assert (cube.n_inequalities, cube.n_vertices) == (6, 8)


def test_h_form_and_v_form_round_trip():
    rng = np.random.default_rng(0)
    poly = Polytope.from_vertices(rng.normal(size=(40, 3)))
    again = Polytope.from_halfspaces(poly.A, poly.b)
    assert again.volume == pytest.approx(poly.volume, rel=1e-9)
    assert again.n_inequalities == poly.n_inequalities
    assert again.n_vertices == poly.n_vertices


def test_membership_and_margin():
    box = Polytope.box([-1, -1, -1], [1, 1, 1])
    assert box.contains([[0, 0, 0], [1, 1, 1], [1.01, 0, 0]]).tolist() == [True, True, False]
    assert box.margin([0.5, 0.0, 0.0]) == pytest.approx(0.5)
    assert box.margin([1.5, 0.0, 0.0]) == pytest.approx(-0.5)


def test_degenerate_inputs_are_errors():
    with pytest.raises(GeometryError):
        Polytope.from_vertices(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]))
    with pytest.raises(GeometryError, match="no interior"):
        Polytope.from_halfspaces(np.array([[1.0, 0, 0], [-1.0, 0, 0]]), np.array([-1.0, -1.0]))
    with pytest.raises(GeometryError, match="do not bound"):
        Polytope.from_halfspaces(np.array([[1.0, 0, 0], [-1.0, 0, 0]]), np.array([1.0, 1.0]))


generators = st.integers(3, 6).flatmap(
    lambda n: st.lists(
        st.lists(st.floats(-2, 2, allow_nan=False), min_size=3, max_size=3),
        min_size=n,
        max_size=n,
    )
)


@settings(max_examples=80, deadline=None)
@given(cols=generators, delta=st.lists(st.floats(0.1, 2.0), min_size=6, max_size=6))
def test_zonotope_volume_formula_equals_hull_volume(cols, delta):
    G = np.array(cols).T
    if np.linalg.matrix_rank(G, tol=1e-3) < 3 or np.abs(np.linalg.svd(G)[1]).min() < 1e-2:
        return  # flat zonotopes have no 3-D hull to compare with
    z = Zonotope(G, np.array([0.3, -1.0, 2.0])).scaled(delta[: G.shape[1]])
    hull = ConvexHull(z.vertex_candidates)
    assert z.volume == pytest.approx(hull.volume, rel=1e-7)
    # Every vertex of the hull is one of the candidates E(Z) of eq:list_ver.
    assert set(hull.vertices) <= set(range(len(z.vertex_candidates)))


def test_volume_needs_the_factor_two_to_the_d():
    # The unit cube [-1, 1]^3 = Z(I, 0) has volume 8, the paper's eq:vol as printed gives 1.
    assert zonotope_volume(np.eye(3)) == pytest.approx(8.0)


def test_zonotope_membership():
    z = Zonotope(np.array([[1.0, 0, 0, 1], [0, 1.0, 0, 1], [0, 0, 1.0, 0]]), np.zeros(3))
    assert z.contains([2.0, 2.0, 1.0])
    assert not z.contains([2.0, -2.0, 0.0])
