"""Reference trajectories of the flat output: the paper's Ref. 1-4 and user way-points.

Every reference honours :class:`Reference` (``sample(t) -> ReferenceSample``); the
nominal inputs follow from ``eq:flat_rep`` (:func:`nominal_inputs`).
"""

from controllers.references.base import Reference, ReferenceSample
from controllers.references.files import WaypointFileError, load_waypoints, waypoint_reference
from controllers.references.nominal import nominal_inputs, reference_within_limits, within_limits
from controllers.references.paper import ref1, ref2, ref3, ref4
from controllers.references.registry import (
    SUITES,
    UnknownReferenceError,
    get_reference,
    reference_names,
    suite_names,
)
from controllers.references.sinusoid import SinusoidalReference
from controllers.references.spline import SplineReference, minimum_energy_spline, spline_reference
from controllers.references.steps import StepReference

__all__ = [
    "SUITES",
    "Reference",
    "ReferenceSample",
    "SinusoidalReference",
    "SplineReference",
    "StepReference",
    "UnknownReferenceError",
    "WaypointFileError",
    "get_reference",
    "load_waypoints",
    "minimum_energy_spline",
    "nominal_inputs",
    "ref1",
    "ref2",
    "ref3",
    "ref4",
    "reference_names",
    "reference_within_limits",
    "spline_reference",
    "suite_names",
    "waypoint_reference",
    "within_limits",
]
