r"""A Crazyflie's 16-bit thrust command to force and back: the vehicle profiles.

The station's thrust is the paper's mass-normalised :math:`T` (m/s^2). A Crazyflie takes
an unsigned 16-bit command ``c`` (cflib ``Commander.send_setpoint``'s ``thrust``). This
module maps one to the other through a :class:`ThrustModel` of the vehicle, so that the
largest :math:`T` the station may ask for (:attr:`ThrustModel.thrust_max_m_s2`) is what
the vehicle really produces.

The model (firmware >= 2026.04, battery compensation on, the default build)
---------------------------------------------------------------------------
``src/drivers/src/motors.c`` (``motorsCompensateBatteryVoltage``) of
bitcraze/crazyflie-firmware rescales each motor's command to a force,
``F_i = c_i / 65535 * THRUST_MAX``, returns 0 (motor off) when ``F_i < THRUST_MIN``, and
otherwise inverts Bitcraze's measured cubic fit of force against motor voltage to find
the PWM ratio ``V_motor(F_i) / V_battery`` that gives exactly that force whatever the
battery's charge. ``THRUST_MAX``, ``THRUST_MIN``, the fit and ``CF_MASS`` are in
``src/platform/interface/platform_defaults_cf2.h``; the measurements and the method are
in the firmware's ``docs/functional-areas/battery_compensation.md`` and Bitcraze's post
https://www.bitcraze.io/2025/10/keeping-thrust-consistent-as-the-battery-drains/. So the
collective force is linear in the command, one constant per profile:

.. math::
    F(c) = 4 \, \mathrm{THRUST\_MAX} \, c / 65535, \qquad T(c) = F(c) / m.

The legacy commander (``src/modules/src/crtp_commander_rpyt.c``) caps the command at
``MAX_THRUST = 60000`` and zeroes it below ``MIN_THRUST = 1000``, so
:math:`T_{max} = T(60000)`. The PID controller passes the setpoint's thrust through
(``controller_pid.c``: ``actuatorThrust = setpoint->thrust``), and the mixer
(``power_distribution_quadrotor.c``) adds the roll, pitch and yaw differentials on top of
it per motor, so ``c`` is the mean motor command.

The force is only what the battery can give: the compensation needs a motor voltage of
:meth:`ThrustModel.motor_voltage_v` at the motor's force (about 3.1 V for 0.12 N with the
2.1+ propellers), so a loaded battery below that delivers less than :math:`T_{max}`.

Profiles (every value cited)
----------------------------
- :data:`CRAZYFLIE_21`: Crazyflie 2.1 (brushed) with the 2.1+ propellers, firmware
  >= 2026.04: ``CF_MASS = 0.029`` kg, ``THRUST_MAX = 0.12`` N and ``THRUST_MIN =
  0.0128`` N per motor (``platform_defaults_cf2.h``, ``CONFIG_CRAZYFLIE_21_PLUS``).
  7.32e-6 N per count; hover at 38 843; :math:`T_{max}` = 15.15 m/s^2 (1.54 g).
- :data:`CRAZYFLIE_21_THRUST_UPGRADE`: with Bitcraze's thrust upgrade kit:
  ``CF_MASS = 0.0325`` kg, ``THRUST_MAX = 0.18`` N, ``THRUST_MIN = 0.0192`` N.
- :data:`CRAZYFLIE_21_FW_2025_02`: firmware <= 2025.02, whose compensation took the
  command as ``c / 65536 * 60`` grams of total thrust (``motors.c`` at tag 2024.10.2) and
  whose ``CF_MASS`` was 0.027 kg: :math:`T_{max}` = 19.95 m/s^2, about the paper's 2 g.

:data:`BITCRAZE_PWM_THRUST_G` is Bitcraze's measured table (2015, Crazyflie 2.0 motors and
propellers on a bench supply; ``docs/functional-areas/pwm-to-thrust.md``), kept as the
independent check that the profiles ask no more than the motors gave at full PWM.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

GRAM_FORCE_N = 9.80665e-3
"""N per gram-force (the standard gravity of ISO 80000-3)."""

COMMAND_FULL = 65535
"""The 16-bit command that means full force (``UINT16_MAX``)."""

RPYT_MAX_THRUST = 60000
"""``MAX_THRUST`` of ``crtp_commander_rpyt.c``: the legacy setpoint's cap."""

