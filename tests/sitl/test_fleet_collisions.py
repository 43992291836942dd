"""The fleet's sphere collisions as a pure class: positions and time in, collisions out."""

from __future__ import annotations

import numpy as np
import pytest

from sitl.fleet_collisions import Collision, CollisionMonitor


def _at(*xs: float) -> list[np.ndarray]:
    return [np.array([x, 0.0, -1.0]) for x in xs]


def test_a_contact_is_recorded_once_while_it_lasts():
    m = CollisionMonitor(["v1", "v2"], radius_m=0.1)
    assert m.update(0.0, _at(0.0, 0.5), [True, True]) == []
    new = m.update(0.01, _at(0.0, 0.15), [True, True])
    assert new == [Collision(0.01, ("v1", "v2"), pytest.approx(0.15))]
    assert m.update(0.02, _at(0.0, 0.05), [True, True]) == []  # still touching
    assert m.update(0.03, _at(0.0, 0.0), [False, False]) == []  # fell, on the floor
    assert len(m.collisions) == 1
    # apart, then touching again in the air: a second collision
    assert m.update(0.04, _at(0.0, 0.3), [True, True]) == []
    assert [c.t_s for c in m.update(0.05, _at(0.0, 0.1), [True, False])] == [0.05]
    assert len(m.collisions) == 2


def test_the_contact_distance_is_the_sum_of_the_radii():
    m = CollisionMonitor(["a", "b"], radius_m=0.25)
    assert m.update(0.0, _at(0.0, 0.5), [True, True]) == []  # exactly touching is apart
    assert len(m.update(0.01, _at(0.0, 0.4999), [True, True])) == 1


def test_vehicles_on_the_floor_touching_do_not_collide_until_one_lifts_off():
    m = CollisionMonitor(["v1", "v2"], radius_m=0.1)
    assert m.update(0.0, _at(0.0, 0.1), [False, False]) == []
    assert m.min_separation_m is None  # never two airborne
    assert len(m.update(0.01, _at(0.0, 0.1), [False, True])) == 1


def test_min_separation_counts_only_pairs_both_airborne():
    m = CollisionMonitor(["v1", "v2", "v3"], radius_m=0.1)
    m.update(0.0, _at(0.0, 0.3, 2.0), [False, True, True])  # v1-v2 close, v1 grounded
    assert m.min_separation_m == pytest.approx(1.7)
    m.update(0.01, _at(0.0, 1.0, 1.6), [True, True, True])
    assert m.min_separation_m == pytest.approx(0.6)
    m.update(0.02, _at(0.0, 1.0, 5.0), [True, True, True])
    assert m.min_separation_m == pytest.approx(0.6)  # the smallest, not the last
    assert m.report() == {"collisions": [], "min_separation_m": m.min_separation_m, "vehicles": 3}


def test_every_pair_is_watched_in_fleet_order():
    m = CollisionMonitor(["a", "b", "c"], radius_m=0.1)
    new = m.update(1.0, _at(0.0, 5.0, 0.1), [True, True, True])
    assert [c.bodies for c in new] == [("a", "c")]
    assert m.report()["collisions"] == [
        {"t_s": 1.0, "bodies": ["a", "c"], "distance_m": pytest.approx(0.1)}
    ]


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="radius_m = 0"):
        CollisionMonitor(["a", "b"], 0.0)
    with pytest.raises(ValueError, match="each once"):
        CollisionMonitor(["a", "a"], 0.1)
    with pytest.raises(ValueError, match="2 positions and 3 airborne flags for 2 bodies"):
        CollisionMonitor(["a", "b"], 0.1).update(0.0, _at(0.0, 1.0), [True] * 3)
