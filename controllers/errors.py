"""The controllers' own exceptions, so a caller can catch "our" failures and nothing else."""


class ControllersError(Exception):
    """Base class of every error raised by :mod:`controllers`."""


class FlatnessDomainError(ControllersError, ValueError):
    """A flat input outside the domain of the inverse flat mapping."""


class ParameterError(ControllersError, ValueError):
    """A set or controller parameter with an invalid value; the message names it."""


class GeometryError(ControllersError):
    """A geometric construction failed (degenerate hull, empty intersection, ...)."""


class ApproximationError(ControllersError):
    """Algorithm 1 could not produce a verified zonotope."""


class SolverError(ControllersError):
    """A QP backend could not be set up or used (missing package, bad problem data)."""
