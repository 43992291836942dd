"""The simulated world: plant, autopilot, battery, vehicle link and mocap on one clock.

:class:`SimulationCore` is the vehicle-neutral part (plant, battery, mocap frames, the
two clocks, the event order); :class:`Simulation` is the PX4-like vehicle over MAVLink
on it, :class:`sitl.crazyflie.simulation.CrazyflieSimulation` the Crazyflie over CRTP.

One thread, one ``select`` loop, simulation time in integer microseconds. Events
happen at exact simulation times, in a fixed order at equal times: delayed incoming
messages, the autopilot tick (100 Hz), telemetry, the mocap frame, delayed outgoing
datagrams. Between events the plant integrates the motors' current target. A
message is handled at the simulation time it is delivered, and the autopilot
re-decides at once, so a setpoint takes effect from that instant.

The two clocks (see the package docstring for the lockstep contract):

- real time: ``sim = speed x wall`` (:class:`sitl.clock.PacedClock`);
- lockstep: frame by frame, each published frame waiting for its answer.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import selectors
import socket
import time
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl import telemetry
from sitl.battery import Battery, BatteryParams
from sitl.clock import PacedClock
from sitl.config import SitlConfig
from sitl.dynamics import AttitudeTarget, PlantState, PoseSample, VehicleProfile, make_plant
from sitl.mavlink_endpoint import MavlinkEndpoint, parse_uri
from sitl.profiles import PROFILES
from sitl.px4_modes import Commander, CommanderParams, MavResult, Setpoint, param_int
from sitl.qtm_server import QtmServer

TICK_US = 10_000
"""The autopilot's decision period, µs (100 Hz)."""

CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

GLITCH_JUMP_M = 0.5
"""How far off a ``jump`` glitch puts the pose (north, m): beyond any jump gate."""

IGNORE_RATES = 0b0000_0111
IGNORE_THRUST = 0b0100_0000
IGNORE_ATTITUDE = 0b1000_0000


@dataclass
class FrameCounts:
    """The vehicle-neutral counters: mocap frames and lockstep."""

    frames_published: int = 0
    frames_dropped: int = 0
    frames_glitched: int = 0
    lockstep_releases: int = 0
    lockstep_timeouts: int = 0


@dataclass
class SimulationCounts(FrameCounts):
    """Counters a test (or the operator) can read."""

    setpoints: int = 0
    setpoints_rejected: int = 0
    commands: int = 0
    messages_rejected: int = 0
    messages_not_for_us: int = 0
    """Setpoints and commands addressed to another system (ignored)."""
    messages_unknown: int = 0
    """Frames with a message id the vehicle's dialect does not know (ignored)."""


@dataclass(frozen=True)
class TrajectoryPoint:
    """The true state at a published mocap frame (recorded when asked for)."""

    frame_number: int
    time_us: int
    position_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    q_ned_frd: tuple[float, float, float, float]


def effective_profile(config: SitlConfig) -> VehicleProfile:
    """The configured profile with the mocap and fault overrides applied."""
    profile = PROFILES[config.profile]
    changes = {}
    m, f = config.mocap, config.faults
    if m.noise_pos_m is not None:
        changes["pose_noise_pos_m"] = m.noise_pos_m
    if m.noise_rot_rad is not None:
        changes["pose_noise_rot_rad"] = m.noise_rot_rad
    if m.latency_s is not None:
        changes["pose_latency_s"] = m.latency_s
    if f.wind_ned is not None:
        changes["wind_ned"] = f.wind_ned
    if f.gust_std is not None:
        changes["gust_std"] = f.gust_std
    return dataclasses.replace(profile, **changes) if changes else profile


