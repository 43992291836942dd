"""The station's configuration: one TOML file into frozen dataclasses.

Every default flies the bundled SITL (``gs run --sitl``); every limit default is the
paper's (Table I; Table III's presets are chosen per reference). An unknown section or
key, a value of the wrong type or out of range is a :class:`ConfigError` that names it
(``[safety].pose_timeout_s = -1.0: must be positive``). ``gs config --print-default``
writes the commented default file.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controllers.flatness import GRAVITY
from links.signing import SigningKeyError, load_key


class ConfigError(ValueError):
    """A configuration problem; the message names the section, key and value."""


def _positive(section: str, **values: float) -> None:
    for key, value in values.items():
        if not (math.isfinite(value) and value > 0.0):
            raise ConfigError(f"[{section}].{key} = {value!r}: must be a positive number")


def _choice(section: str, key: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"[{section}].{key} = {value!r}: choose one of {', '.join(choices)}")


@dataclass(frozen=True)
class VehicleConfig:
    """The vehicle's input limits (Table I) and its MAVLink system id."""

    thrust_max: float = 2.0 * GRAVITY  # m/s^2 of mass-normalised thrust at MAVLink thrust 1.0
    roll_max_deg: float = 10.0  # deg, phi_max
    pitch_max_deg: float = 10.0  # deg, theta_max
    system_id: int = 1  # MAVLink target system

    def __post_init__(self) -> None:
        _positive("vehicle", thrust_max=self.thrust_max)
        for key in ("roll_max_deg", "pitch_max_deg"):
            value = getattr(self, key)
            if not 0.0 < value < 90.0:
                raise ConfigError(f"[vehicle].{key} = {value!r}: must lie in (0, 90) deg")
        if self.thrust_max <= GRAVITY:
            raise ConfigError(
                f"[vehicle].thrust_max = {self.thrust_max!r}: must exceed g = {GRAVITY} m/s^2"
            )
        if not 1 <= self.system_id <= 255:
            raise ConfigError(f"[vehicle].system_id = {self.system_id!r}: must lie in 1..255")


@dataclass(frozen=True)
class LinkConfig:
    """How the station talks to the vehicle."""

    backend: str = "pymavlink"  # "pymavlink", "mavsdk" or "crazyflie" (cflib)
    url: str = "udpout:127.0.0.1:14550"  # the SITL listens there; crazyflie: a cflib URI
    tlog: bool = True  # write a .tlog of all MAVLink traffic into the flight directory
    connect_timeout_s: float = 10.0
    signing_key_file: str = ""  # MAVLink 2 signing key: 64 hex digits or 32 raw bytes
    signing_passphrase: str = ""  # or a passphrase (key = its SHA-256); "": no signing

    def __post_init__(self) -> None:
        _choice("link", "backend", self.backend, ("pymavlink", "mavsdk", "crazyflie"))
        _positive("link", connect_timeout_s=self.connect_timeout_s)
        try:
            key = self.signing_key()
        except SigningKeyError as exc:
            raise ConfigError(f"[link].signing_key_file / signing_passphrase: {exc}") from None
        if key is not None and self.backend != "pymavlink":
            raise ConfigError(f"[link].backend = {self.backend!r}: signing needs pymavlink")

    def signing_key(self) -> bytes | None:
        """The 32-byte MAVLink 2 signing key, or None when signing is off."""
        return load_key(self.signing_key_file or None, self.signing_passphrase or None)


@dataclass(frozen=True)
class MocapConfig:
    """Where the poses come from."""

    source: str = "qualisys"  # "qualisys", "motioncapture" or "replay"
    host: str = "127.0.0.1"
    port: int = 22223  # QTM's real-time port
    body: str = "cf1"  # the rigid body's name in the mocap system
    latency_s: float = 0.0  # known capture-to-timestamp latency to compensate
    system_type: str = "vicon"  # libmotioncapture's system type, for source "motioncapture"
    replay_file: str = ""  # a flight log's ticks.csv, for source "replay"
    connect_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        _choice("mocap", "source", self.source, ("qualisys", "motioncapture", "replay"))
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"[mocap].port = {self.port!r}: must lie in 0..65535")
        if not (math.isfinite(self.latency_s) and 0.0 <= self.latency_s < 1.0):
            raise ConfigError(f"[mocap].latency_s = {self.latency_s!r}: must lie in [0, 1) s")
        _positive("mocap", connect_timeout_s=self.connect_timeout_s)
        if self.source == "replay" and not self.replay_file:
            raise ConfigError("[mocap].replay_file must name a flight log for source 'replay'")


