r"""The sweep file: what to vary, what to fix, what to keep (TOML).

Three tables; every key is checked before anything runs, and a bad one is refused with
one error naming the file, the key and the value (:class:`SweepSpecError`)::

    [sweep]
    name = "fbmpc-vs-pwampc"       # label of the results (default: the file's stem)
    samples = 100                  # random draws instead of the full grid (optional)
    seed = 1                       # seed of the draws (default 0)
    cross = ["controller"]         # random draws: each flown with every value of these
    metrics = ["rms_m", "max_error_m"]  # metrics kept (default: all, runs.METRICS)
    error_bound_m = 0.25           # a run whose largest error exceeds this failed
    group_by = ["controller"]      # the report's default groups

    [fixed]                        # settings of every run (runs.RunSettings)
    profile = "crazyflie"
    wind_x_m_s = 0.3

    [axes]                         # settings that vary, in this order
    reference = ["ref1", "ref2"]   # a list of values
    seed = { range = [0, 100] }    # integers start <= k < stop
    q_scale = { logspace = [-1, 1, 5] }  # 10^-1 .. 10^1, 5 values (also linspace)
    thrust_scale = { uniform = [0.9, 1.05] }      # drawn (with samples only)
    pose_latency_s = { loguniform = [0.002, 0.02] }

Grid (no ``samples``): every combination of the axes, the first axis slowest. Random
(``samples = N``): ``N`` draws; in each, every axis not in ``cross`` gets one value
(a list's element or a ``range``'s integer uniformly, ``uniform`` and ``loguniform``
continuously) and, unless ``seed`` is an axis or fixed, the plant seed is the draw's
number; each draw is then flown with every combination of the ``cross`` axes, so those
runs share their seed and perturbations and compare in pairs. Draw ``k`` is the same
whatever ``N``, so raising ``N`` extends a sweep (the earlier draws are resumed, not
flown again).

Way-point files are named relative to the sweep file. PWA-MPC has no flat input set:
its runs are flown with ``set = "sv"`` whatever the axis says, and duplicates are flown
once.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.sweep.runs import METRICS, SETTING_NAMES, RunSettings, RunSettingsError

SWEEP_KEYS = ("name", "samples", "seed", "cross", "metrics", "error_bound_m", "group_by")
"""Keys of ``[sweep]``."""

DISTRIBUTIONS = ("range", "linspace", "logspace", "uniform", "loguniform")
"""The forms an axis may take besides a list."""

DEFAULT_ERROR_BOUND_M = 0.25
"""A run whose largest tracking error exceeds this (m) counts as failed, unless the
spec says otherwise: ten times the paper's centimetre-level errors."""

_FILE_SUFFIXES = (".csv", ".toml")


class SweepSpecError(ValueError):
    """A sweep file that cannot be used; the message names the file, the key and value."""


