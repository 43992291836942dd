r"""References that ask for the tilt the input box allows (beyond the paper's four).

Every reference here peaks at a stated share of the horizontal acceleration that
Table I's tilt limit allows at hover thrust, :math:`g \tan 10^\circ = 1.730` m/s^2
(:data:`TILT_ACCEL_M_S2`): the paper's references stay below 0.55 m/s^2. Shapes, all
around the centre :data:`CENTRE_M` (1 m high, inside the default geofence):

===================== ============================================================
name                  shape
===================== ============================================================
``fig8-slow``         figure-eight :math:`(A \sin\theta, \tfrac{A}{2}\sin 2\theta)`,
                      ``A = 0.8`` m, peak acceleration 50 % of the tilt limit
``fig8-medium``       the same, 75 %
``fig8-fast``         the same, 95 %
``circle-fast``       circle of radius 0.6 m, 95 % (1.0 m/s)
``zigzag``            minimum-snap spline through 7 corners alternating 0.35 m
                      either side of the x axis, 0.4 m apart, segment time chosen for
                      a peak of 95 %
``bounce``            vertical :math:`0.3 \sin\theta` m at 4.5 m/s^2 peak (46 % of g;
                      the vertical limit is ``T_max - g`` up and ``g`` down), with a
                      0.23 m sway in x at half the rate, 50 % of the tilt limit
===================== ============================================================

The periodic shapes run on a phase :math:`\theta(t)` whose rate rises from 0 to
:math:`\omega` over :data:`RAMP_S` with the quintic smoother step (so the acceleration
is continuous and the jerk bounded), holds :math:`\omega` for whole laps and falls back
to 0: every reference starts and ends in a hover, so a run sees no step in velocity
(unlike the paper's Ref. 3 and 4). Derivatives are analytic:
:math:`\dot\sigma = f'(\theta)\dot\theta`,
:math:`\ddot\sigma = f''(\theta)\dot\theta^2 + f'(\theta)\ddot\theta`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.flatness import GRAVITY
from controllers.references.base import Reference, ReferenceSample
from controllers.references.spline import spline_reference

TILT_ACCEL_M_S2 = GRAVITY * math.tan(math.radians(10.0))
"""Horizontal acceleration (m/s^2) at hover thrust and Table I's 10 deg tilt."""

CENTRE_M = (0.0, 0.0, 1.0)
"""Centre of every shape (m)."""

RAMP_S = 2.0
"""Time (s) over which the phase rate rises to its value (and falls back at the end)."""

ShapeFn = Callable[[NDArray[np.float64]], tuple[NDArray, NDArray, NDArray]]
"""``theta (n,) -> (f, f', f'')``, each ``(n, 3)``."""


