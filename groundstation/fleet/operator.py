"""The fleet's control socket: one server for every vehicle, the fleet's e-stop on it.

:class:`FleetControlServer` is the operator server (:mod:`groundstation.operator.server`)
of a :class:`~groundstation.fleet.runtime.FleetRuntime`: it speaks the fleet's messages
of :mod:`groundstation.operator.protocol` (:class:`~groundstation.operator.protocol.FleetHello`,
:class:`~groundstation.operator.protocol.FleetSnapshot`, fleet commands answered by one
:class:`~groundstation.operator.protocol.FleetCommandReply`, the e-stop), with one
:class:`~groundstation.operator.server.VehicleFeed` per vehicle, so each vehicle's
samples and events reach a client as a single vehicle's would.

The fleet's loop calls only :meth:`FleetControlServer.observe`, after each fleet tick (it
is a :data:`~groundstation.fleet.runtime.FleetObserver`): one ``deque.append`` per vehicle
that ticked and one assignment for the fleet's own state. Commands reach a vehicle
through its session's ``submit`` (taken on its next tick), the e-stop through the
runtime's ``estop`` (every vehicle killed on the fleet's next tick), never by waiting on
the loop.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from groundstation.config.fleet_file import FleetVehicle
from groundstation.fleet.runtime import FleetRuntime
from groundstation.flight.scripts import ManualFlight
from groundstation.flight.session import FlightError
from groundstation.flight.snapshot import CommandTicket, Outcome, Snapshot
from groundstation.flight.supervisor import Command
from groundstation.operator.codec import Message
from groundstation.operator.protocol import (
    PROTOCOL_VERSION,
    CommandRequest,
    Error,
    EstopRequest,
    FleetCommandReply,
    FleetCommandRequest,
    FleetHello,
    FleetMember,
    FleetSnapshot,
    FleetVehicleState,
    VehicleReply,
)
from groundstation.operator.server import (
    DEFAULT_RATE_HZ,
    SAMPLE_WINDOW_S,
    ControlSocketError,
    Cursor,
    OperatorServer,
    VehicleFeed,
    _Client,
    socket_path,
    vehicle_hello,
)
from groundstation.operator.state import finite_or_none


@dataclass(frozen=True)
class _FleetTick:
    """The fleet's own state after one tick, as the loop left it."""

    t_s: float
    ticks: int
    estop: str | None
    min_separation_m: float | None
    min_separation_flight_m: float | None
    fleet: dict[str, str | None]
    failed: dict[str, str | None]