@dataclass(frozen=True)
class ControllerConfig:
    """Which controller flies, on which constraint set and QP backend."""

    name: str = "fbmpc"  # "fbmpc" or "pwampc"
    set: str = "sv"  # "sv", "pv", "bv", "inscribed" or "yaw" (FB-MPC only)
    backend: str = "daqp"  # "daqp" or "osqp"
    preset: str = ""  # a Table III preset such as "ref2-fbmpc"; "" = the reference's own
    offset_free: bool = True  # compensate the estimator's disturbance acceleration
    n0: int = 2  # N0 of Algorithm 1 for the set "sv"
    rate_hz: float = 0.0  # control rate; 0 = the preset's 1/ts (Table III: 4 to 10 Hz)

    def __post_init__(self) -> None:
        _choice("controller", "name", self.name, ("fbmpc", "pwampc"))
        _choice("controller", "set", self.set, ("sv", "pv", "bv", "inscribed", "yaw"))
        _choice("controller", "backend", self.backend, ("daqp", "osqp"))
        if self.n0 < 1:
            raise ConfigError(f"[controller].n0 = {self.n0!r}: must be >= 1")
        if not (math.isfinite(self.rate_hz) and 0.0 <= self.rate_hz <= 1000.0):
            raise ConfigError(f"[controller].rate_hz = {self.rate_hz!r}: must lie in [0, 1000]")


@dataclass(frozen=True)
class ReferenceConfig:
    """The trajectory to track."""

    name: str = "ref1"  # "ref1".."ref4" or the path of a way-point file (CSV or TOML)
    yaw_deg: float = 0.0  # commanded yaw (the paper flies at 0)

    def __post_init__(self) -> None:
        if not self.name:
            raise ConfigError("[reference].name is empty: give ref1..ref4 or a file")
        if not math.isfinite(self.yaw_deg):
            raise ConfigError(f"[reference].yaw_deg = {self.yaw_deg!r}: must be finite")


@dataclass(frozen=True)
class FlightConfig:
    """The flight sequence around the reference."""

    takeoff_speed_m_s: float = 0.4  # mean speed of the take-off transfer
    landing_speed_m_s: float = 0.25  # mean speed of the landing transfer
    hover_s: float = 2.0  # hover before tracking starts and after it ends
    settle_tolerance_m: float = 0.05  # take-off is complete within this of the start point
    touchdown_height_m: float = 0.04  # landing is complete below this height

    def __post_init__(self) -> None:
        _positive(
            "flight",
            takeoff_speed_m_s=self.takeoff_speed_m_s,
            landing_speed_m_s=self.landing_speed_m_s,
            settle_tolerance_m=self.settle_tolerance_m,
            touchdown_height_m=self.touchdown_height_m,
        )
        if not (math.isfinite(self.hover_s) and self.hover_s >= 0.0):
            raise ConfigError(f"[flight].hover_s = {self.hover_s!r}: must be >= 0")


@dataclass(frozen=True)
class SafetyConfig:
    """The supervisor's thresholds (groundstation.flight.supervisor.Limits)."""

    link_timeout_s: float = 1.5  # age of the vehicle's last message, any type
    pose_timeout_s: float = 1.0  # shorter dropouts are ridden out on the estimator
    invalid_pose_streak: int = 20
    fallback_streak: int = 10
    refused_streak: int = 3
    geofence_min_m: tuple[float, float, float] = (-2.0, -2.0, -0.2)
    geofence_max_m: tuple[float, float, float] = (2.0, 2.0, 2.5)

    def __post_init__(self) -> None:
        _positive(
            "safety",
            link_timeout_s=self.link_timeout_s,
            pose_timeout_s=self.pose_timeout_s,
        )
        for key in ("invalid_pose_streak", "fallback_streak", "refused_streak"):
            if getattr(self, key) < 1:
                raise ConfigError(f"[safety].{key} = {getattr(self, key)!r}: must be >= 1")
        for key in ("geofence_min_m", "geofence_max_m"):
            value = getattr(self, key)
            if len(value) != 3 or not all(math.isfinite(x) for x in value):
                raise ConfigError(f"[safety].{key} = {list(value)!r}: three finite numbers")
        if any(lo >= hi for lo, hi in zip(self.geofence_min_m, self.geofence_max_m, strict=True)):
            raise ConfigError(
                f"[safety].geofence_min_m = {list(self.geofence_min_m)} is not below "
                f"geofence_max_m = {list(self.geofence_max_m)}"
            )


