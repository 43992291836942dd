"""Identify our ``crazyflie`` profile's attitude and thrust response against rotorpy's.

Measures rotorpy's Crazyflie (profile ``rotorpy``, :mod:`sitl.rotorpy_plant`) with the
step and frequency responses of :mod:`sitl.plant_response`, fits the response models
our plant (:class:`sitl.dynamics.Plant`) can express to them, and checks the fit by
measuring our plant with the fitted constants the same way. Prints a report (and
``--json`` the numbers). Needs rotorpy (``pip install -e '.[rotorpy]'``). Usage::

    .venv/bin/python scripts/identify_profile.py [--json FILE]

Models fitted to the normalised 5 degree attitude step (0 to 1 s, roll and pitch):

- first order: ``y = 1 - exp(-t / tau)``;
- first order plus dead time (what ``attitude_time_constant_s`` and
  ``attitude_delay_s`` express): ``y = 1 - exp(-(t - d) / tau)`` for ``t > d``, with
  ``d`` a whole number of the plant's 2 ms steps;
- second order (for comparison only; our plant has no such model):
  ``w_n``, ``zeta``.

The thrust (a 0.05 step of normalised thrust from hover) is fitted with a first order.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares, minimize_scalar

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl.plant_response import (  # noqa: E402 -- after the sys.path set-up
    AXES,
    StepResponse,
    attitude_frequency_response,
    attitude_step,
    thrust_step,
)
from sitl.profiles import PROFILES  # noqa: E402 -- after the sys.path set-up

FREQUENCIES_HZ = (0.25, 0.5, 1.0, 2.0, 4.0)
MAX_DELAY_S = 0.04


def first_order(t: np.ndarray, tau: float, delay: float = 0.0) -> np.ndarray:
    """Unit step response of ``exp(-d s) / (tau s + 1)``."""
    return np.where(t > delay, 1.0 - np.exp(-(t - delay) / tau), 0.0)


def second_order(t: np.ndarray, wn: float, zeta: float) -> np.ndarray:
    """Unit step response of ``wn^2 / (s^2 + 2 zeta wn s + wn^2)``."""
    if abs(zeta - 1.0) < 1e-6:
        return 1.0 - (1.0 + wn * t) * np.exp(-wn * t)
    if zeta < 1.0:
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        return 1.0 - np.exp(-zeta * wn * t) * (
            np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta * zeta) * np.sin(wd * t)
        )
    r = math.sqrt(zeta * zeta - 1.0)
    p1, p2 = wn * (zeta - r), wn * (zeta + r)
    return 1.0 - (p2 * np.exp(-p1 * t) - p1 * np.exp(-p2 * t)) / (p2 - p1)


def fit_first_order(step: StepResponse, step_s: float, with_delay: bool) -> tuple[float, float]:
    """``(tau, delay)`` minimising the squared error (delay on the step grid)."""
    best = (math.inf, 0.0, 0.0)
    delays = np.arange(0, int(round(MAX_DELAY_S / step_s)) + 1) * step_s if with_delay else [0.0]
    for d in delays:
        res = minimize_scalar(
            lambda tau, d=d: float(np.sum((first_order(step.t_s, tau, d) - step.y) ** 2)),
            bounds=(0.005, 1.0),
            method="bounded",
            options={"xatol": 1e-6},
        )
        if res.fun < best[0]:
            best = (res.fun, float(res.x), float(d))
    return best[1], best[2]


def fit_second_order(step: StepResponse) -> tuple[float, float]:
    """``(w_n, zeta)`` minimising the squared error."""
    res = least_squares(
        lambda x: second_order(step.t_s, x[0], x[1]) - step.y,
        x0=(10.0, 1.0),
        bounds=((0.5, 0.05), (200.0, 20.0)),
    )
    return float(res.x[0]), float(res.x[1])


def errors(model: np.ndarray, measured: np.ndarray) -> tuple[float, float]:
    """RMS and maximum absolute difference (fractions of the step)."""
    d = model - measured
    return float(np.sqrt(np.mean(d * d))), float(np.max(np.abs(d)))


def identify() -> dict:
    """Measure rotorpy, fit, verify on our plant; the report's numbers."""
    rotorpy = PROFILES["rotorpy"]
    h = rotorpy.internal_step_s
    out: dict = {"attitude": {}, "frequency_hz": list(FREQUENCIES_HZ)}
    for axis in AXES:
        step = attitude_step(rotorpy, axis)
        tau1, _ = fit_first_order(step, h, with_delay=False)
        tau, delay = fit_first_order(step, h, with_delay=True)
        wn, zeta = fit_second_order(step)
        out["attitude"][axis] = {
            "rotorpy_t63_s": step.time_to(1 - math.exp(-1)),
            "rotorpy_t90_s": step.time_to(0.9),
            "rotorpy_overshoot": float(step.y.max() - 1.0),
            "first_order": {"tau_s": tau1, "rms_max": errors(first_order(step.t_s, tau1), step.y)},
            "first_order_delay": {
                "tau_s": tau,
                "delay_s": delay,
                "rms_max": errors(first_order(step.t_s, tau, delay), step.y),
            },
            "second_order": {
                "wn_rad_s": wn,
                "zeta": zeta,
                "rms_max": errors(second_order(step.t_s, wn, zeta), step.y),
            },
        }
    thrust = thrust_step(rotorpy)
    tau_t, _ = fit_first_order(thrust, h, with_delay=False)
    out["thrust"] = {
        "rotorpy_t63_s": thrust.time_to(1 - math.exp(-1)),
        "tau_s": tau_t,
        "rms_max": errors(first_order(thrust.t_s, tau_t), thrust.y),
    }
    # The fitted model, flown in our plant and measured as rotorpy was.
    taus = [out["attitude"][a]["first_order_delay"]["tau_s"] for a in AXES]
    delays = [out["attitude"][a]["first_order_delay"]["delay_s"] for a in AXES]
    fitted = dataclasses.replace(
        PROFILES["crazyflie"],
        name="fitted",
        attitude_time_constant_s=float(np.mean(taus)),
        attitude_delay_s=float(np.mean(delays)),
        thrust_time_constant_s=tau_t,
    )
    profiles = {"rotorpy": rotorpy, "fitted": fitted, "crazyflie": PROFILES["crazyflie"]}
    out["fitted"] = {
        "attitude_time_constant_s": fitted.attitude_time_constant_s,
        "attitude_delay_s": fitted.attitude_delay_s,
        "thrust_time_constant_s": fitted.thrust_time_constant_s,
    }
    out["plants"] = {}
    for name, profile in profiles.items():
        entry = {}
        for axis in AXES:
            step = attitude_step(profile, axis)
            gain, phase = attitude_frequency_response(profile, FREQUENCIES_HZ, axis)
            entry[axis] = {
                "step": step.y.tolist(),
                "gain": gain.tolist(),
                "phase_rad": phase.tolist(),
            }
        entry["thrust_step"] = thrust_step(profile).y.tolist()
        out["plants"][name] = entry
    ref = out["plants"]["rotorpy"]
    for name in ("fitted", "crazyflie"):
        p = out["plants"][name]
        p["step_rms_max"] = {
            a: errors(np.array(p[a]["step"]), np.array(ref[a]["step"])) for a in AXES
        }
        p["thrust_rms_max"] = errors(np.array(p["thrust_step"]), np.array(ref["thrust_step"]))
    return out


