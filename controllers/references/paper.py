r"""The paper's four reference trajectories, §IV-B "Scenarios of trajectories".

* Ref. 1 (:func:`ref1`): the order-8 (degree-7) minimum-snap B-spline through the nine
  way-points :data:`REF1_WAYPOINTS_M` at :math:`t_k = (k-1)\,30/8` s, hover at both ends
  (see :mod:`controllers.references.spline` for the energy and how it is minimised).
  Duration 30 s.
* Ref. 2 (:func:`ref2`): "set points given under sequences of step functions". The paper
  gives no values; our default uses the same volume and timing as Ref. 1: the set point
  jumps to Ref. 1's way-point :math:`w_k` at :math:`t_k` and holds it, so the vehicle
  visits the same nine points, but through steps of 0.30 m to 0.55 m instead of a smooth
  curve. The run lasts one more interval (33.75 s) so that the last step (back to
  the start point at 30 s) is seen settling. Velocity and flat-input references are zero
  (:mod:`controllers.references.steps`).
* Ref. 3 (:func:`ref3`): the circle :math:`(0.5\cos\omega t, 0.5\sin\omega t, 0.3)` m with
  :math:`\omega = 0.3\pi` rad/s, period 6.67 s. Duration 20 s: three full laps, which
  end where they start.
* Ref. 4 (:func:`ref4`): :math:`(0.5\cos\omega t, 0.5\sin\omega t,
  0.5\sin(0.5\omega t) + 0.5)` m with :math:`\omega = \pi/15` rad/s. Duration 30 s: one
  lap of the horizontal circle, while the height rises from 0.5 m to 1 m and returns.
  Not the full period of the height (60 s): its second half goes down to
  :math:`z = 0`, the floor, at 45 s, which no flight can track.

Ref. 3 and Ref. 4 have a non-zero velocity at ``t = 0``; a vehicle that starts there in
hover sees a start transient.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.references.sinusoid import SinusoidalReference
from controllers.references.spline import SplineReference, spline_reference
from controllers.references.steps import StepReference

REF1_WAYPOINTS_M = 0.1 * np.array(
    [
        (0.0, 0.0, 3.5),
        (3.0, -3.0, 4.0),
        (6.0, 0.0, 7.5),
        (6.0, 3.0, 8.0),
        (3.0, 6.0, 8.0),
        (0.0, 6.0, 8.0),
        (-3.0, 3.0, 8.0),
        (-3.0, 0.0, 5.0),
        (0.0, 0.0, 3.5),
    ]
)
"""Ref. 1's way-points :math:`w_k` (m): the paper prints them in units of 10 cm."""

REF1_SEGMENT_S = 30.0 / 8.0
"""Time between Ref. 1's way-points (s): :math:`t_k = (k-1)\\,30/8`."""

REF1_TIMES_S = REF1_SEGMENT_S * np.arange(REF1_WAYPOINTS_M.shape[0])
"""Ref. 1's way-point times :math:`t_k` (s), 0 to 30."""

REF3_RATE_RAD_S = 0.3 * math.pi
"""Ref. 3's :math:`\\omega` (rad/s)."""

REF4_RATE_RAD_S = math.pi / 15.0
"""Ref. 4's :math:`\\omega` (rad/s)."""


def ref1() -> SplineReference:
    """Ref. 1: the minimum-snap degree-7 B-spline through the nine way-points, 30 s."""
    return spline_reference("ref1", REF1_TIMES_S, REF1_WAYPOINTS_M)


def ref2() -> StepReference:
    """Ref. 2: steps through Ref. 1's way-points at Ref. 1's times, 33.75 s."""
    return StepReference(
        name="ref2",
        duration_s=float(REF1_TIMES_S[-1] + REF1_SEGMENT_S),
        times_s=REF1_TIMES_S,
        points_m=REF1_WAYPOINTS_M,
    )


def ref3() -> SinusoidalReference:
    """Ref. 3: the circle of radius 0.5 m at 0.3 m height, three laps (20 s)."""
    w = REF3_RATE_RAD_S
    return SinusoidalReference(
        name="ref3",
        duration_s=3 * 2 * math.pi / w,
        amplitude_m=np.array([0.5, 0.5, 0.0]),
        rate_rad_s=np.array([w, w, 0.0]),
        phase_rad=np.array([math.pi / 2, 0.0, 0.0]),
        offset_m=np.array([0.0, 0.0, 0.3]),
    )


def ref4() -> SinusoidalReference:
    """Ref. 4: the circle with a sinusoidal height, one lap (30 s; module docstring)."""
    w = REF4_RATE_RAD_S
    return SinusoidalReference(
        name="ref4",
        duration_s=2 * math.pi / w,
        amplitude_m=np.array([0.5, 0.5, 0.5]),
        rate_rad_s=np.array([w, w, 0.5 * w]),
        phase_rad=np.array([math.pi / 2, 0.0, 0.0]),
        offset_m=np.array([0.0, 0.0, 0.5]),
    )
