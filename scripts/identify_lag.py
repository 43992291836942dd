"""The step test behind ``[controller].lag_s`` and ``lag_z_s`` (lag-aware FB-MPC).

From a settled hover, command a 5 deg pitch step (thrust raised to keep the height) and,
separately, a 10 % thrust step; record the achieved acceleration (the plant's velocity
differenced over its 2 ms step) and take the time it needs to reach 63 % of its change
(:func:`controllers.lag.identify_time_constant`). For a first-order lag after a dead
time that is their sum: the lag-aware model's first-order stand-in. The 90 % time is
printed beside it: a first-order lag reaches 90 % at 2.30 times its 63 % time; when the
response's tail is slower than that (rotorpy's), use the mean delay (the area above the
normalised response), which weighs the tail: it is printed first.

On a real vehicle, do the same from a flight log at the mocap rate (differencing twice
is noisy there: fit over several steps).

Usage::

    .venv/bin/python scripts/identify_lag.py [--profile crazyflie|rotorpy]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from controllers.lag import identify_mean_delay, identify_time_constant
from controllers.limits import InputLimits
from links.frames import attitude_target_from_flu, world_ned_to_flu
from sitl.dynamics import PROFILES, AttitudeTarget, make_plant

STEP_S = 0.002
RECORD_S = 1.5


def _target(thrust: float, pitch: float, limits: InputLimits) -> AttitudeTarget:
    cmd = attitude_target_from_flu(thrust, 0.0, pitch, 0.0, thrust_max=limits.thrust_max)
    return AttitudeTarget(tuple(cmd.q_ned_frd), cmd.thrust_norm)


def step_response(profile: str, thrust: float, pitch: float, axis: int) -> np.ndarray:
    """Times (s) and achieved acceleration on ``axis`` (m/s^2) after the step."""
    limits = InputLimits()
    prof = PROFILES[profile]
    plant = make_plant(prof, position_ned=(0.0, 0.0, -50.0))
    hover = _target(limits.g / prof.thrust_gain, 0.0, limits)
    for _ in range(int(2.0 / 0.01)):
        plant.step(hover, 0.01)
    target = _target(thrust / prof.thrust_gain, pitch, limits)
    velocities = [world_ned_to_flu(plant.state.velocity_ned)[axis]]
    for _ in range(int(RECORD_S / STEP_S)):
        velocities.append(world_ned_to_flu(plant.step(target, STEP_S).velocity_ned)[axis])
    v = np.array(velocities)
    accel = np.diff(v) / STEP_S + prof.drag_per_s * 0.5 * (v[1:] + v[:-1])  # undo the drag
    t = STEP_S * np.arange(accel.size)
    return np.stack([t, np.concatenate([[0.0], accel[1:]])])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="crazyflie", choices=tuple(PROFILES))
    args = parser.parse_args()
    g = InputLimits().g
    pitch = math.radians(5.0)
    tilt = step_response(args.profile, g / math.cos(pitch), pitch, axis=0)
    thrust = step_response(args.profile, 1.1 * g, 0.0, axis=2)
    for name, (t, a) in (("lag_s (tilt, x)", tilt), ("lag_z_s (thrust, z)", thrust)):
        t63 = identify_time_constant(t, a)
        t90 = identify_time_constant(t, a, 0.9)
        mean = identify_mean_delay(t, a)
        print(
            f"{args.profile}: {name}: mean delay {mean:.3f} s; 63 % after {t63:.3f} s, "
            f"90 % after {t90:.3f} s"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
