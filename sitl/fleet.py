"""A fleet: N PX4-like vehicles in one process, one clock, one event loop, one mocap stream.

:class:`FleetSimulation` is a :class:`sitl.event_loop.SimulationCore` whose hooks fan out
to N :class:`FleetVehicle` (each a :class:`sitl.simulation.Simulation`: its own plant,
autopilot, battery, failsafes, MAVLink endpoint and system id, seeded noise and faults;
see :mod:`sitl.fleet_config`). The core's loop, its order of events and its two clocks
are used unchanged: at equal times the vehicles take their turn in fleet order inside
each kind of event (incoming messages, autopilot tick, telemetry, mocap frame, outgoing).

Mocap: one Qualisys server, one frame per frame time carrying every body in fleet order.
A body inside its vehicle's dropout window is sent untracked (NaN, as QTM does); when
every body is inside one, no frame is published (as the single vehicle).

Lockstep (the package docstring's contract, per vehicle): the world moves on past a
published frame once every vehicle *waited for* has answered it on its own endpoint
(:meth:`FleetVehicle.has_answered`), or after the lockstep timeout. A vehicle is waited
for when its body was tracked in the frame and a station has talked to it (some MAVLink
frame arrived on its endpoint, :attr:`FleetVehicle.talked_to`); a vehicle no station
flies does not hold the others back.

Collisions (:mod:`sitl.fleet_collisions`): after every advance of the clock the true
centres are checked; each vehicle of a new collision is dropped: a STATUSTEXT
``collision with vK`` (CRITICAL), then the autopilot's forced disarm (the kill: motors
off at once; its own STATUSTEXT), then a HEARTBEAT saying disarmed; it falls to the floor.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable

from sitl import telemetry
from sitl.dynamics import PlantState, PoseSample
from sitl.event_loop import FrameCounts, SimulationCore, TrajectoryPoint
from sitl.fleet_collisions import Collision, CollisionMonitor
from sitl.fleet_config import FleetConfig
from sitl.px4_modes import CMD_COMPONENT_ARM_DISARM, FORCE_MAGIC, Severity
from sitl.qtm_server import QtmServer
from sitl.simulation import Simulation


class FleetVehicle(Simulation):
    """One vehicle of a fleet: a :class:`Simulation` whose loop, clock and mocap server are
    the fleet's (:class:`FleetSimulation` calls its hooks; its own :meth:`run` is unused).
    """

    batch_bytes = 0  # the fleet's frames are not held: each message goes out as it is sent

    def _open_mocap(self) -> None:
        """No server of its own: the fleet's one server carries every body."""

    @property
    def body(self) -> str:
        """The vehicle's rigid body name."""
        return self.config.mocap.body

    @property
    def talked_to(self) -> bool:
        """True once a good MAVLink frame arrived on the vehicle's endpoint."""
        return self.link.stats.frames_in > 0

    def has_answered(self) -> bool:
        """Whether the vehicle holds its answer to the frame the fleet waits on: a
        ``SET_ATTITUDE_TARGET`` echoing the frame's time (:meth:`_check_release`), or no
        frame to answer (its body untracked in it)."""
        return self._awaiting_ms is None or self._released

    def in_dropout(self, t_s: float) -> bool:
        """Whether ``t_s`` is inside one of the vehicle's mocap dropout windows."""
        return any(start <= t_s < start + length for start, length in self.config.mocap.dropouts)

    def measure(self, t_s: float) -> PoseSample:
        """The mocap's pose of the body now, spoiled as a glitch window says."""
        return self._glitch(t_s, self.plant.measure_pose())

    def frame_published(self, frame_number: int, time_us: int, tracked: bool) -> None:
        """The fleet published frame ``frame_number`` (with this body if ``tracked``):
        record the true state and, in lockstep, wait for the answer if tracked."""
        if tracked:
            self.stats.frames_published += 1
        if self.trajectory is not None:
            s = self.plant.state
            self.trajectory.append(
                TrajectoryPoint(
                    frame_number,
                    time_us,
                    tuple(s.position_ned.tolist()),
                    tuple(s.velocity_ned.tolist()),
                    s.q_ned_frd,
                )
            )
        self._awaiting_ms = time_us // 1000 if tracked and self.config.lockstep else None
        self._released = False

    def crash(self, other: str) -> None:
        """Collided with ``other``: say so, then the forced disarm (motors off in the air)."""
        now_s = self._now_us * 1e-6
        text = telemetry.statustext(self.link.encoder, Severity.CRITICAL, f"collision with {other}")
        self.link.send(text, now_s)
        params = (0.0, float(FORCE_MAGIC), 0.0, 0.0, 0.0, 0.0, 0.0)
        self.commander.on_command(now_s, CMD_COMPONENT_ARM_DISARM, params, self.plant.state)
        self._decide()
        self._send_message(telemetry.HEARTBEAT)

    def send_heartbeat(self) -> None:
        """One HEARTBEAT now (the frozen start's discovery beat)."""
        self._send_message(telemetry.HEARTBEAT)


