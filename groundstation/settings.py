"""A setting: a dataclass field that carries its unit, meaning, source and check.

Each section of the station's configuration (:mod:`groundstation.config`) is the frozen
dataclass its component consumes (``[safety]`` is the supervisor's
:class:`~groundstation.flight.supervisor.SafetyConfig`, ``[estimator]`` the estimator's
:class:`~groundstation.estimation.estimator_config.EstimatorConfig`...). Every field is
declared with :func:`setting`, so the help a user reads in the default file
(``gs config --print-default``), the validation of a value and the default itself come
from one place::

    pose_timeout_s: float = setting(
        1.0, unit="s", meaning="Pose age after which ...", source="ours", check=positive()
    )

A failed check raises :class:`SettingError` naming the class, the key and the value; the
configuration loader turns it into ``[section].key = value: problem``.

This module imports nothing of the station, so every component can declare its settings
without depending on the configuration package.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

NO_UNIT = "-"
"""The unit of a setting that has none (a name, a switch, a count of things)."""


@dataclass(frozen=True)
class Check:
    """A test a setting's value must pass.

    Attributes
    ----------
    holds
        True when the value is acceptable.
    rule
        The rule as the default file shows it (``"> 0"``, ``"one of daqp, osqp"``).
    problem
        What the error says when it fails (``"must be a positive number"``).
    """

    holds: Callable[[Any], bool]
    rule: str
    problem: str


@dataclass(frozen=True)
class Setting:
    """A field's metadata (``dataclasses.field(metadata={"setting": Setting(...)})``).

    Attributes
    ----------
    unit
        SI unit or degrees (``"s"``, ``"m/s^2"``, ``"deg"``); :data:`NO_UNIT` for none.
    meaning
        What the value does, in a sentence or two.
    source
        Where the default comes from: the paper's table, a PX4 parameter, a measurement
        of ours, a protocol's constant, or a choice of ours.
    check
        The value's test, or None when any value of the field's type will do.
    """

    unit: str
    meaning: str
    source: str
    check: Check | None = None


class SettingError(ValueError):
    """A setting's value fails its check; names the owner, the key and the value."""

    def __init__(self, owner: str, key: str, value: Any, problem: str) -> None:
        self.owner, self.key, self.value, self.problem = owner, key, value, problem
        super().__init__(f"{owner}.{key} = {show(value)}: {problem}")


def setting(
    default: Any, *, unit: str, meaning: str, source: str, check: Check | None = None
) -> Any:
    """A dataclass field with its default and :class:`Setting` metadata."""
    return dataclasses.field(
        default=default, metadata={"setting": Setting(unit, meaning, source, check)}
    )


def setting_of(f: dataclasses.Field) -> Setting:
    """The :class:`Setting` of a field; ``KeyError`` names a field declared without one."""
    try:
        return f.metadata["setting"]
    except KeyError:
        raise KeyError(f"field {f.name!r} has no setting metadata") from None


def check_settings(obj: Any) -> None:
    """Run every field's check in order; raise :class:`SettingError` at the first failure."""
    for f in dataclasses.fields(obj):
        check = setting_of(f).check
        value = getattr(obj, f.name)
        if check is not None and not _holds(check, value):
            raise SettingError(type(obj).__name__, f.name, value, check.problem)


def _holds(check: Check, value: Any) -> bool:
    try:
        return bool(check.holds(value))
    except (TypeError, ValueError):  # a value of the wrong type fails the check
        return False


def show(value: Any) -> str:
    """A value as an error shows it: tuples as TOML lists."""
    return repr(list(value)) if isinstance(value, tuple) else repr(value)


# --- the checks ---------------------------------------------------------------------------


def positive() -> Check:
    """A finite number above 0."""
    return Check(lambda v: math.isfinite(v) and v > 0.0, "> 0", "must be a positive number")


def non_negative() -> Check:
    """A finite number at or above 0."""
    return Check(lambda v: math.isfinite(v) and v >= 0.0, ">= 0", "must be >= 0")


def finite() -> Check:
    """Any finite number."""
    return Check(math.isfinite, "finite", "must be finite")


def at_least(low: int) -> Check:
    """An integer at or above ``low``."""
    return Check(lambda v: v >= low, f">= {low}", f"must be >= {low}")


def integer_range(low: int, high: int) -> Check:
    """An integer in ``low..high``."""
    return Check(lambda v: low <= v <= high, f"{low}..{high}", f"must lie in {low}..{high}")


def interval(low: float, high: float, *, closed: str = "[]", unit: str = "") -> Check:
    """A finite number in an interval; ``closed`` gives its brackets (``"()"``, ``"[)"``...)."""
    text = f"{closed[0]}{low:g}, {high:g}{closed[1]}" + (f" {unit}" if unit else "")

    def holds(v: float) -> bool:
        above = v >= low if closed[0] == "[" else v > low
        below = v <= high if closed[1] == "]" else v < high
        return math.isfinite(v) and above and below

    return Check(holds, text, f"must lie in {text}")


def exceeds(bound: float, name: str, unit: str) -> Check:
    """A finite number above a named bound (``g``)."""
    text = f"{name} = {bound} {unit}"
    return Check(lambda v: math.isfinite(v) and v > bound, f"> {text}", f"must exceed {text}")


def one_of(*choices: str) -> Check:
    """One of a few names."""
    listed = ", ".join(choices)
    return Check(lambda v: v in choices, f"one of {listed}", f"choose one of {listed}")


def not_empty(what: str) -> Check:
    """A non-empty string; ``what`` says what it should name."""
    return Check(bool, "not empty", f"is empty: give {what}")


def finite_vector(n: int) -> Check:
    """``n`` finite numbers."""
    return Check(
        lambda v: len(v) == n and all(math.isfinite(x) for x in v),
        f"{n} finite numbers",
        f"must be {n} finite numbers",
    )


__all__ = [
    "NO_UNIT",
    "Check",
    "Setting",
    "SettingError",
    "at_least",
    "check_settings",
    "exceeds",
    "finite",
    "finite_vector",
    "integer_range",
    "interval",
    "non_negative",
    "not_empty",
    "one_of",
    "positive",
    "setting",
    "setting_of",
    "show",
]
