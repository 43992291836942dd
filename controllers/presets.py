"""The paper's control parameters, Table III (``tab:paras``), as named presets.

One preset per reference (``ref1`` .. ``ref4``) and controller (``fbmpc``, ``pwampc``),
named ``"<reference>-<controller>"``, e.g. ``"ref2-fbmpc"``. ``Q`` weighs the state
``xi = (x, y, z, x', y', z')``; FB-MPC's ``R`` weighs the flat input ``v``, PWA-MPC's
``R`` weighs ``u = (T, roll, pitch)``. Every value is Table III's; the sample time and
horizon are shared by both controllers of a reference in the table.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from controllers.errors import ParameterError


@dataclass(frozen=True)
class MPCPreset:
    """Weights, sample time and horizon of one Table III row.

    Attributes
    ----------
    reference
        ``"ref1"`` .. ``"ref4"``.
    controller
        ``"fbmpc"`` or ``"pwampc"``.
    Q_diag
        ``(6,)`` diagonal of ``Q`` on ``(x, y, z, x', y', z')``.
    R_diag
        ``(3,)`` diagonal of ``R`` (on ``v`` for FB-MPC, on ``(T, roll, pitch)`` for PWA).
    ts
        Sample time (s).
    horizon
        ``Np``.
    """

    reference: str
    controller: str
    Q_diag: tuple[float, float, float, float, float, float]
    R_diag: tuple[float, float, float]
    ts: float
    horizon: int

    @property
    def name(self) -> str:
        """``"<reference>-<controller>"``."""
        return f"{self.reference}-{self.controller}"

    @property
    def Q(self) -> NDArray[np.float64]:
        """``(6, 6)`` state weight."""
        return np.diag(self.Q_diag)

    @property
    def R(self) -> NDArray[np.float64]:
        """``(3, 3)`` input weight."""
        return np.diag(self.R_diag)


_ROWS = (
    # Table III, Ref.1 FB-MPC: Q = diag(35 I2, 50, 5 I3), R = I3, ts = 0.1 s, Np = 20
    MPCPreset("ref1", "fbmpc", (35, 35, 50, 5, 5, 5), (1, 1, 1), 0.1, 20),
    # Table III, Ref.1 PWA-MPC: Q = diag(35 I2, 50, 5 I3), R = diag(5, 75 I2), 0.1 s, 20
    MPCPreset("ref1", "pwampc", (35, 35, 50, 5, 5, 5), (5, 75, 75), 0.1, 20),
    # Table III, Ref.2 FB-MPC: Q = diag(50 I3, 5 I3), R = 5 I3, ts = 0.25 s, Np = 20
    MPCPreset("ref2", "fbmpc", (50, 50, 50, 5, 5, 5), (5, 5, 5), 0.25, 20),
    # Table III, Ref.2 PWA-MPC: Q = diag(50 I3, 5 I3), R = diag(5, 75 I2), 0.25 s, 20
    MPCPreset("ref2", "pwampc", (50, 50, 50, 5, 5, 5), (5, 75, 75), 0.25, 20),
    # Table III, Ref.3 FB-MPC: Q = diag(180 I3, 10 I3), R = 5 I3, ts = 0.2 s, Np = 10
    MPCPreset("ref3", "fbmpc", (180, 180, 180, 10, 10, 10), (5, 5, 5), 0.2, 10),
    # Table III, Ref.3 PWA-MPC: Q = diag(50 I3, 5 I3), R = diag(5, 80 I2), 0.2 s, 10
    MPCPreset("ref3", "pwampc", (50, 50, 50, 5, 5, 5), (5, 80, 80), 0.2, 10),
    # Table III, Ref.4 FB-MPC: Q = diag(90 I3, 5 I3), R = 5 I3, ts = 0.25 s, Np = 20
    MPCPreset("ref4", "fbmpc", (90, 90, 90, 5, 5, 5), (5, 5, 5), 0.25, 20),
    # Table III, Ref.4 PWA-MPC: Q = diag(35 I2, 50, 5 I3), R = diag(5, 75 I2), 0.25 s, 20
    MPCPreset("ref4", "pwampc", (35, 35, 50, 5, 5, 5), (5, 75, 75), 0.25, 20),
)

PRESETS = MappingProxyType({row.name: row for row in _ROWS})
"""Every Table III preset by name (read-only)."""


def get_preset(name: str, controller: str | None = None) -> MPCPreset:
    """The preset ``name`` (``"ref2-fbmpc"``), or ``get_preset("ref2", "fbmpc")``.

    Raises
    ------
    ParameterError
        For an unknown name, listing the known ones.
    """
    key = name if controller is None else f"{name}-{controller}"
    try:
        return PRESETS[key]
    except KeyError:
        raise ParameterError(
            f"unknown MPC preset {key!r}; known presets: {', '.join(PRESETS)}"
        ) from None


def retimed(
    preset: MPCPreset, rate_hz: float | None = None, horizon_s: float | None = None
) -> MPCPreset:
    """``preset`` flown at ``rate_hz`` (Hz) with a preview of ``horizon_s`` (s).

    ``rate_hz`` changes ``ts`` to ``1 / rate_hz`` and keeps ``Q``, ``R`` and ``Np``, so
    the preview ``Np ts`` shrinks with the rate; ``horizon_s`` then sets
    ``Np = round(horizon_s / ts)`` (at least 1), so that a preset flown at another rate
    keeps the preview time it was tuned for (pass ``horizon_s = preset.ts *
    preset.horizon``). ``None`` (or 0) leaves each unchanged.

    Raises
    ------
    ParameterError
        A negative or non-finite rate or horizon, or ``Np`` above 1000.
    """
    ts, horizon = preset.ts, preset.horizon
    if rate_hz:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ParameterError(f"rate_hz = {rate_hz!r} must be a positive number (Hz)")
        ts = 1.0 / rate_hz
    if horizon_s:
        if not (math.isfinite(horizon_s) and horizon_s > 0.0):
            raise ParameterError(f"horizon_s = {horizon_s!r} must be a positive number (s)")
        horizon = max(1, round(horizon_s / ts))
        if horizon > 1000:
            raise ParameterError(
                f"horizon_s = {horizon_s!r} s at ts = {ts!r} s gives Np = {horizon} > 1000"
            )
    return dataclasses.replace(preset, ts=ts, horizon=horizon)