RPYT_MIN_THRUST = 1000
"""``MIN_THRUST`` of ``crtp_commander_rpyt.c``: commands below it become 0."""

VMOTOR_TO_THRUST_21_PLUS = (
    -0.02476537915958403,
    0.06523793527519485,
    -0.026792504967750107,
    0.006776789303971145,
)
"""Per-motor force (N) as a cubic in motor voltage (V), 2.1+ propellers, lowest power
first (``VMOTOR2THRUST0..3`` of ``platform_defaults_cf2.h``; Bitcraze's thrust stand)."""

VMOTOR_TO_THRUST_UPGRADE = (
    0.006728127583707208,
    0.01011557616217668,
    0.010263198062061085,
    0.0028358638322392503,
)
"""The same for the thrust upgrade kit."""

BITCRAZE_PWM_THRUST_G = (
    (0.0, 0.0),
    (6.25, 1.6),
    (12.5, 4.8),
    (18.75, 7.9),
    (25.0, 10.9),
    (31.25, 13.9),
    (37.5, 17.3),
    (43.75, 21.0),
    (50.0, 24.4),
    (56.25, 28.6),
    (62.5, 32.8),
    (68.75, 37.3),
    (75.0, 41.7),
    (81.25, 46.0),
    (87.5, 51.9),
    (93.75, 57.9),
)
"""Bitcraze's measured PWM duty (%) -> total thrust (g) of a Crazyflie 2.0, supply 4.01 V
sagging to 3.30 V (``docs/functional-areas/pwm-to-thrust.md``; its 43.75 % row is
printed "43.25")."""


class ThrustError(ValueError):
    """A thrust the model cannot turn into a command (not finite, negative, above T_max)."""


@dataclass(frozen=True)
class ThrustModel:
    """A vehicle's linear force-per-command model and its mass (module docstring).

    Attributes
    ----------
    name
        The profile's name.
    mass_kg
        Take-off mass, kg (the firmware's ``CF_MASS`` unless measured).
    force_per_count_n
        Collective force per command count, N (all motors together).
    motor_force_min_n
        Per-motor force below which the firmware switches the motor off, N (0: none).
    motors
        Number of motors.
    command_cap
        Largest command the setpoint path passes (RPYT ``MAX_THRUST``).
    vmotor_to_thrust
        The measured cubic of per-motor force in motor voltage, lowest power first, or
        None when the profile's firmware has none.
    source
        Where the numbers come from.
    """

    name: str
    mass_kg: float
    force_per_count_n: float
    motor_force_min_n: float = 0.0
    motors: int = 4
    command_cap: int = RPYT_MAX_THRUST
    vmotor_to_thrust: tuple[float, float, float, float] | None = None
    source: str = ""

    def __post_init__(self) -> None:
        for key in ("mass_kg", "force_per_count_n"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"ThrustModel.{key} = {value!r} must be a positive number")
        if not 0 < self.command_cap <= COMMAND_FULL:
            raise ValueError(
                f"ThrustModel.command_cap = {self.command_cap!r} must lie in 1..{COMMAND_FULL}"
            )

    @property
    def thrust_per_count_m_s2(self) -> float:
        """Mass-normalised thrust of one command count, m/s^2."""
        return self.force_per_count_n / self.mass_kg

    @property
    def thrust_max_m_s2(self) -> float:
        """``T_max``: the mass-normalised thrust at the command cap, m/s^2."""
        return self.thrust_m_s2(self.command_cap)

    @property
    def thrust_min_m_s2(self) -> float:
        """The smallest non-zero thrust the motors make (below it they are off), m/s^2."""
        return self.motors * self.motor_force_min_n / self.mass_kg

    def force_n(self, command: int) -> float:
        """Collective force of ``command`` (all motors equal), N: 0 below the motors' minimum
        or the RPYT floor, the cap applied."""
        c = min(int(command), self.command_cap)
        if c < RPYT_MIN_THRUST:
            return 0.0
        force = c * self.force_per_count_n
        if force < self.motors * self.motor_force_min_n:
            return 0.0
        return force

    def thrust_m_s2(self, command: int) -> float:
        """Mass-normalised thrust of ``command``, m/s^2 (see :meth:`force_n`)."""
        return self.force_n(command) / self.mass_kg

    def command(self, thrust_m_s2: float) -> int:
        """The command nearest to ``thrust_m_s2`` in ``[0, thrust_max_m_s2]``.

        Exactly 0 for a zero thrust (the firmware's thrust lock opens on a 0). Raises
        :class:`ThrustError` for a value that is not finite, negative or above ``T_max``
        (beyond rounding): the station's boundary check refuses those first.
        """
        if not math.isfinite(thrust_m_s2) or thrust_m_s2 < 0.0:
            raise ThrustError(f"thrust = {thrust_m_s2!r} m/s^2 is not a finite value >= 0")
        counts = thrust_m_s2 / self.thrust_per_count_m_s2
        if counts > self.command_cap + 0.5:
            raise ThrustError(
                f"thrust = {thrust_m_s2!r} m/s^2 exceeds T_max = "
                f"{self.thrust_max_m_s2!r} m/s^2 of {self.name}"
            )
        return min(self.command_cap, round(counts))

    @property
    def hover_command(self) -> int:
        """The command that holds the mass against gravity (9.81 m/s^2)."""
        return self.command(9.81)

    def motor_voltage_v(self, motor_force_n: float) -> float | None:
        """Motor voltage that gives ``motor_force_n`` per motor by the measured cubic, V;
        None without a cubic. The battery must hold at least this under load."""
        if self.vmotor_to_thrust is None:
            return None
        a0, a1, a2, a3 = self.vmotor_to_thrust
        lo, hi = 0.0, 10.0  # the cubic rises over the motors' range: bisect it
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if a0 + mid * (a1 + mid * (a2 + mid * a3)) < motor_force_n:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)


