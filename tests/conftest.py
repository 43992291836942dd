"""The suite's plugins, for every test: the boundary and bind audits
(:mod:`tests.support.audit`) and the shared fixtures (:mod:`tests.support.fixtures`).

The constraint-set cache of every test and every child it starts is the one the session
found (``$FBMPC_GS_CACHE``, else the user's, :func:`groundstation.set_cache.default_cache_dir`):
the Crazyflie tests point ``XDG_CACHE_HOME`` at a directory of their own for cflib's TOC
cache, which would otherwise move the set cache too and have each of their stations
compute its set afresh (seconds each). The cache writes its entries atomically, so
parallel workers share it safely.
"""

import os

import pytest

from groundstation.set_cache import default_cache_dir

pytest_plugins = ["tests.support.audit", "tests.support.fixtures"]

SET_CACHE_ENV = "FBMPC_GS_CACHE"


def pytest_configure(config: pytest.Config) -> None:
    os.environ.setdefault(SET_CACHE_ENV, str(default_cache_dir()))
