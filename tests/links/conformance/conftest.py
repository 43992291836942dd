"""The suites' fixtures: a connected link per vehicle-link backend, a pose source per
pose-source backend (:mod:`tests.links.conformance.backends` lists both)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from links.mocap.pose import PoseSource
from links.vehicle import VehicleLink
from tests.links.conformance.backends import POSE_SOURCES, VEHICLE_LINKS, LinkBackend, PoseBackend
from tests.support.waits import WAIT_S


def _require(module: str | None, backend: str) -> None:
    if module is not None:
        pytest.importorskip(
            module, reason=f"the {backend} backend needs {module}, which is not installed"
        )


@pytest.fixture(params=VEHICLE_LINKS, ids=lambda b: b.name)
def vehicle_link(request: pytest.FixtureRequest, sitl: Callable, closing: Callable) -> VehicleLink:
    """A link of one backend, connected to its own SITL child (both gone at teardown)."""
    backend: LinkBackend = request.param
    _require(backend.requires, backend.name)
    running = sitl(*backend.sitl_options())
    link = closing(backend.make_link(running))
    assert link.connect(WAIT_S), f"{backend.name}: no vehicle within {WAIT_S} s"
    return link


@pytest.fixture(params=POSE_SOURCES, ids=lambda b: b.name)
def pose_source(
    request: pytest.FixtureRequest, sitl: Callable, closing: Callable, tmp_path: Path
) -> PoseSource:
    """A pose source of one backend, not yet connected (closed at teardown)."""
    backend: PoseBackend = request.param
    _require(backend.requires, backend.name)
    return closing(backend.make_source(sitl, tmp_path))
