"""The fleet supervisor: above the vehicles' own supervisors, it keeps them apart.

A pure class, like the vehicle supervisor (:mod:`groundstation.flight.supervisor`): each
tick the fleet's view of every vehicle (:class:`VehicleView`) and the time in, a
:class:`FleetDecision` out (operator commands to hand to vehicles, the vehicles whose
reference is paused this tick, events with their reasons). No sockets, no threads;
table-tested with a fake clock (``tests/groundstation/test_fleet_supervisor.py``).

Its rules, by precedence:

1. **E-stop** (:meth:`FleetSupervisor.estop`): every vehicle not yet killed gets
   ``kill`` in the same tick.
2. **A vehicle's failsafe** (its own supervisor landed it, the vehicle took over, it was
   killed, or its session failed): that vehicle is left to its own landing; the others,
   by ``[fleet].on_failsafe``, ``hold`` (tracking stopped: they hover where they are)
   or ``land``. Held ones land, in the file's order, once every failed vehicle is down:
   a headless fleet has no operator to resume them.
3. **Separation** (``[fleet].separation`` ``positions`` or ``plans``): two airborne
   vehicles whose estimated centres are closer than ``min_separation_m`` both hold, and
   land ``hold_then_land_s`` later.
4. **Plans** (``separation = "plans"``): reference time-shifting. The vehicles have a
   priority, their order in the fleet file. A tracking vehicle whose MPC plan
   (:func:`~groundstation.fleet.separation.planned_positions`) comes, at any instant of
   the horizon, within ``min_separation_m`` of the plan of a vehicle before it pauses
   its reference time this tick: its reference holds its point, and its MPC, seeing the
   reference stand still, plans to slow down and wait. Once the conflict clears (the
   other has passed) its reference time runs again from where it stopped. A pause
   longer than ``hold_then_land_s`` (a conflict that does not clear: the other holds
   where this one must pass) lands the paused vehicle.

Why time-shifting and not a keep-out constraint: it changes no controller. The QP
stays the paper's (the same polytope on ``v``, the same cost), so every property the
single-vehicle tests hold for it still holds; the price is that it resolves only
conflicts where waiting helps (paths that cross), not head-on swaps, which end in rule
4's landing (and rule 3 guards the distance meanwhile).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from groundstation.config.schema import FleetConfig
from groundstation.fleet.separation import plan_distance_m
from groundstation.flight.supervisor import AIRBORNE, Command, Phase


@dataclass(frozen=True)
class VehicleView:
    """What the fleet supervisor sees of one vehicle this tick.

    Attributes
    ----------
    name
        The vehicle's name.
    phase
        Its own supervisor's phase.
    position_m
        ``(3,)`` its estimated position (m), or ``None`` without an estimate.
    plan_m
        ``(Np + 1, 3)`` its MPC plan's positions from now (m), or ``None``.
    failsafe
        Why its own supervisor (or the vehicle, or a failed session) ended its flight,
        or ``None``.
    """

    name: str
    phase: Phase
    position_m: NDArray[np.float64] | None = None
    plan_m: NDArray[np.float64] | None = None
    failsafe: str | None = None

    @property
    def airborne(self) -> bool:
        """Whether it flies (take-off to landing)."""
        return self.phase in AIRBORNE


@dataclass(frozen=True)
class FleetEvent:
    """A fleet supervisor's event: its kind, the vehicles involved, why."""

    t_s: float
    kind: str
    vehicles: tuple[str, ...]
    reason: str
    distance_m: float | None = None


@dataclass(frozen=True)
class FleetDecision:
    """What the fleet supervisor decided this tick.

    Attributes
    ----------
    commands
        Operator commands to submit, by vehicle.
    paused
        The vehicles whose reference time stands still this tick.
    events
        What happened, with the reason.
    overridden
        The vehicles the fleet flies now (held or landed by it, killed): their own
        flight scripts must send nothing more.
    min_distance_m
        The least distance between two airborne vehicles' estimates (inf: fewer than two).
    """

    commands: dict[str, Command]
    paused: frozenset[str]
    events: tuple[FleetEvent, ...]
    overridden: frozenset[str]
    min_distance_m: float


@dataclass
class _Hold:
    since_s: float
    reason: str
    land_at_s: float  # inf: when the failed vehicles are down


