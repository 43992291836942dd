"""The station's own exceptions."""


class UsageError(Exception):
    """A user-fixable error (bad option, bad file): printed as one line, exit code 2."""
