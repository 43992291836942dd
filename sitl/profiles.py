"""Vehicle profiles: the physical parameters of the simulated quadcopter, as data.

Each value carries its unit and where it comes from, as rotorpy's
``vehicles/crazyflie_params.py`` does. Sources cited below:

[rotorpy]  S. Folk et al., RotorPy, ``rotorpy/vehicles/crazyflie_params.py``
           (values from J. Förster, "System Identification of the Crazyflie 2.0
           Nano Quadrocopter", ETH Zürich, 2015, and Bitcraze's thrust measurements
           https://wiki.bitcraze.io/misc:investigations:thrust).
[design]   ``DESIGN.md`` of this project: normalised thrust 1.0 = ``T_max`` = 2 g, so
           0.5 hovers; the ground station's model uses these numbers.
[assumed]  An order-of-magnitude engineering estimate, not a measurement: change it
           when a measurement of the real set-up exists.

Derived numbers (so a reader can check them):

- Crazyflie maximum thrust: 4 rotors x 14.5 g-force at 2500 rad/s [rotorpy] =
  0.569 N on 0.030 kg = 18.97 m/s^2, i.e. 0.967 of the 2 g the station assumes,
  hence ``thrust_gain = 0.967`` (hover needs normalised thrust 0.517, not 0.5).
- Crazyflie linear drag: rotor drag ``k_d = 10.25e-7 kg/rad`` per rotor [rotorpy,
  Förster] times 4 rotors at the hover speed ``sqrt(0.030 * 9.81 / 4 / 2.3e-8) = 1789
  rad/s``, divided by 0.030 kg: 0.24 1/s.
- Crazyflie attitude response: rotorpy's attitude loop (``kp_att = 1030 1/s^2``,
  ``kd_att = 51 1/s``) closes a second-order loop with ``w_n = 32 rad/s``,
  ``zeta = 0.79``; its first-order equivalent ``2 zeta / w_n`` is 0.049 s.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

STANDARD_GRAVITY = 9.81
"""m/s^2, the value the paper and the station use (not 9.80665), so ``ideal`` matches."""


@dataclass(frozen=True)
class VehicleProfile:
    """Physical parameters of a simulated quadcopter (SI units; see each field).

    Attributes
    ----------
    name : str
        The profile's name (``PROFILES`` key).
    thrust_max : float
        m/s^2: mass-normalised thrust the *model* assigns to normalised thrust 1.0.
    g : float
        m/s^2: gravity, along +z of NED.
    attitude_time_constant_s : float
        s: first-order response of the attitude to the commanded attitude; 0 = at once.
    thrust_time_constant_s : float
        s: first-order motor lag of the collective thrust; 0 = at once.
    drag_per_s : float
        1/s: linear drag, ``a_drag = -drag_per_s * (velocity - wind)``.
    thrust_gain : float
        1: true thrust over modelled thrust (mass or motor mismatch); 1.0 is ideal.
    wind_ned : tuple of float
        m/s: mean wind velocity in NED.
    gust_std : float
        m/s: standard deviation of each NED gust component (Ornstein-Uhlenbeck).
    gust_time_constant_s : float
        s: correlation time of the gusts.
    pose_noise_pos_m : float
        m: standard deviation of the mocap position noise, per axis.
    pose_noise_rot_rad : float
        rad: standard deviation of the mocap attitude noise, per body axis.
    pose_latency_s : float
        s: age of a mocap pose when it is measured.
    internal_step_s : float
        s: the fixed RK4 step of the plant, independent of any caller's period.
    """

    name: str
    thrust_max: float = 2.0 * STANDARD_GRAVITY
    g: float = STANDARD_GRAVITY
    attitude_time_constant_s: float = 0.0
    thrust_time_constant_s: float = 0.0
    drag_per_s: float = 0.0
    thrust_gain: float = 1.0
    wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std: float = 0.0
    gust_time_constant_s: float = 1.0
    pose_noise_pos_m: float = 0.0
    pose_noise_rot_rad: float = 0.0
    pose_latency_s: float = 0.0
    internal_step_s: float = 0.002

    def __post_init__(self) -> None:
        checks = {
            "thrust_max": self.thrust_max > 0.0,
            "g": self.g > 0.0,
            "attitude_time_constant_s": self.attitude_time_constant_s >= 0.0,
            "thrust_time_constant_s": self.thrust_time_constant_s >= 0.0,
            "drag_per_s": self.drag_per_s >= 0.0,
            "thrust_gain": self.thrust_gain > 0.0,
            "gust_std": self.gust_std >= 0.0,
            "gust_time_constant_s": self.gust_time_constant_s > 0.0,
            "pose_noise_pos_m": self.pose_noise_pos_m >= 0.0,
            "pose_noise_rot_rad": self.pose_noise_rot_rad >= 0.0,
            "pose_latency_s": self.pose_latency_s >= 0.0,
            "internal_step_s": 0.0 < self.internal_step_s <= 0.02,
        }
        for field, ok in checks.items():
            if not ok:
                raise ValueError(
                    f"VehicleProfile {self.name!r}: {field} = {getattr(self, field)!r} "
                    "is out of range"
                )
        if len(self.wind_ned) != 3:
            raise ValueError(
                f"VehicleProfile {self.name!r}: wind_ned = {self.wind_ned!r} needs 3 components"
            )


IDEAL = VehicleProfile(
    name="ideal",
    # eq:drone_dyna exactly: attitude and thrust applied at once, no drag, no wind,
    # no noise, no latency, true thrust = modelled thrust [design].
    thrust_max=2.0 * STANDARD_GRAVITY,  # m/s^2 [design]
    internal_step_s=0.002,  # s; any step is exact here (piecewise-constant input)
)

CRAZYFLIE = VehicleProfile(
    name="crazyflie",
    thrust_max=2.0 * STANDARD_GRAVITY,  # m/s^2, the station's nominal T_max [design]
    attitude_time_constant_s=0.05,  # s, first-order equivalent of the attitude loop [rotorpy]
    thrust_time_constant_s=0.072,  # s, motor response time 'tau_m' [rotorpy]
    drag_per_s=0.24,  # 1/s, rotor drag at hover speed, see module docstring [rotorpy, Förster]
    thrust_gain=0.967,  # 1, 18.97 / 19.62 m/s^2, see module docstring [rotorpy, Bitcraze]
    wind_ned=(0.0, 0.0, 0.0),  # m/s, indoor lab: still air; wind is a fault knob [assumed]
    gust_std=0.0,  # m/s, indoor lab [assumed]
    gust_time_constant_s=1.0,  # s, only used when gusts are switched on [assumed]
    pose_noise_pos_m=0.0003,  # m, 0.3 mm per axis, Qualisys-class 6DOF tracking [assumed]
    pose_noise_rot_rad=0.002,  # rad, 0.3 mm over a ~0.1 m marker spread [assumed]
    pose_latency_s=0.004,  # s, camera exposure + 6DOF solve + network [assumed]
    internal_step_s=0.002,  # s, 25x below the fastest time constant (0.05 s)
)

PROFILES: MappingProxyType[str, VehicleProfile] = MappingProxyType(
    {"ideal": IDEAL, "crazyflie": CRAZYFLIE}
)
"""The bundled profiles by name (a read-only mapping of frozen profiles)."""
