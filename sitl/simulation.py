"""The PX4-like vehicle over MAVLink, on the vehicle-neutral event loop of
:mod:`sitl.event_loop`: its autopilot (:mod:`sitl.px4_modes`), its MAVLink endpoint, its
telemetry, and the counters a test reads.
"""

from __future__ import annotations

import heapq
import math
import socket
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl import telemetry
from sitl.config import SitlConfig
from sitl.dynamics import PlantState
from sitl.event_loop import TICK_US, FrameCounts, SimulationCore, lockstep_clock_field
from sitl.mavlink_endpoint import BATCH_BYTES, MavlinkEndpoint, parse_uri
from sitl.px4_modes import Commander, CommanderParams, MavResult, Setpoint, param_int

CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

IGNORE_RATES = 0b0000_0111
IGNORE_THRUST = 0b0100_0000
IGNORE_ATTITUDE = 0b1000_0000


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


class Simulation(SimulationCore):
    """The PX4-like vehicle over MAVLink; :meth:`run` until :meth:`stop`.

    Parameters
    ----------
    config : SitlConfig
        The whole configuration.
    record_trajectory : bool
        Keep a :class:`TrajectoryPoint` per published frame in :attr:`trajectory`.
    """

    batch_bytes = BATCH_BYTES
    """The endpoint's datagram batching (:mod:`sitl.mavlink_endpoint`), flushed before each
    ``select`` of the loop; 0 (a fleet's vehicles, whose loop does not flush) sends each
    message at once."""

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
        self._beat_said: tuple[bool, object] | None = None  # (armed, mode) of the last one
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
                batch_bytes=self.batch_bytes,
            )
            self._open_mocap()
        except OSError:
            self.close()
            raise

    def ready_line(self) -> str:
        """``SITL READY mavlink=URI[,URI] mocap=HOST:PORT profile=NAME clock=MODE seed=N``."""
        host, port = self.mocap.address
        clock = lockstep_clock_field(self.config)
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
        # Heartbeats go out once a wall-clock second so links can discover us, and at
        # once when what they say changes (an arm, a mode): frozen time sends nothing
        # else, and a link would otherwise learn an accepted arm up to 1 s of wall later.
        now = time.monotonic()
        if self._next_beat is None:
            self._next_beat = now
        said, due = (self.commander.armed, self.commander.mode), now >= self._next_beat
        if due or said != self._beat_said:
            self._send_message(telemetry.HEARTBEAT)
            self._beat_said = said
            if due:
                self._next_beat += 1.0
        self._poll(max(0.0, min(0.05, self._next_beat - time.monotonic())))
        # Frozen time cannot delay: --mavlink-latency starts with the clock (else
        # no heartbeat would ever reach a station that waits for one to stream).
        self._deliver_due(everything=True)
        self.link.flush_due(math.inf)

    def _link_sockets(self) -> list[socket.socket]:
        return self.link.sockets

    def _flush_link(self) -> None:
        self.link.flush()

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
        report = None  # one report for the streams due together (the plant's state once)
        for message_id in self._schedule.take_due(t_us):
            report = report or self._report()
            self._send_message(message_id, report)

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

    def _report(self) -> telemetry.VehicleReport:
        return telemetry.VehicleReport(
            self._now_us,
            self.plant.state,
            self.commander,
            self.battery,
            self.link.stats.bad_frames,
            self.link.stats.frames_in,
        )

    def _send_message(self, message_id: int, report: telemetry.VehicleReport | None = None) -> None:
        report = report or self._report()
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
