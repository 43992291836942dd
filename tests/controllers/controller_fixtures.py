"""Small references and sets for the controller tests (the paper's Ref. 1-4 live elsewhere)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.flatness import GRAVITY
from controllers.limits import InputLimits
from controllers.polytope import Polytope
from controllers.references.base import ReferenceSample

B_V = Polytope.box([-0.815, -0.815, -3.27], [0.815, 0.815, 3.27])
"""The paper's B_v (Table II), sound for every yaw."""


@dataclass(frozen=True)
class SinusoidReference:
    """``sigma(t) = centre + amplitude * sin(omega t + phase)`` per axis."""

    centre: tuple[float, float, float] = (0.0, 0.0, 1.0)
    amplitude: tuple[float, float, float] = (0.5, 0.3, 0.2)
    omega: tuple[float, float, float] = (0.6, 0.9, 0.5)
    phase: tuple[float, float, float] = (0.0, 0.5, 1.0)
    duration_s: float = 20.0
    name: str = "sinusoid"

    def sample(self, t):
        t = np.asarray(t, dtype=float)
        tt = t[..., None]
        c, a = np.array(self.centre), np.array(self.amplitude)
        w, p = np.array(self.omega), np.array(self.phase)
        arg = w * tt + p
        return ReferenceSample(
            t=t,
            position=c + a * np.sin(arg),
            velocity=a * w * np.cos(arg),
            acceleration=-a * w**2 * np.sin(arg),
        )


@dataclass(frozen=True)
class HoverReference:
    """A fixed point."""

    point: tuple[float, float, float] = (0.0, 0.0, 1.0)
    duration_s: float = 10.0
    name: str = "hover"

    def sample(self, t):
        t = np.asarray(t, dtype=float)
        shape = (*t.shape, 3)
        return ReferenceSample(
            t=t,
            position=np.broadcast_to(np.array(self.point), shape).copy(),
            velocity=np.zeros(shape),
            acceleration=np.zeros(shape),
        )


def yaw_frame_polytope(limits: InputLimits, n: int = 5) -> Polytope:
    """A polytope in yaw-frame coordinates inside the exact set: the hull of the apex
    ``(0, 0, -g)`` and points of the thrust sphere whose directions satisfy
    ``|a1| <= w tan(theta_max)``, ``|a2| <= w tan(phi_max)`` (a convex set)."""
    g = limits.g
    s = np.linspace(-1.0, 1.0, n)
    s1, s2 = np.meshgrid(s, s)
    d = np.stack(
        [
            s1.ravel() * math.tan(limits.pitch_max_rad),
            s2.ravel() * math.tan(limits.roll_max_rad),
            np.ones(n * n),
        ],
        axis=1,
    )
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    points = np.vstack([[0.0, 0.0, -g], np.array([0.0, 0.0, -g]) + limits.thrust_max * d])
    return Polytope.from_vertices(points)


def cone_cap_polytope(limits: InputLimits, n_rim: int = 10) -> Polytope:
    """Hull of the apex, ``n_rim`` points on the rim and the top of V-tilde: 2 n_rim facets."""
    g, tmax, eps = limits.g, limits.thrust_max, limits.tilt_max_rad
    angles = 2 * math.pi * np.arange(n_rim) / n_rim
    rim = np.stack(
        [
            tmax * math.sin(eps) * np.cos(angles),
            tmax * math.sin(eps) * np.sin(angles),
            np.full(n_rim, tmax * math.cos(eps) - g),
        ],
        axis=1,
    )
    return Polytope.from_vertices(np.vstack([[0, 0, -g], rim, [0, 0, tmax - g]]))


__all__ = [
    "B_V",
    "GRAVITY",
    "HoverReference",
    "SinusoidReference",
    "cone_cap_polytope",
    "yaw_frame_polytope",
]