def _smoother(x: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Quintic smoother step ``S(x)``, its integral and its derivative on ``[0, 1]``."""
    x = np.clip(x, 0.0, 1.0)
    s = x**3 * (10.0 - 15.0 * x + 6.0 * x * x)
    integral = x**4 * (2.5 - 3.0 * x + x * x)
    ds = 30.0 * x * x * (1.0 - x) ** 2
    return s, integral, ds


@dataclass(frozen=True, eq=False)
class PhaseReference:
    r"""``sigma(t) = centre + f(theta(t))`` with the ramped phase of the module docstring.

    Attributes
    ----------
    name
        Short name.
    shape
        :data:`ShapeFn`, with ``f(0)`` the start point relative to the centre.
    rate_rad_s
        :math:`\omega` (rad/s).
    laps
        Whole periods of ``2 pi`` flown at full rate (between the ramps).
    ramp_s
        Ramp time (s).
    """

    name: str
    shape: ShapeFn
    rate_rad_s: float
    laps: int
    ramp_s: float = RAMP_S

    @property
    def duration_s(self) -> float:
        """Ramp up, the laps at full rate, ramp down (s)."""
        return 2.0 * self.ramp_s + self._cruise_s

    @property
    def _cruise_s(self) -> float:
        # the two ramps cover omega * ramp_s of phase together; the cruise tops it up
        # to whole laps, so the reference ends where it starts
        total = 2.0 * math.pi * self.laps
        return max(0.0, (total - self.rate_rad_s * self.ramp_s) / self.rate_rad_s)

    def phase(self, t: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """``(theta, theta', theta'')`` at the times ``t`` (s)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w, T, cruise = self.rate_rad_s, self.ramp_s, self._cruise_s
        s_up, i_up, d_up = _smoother(t / T)
        t_down = np.clip(t - T - cruise, 0.0, T)
        s_dn, i_dn, d_dn = _smoother(1.0 - t_down / T)
        _, i_full, _ = _smoother(np.ones(1))
        # theta' = w S(t/T) on the ramp up, w on the cruise, w S(1 - t'/T) on the way down
        theta = np.where(
            t <= T,
            w * T * i_up,
            w * T * i_full + w * np.clip(t - T, 0.0, cruise) + w * T * (i_full - i_dn),
        )
        rate = np.where(t <= T, w * s_up, np.where(t <= T + cruise, w, w * s_dn))
        accel = np.where(t <= T, w * d_up / T, np.where(t <= T + cruise, 0.0, -w * d_dn / T))
        before, after = t < 0.0, t > self.duration_s
        theta = np.where(before, 0.0, np.where(after, w * T * (2 * i_full[0]) + w * cruise, theta))
        rate = np.where(before | after, 0.0, rate)
        accel = np.where(before | after, 0.0, accel)
        return theta, rate, accel

    def sample(self, t: ArrayLike) -> ReferenceSample:
        """The reference and its analytic derivatives at the times ``t`` (s)."""
        times = np.atleast_1d(np.asarray(t, dtype=float))
        theta, rate, accel = self.phase(times)
        f, df, ddf = self.shape(theta)
        return ReferenceSample(
            t=times,
            position=np.asarray(CENTRE_M) + f,
            velocity=df * rate[:, None],
            acceleration=ddf * (rate**2)[:, None] + df * accel[:, None],
        )


def _figure_eight(amplitude_m: float) -> ShapeFn:
    a = amplitude_m

    def shape(theta: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        s, c, s2, c2 = np.sin(theta), np.cos(theta), np.sin(2 * theta), np.cos(2 * theta)
        z = np.zeros_like(theta)
        f = np.stack([a * s, 0.5 * a * s2, z], axis=1)
        df = np.stack([a * c, a * c2, z], axis=1)
        ddf = np.stack([-a * s, -2.0 * a * s2, z], axis=1)
        return f, df, ddf

    return shape


def _circle(radius_m: float) -> ShapeFn:
    r = radius_m

    def shape(theta: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        s, c, z = np.sin(theta), np.cos(theta), np.zeros_like(theta)
        f = np.stack([r * (c - 1.0), r * s, z], axis=1)  # starts at the centre
        df = np.stack([-r * s, r * c, z], axis=1)
        ddf = np.stack([-r * c, -r * s, z], axis=1)
        return f, df, ddf

    return shape


def _bounce(height_m: float, sway_m: float) -> ShapeFn:
    def shape(theta: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        # the sway runs at half the bounce's rate: one sway per two bounces
        s, c = np.sin(theta), np.cos(theta)
        sh, ch = np.sin(0.5 * theta), np.cos(0.5 * theta)
        z = np.zeros_like(theta)
        f = np.stack([sway_m * sh, z, height_m * s], axis=1)
        df = np.stack([0.5 * sway_m * ch, z, height_m * c], axis=1)
        ddf = np.stack([-0.25 * sway_m * sh, z, -height_m * s], axis=1)
        return f, df, ddf

    return shape


def _peak_rate(shape: ShapeFn, peak_accel: float, axes: slice = slice(0, 2)) -> float:
    """The rate (rad/s) at which the steady shape peaks at ``peak_accel`` (m/s^2) on ``axes``."""
    theta = np.linspace(0.0, 4.0 * math.pi, 4001)
    _, _, ddf = shape(theta)
    unit = float(np.max(np.linalg.norm(ddf[:, axes], axis=1)))
    return math.sqrt(peak_accel / unit)


FIG8_AMPLITUDE_M = 0.8
FIG8_SHARES = {"fig8-slow": 0.50, "fig8-medium": 0.75, "fig8-fast": 0.95}
"""Peak horizontal acceleration of each figure-eight, as a share of the tilt limit."""


def figure_eight(name: str = "fig8-fast") -> PhaseReference:
    """The figure-eight ``name`` (``fig8-slow``, ``fig8-medium``, ``fig8-fast``), 3 laps."""
    shape = _figure_eight(FIG8_AMPLITUDE_M)
    rate = _peak_rate(shape, FIG8_SHARES[name] * TILT_ACCEL_M_S2)
    return PhaseReference(name, shape, rate, laps=3)


def circle_fast() -> PhaseReference:
    """Circle of radius 0.6 m at 95 % of the tilt limit, 4 laps."""
    shape = _circle(0.6)
    return PhaseReference("circle-fast", shape, _peak_rate(shape, 0.95 * TILT_ACCEL_M_S2), 4)


def bounce() -> PhaseReference:
    """Vertical 0.3 m at 4.5 m/s^2 with an x-sway at 50 % of the tilt limit, 6 bounces."""
    height, peak_z = 0.3, 4.5
    rate = math.sqrt(peak_z / height)
    sway = 0.5 * TILT_ACCEL_M_S2 / (0.25 * rate * rate)
    return PhaseReference("bounce", _bounce(height, min(sway, 0.3)), rate, laps=6)


ZIGZAG_CORNERS = 7
ZIGZAG_STEP_M = 0.4
ZIGZAG_HALF_WIDTH_M = 0.35


def zigzag() -> Reference:
    """The minimum-snap spline through the zigzag's corners, timed for a 95 % peak."""
    k = np.arange(ZIGZAG_CORNERS)
    x = (k - (ZIGZAG_CORNERS - 1) / 2.0) * ZIGZAG_STEP_M
    y = np.where(k % 2 == 0, -ZIGZAG_HALF_WIDTH_M, ZIGZAG_HALF_WIDTH_M)
    y[0] = y[-1] = 0.0  # start and end on the axis
    points = np.stack([x, y, np.zeros_like(x)], axis=1) + np.asarray(CENTRE_M)
    segment = 1.0
    for _ in range(3):  # the peak acceleration scales as 1 / segment^2
        times = segment * k
        ref = spline_reference("zigzag", times, points)
        grid = np.linspace(0.0, float(times[-1]), 2001)
        peak = float(np.max(np.linalg.norm(ref.sample(grid).acceleration[:, :2], axis=1)))
        segment *= math.sqrt(peak / (0.95 * TILT_ACCEL_M_S2))
    return spline_reference("zigzag", segment * k, points)


AGGRESSIVE_REFERENCES: Mapping[str, Callable[[], Reference]] = MappingProxyType(
    {
        "fig8-slow": lambda: figure_eight("fig8-slow"),
        "fig8-medium": lambda: figure_eight("fig8-medium"),
        "fig8-fast": lambda: figure_eight("fig8-fast"),
        "circle-fast": circle_fast,
        "zigzag": zigzag,
        "bounce": bounce,
    }
)
"""The aggressive suite by name (``gs eval --suite aggressive``), each a constructor."""