def report(out: dict) -> str:
    lines = ["rotorpy 3.0.0 Crazyflie (cmd_ctatt, aero on), 5 deg attitude step, 2 ms steps"]
    for axis, a in out["attitude"].items():
        lines.append(
            f"  {axis}: 63 % at {1e3 * a['rotorpy_t63_s']:.0f} ms, 90 % at "
            f"{1e3 * a['rotorpy_t90_s']:.0f} ms, overshoot {100 * a['rotorpy_overshoot']:.1f} %"
        )
        fo, fd, so = a["first_order"], a["first_order_delay"], a["second_order"]
        lines.append(
            f"    first order        tau {1e3 * fo['tau_s']:6.1f} ms               "
            f"rms {100 * fo['rms_max'][0]:.2f} %  max {100 * fo['rms_max'][1]:.2f} %"
        )
        lines.append(
            f"    first order + delay tau {1e3 * fd['tau_s']:6.1f} ms delay "
            f"{1e3 * fd['delay_s']:4.0f} ms  rms {100 * fd['rms_max'][0]:.2f} %  "
            f"max {100 * fd['rms_max'][1]:.2f} %"
        )
        lines.append(
            f"    second order       w_n {so['wn_rad_s']:6.2f} rad/s zeta "
            f"{so['zeta']:.2f}   rms {100 * so['rms_max'][0]:.2f} %  "
            f"max {100 * so['rms_max'][1]:.2f} %"
        )
    t = out["thrust"]
    lines.append(
        f"  thrust step (+0.05 from hover): 63 % at {1e3 * t['rotorpy_t63_s']:.0f} ms; "
        f"first order tau {1e3 * t['tau_s']:.1f} ms, rms {100 * t['rms_max'][0]:.2f} %"
    )
    f = out["fitted"]
    lines.append(
        f"fitted: attitude_time_constant_s {f['attitude_time_constant_s']:.4f}, "
        f"attitude_delay_s {f['attitude_delay_s']:.3f}, thrust_time_constant_s "
        f"{f['thrust_time_constant_s']:.4f}"
    )
    lines.append("our plant against rotorpy (step: rms / max error, fraction of the step):")
    for name in ("fitted", "crazyflie"):
        p = out["plants"][name]
        steps = ", ".join(
            f"{a} {100 * r:.2f} / {100 * m:.2f} %" for a, (r, m) in p["step_rms_max"].items()
        )
        r, m = p["thrust_rms_max"]
        lines.append(f"  {name:<10} attitude {steps}; thrust {100 * r:.2f} / {100 * m:.2f} %")
    lines.append("frequency response (roll), gain and phase (deg):")
    lines.append("  f Hz      " + "".join(f"{name:>20}" for name in out["plants"]))
    for i, fz in enumerate(out["frequency_hz"]):
        cells = "".join(
            f"{p['roll']['gain'][i]:>10.3f}{math.degrees(p['roll']['phase_rad'][i]):>10.1f}"
            for p in out["plants"].values()
        )
        lines.append(f"  {fz:<8.2f}" + cells)
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = parser.parse_args()
    out = identify()
    print(report(out))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
