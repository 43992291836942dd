"""A fleet's configuration: the shared world and one :class:`SitlConfig` per vehicle.

A fleet of N PX4-like vehicles (``--vehicles N``) shares one clock, one event loop and
one Qualisys server; everything else is each vehicle's own. Vehicle ``k`` (1..N) is
vehicle 1's configuration with:

- MAVLink system id ``k``;
- its MAVLink URIs those of ``--mavlink`` with the port moved on by ``k - 1`` (as PX4's
  multi-vehicle SITL does; port 0 stays 0, a free port);
- the seed ``seed + k - 1`` (noise, gusts, link loss), so vehicle 1 draws what the
  single vehicle draws;
- its rigid body, ``v<k>`` unless named (``--bodies``);
- its start: on the floor at ``x = (k - 1) * spacing_m``, ``y = 0`` of the mocap's world
  (z up, x = north, y = west), from vehicle 1's start (the single vehicle's, by default
  the origin), or where ``starts_xy`` puts it;
- its faults: those of its own configuration in ``own`` (the options after
  ``--fault-vehicle k``), else the ``world`` configuration's (every vehicle's).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from sitl.config import SitlConfig, SitlConfigError
from sitl.mavlink_endpoint import parse_uri

DEFAULT_SPACING_M = 1.0
"""Distance between neighbouring start positions along x, m."""
DEFAULT_COLLISION_RADIUS_M = 0.1
"""Each vehicle's collision sphere, m (a Crazyflie 2.1 is 92 mm motor to motor)."""

BODY_NAME_FORBIDDEN = "<&,@#; "
"""Characters a body name cannot hold: not XML-safe for QTM's parameters, or separators
of the ready line's ``vehicles=BODY@URI#SYSID,...`` field and of ``--bodies``."""


@dataclass(frozen=True)
class FleetConfig:
    """What one fleet run needs.

    Attributes
    ----------
    world : SitlConfig
        The shared part: clock (``lockstep``, ``lockstep_timeout_s``, ``speed``), the
        mocap server (``mocap.host``, ``mocap.port``, ``mocap.rate_hz``), the base seed and
        the profile; its vehicle, link and fault fields are not used.
    vehicles : tuple of SitlConfig
        Vehicle ``k``'s own configuration at index ``k - 1`` (its system id, URIs, seed,
        ``mocap.body``, start, faults).
    collision_radius_m : float
        Every vehicle's collision sphere radius, m.
    """

    world: SitlConfig
    vehicles: tuple[SitlConfig, ...]
    collision_radius_m: float = DEFAULT_COLLISION_RADIUS_M

    def __post_init__(self) -> None:
        if not self.vehicles:
            raise SitlConfigError("a fleet needs at least one vehicle")
        if self.world.vehicle_type != "px4":
            raise SitlConfigError(
                f"vehicle_type = {self.world.vehicle_type!r}: a fleet simulates only the "
                "PX4-like vehicle over MAVLink so far"
            )
        if not (math.isfinite(self.collision_radius_m) and self.collision_radius_m > 0):
            raise SitlConfigError(f"collision radius = {self.collision_radius_m!r} m must be > 0")
        bodies = self.bodies
        for name in bodies:
            if not name or any(c in name for c in BODY_NAME_FORBIDDEN):
                raise SitlConfigError(
                    f"fleet body name {name!r} is empty or holds one of {BODY_NAME_FORBIDDEN!r}"
                )
        if len(set(bodies)) != len(bodies):
            raise SitlConfigError(f"fleet bodies {bodies!r}: each name once")
        ids = [v.vehicle.system_id for v in self.vehicles]
        if len(set(ids)) != len(ids):
            raise SitlConfigError(f"fleet system ids {ids!r}: each once")

    @property
    def bodies(self) -> tuple[str, ...]:
        """The rigid bodies' names, vehicle 1 first."""
        return tuple(v.mocap.body for v in self.vehicles)


def shifted_uri(text: str, offset: int) -> str:
    """The MAVLink URI ``text`` with its port moved on by ``offset`` (port 0 stays 0)."""
    uri = parse_uri(text)
    if uri.port == 0:
        return str(uri)
    port = uri.port + offset
    if port > 65535:
        raise SitlConfigError(f"MAVLink URI {text!r} + {offset}: port {port} is out of range")
    return str(dataclasses.replace(uri, port=port))


def parse_starts(text: str) -> tuple[tuple[float, float], ...]:
    """``"x,y;x,y;..."`` (m, the mocap's world) as pairs; ``SitlConfigError`` names a bad one."""
    out = []
    for part in text.split(";"):
        try:
            x, y = (float(c) for c in part.split(","))
        except ValueError:
            raise SitlConfigError(f"start {part!r} in {text!r}: expected X,Y in metres") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise SitlConfigError(f"start {part!r} in {text!r}: not finite")
        out.append((x, y))
    return tuple(out)


def fleet_config(
    world: SitlConfig,
    count: int,
    *,
    spacing_m: float = DEFAULT_SPACING_M,
    starts_xy: Sequence[tuple[float, float]] | None = None,
    bodies: Sequence[str] | None = None,
    collision_radius_m: float = DEFAULT_COLLISION_RADIUS_M,
    own: Mapping[int, SitlConfig] | None = None,
) -> FleetConfig:
    """The fleet of ``count`` vehicles around ``world`` (module docstring for the rules);
    ``own[k]``, when given, is vehicle ``k``'s configuration (its faults) instead of ``world``.

    Raises
    ------
    SitlConfigError
        A count, spacing, start, body or fault vehicle that does not fit; the message
        names it.
    """
    if count < 1:
        raise SitlConfigError(f"--vehicles {count}: needs at least 1")
    if not (math.isfinite(spacing_m) and spacing_m >= 0):
        raise SitlConfigError(f"--spacing {spacing_m!r}: needs a finite distance >= 0 m")
    names = tuple(bodies) if bodies is not None else tuple(f"v{k}" for k in range(1, count + 1))
    if len(names) != count:
        raise SitlConfigError(f"--bodies {','.join(names)!r}: {len(names)} names for {count}")
    if starts_xy is not None and len(starts_xy) != count:
        raise SitlConfigError(f"--starts: {len(starts_xy)} positions for {count} vehicles")
    if world.lockstep_control_hz is not None:
        raise SitlConfigError(
            f"--lockstep-control-hz {world.lockstep_control_hz!r} with a fleet: a fleet's "
            "lockstep waits at every frame (rule 10 of the contract)"
        )
    own = own or {}
    wrong = sorted(k for k in own if not 1 <= k <= count)
    if wrong:
        raise SitlConfigError(f"--fault-vehicle {wrong[0]}: vehicles are 1..{count}")
    north, east, down = world.vehicle.start_position_ned
    vehicles = []
    for k in range(1, count + 1):
        source = own.get(k, world)
        if starts_xy is None:
            start = (north + (k - 1) * spacing_m, east, down)
        else:
            x, y = starts_xy[k - 1]
            start = (x, -y, down)  # the mocap's y points west: east = -y
        try:
            vehicles.append(
                dataclasses.replace(
                    source,
                    seed=world.seed + k - 1,
                    mavlink=tuple(shifted_uri(u, k - 1) for u in world.mavlink),
                    mocap=dataclasses.replace(source.mocap, body=names[k - 1]),
                    vehicle=dataclasses.replace(
                        source.vehicle, system_id=k, start_position_ned=start
                    ),
                )
            )
        except SitlConfigError:
            raise
        except ValueError as exc:
            raise SitlConfigError(f"vehicle {k}: {exc}") from None
    return FleetConfig(world, tuple(vehicles), collision_radius_m)
