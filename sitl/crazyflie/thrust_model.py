"""A Crazyflie's 16-bit thrust command to force, as the firmware maps it.

Chain (bitcraze/crazyflie-firmware): the setpoint's thrust (0..65535) becomes the PID
controller's ``control.thrust``, the mixer adds the attitude terms per motor
(``src/modules/src/power_distribution_quadrotor.c``), and with battery compensation on
(``CONFIG_ENABLE_THRUST_BAT_COMPENSATED``, the default) firmware >= 2026.04 makes each
motor produce ``cmd / 65535 * THRUST_MAX`` newtons whatever the battery voltage
(``src/drivers/src/motors.c`` ``motorsCompensateBatteryVoltage``; the constants in
``src/platform/interface/platform_defaults_cf2.h``, "2.1+ propellers"), and turns a
motor off below ``THRUST_MIN``. The plant takes collective thrust only, so the
attitude terms of the mixer (zero on average) are left out.

Sources of the numbers:

[fw-cf2]   ``platform_defaults_cf2.h`` at firmware 2026.08: ``THRUST_MAX`` 0.12 N,
           ``THRUST_MIN`` 0.0128 N per motor; ``CF_MASS`` 0.029 kg.
[fw-2025]  The same file at 2025.09 - 2025.12: ``THRUST_MAX`` 0.1125 N, ``THRUST_MIN`` 0.02 N.
[fw-rpyt]  ``src/modules/src/crtp_commander_rpyt.c``: ``MIN_THRUST`` 1000, ``MAX_THRUST``
           60000 for the legacy setpoint.

Derived (so a reader can check): a Crazyflie 2.1 at 0.029 kg has at most 4 x 0.12 N =
0.48 N = 16.55 m/s^2 (1.69 g); it hovers at ``65535 * 0.029 * 9.81 / 0.48`` = 38 842,
and the legacy setpoint's cap 60000 gives 0.439 N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

COMMAND_MAX = 65535
"""The largest 16-bit thrust command."""


@dataclass(frozen=True)
class ThrustModel:
    """Force per thrust command of one Crazyflie type (SI units; sources above).

    Attributes
    ----------
    name : str
        The model's name (:data:`THRUST_MODELS` key).
    mass_kg : float
        kg, the vehicle's mass (the force becomes an acceleration with it).
    motors : int
        Number of motors.
    motor_thrust_max_n : float
        N, one motor's force at command 65535 (``THRUST_MAX``).
    motor_thrust_min_n : float
        N, below this force a motor is off (``THRUST_MIN``).
    rpyt_thrust_min, rpyt_thrust_max : int
        The legacy setpoint's floor (below: 0) and cap (``MIN_THRUST``, ``MAX_THRUST``).
    """

    name: str
    mass_kg: float = 0.029  # [fw-cf2] CF_MASS
    motors: int = 4
    motor_thrust_max_n: float = 0.12  # [fw-cf2] THRUST_MAX, "2.1+ propellers"
    motor_thrust_min_n: float = 0.0128  # [fw-cf2] THRUST_MIN
    rpyt_thrust_min: int = 1000  # [fw-rpyt] MIN_THRUST
    rpyt_thrust_max: int = 60000  # [fw-rpyt] MAX_THRUST

    def __post_init__(self) -> None:
        if not (
            self.mass_kg > 0
            and self.motors > 0
            and self.motor_thrust_max_n > 0
            and 0 <= self.motor_thrust_min_n < self.motor_thrust_max_n
        ):
            raise ValueError(
                f"ThrustModel {self.name!r}: masses and forces must be positive "
                "and THRUST_MIN below THRUST_MAX"
            )

    def motor_force_n(self, command: float) -> float:
        """N, one motor's force at ``command`` (clipped to 0..65535; off below the minimum)."""
        force = min(max(command, 0.0), COMMAND_MAX) / COMMAND_MAX * self.motor_thrust_max_n
        return force if force >= self.motor_thrust_min_n else 0.0

    def acceleration(self, command: float) -> float:
        """m/s^2, the mass-normalised collective thrust at ``command`` on every motor."""
        return self.motors * self.motor_force_n(command) / self.mass_kg

    @property
    def acceleration_max(self) -> float:
        """m/s^2 at command 65535."""
        return self.acceleration(COMMAND_MAX)

    def command_for(self, acceleration: float) -> int:
        """The command (0..65535) whose thrust is closest to ``acceleration`` (m/s^2)."""
        if not math.isfinite(acceleration) or acceleration <= 0:
            return 0
        force = acceleration * self.mass_kg / self.motors
        return min(COMMAND_MAX, round(force / self.motor_thrust_max_n * COMMAND_MAX))


CF21_BRUSHED = ThrustModel(name="cf21")
"""Crazyflie 2.1(+) with the 2.1+ propellers, firmware >= 2026.04 [fw-cf2]."""

CF21_FW2025 = ThrustModel(name="cf21-fw2025", motor_thrust_max_n=0.1125, motor_thrust_min_n=0.02)
"""The same vehicle under firmware 2025.09 - 2025.12 [fw-2025]."""

THRUST_MODELS: MappingProxyType[str, ThrustModel] = MappingProxyType(
    {m.name: m for m in (CF21_BRUSHED, CF21_FW2025)}
)
"""The bundled thrust models by name."""
