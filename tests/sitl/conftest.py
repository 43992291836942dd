"""Fixtures: in-process SITLs (:mod:`tests.support.sim`) and raw MAVLink peers
(:mod:`tests.support.raw_gcs`), stopped and closed at teardown."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from sitl.config import SitlConfig
from tests.support.raw_gcs import RawGcs
from tests.support.sim import RunningSim, free_config


@pytest.fixture
def start_sim() -> Iterator[Callable[..., RunningSim]]:
    """Start SITLs (``start_sim(config)``); every one is stopped at teardown."""
    running: list[RunningSim] = []

    def start(config: SitlConfig | None = None, **kwargs) -> RunningSim:
        r = RunningSim(config or free_config(), **kwargs)
        running.append(r)
        return r

    yield start
    for r in running:
        r.close()


@pytest.fixture
def gcs_factory() -> Iterator[Callable[[int], RawGcs]]:
    """Raw MAVLink peers (``gcs_factory(port)``), closed at teardown."""
    peers: list[RawGcs] = []

    def make(port: int) -> RawGcs:
        g = RawGcs(port)
        peers.append(g)
        return g

    yield make
    for g in peers:
        g.close()