CRAZYFLIE_21 = ThrustModel(
    name="crazyflie-2.1",
    mass_kg=0.029,  # kg, CF_MASS
    force_per_count_n=4 * 0.12 / COMMAND_FULL,  # N/count, 4 x THRUST_MAX / 65535
    motor_force_min_n=0.012817578393224994,  # N per motor, THRUST_MIN
    vmotor_to_thrust=VMOTOR_TO_THRUST_21_PLUS,
    source="crazyflie-firmware >= 2026.04, platform_defaults_cf2.h (2.1+ propellers), "
    "motors.c motorsCompensateBatteryVoltage",
)
"""Crazyflie 2.1, 2.1+ propellers, firmware >= 2026.04 (module docstring)."""

CRAZYFLIE_21_THRUST_UPGRADE = ThrustModel(
    name="crazyflie-2.1-thrust-upgrade",
    mass_kg=0.0325,  # kg, CF_MASS with CONFIG_CRAZYFLIE_THRUST_UPGRADE_KIT
    force_per_count_n=4 * 0.18 / COMMAND_FULL,  # N/count, 4 x THRUST_MAX / 65535
    motor_force_min_n=0.01922636758983749,  # N per motor, THRUST_MIN
    vmotor_to_thrust=VMOTOR_TO_THRUST_UPGRADE,
    source="crazyflie-firmware >= 2026.04, platform_defaults_cf2.h (thrust upgrade kit)",
)
"""Crazyflie 2.1 with the thrust upgrade kit, firmware >= 2026.04."""

CRAZYFLIE_21_FW_2025_02 = ThrustModel(
    name="crazyflie-2.1-fw-2025.02",
    mass_kg=0.027,  # kg, CF_MASS up to 2024.10
    force_per_count_n=60.0 * GRAM_FORCE_N / 65536,  # N/count: c / 65536 * 60 g
    source="crazyflie-firmware <= 2025.02, motors.c motorsCompensateBatteryVoltage "
    "(t = c / 65536 * 60 g)",
)
"""Crazyflie 2.1 on firmware up to 2025.02 (the paper's era: T_max about 2 g)."""

PROFILES = {m.name: m for m in (CRAZYFLIE_21, CRAZYFLIE_21_THRUST_UPGRADE, CRAZYFLIE_21_FW_2025_02)}
"""The thrust models by name."""