class SimulationCore:
    """The vehicle-neutral simulation: plant, battery, mocap and the two clocks.

    A vehicle (:class:`Simulation` for the PX4 one over MAVLink,
    :class:`sitl.crazyflie.simulation.CrazyflieSimulation`) adds its link and its
    on-board logic through the hooks below; the event loop, its order of events and
    the lockstep frame handling are shared.

    Parameters
    ----------
    config : SitlConfig
        The whole configuration.
    record_trajectory : bool
        Keep a :class:`TrajectoryPoint` per published frame in :attr:`trajectory`.
    """

    stats: FrameCounts

    def __init__(self, config: SitlConfig, record_trajectory: bool = False) -> None:
        self.config = config
        self.profile = effective_profile(config)
        v = config.vehicle
        self.plant = make_plant(
            self.profile,
            seed=config.seed,
            position_ned=v.start_position_ned,
            yaw_rad=v.start_yaw_rad,
        )
        f = config.faults
        self.battery = Battery(
            BatteryParams(
                capacity_mah=f.battery_capacity_mah,
                drain_factor=f.battery_drain,
                initial_fraction=f.battery_initial_fraction,
            )
        )
        self.trajectory: list[TrajectoryPoint] | None = [] if record_trajectory else None
        self._now_us = 0
        self._next_tick_us = 0
        self._frame_number = 0
        self._target = AttitudeTarget()
        self._awaiting_ms: int | None = None
        self._released = False
        self._stop = False
        self._selector = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self.mocap: QtmServer | None = None
        self._wake_r.setblocking(False)

    def _open_mocap(self) -> None:
        self.mocap = QtmServer(
            self.config.mocap.host,
            self.config.mocap.port,
            self.config.mocap.body,
            self.config.mocap.rate_hz,
        )

    # -- the vehicle's hooks -------------------------------------------------------------

    def _link_sockets(self) -> list[socket.socket]:
        """The vehicle link's sockets to read."""
        raise NotImplementedError

    def _on_link_readable(self, sock: socket.socket) -> None:
        """Read ``sock``; set ``self._released`` when a frame's answer came."""
        raise NotImplementedError

    def _link_next_due_us(self) -> list[int]:
        """Due times of the vehicle's pending events (incoming, telemetry, outgoing), µs."""
        raise NotImplementedError

    def _deliver_due(self, everything: bool = False) -> None:
        """Handle the incoming messages due now (all of them with ``everything``)."""
        raise NotImplementedError

    def _tick(self) -> None:
        """The autopilot's periodic decision (every :data:`TICK_US`)."""
        raise NotImplementedError

    def _telemetry_due(self, t_us: int) -> None:
        """Send the telemetry due at ``t_us``."""

    def _flush_due(self, t_us: int) -> None:
        """Transmit the delayed outgoing datagrams due at ``t_us``."""

    def _while_frozen(self) -> None:
        """One wait of the lockstep's frozen start (before any client streams): answer
        everything at t = 0 (frozen time delays nothing)."""
        raise NotImplementedError

    # -- public ------------------------------------------------------------------------

    @property
    def now_us(self) -> int:
        """Simulation time, µs."""
        return self._now_us

    @property
    def state(self) -> PlantState:
        """The plant's true state."""
        return self.plant.state

    def stop(self) -> None:
        """Ask :meth:`run` to return (safe from another thread or a signal handler)."""
        self._stop = True
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass

    def close(self) -> None:
        """Close every socket (idempotent)."""
        if self.mocap is not None:
            self.mocap.close()
        self._selector.close()
        self._wake_r.close()
        self._wake_w.close()

    def run(self) -> None:
        """Simulate until :meth:`stop`; then the sockets stay open until :meth:`close`."""
        if self.config.lockstep:
            self._run_lockstep()
        else:
            self._run_realtime(PacedClock(self.config.speed))

    # -- the two clocks ----------------------------------------------------------------

    def _run_realtime(self, clock: PacedClock, while_streaming_stops: bool = False) -> None:
        clock.rebase(self._now_us)
        while not self._stop:
            if while_streaming_stops and self.mocap.streaming:
                return
            self._advance_to(max(self._now_us, clock.now_us()))
            wait = clock.wall_seconds_until(self._next_event_us())
            self._poll(min(max(wait, 0.0), 0.05))
            self._advance_to(max(self._now_us, clock.now_us()))
            self._deliver_due()

    def _run_lockstep(self) -> None:
        timeout = self.config.lockstep_timeout_s
        # Frozen at t = 0 until the first mocap client streams: a fixed start for every run.
        while not self._stop and not self.mocap.streaming:
            self._while_frozen()
        while not self._stop:
            if not self.mocap.streaming:  # the client went away: keep flying in real time
                self._run_realtime(PacedClock(1.0), while_streaming_stops=True)
                continue
            self._advance_to(self._frame_time_us(self._frame_number))
            if self._awaiting_ms is None:
                continue
            deadline = time.monotonic() + timeout
            while not (self._released or self._stop):
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not self.mocap.streaming:
                    self.stats.lockstep_timeouts += 1
                    break
                self._poll(remaining)
                self._deliver_due()
            if self._released:
                self.stats.lockstep_releases += 1
            self._awaiting_ms, self._released = None, False

    # -- events ------------------------------------------------------------------------

    def _frame_time_us(self, frame_number: int) -> int:
        return round(frame_number * 1e6 / self.config.mocap.rate_hz)

    def _next_event_us(self) -> int:
        return min(
            [self._next_tick_us, self._frame_time_us(self._frame_number), *self._link_next_due_us()]
        )

    def _advance_to(self, t_us: int) -> None:
        """Process every event up to ``t_us``; stop early after a lockstep frame."""
        while self._awaiting_ms is None:
            nxt = self._next_event_us()
            if nxt > t_us:
                break
            self._integrate_to(nxt)
            self._deliver_due()
            if self._next_tick_us <= nxt:
                self._tick()
                self._next_tick_us += TICK_US
            self._telemetry_due(nxt)
            if self._frame_time_us(self._frame_number) <= nxt:
                self._frame()
            self._flush_due(nxt)
        if self._awaiting_ms is None:
            self._integrate_to(t_us)

    def _integrate_to(self, t_us: int) -> None:
        if t_us > self._now_us:
            self.plant.step_to(self._target, t_us * 1e-6)
            self._now_us = t_us

    def _frame(self) -> None:
        number = self._frame_number
        self._frame_number += 1
        t_s = self._now_us * 1e-6
        if any(start <= t_s < start + length for start, length in self.config.mocap.dropouts):
            self.stats.frames_dropped += 1
            return
        if not self.mocap.wants(number):
            return
        sample = self._glitch(t_s, self.plant.measure_pose())
        if self.mocap.publish(self._now_us, number, sample):
            self.stats.frames_published += 1
            if self.trajectory is not None:
                s = self.plant.state
                self.trajectory.append(
                    TrajectoryPoint(
                        number,
                        self._now_us,
                        tuple(s.position_ned.tolist()),
                        tuple(s.velocity_ned.tolist()),
                        s.q_ned_frd,
                    )
                )
            if self.config.lockstep:
                self._awaiting_ms = self._now_us // 1000
                self._released = False

    def _glitch(self, t_s: float, sample: PoseSample) -> PoseSample:
        """``sample`` spoiled as a glitch window at ``t_s`` says (``--mocap-glitch``)."""
        kind = next(
            (k for start, length, k in self.config.mocap.glitches if start <= t_s < start + length),
            None,
        )
        if kind is None:
            return sample
        self.stats.frames_glitched += 1
        offset = (math.nan,) * 3 if kind == "nan" else (GLITCH_JUMP_M, 0.0, 0.0)
        position = np.asarray(sample.position_ned, dtype=float) + np.asarray(offset)
        position.setflags(write=False)
        return dataclasses.replace(sample, position_ned=position)

    # -- sockets -----------------------------------------------------------------------

    def _poll(self, timeout_s: float) -> None:
        sel = self._selector
        wanted = {self._wake_r: selectors.EVENT_READ}
        link_sockets = self._link_sockets()
        for s in link_sockets:
            wanted[s] = selectors.EVENT_READ
        for s in self.mocap.read_sockets:
            wanted[s] = selectors.EVENT_READ
        for s in self.mocap.write_sockets:
            wanted[s] = wanted.get(s, 0) | selectors.EVENT_WRITE
        registered = sel.get_map()
        for key in list(registered.values()):
            if key.fileobj not in wanted or key.fileobj.fileno() < 0:
                sel.unregister(key.fileobj)
        for s, events in wanted.items():
            if s in registered:
                if registered[s].events != events:
                    sel.modify(s, events)
            else:
                sel.register(s, events)
        link_set = set(link_sockets)
        for key, events in sel.select(timeout_s):
            s = key.fileobj
            if s is self._wake_r:
                try:
                    s.recv(4096)
                except OSError:
                    pass
            elif s in link_set:
                self._on_link_readable(s)
            else:
                if events & selectors.EVENT_READ:
                    self.mocap.on_readable(s)
                if events & selectors.EVENT_WRITE:
                    self.mocap.on_writable(s)


