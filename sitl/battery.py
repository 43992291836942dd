"""A simulated battery that runs down with the thrust it delivers.

Model: a constant idle current plus a current proportional to the normalised
thrust, drawn from ``capacity_mah``; the cell voltage falls linearly from
``full_cell_v`` to ``empty_cell_v`` with the charge used (a LiPo's plateau, no sag).
Crazyflie 2.1 defaults: 1S 250 mAh LiPo, about 7 min hover [Bitcraze product page],
so at hover (thrust 0.5) the current is about 250 mAh / (7/60 h) = 2.1 A.
``drain_factor`` > 1 runs it down faster (a fault knob).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class BatteryParams:
    """Parameters of :class:`Battery` (units in the names)."""

    capacity_mah: float = 250.0  # Crazyflie 2.1 stock LiPo [Bitcraze]
    cells: int = 1
    full_cell_v: float = 4.2  # LiPo fully charged
    empty_cell_v: float = 3.3  # LiPo at its usable end
    idle_current_a: float = 0.1  # electronics, radio [assumed]
    current_at_full_thrust_a: float = 4.0  # ~2 A at hover, see module docstring [assumed]
    drain_factor: float = 1.0  # fault knob: multiplies every current
    initial_fraction: float = 1.0  # state of charge at start, 0..1

    def __post_init__(self) -> None:
        if not self.capacity_mah > 0.0:
            raise ValueError(f"BatteryParams.capacity_mah = {self.capacity_mah!r} must be > 0")
        if not self.drain_factor >= 0.0:
            raise ValueError(f"BatteryParams.drain_factor = {self.drain_factor!r} must be >= 0")
        if not 0.0 <= self.initial_fraction <= 1.0:
            raise ValueError(
                f"BatteryParams.initial_fraction = {self.initial_fraction!r} is outside [0, 1]"
            )
        if self.cells < 1:
            raise ValueError(f"BatteryParams.cells = {self.cells!r} must be >= 1")


class Battery:
    """The state of charge, advanced by :meth:`drain`."""

    def __init__(self, params: BatteryParams | None = None) -> None:
        self.params = params or BatteryParams()
        self._used_mah = (1.0 - self.params.initial_fraction) * self.params.capacity_mah
        self._current_a = self.params.idle_current_a

    @property
    def fraction(self) -> float:
        """Remaining charge, 0..1."""
        return max(0.0, 1.0 - self._used_mah / self.params.capacity_mah)

    @property
    def voltage_v(self) -> float:
        """Pack voltage, V."""
        p = self.params
        return p.cells * (p.empty_cell_v + (p.full_cell_v - p.empty_cell_v) * self.fraction)

    @property
    def current_a(self) -> float:
        """The current drawn during the last :meth:`drain`, A."""
        return self._current_a

    @property
    def consumed_mah(self) -> float:
        """Charge used since full, mAh."""
        return self._used_mah

    def drain(self, duration_s: float, thrust_norm: float, armed: bool) -> None:
        """Draw current for ``duration_s`` at normalised thrust ``thrust_norm``."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"duration_s = {duration_s!r} is not a non-negative time")
        p = self.params
        motor = p.current_at_full_thrust_a * thrust_norm if armed else 0.0
        self._current_a = (p.idle_current_a + motor) * p.drain_factor
        self._used_mah = min(p.capacity_mah, self._used_mah + self._current_a * duration_s / 3.6)
