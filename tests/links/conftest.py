"""Fixtures: SITL processes (stopped at teardown) and links to them (closed at teardown)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from tests.links.sitl_process import SitlProcess, start_sitl


@pytest.fixture
def sitl() -> Iterator[Callable[..., SitlProcess]]:
    """``sitl(*args)`` starts a SITL process; every one is stopped at teardown."""
    running: list[SitlProcess] = []

    def start(*args: str) -> SitlProcess:
        process = start_sitl(*args)
        running.append(process)
        return process

    yield start
    for process in running:
        process.stop()


@pytest.fixture
def closing() -> Iterator[Callable]:
    """``closing(obj)`` returns ``obj`` and calls ``obj.close()`` at teardown."""
    opened = []

    def register(obj):
        opened.append(obj)
        return obj

    yield register
    for obj in reversed(opened):
        obj.close()
