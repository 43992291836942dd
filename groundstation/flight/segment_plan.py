"""Which segment a vehicle flies now, and when a take-off or a landing is done.

Each airborne phase the station flies has its segment (:mod:`groundstation.flight.
segments`: a reference and the controller that tracks it): the take-off from where the
vehicle stands, a hover where it is, the tracking of the flight's reference, the
landing. :class:`SegmentPlan` holds the one flying and builds the next on a phase's
entry. Building one takes milliseconds (tracking's, with the reference's precomputed
terms, tens of ms: periods at 200 Hz), so the segments whose references are known from
the start (the tracking, the hover after the take-off) are built with the plan, before
the loop, and the first entry of their phase takes them.

Why apart from :mod:`groundstation.flight.vehicle_session`: the session's tick reads
the segment in many places, but choosing it is one rule of its own (the phase, who
flies the vehicle, where it came from), tested without a link, a pose source or a clock.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from groundstation.estimation.estimator import Estimate
from groundstation.flight.safety import AIRBORNE, Phase
from groundstation.flight.segments import Segment, SegmentError, SegmentFactory
from links.modes import LandedState


class SegmentPlan:
    """The segment flying now (:attr:`segment`) and the ones built ahead (module
    docstring)."""

    def __init__(self, factory: SegmentFactory) -> None:
        self.factory = factory
        self.segment: Segment | None = None
        """The segment the controller steps, or None (on the ground, the vehicle flying
        itself, a take-off the vehicle has not accepted yet)."""
        self._ahead: dict[str, Segment] = _built_if_buildable(
            tracking=lambda: factory.tracking(0.0),
            hover=lambda: factory.hover(factory.start_point(), 0.0),  # after the take-off
        )

    @property
    def built_ahead(self) -> frozenset[str]:
        """The names of the segments built ahead and not taken yet."""
        return frozenset(self._ahead)

    def enter(
        self, phase: Phase, now: float, position: NDArray[np.float64], vehicle_in_control: bool
    ) -> None:
        """The segment of the new ``phase`` at ``now``, the vehicle at ``position``:
        built (a few ms: one tick may run late), or the one built ahead."""
        f = self.factory
        if vehicle_in_control or phase not in AIRBORNE:
            self.segment = None
        elif phase is Phase.TAKEOFF:
            self.segment = None  # built when the vehicle accepts offboard (take_off)
        elif phase is Phase.HOVER:
            if self.segment is not None and self.segment.name == "takeoff":
                self.segment = self.take("hover", now, lambda t: f.hover(f.start_point(), t))
            else:
                self.segment = f.hover(position, now)
        elif phase is Phase.TRACKING:
            self.segment = self.take("tracking", now + f.tracking_lead_s, f.tracking)
        elif phase is Phase.LANDING:
            self.segment = f.landing(position, now)

    def take_off(self, start: NDArray[np.float64], now: float) -> None:
        """The take-off from ``start``, from ``now``: the vehicle accepted offboard."""
        self.segment = self.factory.takeoff(start, now)

    def take(self, name: str, start_s: float, build: Callable[[float], Segment]) -> Segment:
        """Segment ``name`` from ``start_s``: the one built ahead, the first time; a fresh
        one (``build(start_s)``) after, as a controller keeps its plan and warm start."""
        segment = self._ahead.pop(name, None)
        if segment is None:
            return build(start_s)
        segment.start_s = start_s
        return segment

    def takeoff_done(self, now: float, est: Estimate | None, tolerance_m: float) -> bool:
        """The take-off's reference has ended and the estimate is within
        ``tolerance_m`` of the start point."""
        seg = self.segment
        if seg is None or seg.name != "takeoff" or est is None or not seg.finished(now):
            return False
        target = self.factory.start_point()
        return bool(np.linalg.norm(est.position - target) <= tolerance_m)

    def landing_done(
        self, now: float, est: Estimate | None, landed: LandedState, touchdown_height_m: float
    ) -> bool:
        """Down: the vehicle's land detector says so (it refuses a disarm before it
        agrees); without one, the landing's reference has ended with the estimate below
        ``touchdown_height_m`` and hardly moving."""
        seg = self.segment
        if seg is None or seg.name != "landing" or est is None:
            return False
        if landed is not LandedState.UNDEFINED:
            return landed is LandedState.ON_GROUND
        low = est.position[2] <= touchdown_height_m
        return bool(seg.finished(now) and low and abs(est.velocity[2]) < 0.1)


def _built_if_buildable(**builds: Callable[[], Segment]) -> dict[str, Segment]:
    """The segments of ``builds`` that build. One that cannot (a factory without the
    constraint set FB-MPC's tracking needs, for a session that only lands a vehicle it
    met) is left out: its phase builds it on entry and raises there, as it did before
    segments were built ahead."""
    built = {}
    for name, build in builds.items():
        try:
            built[name] = build()
        except SegmentError:
            continue
    return built


__all__ = ["SegmentPlan"]
