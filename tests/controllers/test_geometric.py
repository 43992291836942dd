"""The geometric baseline (controllers.geometric): its gains, tracking and saturation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.errors import ParameterError
from controllers.flatness import h_psi
from controllers.geometric import MELLINGER_CRAZYFLIE, GeometricController, GeometricGains
from controllers.interface import VehicleState
from controllers.lag import lagged_double_integrator
from controllers.limits import InputLimits
from tests.controllers.controller_fixtures import (
    B_V,
    HoverReference,
    SinusoidReference,
    yaw_frame_polytope,
)

LIMITS = InputLimits()


def test_gains_are_the_firmware_s_over_its_mass() -> None:
    g = MELLINGER_CRAZYFLIE
    assert g.kp == pytest.approx((12.5, 12.5, 39.0625))
    assert g.kd == pytest.approx((6.25, 6.25, 12.5))
    assert g.ki == pytest.approx((1.5625,) * 3)
    assert g.i_range == (2.0, 2.0, 0.4)
    with pytest.raises(ParameterError, match="kp"):
        GeometricGains(kp=(1, 1), kd=(1, 1, 1), ki=(0, 0, 0), i_range=(1, 1, 1))


def _fly(controller, steps, ts, taus=(0.0, 0.0, 0.0), d=None):
    d = np.zeros(3) if d is None else d
    A, B = lagged_double_integrator(ts, taus)
    ref = controller.reference
    x = np.concatenate([np.reshape(ref.sample(np.zeros(1)).xi, -1), np.zeros(3)])
    errors = []
    for k in range(steps):
        result = controller.step(VehicleState(x[:6], 0.3), k * ts)
        x = A @ x + B @ (h_psi(result.u, 0.3) + d)
        errors.append(x[:3] - np.reshape(ref.sample(np.array([(k + 1) * ts])).position, -1))
    return np.array(errors)


def test_tracks_a_smooth_reference_at_50_hz() -> None:
    controller = GeometricController(
        SinusoidReference(), yaw_frame_polytope(LIMITS), 0.02, frame="yaw"
    )
    errors = _fly(controller, 500, 0.02)
    rms = math.sqrt(np.mean(np.sum(errors[100:] ** 2, axis=1)))
    assert rms < 5e-3, rms  # a PID with feed-forward: millimetres, not the MPC's microns


def test_the_integral_removes_an_unknown_constant_disturbance() -> None:
    controller = GeometricController(HoverReference(), B_V, 0.02)
    d = np.array([0.3, -0.2, -0.25])
    errors = _fly(controller, 1500, 0.02, d=d)
    offset_without_integral = np.abs(d) / np.array(MELLINGER_CRAZYFLIE.kp)  # 24, 16, 6 mm
    assert np.all(np.abs(errors[-1]) < 0.35 * offset_without_integral), errors[-1]
    assert np.all(np.abs(errors[-1]) < np.abs(errors[-500]))  # still shrinking


def test_saturates_into_the_set_with_the_vertical_first() -> None:
    far = HoverReference(point=(5.0, 0.0, 3.0))  # 5 m and 2 m away: both saturate
    controller = GeometricController(far, B_V, 0.02)
    result = controller.step(VehicleState.from_parts([0, 0, 1.0], [0, 0, 0]), 0.0)
    assert np.all(B_V.A @ result.v <= B_V.b + 1e-9)
    assert result.v[2] == pytest.approx(3.27, abs=1e-6)  # B_v's top: height first
    assert result.v[0] == pytest.approx(0.815, abs=1e-6)