class Simulation(SimulationCore):
    """The PX4-like vehicle over MAVLink; :meth:`run` until :meth:`stop`.

    Parameters
    ----------
    config : SitlConfig
        The whole configuration.
    record_trajectory : bool
        Keep a :class:`TrajectoryPoint` per published frame in :attr:`trajectory`.
    """

    def __init__(self, config: SitlConfig, record_trajectory: bool = False) -> None:
        super().__init__(config, record_trajectory)
        v, f = config.vehicle, config.faults
        self.commander = Commander(
            CommanderParams(
                offboard_loss_timeout_s=v.offboard_loss_timeout_s,
                failsafe_hold_s=v.failsafe_hold_s,
                land_speed_m_s=v.land_speed_m_s,
                disarm_land_s=v.disarm_land_s,
                disarm_preflight_s=v.disarm_preflight_s,
                thrust_max=self.profile.thrust_max,
                g=self.profile.g,
            )
        )
        self.stats = SimulationCounts()
        self._schedule = telemetry.TelemetrySchedule()
        self._target = self.commander.update(0.0, self.plant.state)
        self._incoming: list[tuple[float, int, mavlink.MAVLink_message]] = []
        self._order = 0
        self._next_beat: float | None = None
        self.link: MavlinkEndpoint | None = None
        try:
            self.link = MavlinkEndpoint(
                [parse_uri(u) for u in config.mavlink],
                system_id=v.system_id,
                component_id=v.component_id,
                loss=f.mavlink_loss,
                latency_s=f.mavlink_latency_s,
                seed=config.seed,
                blackouts=f.mavlink_blackouts,
                signing_key=config.signing_key(),
            )
            self._open_mocap()
        except OSError:
            self.close()
            raise

    def ready_line(self) -> str:
        """``SITL READY mavlink=URI[,URI] mocap=HOST:PORT profile=NAME clock=MODE seed=N``."""
        host, port = self.mocap.address
        clock = "lockstep" if self.config.lockstep else f"realtime:{self.config.speed:g}"
        return (
            f"SITL READY mavlink={','.join(self.link.bound_uris())} mocap={host}:{port} "
            f"profile={self.profile.name} clock={clock} seed={self.config.seed}"
        )

    def close(self) -> None:
        """Close every socket (idempotent)."""
        if self.link is not None:
            self.link.close()
        super().close()

    # -- the loop's hooks ----------------------------------------------------------------

    def _while_frozen(self) -> None:
        # Heartbeats go out once a wall-clock second so links can discover us.
        if self._next_beat is None:
            self._next_beat = time.monotonic()
        if time.monotonic() >= self._next_beat:
            self._send_message(telemetry.HEARTBEAT)
            self._next_beat += 1.0
        self._poll(max(0.0, min(0.05, self._next_beat - time.monotonic())))
        # Frozen time cannot delay: --mavlink-latency starts with the clock (else
        # no heartbeat would ever reach a station that waits for one to stream).
        self._deliver_due(everything=True)
        self.link.flush_due(math.inf)

    def _link_sockets(self) -> list[socket.socket]:
        return self.link.sockets

    def _on_link_readable(self, sock: socket.socket) -> None:
        for due_s, msg in self.link.read(sock, self._now_us * 1e-6):
            self._check_release(msg)
            self._order += 1
            heapq.heappush(self._incoming, (due_s, self._order, msg))

    def _link_next_due_us(self) -> list[int]:
        candidates = []
        due = self._schedule.next_due_us()
        if due is not None:
            candidates.append(due)
        if self._incoming:
            candidates.append(math.ceil(self._incoming[0][0] * 1e6))
        out = self.link.next_due_s()
        if out is not None:
            candidates.append(math.ceil(out * 1e6))
        return candidates

    def _telemetry_due(self, t_us: int) -> None:
        for message_id in self._schedule.take_due(t_us):
            self._send_message(message_id)

    def _flush_due(self, t_us: int) -> None:
        self.link.flush_due(t_us * 1e-6)

    def _tick(self) -> None:
        state = self.plant.state
        self.battery.drain(TICK_US * 1e-6, state.thrust_norm, self.commander.armed)
        self._decide(state)

    def _decide(self, state: PlantState | None = None) -> None:
        state = state or self.plant.state
        self._target = self.commander.update(self._now_us * 1e-6, state, self.battery.fraction)
        for severity, text in self.commander.drain_events():
            self.link.send(
                telemetry.statustext(self.link.encoder, severity, text), self._now_us * 1e-6
            )

    def _send_message(self, message_id: int) -> None:
        report = telemetry.VehicleReport(
            self._now_us,
            self.plant.state,
            self.commander,
            self.battery,
            self.link.stats.bad_frames,
            self.link.stats.frames_in,
        )
        self.link.send(telemetry.build(message_id, report, self.link.encoder), self._now_us * 1e-6)

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, self.config.vehicle.system_id)

    def _check_release(self, msg: mavlink.MAVLink_message) -> None:
        if (
            self._awaiting_ms is not None
            and msg.get_type() == "SET_ATTITUDE_TARGET"
            and self._for_us(msg)
            and msg.time_boot_ms >= self._awaiting_ms
        ):
            self._released = True

    def _deliver_due(self, everything: bool = False) -> None:
        now_s = math.inf if everything else self._now_us * 1e-6
        while self._incoming and self._incoming[0][0] <= now_s + 1e-9:
            _, _, msg = heapq.heappop(self._incoming)
            try:
                self._handle(msg)
            except ValueError:  # a field we cannot use (the message names it): drop it
                self.stats.messages_rejected += 1

    # -- MAVLink messages ----------------------------------------------------------------

    def _handle(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET" and self._for_us(msg):
            setpoint = self._setpoint(msg)
            if setpoint is None:
                self.stats.setpoints_rejected += 1
                return
            self.stats.setpoints += 1
            self.commander.on_setpoint(self._now_us * 1e-6, setpoint)
            self._decide()
        elif kind == "COMMAND_LONG" and self._for_us(msg):
            self.stats.commands += 1
            result = self._command(msg)
            ack = self.link.encoder.command_ack_encode(
                msg.command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
            self.link.send(ack, self._now_us * 1e-6)
            self._after_command(msg, result)
            self._decide()
        elif kind == "COMMAND_INT" and self._for_us(msg):
            self.stats.commands += 1
            ack = self.link.encoder.command_ack_encode(
                msg.command,
                int(MavResult.UNSUPPORTED),
                0,
                0,
                msg.get_srcSystem(),
                msg.get_srcComponent(),
            )
            self.link.send(ack, self._now_us * 1e-6)
        elif kind in ("SET_ATTITUDE_TARGET", "COMMAND_LONG", "COMMAND_INT"):
            self.stats.messages_not_for_us += 1
        elif kind.startswith("UNKNOWN_"):
            self.stats.messages_unknown += 1

    @staticmethod
    def _setpoint(msg: mavlink.MAVLink_message) -> Setpoint | None:
        mask = msg.type_mask
        q = None if mask & IGNORE_ATTITUDE else tuple(float(c) for c in msg.q)
        if q is not None and (not all(math.isfinite(c) for c in q) or sum(c * c for c in q) < 1e-6):
            return None
        rates = None
        if q is None and (mask & IGNORE_RATES) != IGNORE_RATES:
            raw = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
            rates = tuple(0.0 if mask & (1 << i) else float(r) for i, r in enumerate(raw))
            if not all(math.isfinite(r) for r in rates):
                return None
        thrust = None if mask & IGNORE_THRUST else float(msg.thrust)
        if thrust is not None and not math.isfinite(thrust):
            return None
        return Setpoint(q, rates, thrust)

    def _command(self, msg: mavlink.MAVLink_message) -> MavResult:
        params = (
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.param5,
            msg.param6,
            msg.param7,
        )
        if msg.command == CMD_SET_MESSAGE_INTERVAL:
            return self._schedule.set_interval(param_int(params[0]), params[1], self._now_us)
        if msg.command == CMD_REQUEST_MESSAGE:
            ok = param_int(params[0]) in telemetry.REQUESTABLE
            return MavResult.ACCEPTED if ok else MavResult.UNSUPPORTED
        if msg.command == CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return MavResult.ACCEPTED
        result = self.commander.on_command(
            self._now_us * 1e-6, msg.command, params, self.plant.state
        )
        return MavResult.UNSUPPORTED if result is None else result

    def _after_command(self, msg: mavlink.MAVLink_message, result: MavResult) -> None:
        if result != MavResult.ACCEPTED:
            return
        if msg.command == CMD_REQUEST_MESSAGE:
            self._send_message(param_int(msg.param1))
        elif msg.command == CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_message(telemetry.AUTOPILOT_VERSION)
