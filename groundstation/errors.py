"""The station's own exceptions."""


class UsageError(Exception):
    """A user-fixable error (bad option, bad file): printed as one line, exit code 2."""


class FlightError(RuntimeError):
    """The flight could not start (no vehicle, no mocap); the message says which.

    Raised by :mod:`groundstation.flight.session` (and imported from there by most of its
    users); defined here so that a light module (the SITL's request) can raise it."""
