"""Fixtures every test may use (a plugin ``tests/conftest.py`` registers).

- ``sitl(*args)``: a ``python -m sitl`` child, ready (its READY line read), stopped at
  teardown;
- ``closing(obj)``: ``obj``, closed (``obj.close()``) at teardown, the last first.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from groundstation.flight.sitl_process import SitlProcess
from tests.support.processes import start_sitl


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