@dataclass(frozen=True)
class LogConfig:
    """Where flights are recorded."""

    dir: str = "flights"


@dataclass(frozen=True)
class StationConfig:
    """The whole configuration."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    flight: FlightConfig = field(default_factory=FlightConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    log: LogConfig = field(default_factory=LogConfig)

    def __post_init__(self) -> None:
        if self.controller.set == "yaw" and self.controller.name != "fbmpc":
            raise ConfigError("[controller].set = 'yaw' needs [controller].name = 'fbmpc'")

    def replace(self, section: str, **changes: Any) -> StationConfig:
        """A copy with some keys of one section changed (validated like the file)."""
        current = getattr(self, section)
        return dataclasses.replace(
            self,
            **{section: _build(section, type(current), {**dataclasses.asdict(current), **changes})},
        )


def load_config(path: str | Path | None) -> StationConfig:
    """The configuration in ``path`` (TOML), or the defaults for ``None``."""
    if path is None:
        return StationConfig()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from exc
    return config_from_dict(data)


def config_from_dict(data: dict[str, Any]) -> StationConfig:
    """Build and validate a :class:`StationConfig` from a TOML-shaped dictionary."""
    sections = {f.name: f for f in dataclasses.fields(StationConfig)}
    built = {}
    hints = typing.get_type_hints(StationConfig)
    for name, table in data.items():
        if name not in sections:
            raise ConfigError(f"unknown section [{name}]; known: {', '.join(sections)}")
        if not isinstance(table, dict):
            raise ConfigError(f"[{name}] must be a table, got {table!r}")
        built[name] = _build(name, hints[name], table)
    return StationConfig(**built)


_RENAMED = {("safety", "heartbeat_timeout_s"): "link_timeout_s"}
"""Keys that were renamed, for the error an old file gets."""


def _build(section: str, cls: type, table: dict[str, Any]) -> Any:
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    values = {}
    for key, value in table.items():
        if key not in known:
            renamed = _RENAMED.get((section, key))
            hint = f"; it is now [{section}].{renamed}" if renamed else ""
            raise ConfigError(
                f"unknown key [{section}].{key}{hint}; known: {', '.join(sorted(known))}"
            )
        values[key] = _coerce(section, key, value, hints[key])
    try:
        return cls(**values)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"[{section}]: {exc}") from exc


def _coerce(section: str, key: str, value: Any, hint: Any) -> Any:
    where = f"[{section}].{key} = {value!r}"
    origin = typing.get_origin(hint)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: must be true or false")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: must be an integer")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: must be a number")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: must be a string")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: must be a list")
        args = typing.get_args(hint)
        if len(value) != len(args):
            raise ConfigError(f"{where}: must have {len(args)} entries")
        return tuple(_coerce(section, key, v, a) for v, a in zip(value, args, strict=True))
    if isinstance(hint, types.UnionType):
        raise ConfigError(f"{where}: unsupported optional value")
    raise ConfigError(f"{where}: unsupported type {hint!r}")


def default_config_text() -> str:
    """The default configuration as a commented TOML file (``gs config --print-default``)."""
    lines = [
        "# fbmpc-groundstation configuration. Every value shown is the default;",
        "# delete what you do not change. Units: SI (m, s, m/s^2), angles in degrees.",
    ]
    for section in dataclasses.fields(StationConfig):
        cls = typing.get_type_hints(StationConfig)[section.name]
        lines += ["", f"[{section.name}]", f"# {cls.__doc__.splitlines()[0]}"]
        comments = _field_comments(cls)
        for f in dataclasses.fields(cls):
            value = getattr(cls(), f.name)
            comment = f"  # {comments[f.name]}" if f.name in comments else ""
            lines.append(f"{f.name} = {_toml_value(value)}{comment}")
    return "\n".join(lines) + "\n"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _field_comments(cls: type) -> dict[str, str]:
    """The trailing ``# comment`` of each field in the class source."""
    import inspect

    comments = {}
    for line in inspect.getsource(cls).splitlines():
        stripped = line.strip()
        if ":" in stripped and "#" in stripped and not stripped.startswith("#"):
            name = stripped.split(":", 1)[0].strip()
            comments[name] = stripped.split("#", 1)[1].strip()
    return comments
