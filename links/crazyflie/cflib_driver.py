"""cflib itself, for the Crazyflie link: the optional import, the URIs its drivers take,
and where it caches the vehicles' tables of contents.

Why a module of its own: cflib is an optional dependency (``gs[crazyflie]``), imported
only when a link connects (:func:`load_cflib`), so that the rest of the station, and
of :mod:`links.crazyflie`, works without it; everything that knows cflib's
installation (its import, its URI schemes, its cache) is here.
"""

from __future__ import annotations

import os
from typing import Any

from links.vehicle import LinkError

URI_SCHEMES = ("radio://", "udp://", "usb://", "tcp://")
"""The cflib link drivers a URI may name."""


def default_toc_cache() -> str | None:
    """``$XDG_CACHE_HOME/gs/cflib-toc`` (``~/.cache/...``), made if missing; None when it
    cannot be made."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    path = os.path.join(base, "gs", "cflib-toc")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None
    return path


def load_cflib() -> tuple[Any, Any, Any]:
    """``(cflib.crtp, Crazyflie, LogConfig)``; LinkError naming the extra when cflib is
    not installed."""
    try:
        import cflib.crtp
        from cflib.crazyflie import Crazyflie
        from cflib.crazyflie.log import LogConfig
    except ImportError as exc:  # the optional dependency
        raise LinkError(
            f"the crazyflie backend needs cflib>=0.1.32 (pip install 'gs[crazyflie]'): {exc}"
        ) from exc
    return cflib.crtp, Crazyflie, LogConfig
