"""The estimator's settings, the ``[estimator]`` section of the configuration.

The defaults are tuned on the SITL's ``crazyflie`` profile (0.3 mm pose noise, 4 ms
latency, poses at 100 Hz, attitude lag 50 ms, motor lag 72 ms, thrust 3.3 % short)
flown by FB-MPC on Ref. 1-4: at the control instants the position error is about
0.25 mm RMS and the velocity error about 1 cm/s RMS per axis
(``tests/groundstation/test_estimator.py``). Smaller process noises are smoother still
on those references but slower to follow an input the model mispredicts. The model and
the gate are in :mod:`groundstation.estimation.estimator`'s docstring.
"""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.settings import SettingError, at_least, check_settings, positive, setting

TUNED = "ours: tuned on the SITL's crazyflie profile, FB-MPC on Ref. 1-4"


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise and gating of the state estimator (SI units)."""

    position_noise_m: float = setting(
        0.0005,
        unit="m",
        meaning="Standard deviation of a pose's position, per axis: a little above the "
        "0.3 mm of a Qualisys-class system, for the marker model's errors.",
        source=TUNED,
        check=positive(),
    )
    accel_noise: float = setting(
        0.2,
        unit="(m/s^2)/sqrt(Hz)",
        meaning="sqrt(q_a), density of the unmodelled acceleration: the commanded v "
        "reaches the vehicle through its attitude and motor lags (0.1 to 1.0 measured: "
        "the velocity error grows from 0.6 to 2.8 cm/s RMS).",
        source=TUNED,
        check=positive(),
    )
    disturbance_rate_noise: float = setting(
        0.5,
        unit="(m/s^3)/sqrt(Hz)",
        meaning="sqrt(q_d), density of the random walk of the disturbance d: how fast it "
        "may drift; 0.5 learns a step of d in about 2 s.",
        source=TUNED,
        check=positive(),
    )
    initial_velocity_std_m_s: float = setting(
        0.5,
        unit="m/s",
        meaning="Standard deviation of the zero velocity a (re-)initialisation assumes.",
        source="ours: choice",
        check=positive(),
    )
    initial_disturbance_std_m_s2: float = setting(
        2.0,
        unit="m/s^2",
        meaning="Standard deviation of the zero disturbance a (re-)initialisation assumes.",
        source="ours: choice",
        check=positive(),
    )
    gate_sigma: float = setting(
        5.0,
        unit="sigma",
        meaning="Jump gate in innovation standard deviations (3-D norm against the "
        "per-axis sigma; chi^2_3 > 25 has probability 1.5e-5).",
        source="ours: chi-square bound",
        check=positive(),
    )
    min_gate_m: float = setting(
        0.02,
        unit="m",
        meaning="Floor of the gate radius: a pose the model mispredicts by millimetres "
        "(take-off, touch-down, a bump) is not rejected.",
        source=TUNED,
        check=positive(),
    )
    max_jump_m: float = setting(
        0.2,
        unit="m",
        meaning="Ceiling of the gate radius: no pose further than this from the "
        "prediction is fused (a marker swap, a reflection).",
        source="ours: choice",
        check=positive(),
    )
    reinit_after: int = setting(
        10,
        unit="poses",
        meaning="Consecutive jumps after which the filter re-initialises on the new pose "
        "(10 is 0.1 s at 100 Hz, well inside the supervisor's invalid-pose streak).",
        source="ours: choice",
        check=at_least(1),
    )

    def __post_init__(self) -> None:
        check_settings(self)
        if not isinstance(self.reinit_after, int):
            raise SettingError(
                "EstimatorConfig", "reinit_after", self.reinit_after, "must be an integer"
            )
        if self.min_gate_m > self.max_jump_m:
            raise SettingError(
                "EstimatorConfig",
                "min_gate_m",
                self.min_gate_m,
                f"exceeds max_jump_m = {self.max_jump_m!r}",
            )