@dataclass(frozen=True)
class Axis:
    """One varying setting: a list of values, or a distribution to draw from.

    Attributes
    ----------
    name
        The setting (:class:`~groundstation.sweep.runs.RunSettings` field).
    values
        The values of a list, ``range``, ``linspace`` or ``logspace``; ``None`` for a
        continuous distribution.
    distribution
        ``None`` for values, else ``("uniform" | "loguniform", low, high)``.
    """

    name: str
    values: tuple[Any, ...] | None
    distribution: tuple[str, float, float] | None = None

    def draw(self, rng: np.random.Generator) -> Any:
        """One value drawn from the axis (uniform over its values, or continuous)."""
        if self.values is not None:
            return self.values[int(rng.integers(len(self.values)))]
        kind, low, high = self.distribution  # type: ignore[misc]
        if kind == "uniform":
            return float(rng.uniform(low, high))
        return float(math.exp(rng.uniform(math.log(low), math.log(high))))


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, expanded and validated sweep file.

    Attributes
    ----------
    path
        The file.
    name
        The sweep's name.
    runs
        Every run, in order, validated, without duplicates.
    axes
        The varying settings, in the file's order.
    fixed
        The fixed settings.
    samples, seed, cross
        Random draws (``samples`` is ``None`` for a grid), their seed, the crossed axes.
    metrics
        The metrics kept in each row.
    error_bound_m
        A run whose largest error exceeds this failed (m).
    group_by
        The report's default groups.
    duplicates
        Runs dropped as duplicates of earlier ones.
    text
        The file's text (kept beside the results).
    """

    path: Path
    name: str
    runs: tuple[RunSettings, ...]
    axes: tuple[Axis, ...]
    fixed: Mapping[str, Any]
    samples: int | None
    seed: int
    cross: tuple[str, ...]
    metrics: tuple[str, ...]
    error_bound_m: float
    group_by: tuple[str, ...]
    duplicates: int
    text: str

    @property
    def varying(self) -> tuple[str, ...]:
        """Names of the axes."""
        return tuple(axis.name for axis in self.axes)


def load_spec(path: str | Path) -> SweepSpec:
    """Read, check and expand the sweep file ``path`` (module docstring).

    Raises
    ------
    SweepSpecError
        Anything wrong with the file; one error naming the key and the value.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SweepSpecError(f"{path}: cannot read the sweep file ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepSpecError(f"{path}: not valid TOML: {exc}") from None
    return parse_spec(data, path, text)


def parse_spec(data: Mapping[str, Any], path: Path, text: str = "") -> SweepSpec:
    """A :class:`SweepSpec` from the parsed TOML ``data`` of the file ``path``."""

    def bad(key: str, value: Any, why: str) -> SweepSpecError:
        return SweepSpecError(f"{path}: {key} = {value!r}: {why}")

    for table in data:
        if table not in ("sweep", "fixed", "axes"):
            raise bad(table, data[table], "unknown table: use [sweep], [fixed], [axes]")
    sweep = _table(data, "sweep", path)
    fixed = dict(_table(data, "fixed", path))
    raw_axes = _table(data, "axes", path)
    for key in sweep:
        if key not in SWEEP_KEYS:
            raise bad(f"[sweep].{key}", sweep[key], f"unknown key: use {', '.join(SWEEP_KEYS)}")
    for where, table in (("fixed", fixed), ("axes", raw_axes)):
        for key in table:
            if key not in SETTING_NAMES:
                raise bad(
                    f"[{where}].{key}",
                    table[key],
                    f"unknown setting: use one of {', '.join(SETTING_NAMES)}",
                )
    for key in raw_axes:
        if key in fixed:
            raise bad(f"[axes].{key}", raw_axes[key], "also set in [fixed]: choose one")
    if not raw_axes:
        raise bad("[axes]", {}, "no axis: a sweep varies at least one setting")

    name = sweep.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise bad("[sweep].name", name, "a non-empty string")
    samples = sweep.get("samples")
    if samples is not None and (
        isinstance(samples, bool) or not isinstance(samples, int) or samples < 1
    ):
        raise bad("[sweep].samples", samples, "a positive integer (the number of draws)")
    seed = sweep.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise bad("[sweep].seed", seed, "a non-negative integer")
    cross = _names(sweep, "cross", (), path)
    for axis in cross:
        if axis not in raw_axes:
            raise bad("[sweep].cross", list(cross), f"{axis!r} is not an axis")
    if cross and samples is None:
        raise bad("[sweep].cross", list(cross), "only with samples = N (a grid crosses all)")
    metrics = _names(sweep, "metrics", METRICS, path)
    for metric in metrics:
        if metric not in METRICS:
            raise bad(
                "[sweep].metrics",
                list(metrics),
                f"unknown metric {metric!r}: use {', '.join(METRICS)}",
            )
    bound = sweep.get("error_bound_m", DEFAULT_ERROR_BOUND_M)
    if isinstance(bound, bool) or not isinstance(bound, int | float) or not bound > 0.0:
        raise bad("[sweep].error_bound_m", bound, "a positive number (m)")
    group_by = _names(sweep, "group_by", ("controller", "set"), path)
    for column in group_by:
        if column not in SETTING_NAMES:
            raise bad("[sweep].group_by", list(group_by), f"{column!r} is not a setting")

    axes = tuple(_axis(key, value, samples is not None, path) for key, value in raw_axes.items())
    base = path.parent
    for key in ("reference",):
        if key in fixed:
            fixed[key] = _reference(fixed[key], base)
    axes = tuple(
        replace(a, values=tuple(_reference(v, base) for v in a.values))
        if a.name == "reference" and a.values is not None
        else a
        for a in axes
    )

    combos = _grid(axes) if samples is None else _draws(axes, cross, samples, seed, "seed" in fixed)
    runs: list[RunSettings] = []
    seen: set[RunSettings] = set()
    duplicates = 0
    for values in combos:
        settings = _settings(fixed, values, path)
        if settings.controller == "pwampc" and settings.set != "sv":
            settings = replace(settings, set="sv")
        if settings in seen:
            duplicates += 1
            continue
        seen.add(settings)
        runs.append(settings)
    return SweepSpec(
        path=path,
        name=name,
        runs=tuple(runs),
        axes=axes,
        fixed=fixed,
        samples=samples,
        seed=seed,
        cross=cross,
        metrics=metrics,
        error_bound_m=float(bound),
        group_by=group_by,
        duplicates=duplicates,
        text=text,
    )


# ----- parts ----------------------------------------------------------------------------------


def _table(data: Mapping[str, Any], name: str, path: Path) -> Mapping[str, Any]:
    table = data.get(name, {})
    if not isinstance(table, Mapping):
        raise SweepSpecError(f"{path}: {name} = {table!r}: a table [{name}]")
    return table


def _names(
    sweep: Mapping[str, Any], key: str, default: tuple[str, ...], path: Path
) -> tuple[str, ...]:
    value = sweep.get(key, list(default))
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SweepSpecError(f"{path}: [sweep].{key} = {value!r}: a list of names")
    return tuple(value)


def _axis(name: str, value: Any, random: bool, path: Path) -> Axis:
    key = f"[axes].{name}"

    def bad(why: str) -> SweepSpecError:
        return SweepSpecError(f"{path}: {key} = {value!r}: {why}")

    if isinstance(value, list):
        if not value:
            raise bad("an empty list: give at least one value")
        return Axis(name, tuple(value))
    if not isinstance(value, Mapping) or len(value) != 1 or next(iter(value)) not in DISTRIBUTIONS:
        raise bad(f"a list of values or a table with one of {', '.join(DISTRIBUTIONS)}")
    kind, args = next(iter(value.items()))
    if not isinstance(args, list) or not all(
        isinstance(a, int | float) and not isinstance(a, bool) and math.isfinite(a) for a in args
    ):
        raise bad(f"{kind} takes a list of numbers")
    if kind == "range":
        if len(args) not in (2, 3) or not all(isinstance(a, int) for a in args):
            raise bad("range = [start, stop] or [start, stop, step], integers")
        values = tuple(range(*args))
        if not values:
            raise bad("an empty range")
        return Axis(name, values)
    if kind in ("linspace", "logspace"):
        if len(args) != 3 or not isinstance(args[2], int) or args[2] < 1:
            raise bad(f"{kind} = [start, stop, count], count a positive integer")
        space = np.linspace if kind == "linspace" else np.logspace
        return Axis(name, tuple(float(v) for v in space(args[0], args[1], args[2])))
    if not random:
        raise bad(f"{kind} is drawn: it needs [sweep].samples = N")
    if len(args) != 2 or not args[0] < args[1] or (kind == "loguniform" and args[0] <= 0):
        raise bad(f"{kind} = [low, high] with low < high" + (", low > 0" if kind[0] == "l" else ""))
    return Axis(name, None, (kind, float(args[0]), float(args[1])))


def _reference(value: Any, base: Path) -> Any:
    if isinstance(value, str) and Path(value).suffix.lower() in _FILE_SUFFIXES:
        path = Path(value)
        return str(path if path.is_absolute() else (base / path).resolve())
    return value


def _grid(axes: Sequence[Axis]) -> list[dict[str, Any]]:
    names = [a.name for a in axes]
    return [
        dict(zip(names, combo, strict=True))
        for combo in itertools.product(*(a.values for a in axes))
    ]


def _draws(
    axes: Sequence[Axis], cross: Sequence[str], samples: int, seed: int, seed_fixed: bool
) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    drawn = [a for a in axes if a.name not in cross]
    crossed = [a for a in axes if a.name in cross]
    combos = []
    for k in range(samples):
        draw: dict[str, Any] = {a.name: a.draw(rng) for a in drawn}
        if not seed_fixed:
            draw.setdefault("seed", k)
        for combo in itertools.product(*(a.values for a in crossed)):
            combos.append({**draw, **dict(zip((a.name for a in crossed), combo, strict=True))})
    return combos


def _settings(fixed: Mapping[str, Any], values: Mapping[str, Any], path: Path) -> RunSettings:
    merged = {**fixed, **values}
    try:
        return RunSettings.from_mapping(merged)
    except RunSettingsError as exc:
        name = str(exc).split(" = ", 1)[0]
        where = "[fixed]" if name in fixed else "[axes]"
        raise SweepSpecError(f"{path}: {where}.{exc}") from None
    except TypeError as exc:  # a value of a type dataclass checks cannot name
        raise SweepSpecError(f"{path}: {exc}") from None


__all__ = [
    "DEFAULT_ERROR_BOUND_M",
    "DISTRIBUTIONS",
    "SWEEP_KEYS",
    "Axis",
    "SweepSpec",
    "SweepSpecError",
    "load_spec",
    "parse_spec",
]