class FleetControlServer(OperatorServer):
    """Serves the control socket of a fleet flight (module docstring).

    Parameters
    ----------
    runtime
        The fleet's runtime.
    path
        The socket's path; a stale socket there is replaced, a live one is an error.
    info
        Fields of the :class:`~groundstation.operator.protocol.FleetHello` (``log_dir``)
        over what the runtime knows.
    rate_hz
        Snapshots per second to each client.
    """

    def __init__(
        self,
        runtime: FleetRuntime,
        path: str | os.PathLike[str],
        info: dict[str, Any] | None = None,
        rate_hz: float = DEFAULT_RATE_HZ,
    ) -> None:
        assert rate_hz > 0.0, f"snapshot rate must be positive, got {rate_hz}"
        members = runtime.members
        config = runtime.supervisor.config
        hello = FleetHello(
            version=PROTOCOL_VERSION,
            pid=os.getpid(),
            vehicles=tuple(FleetMember(m.name, vehicle_hello(m.session, rate_hz)) for m in members),
            rate_hz=1.0 / runtime.pacer.ts,
            lockstep=members[0].session.lockstep,
            snapshot_rate_hz=rate_hz,
            sample_window_s=SAMPLE_WINDOW_S,
            min_separation_m=config.min_separation_m,
            separation=config.separation,
        )
        super().__init__(path, dataclasses.replace(hello, **(info or {})), rate_hz)
        self.runtime = runtime
        self.feeds = {m.name: VehicleFeed(m.session) for m in members}
        self._seen: dict[str, Snapshot | None] = {m.name: None for m in members}
        self._tick: _FleetTick | None = None

    def __enter__(self) -> FleetControlServer:
        self.start()
        return self

    # --- the fleet loop's side ---------------------------------------------------------

    def observe(self, runtime: FleetRuntime, now: float) -> Outcome | None:
        """Hand the fleet's tick over (a fleet observer: called by the loop, never blocks,
        ends nothing)."""
        for m in runtime.members:
            snap = m.last
            if snap is not None and snap is not self._seen[m.name]:  # a failed one's stays
                self._seen[m.name] = snap
                self.feeds[m.name].observe(snap)
        supervisor = runtime.supervisor
        decision = runtime.last_decision
        self._tick = _FleetTick(  # one assignment: the server thread reads it whole
            t_s=float(now),
            ticks=runtime.ticks,
            estop=supervisor.estop_reason,
            min_separation_m=None if decision is None else finite_or_none(decision.min_distance_m),
            min_separation_flight_m=finite_or_none(runtime.min_distance_m),
            fleet={m.name: supervisor.override_reason(m.name) for m in runtime.members},
            failed={m.name: m.failed for m in runtime.members},
        )
        return None

    # --- what is served ----------------------------------------------------------------

    def _drain(self) -> bool:
        for feed in self.feeds.values():
            feed.drain()
        return self._tick is not None and any(f.latest is not None for f in self.feeds.values())

    def _cursors(self) -> dict[str, Cursor]:
        return {name: feed.cursor() for name, feed in self.feeds.items()}

    def _base(self) -> FleetSnapshot:
        tick = self._tick
        assert tick is not None
        vehicles = tuple(
            FleetVehicleState(
                name,
                feed.base_state(self._snapshot_seq),
                fleet=tick.fleet.get(name),
                failed=tick.failed.get(name),
            )
            for name, feed in self.feeds.items()
            if feed.latest is not None
        )
        return FleetSnapshot(
            seq=self._snapshot_seq,
            t_s=tick.t_s,
            ticks=tick.ticks,
            vehicles=vehicles,
            estop=tick.estop,
            min_separation_m=tick.min_separation_m,
            min_separation_flight_m=tick.min_separation_flight_m,
        )

    def _state_for(self, client: _Client, base: Message) -> FleetSnapshot:
        assert isinstance(base, FleetSnapshot)
        vehicles = tuple(
            dataclasses.replace(
                v, state=self.feeds[v.name].for_client(client.cursors[v.name], v.state)
            )
            for v in base.vehicles
        )
        lost = sum(feed.overflowed for feed in self.feeds.values())  # every client's
        return dataclasses.replace(base, vehicles=vehicles, snapshots_dropped=client.dropped + lost)

    def _command(self, client: _Client, request: Message) -> None:
        names = tuple(self.feeds)
        if isinstance(request, EstopRequest):
            self.runtime.estop(request.reason)
            why = f"e-stop ({request.reason}): killed on the fleet's next tick"
            replies = tuple(VehicleReply(name, True, why) for name in names)
            self._queue(client, FleetCommandReply(request.id, Command.KILL, replies))
            return
        if not isinstance(request, FleetCommandRequest):
            rid = request.id if isinstance(request, CommandRequest) else None
            why = (
                f"{request.TYPE}: this server flies a fleet ({', '.join(names)}); address "
                f"a command to vehicles by name ({FleetCommandRequest.TYPE!r}), or e-stop "
                f"them all ({EstopRequest.TYPE!r})"
            )
            self._queue(client, Error(rid, why))
            return
        unknown = [n for n in request.vehicles if n not in self.feeds]
        if unknown:
            why = f"{request.TYPE}: no vehicle {unknown[0]!r} in the fleet ({', '.join(names)})"
            self._queue(client, Error(request.id, why))
            return
        members = {m.name: m for m in self.runtime.members}
        tickets = []
        for name in request.vehicles:
            m = members[name]
            if m.live:
                tickets.append(m.session.submit(request.command))
            else:  # its session no longer ticks: nobody would answer
                ticket = CommandTicket(request.command)
                ticket.resolve((False, f"its session stopped: {m.failed}"))
                tickets.append(ticket)

        def answer(replies: list[tuple[bool, str]]) -> FleetCommandReply:
            return FleetCommandReply(
                request.id,
                request.command,
                tuple(
                    VehicleReply(name, accepted, reason)
                    for name, (accepted, reason) in zip(request.vehicles, replies, strict=True)
                ),
            )

        self._expect(client, tuple(tickets), answer)


@contextlib.contextmanager
def serve_fleet(
    runtime: FleetRuntime, control_socket: str, log_dir: Path
) -> Iterator[FleetControlServer | None]:
    """The fleet's control socket at ``control_socket`` (``auto``: the per-run path,
    ``off``: none), closed on the way out; :class:`FlightError` when it cannot be served."""
    path = socket_path(control_socket)
    if path is None:
        yield None
        return
    server = FleetControlServer(runtime, path, {"log_dir": str(log_dir)})
    try:
        server.start()
    except ControlSocketError as exc:
        raise FlightError(str(exc)) from exc
    try:
        yield server
    finally:
        server.close()


def manual_flights(vehicles: list[FleetVehicle]) -> dict[str, ManualFlight]:
    """``gs run --fleet --manual``: every vehicle waits for the operator's commands, its
    flight over once down and disarmed after flying, or killed (as one vehicle's)."""
    return {v.name: ManualFlight(hover_s=v.config.flight.hover_s) for v in vehicles}


__all__ = ["FleetControlServer", "manual_flights", "serve_fleet"]