class FleetSimulation(SimulationCore):
    """N vehicles on one clock and one ``select`` loop; :meth:`run` until :meth:`stop`.

    Parameters
    ----------
    config : FleetConfig
        The shared world and each vehicle's configuration.
    record_trajectory : bool
        Keep each vehicle's true state at every published frame in its ``trajectory``.
    on_collision : callable, optional
        Called with each :class:`Collision` as it happens (the CLI prints it).

    Attributes
    ----------
    vehicles : list of FleetVehicle
        Vehicle ``k`` at index ``k - 1``.
    collisions : CollisionMonitor
        The collisions so far and the smallest airborne separation.
    """

    def __init__(
        self,
        config: FleetConfig,
        record_trajectory: bool = False,
        on_collision: Callable[[Collision], None] | None = None,
    ) -> None:
        super().__init__(config.world)
        self.fleet_config = config
        self.stats = FrameCounts()
        self.on_collision = on_collision
        self.collisions = CollisionMonitor(config.bodies, config.collision_radius_m)
        self.vehicles: list[FleetVehicle] = []
        self._owner: dict[socket.socket, FleetVehicle] = {}
        self._next_beat: float | None = None
        try:
            for vehicle_config in config.vehicles:
                self.vehicles.append(FleetVehicle(vehicle_config, record_trajectory))
            self._owner = {s: v for v in self.vehicles for s in v.link.sockets}
            self._open_mocap()
        except (OSError, ValueError):
            self.close()
            raise

    def _open_mocap(self) -> None:
        m = self.config.mocap
        self.mocap = QtmServer(m.host, m.port, rate_hz=m.rate_hz, bodies=self.fleet_config.bodies)

    @property
    def state(self) -> PlantState:
        """Not one state: each vehicle has its own (``vehicles[k - 1].state``); the core's
        own plant stands unused."""
        raise AttributeError("a fleet has one state per vehicle: use vehicles[k - 1].state")

    def ready_line(self) -> str:
        """The single vehicle's ready line for vehicle 1, then
        ``vehicles=BODY@URI#SYSID,...`` (each vehicle's first MAVLink URI)."""
        host, port = self.mocap.address
        clock = "lockstep" if self.config.lockstep else f"realtime:{self.config.speed:g}"
        first = self.vehicles[0]
        fleet = ",".join(
            f"{v.body}@{v.link.bound_uris()[0]}#{v.config.vehicle.system_id}" for v in self.vehicles
        )
        return (
            f"SITL READY mavlink={','.join(first.link.bound_uris())} mocap={host}:{port} "
            f"profile={first.profile.name} clock={clock} seed={self.config.seed} "
            f"vehicles={fleet}"
        )

    def report(self) -> dict[str, object]:
        """The fleet report: collisions, smallest airborne separation, vehicle count."""
        return self.collisions.report()

    def close(self) -> None:
        """Close every socket (idempotent)."""
        for v in self.vehicles:
            v.close()
        super().close()

    # -- the loop's hooks, fanned out to the vehicles ----------------------------------------

    def _while_frozen(self) -> None:
        # As the single vehicle: heartbeats once a wall-clock second, everything at t = 0.
        if self._next_beat is None:
            self._next_beat = time.monotonic()
        if time.monotonic() >= self._next_beat:
            for v in self.vehicles:
                v.send_heartbeat()
            self._next_beat += 1.0
        self._poll(max(0.0, min(0.05, self._next_beat - time.monotonic())))
        self._deliver_due(everything=True)
        for v in self.vehicles:
            v._flush_due(math.inf)

    def _link_sockets(self) -> list[socket.socket]:
        return list(self._owner)

    def _on_link_readable(self, sock: socket.socket) -> None:
        self._owner[sock]._on_link_readable(sock)
        if self._awaiting_ms is not None:
            self._released = self._all_answered()

    def _all_answered(self) -> bool:
        return all(v.has_answered() for v in self.vehicles if v.talked_to)

    def _link_next_due_us(self) -> list[int]:
        return [t for v in self.vehicles for t in v._link_next_due_us()]

    def _deliver_due(self, everything: bool = False) -> None:
        for v in self.vehicles:
            v._deliver_due(everything)

    def _tick(self) -> None:
        for v in self.vehicles:
            v._tick()

    def _telemetry_due(self, t_us: int) -> None:
        for v in self.vehicles:
            v._telemetry_due(t_us)

    def _flush_due(self, t_us: int) -> None:
        for v in self.vehicles:
            v._flush_due(t_us)

    # -- the world -----------------------------------------------------------------------

    def _integrate_to(self, t_us: int) -> None:
        if t_us <= self._now_us:
            return
        for v in self.vehicles:
            v._integrate_to(t_us)
        self._now_us = t_us
        self._check_collisions()

    def _check_collisions(self) -> None:
        states = [v.plant.state for v in self.vehicles]
        new = self.collisions.update(
            self._now_us * 1e-6,
            [s.position_ned for s in states],
            [not s.on_ground for s in states],
        )
        by_body = {v.body: v for v in self.vehicles}
        for collision in new:
            a, b = collision.bodies
            by_body[a].crash(b)
            by_body[b].crash(a)
            if self.on_collision is not None:
                self.on_collision(collision)

    def _frame(self) -> None:
        number = self._frame_number
        self._frame_number += 1
        t_s = self._now_us * 1e-6
        dropped = [v.in_dropout(t_s) for v in self.vehicles]
        for v, d in zip(self.vehicles, dropped, strict=True):
            v.stats.frames_dropped += d
        if all(dropped):
            self.stats.frames_dropped += 1
            return
        if not self.mocap.wants(number):
            return
        samples = [
            None if d else v.measure(t_s) for v, d in zip(self.vehicles, dropped, strict=True)
        ]
        if not self.mocap.publish_bodies(self._now_us, number, samples):
            return
        self.stats.frames_published += 1
        self._published_since_wait += 1  # every fleet frame waits: one frame's budget
        for v, d in zip(self.vehicles, dropped, strict=True):
            v.frame_published(number, self._now_us, tracked=not d)
        if self.config.lockstep:
            self._awaiting_ms = self._now_us // 1000
            self._released = self._all_answered()
            if self._released:
                # No vehicle to wait for, so the loop will not wait on the sockets: read
                # them once now, or a station's first message (or a mocap client's
                # command) would never be read while frames run unanswered.
                self._poll(0.0)
                self._deliver_due()