@dataclass
class FleetSupervisor:
    """The fleet's rules (module docstring), for the vehicles in priority order."""

    config: FleetConfig
    names: tuple[str, ...]
    _estop: str | None = None
    _killed: set[str] = field(default_factory=set)
    _failed: dict[str, str] = field(default_factory=dict)
    _held: dict[str, _Hold] = field(default_factory=dict)
    _landing: dict[str, str] = field(default_factory=dict)
    _paused_since: dict[str, float] = field(default_factory=dict)

    def estop(self, reason: str) -> None:
        """Kill every vehicle on the next :meth:`update` (thread-safe: one assignment)."""
        self._estop = reason

    @property
    def estopped(self) -> bool:
        """Whether the e-stop was asked for."""
        return self._estop is not None

    @property
    def estop_reason(self) -> str | None:
        """Why the e-stop was asked for (``None``: it was not)."""
        return self._estop

    def estop_pending(self, vehicles: int) -> bool:
        """Whether an e-stop was asked and not every one of ``vehicles`` was told yet."""
        return self._estop is not None and len(self._killed) < vehicles

    def update(self, now: float, views: list[VehicleView]) -> FleetDecision:
        """The decision for this tick (module docstring)."""
        by_name = {v.name: v for v in views}
        commands: dict[str, Command] = {}
        events: list[FleetEvent] = []
        if self._estop is not None:
            targets = tuple(v.name for v in views if v.name not in self._killed)
            if targets:
                events.append(FleetEvent(now, "estop", targets, self._estop))
            for name in targets:
                commands[name] = Command.KILL
                self._killed.add(name)
            return self._decision(commands, frozenset(), events, views)
        self._failsafes(now, views, commands, events)
        if self.config.separation != "off":
            self._separation(now, views, commands, events)
        paused: frozenset[str] = frozenset()
        if self.config.separation == "plans":
            paused = self._plans(now, views, commands, events)
        self._land_due(now, by_name, commands, events)
        return self._decision(commands, paused, events, views)

    # --- the rules ---------------------------------------------------------------------

    def _failsafes(self, now, views, commands, events) -> None:
        fresh = [v for v in views if v.failsafe and v.name not in self._failed]
        for v in fresh:
            self._failed[v.name] = v.failsafe or ""
            self._held.pop(v.name, None)
            self._landing.pop(v.name, None)
            policy = self.config.on_failsafe
            others = tuple(
                o.name
                for o in views
                if o.name not in self._failed and o.airborne and o.name not in self._landing
            )
            events.append(
                FleetEvent(now, "failsafe", (v.name,), f"{v.failsafe}; the others {policy}")
            )
            for name in others:
                reason = f"failsafe of {v.name}"
                if policy == "land":
                    self._land(name, reason, commands)
                    events.append(FleetEvent(now, "land", (name,), reason))
                elif name not in self._held:
                    self._hold(now, name, reason, math.inf, by=views, commands=commands)
                    events.append(FleetEvent(now, "hold", (name,), reason))

    def _separation(self, now, views, commands, events) -> None:
        flying = [v for v in views if v.airborne and v.position_m is not None]
        for i, a in enumerate(flying):
            for b in flying[i + 1 :]:
                d = float(np.linalg.norm(a.position_m - b.position_m))
                if d >= self.config.min_separation_m:
                    continue
                involved = tuple(
                    n
                    for n in (a.name, b.name)
                    if n not in self._held and n not in self._landing and n not in self._failed
                )
                if not involved:
                    continue
                reason = (
                    f"{a.name} and {b.name} {d:.3f} m apart, below "
                    f"[fleet].min_separation_m = {self.config.min_separation_m}"
                )
                events.append(FleetEvent(now, "separation", involved, reason, d))
                for name in involved:
                    land_at = now + self.config.hold_then_land_s
                    self._hold(now, name, reason, land_at, by=views, commands=commands)

    def _plans(self, now, views, commands, events) -> frozenset[str]:
        paused = set()
        min_d = self.config.min_separation_m
        for j, b in enumerate(views):
            if b.phase is not Phase.TRACKING or b.plan_m is None or b.name in self._held:
                continue
            conflict = None
            for a in views[:j]:
                if not a.airborne or a.plan_m is None:
                    continue
                d = plan_distance_m(a.plan_m, b.plan_m)
                if d < min_d:
                    conflict = (a.name, d)
                    break
            if conflict is None:
                if self._paused_since.pop(b.name, None) is not None:
                    events.append(FleetEvent(now, "resume", (b.name,), "its plan is clear"))
                continue
            paused.add(b.name)
            since = self._paused_since.setdefault(b.name, now)
            if since == now:
                events.append(
                    FleetEvent(
                        now,
                        "pause",
                        (b.name, conflict[0]),
                        f"its plan comes {conflict[1]:.3f} m from {conflict[0]}'s",
                        conflict[1],
                    )
                )
            elif now - since > self.config.hold_then_land_s:
                reason = (
                    f"its plan conflicted with {conflict[0]}'s for more than "
                    f"[fleet].hold_then_land_s = {self.config.hold_then_land_s} s"
                )
                self._paused_since.pop(b.name)
                paused.discard(b.name)
                self._land(b.name, reason, commands)
                events.append(FleetEvent(now, "land", (b.name,), reason))
        return frozenset(paused)

    def _land_due(self, now, by_name, commands, events) -> None:
        failed_down = all(
            name not in by_name or not by_name[name].airborne for name in self._failed
        )
        for name in [n for n in self.names if n in self._held]:
            hold = self._held[name]
            if now >= hold.land_at_s or (math.isinf(hold.land_at_s) and failed_down):
                del self._held[name]
                why = "the failed vehicles are down" if math.isinf(hold.land_at_s) else "held"
                reason = f"{hold.reason}; {why}: landing"
                self._land(name, reason, commands)
                events.append(FleetEvent(now, "land", (name,), reason))

    # --- helpers -----------------------------------------------------------------------

    def _hold(self, now, name, reason, land_at_s, *, by, commands) -> None:
        self._held[name] = _Hold(now, reason, land_at_s)
        self._paused_since.pop(name, None)
        phase = next(v.phase for v in by if v.name == name)
        if phase is Phase.TRACKING:
            commands[name] = Command.STOP

    def _land(self, name: str, reason: str, commands: dict[str, Command]) -> None:
        self._held.pop(name, None)
        self._landing[name] = reason
        commands[name] = Command.LAND

    def _decision(self, commands, paused, events, views) -> FleetDecision:
        flying = [v for v in views if v.airborne and v.position_m is not None]
        best = math.inf
        for i, a in enumerate(flying):
            for b in flying[i + 1 :]:
                best = min(best, float(np.linalg.norm(a.position_m - b.position_m)))
        overridden = frozenset(self._held) | frozenset(self._landing) | frozenset(self._killed)
        return FleetDecision(commands, paused, tuple(events), overridden, best)

    def override_reason(self, name: str) -> str | None:
        """Why the fleet flies ``name`` now (held, landed, killed), or ``None``."""
        if name in self._killed:
            return f"fleet e-stop: {self._estop}"
        if name in self._landing:
            return self._landing[name]
        if name in self._held:
            return self._held[name].reason
        return None
