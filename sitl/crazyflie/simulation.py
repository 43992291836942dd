"""The Crazyflie vehicle on the shared event loop (:class:`sitl.simulation.SimulationCore`).

Incoming CRTP packets are queued with their delivery time (``--link-latency``) and
handled, in arrival order, at that simulation time; a commander packet makes the
firmware decide again at once, like a setpoint to the PX4 vehicle. The firmware's loop
runs on the shared 100 Hz tick; log blocks are the telemetry, sent at their periods
of simulation time. Lockstep: see the contract in :mod:`sitl.crazyflie`.
"""

from __future__ import annotations

import heapq
import math
import socket
from dataclasses import dataclass

from sitl.config import SitlConfig
from sitl.crazyflie.crtp import Packet, Port
from sitl.crazyflie.endpoint import CrtpCounts, CrtpEndpoint
from sitl.crazyflie.firmware import Firmware
from sitl.crazyflie.log_blocks import CH_DATA
from sitl.crazyflie.services import Services, releases_lockstep
from sitl.crazyflie.thrust_model import THRUST_MODELS
from sitl.event_loop import TICK_US, FrameCounts, SimulationCore, lockstep_clock_field


@dataclass
class CrazyflieCounts(FrameCounts):
    """The frame and lockstep counters (the link's are in :attr:`CrazyflieSimulation.link`)."""


class CrazyflieSimulation(SimulationCore):
    """One simulated Crazyflie with its sockets; :meth:`run` until :meth:`stop`.

    Parameters
    ----------
    config : SitlConfig
        The whole configuration (``config.crazyflie`` for the CRTP endpoint).
    record_trajectory : bool
        Keep a :class:`sitl.simulation.TrajectoryPoint` per published frame.
    """

    def __init__(self, config: SitlConfig, record_trajectory: bool = False) -> None:
        super().__init__(config, record_trajectory)
        f, cf = config.faults, config.crazyflie
        self.stats = CrazyflieCounts()
        self.firmware = Firmware(
            THRUST_MODELS[cf.thrust_model], self.profile, self.battery, auto_arm=cf.auto_arm
        )
        self._incoming: list[tuple[float, int, Packet]] = []
        self._order = 0
        self.link: CrtpEndpoint | None = None
        try:
            self.link = CrtpEndpoint(
                cf.host,
                cf.port,
                loss=f.mavlink_loss,
                latency_s=f.mavlink_latency_s,
                seed=config.seed,
                blackouts=f.mavlink_blackouts,
            )
            self._open_mocap()
        except OSError:
            self.close()
            raise
        self.services = Services(self.firmware, self.link.stats)
        self._target = self.firmware.update(0.0, self.plant.state)

    @property
    def crtp_stats(self) -> CrtpCounts:
        """The link's and the services' counters."""
        return self.link.stats

    def ready_line(self) -> str:
        """``SITL READY crtp=udp://HOST:PORT mocap=HOST:PORT profile=NAME clock=MODE seed=N
        vehicle=crazyflie``."""
        host, port = self.mocap.address
        clock = lockstep_clock_field(self.config)
        return (
            f"SITL READY crtp={self.link.uri} mocap={host}:{port} "
            f"profile={self.profile.name} clock={clock} seed={self.config.seed} "
            "vehicle=crazyflie"
        )

    def close(self) -> None:
        """Close every socket (idempotent)."""
        if self.link is not None:
            self.link.close()
        super().close()

    # -- the loop's hooks ----------------------------------------------------------------

    def _while_frozen(self) -> None:
        self._poll(0.05)
        self._deliver_due(everything=True)
        self.link.flush_due(math.inf)

    def _link_sockets(self) -> list[socket.socket]:
        return [self.link.sock]

    def _on_link_readable(self, sock: socket.socket) -> None:
        for due_s, packet in self.link.read(self._now_us * 1e-6):
            if self._awaiting_ms is not None and releases_lockstep(packet):
                self._released = True
            self._order += 1
            heapq.heappush(self._incoming, (due_s, self._order, packet))

    def _link_next_due_us(self) -> list[int]:
        candidates = []
        due = self.firmware.log.next_due_us()
        if due is not None:
            candidates.append(due)
        if self._incoming:
            candidates.append(math.ceil(self._incoming[0][0] * 1e6))
        out = self.link.next_due_s()
        if out is not None:
            candidates.append(math.ceil(out * 1e6))
        return candidates

    def _deliver_due(self, everything: bool = False) -> None:
        now_s = math.inf if everything else self._now_us * 1e-6
        decide = False
        while self._incoming and self._incoming[0][0] <= now_s + 1e-9:
            _, _, packet = heapq.heappop(self._incoming)
            replies, commands = self.services.handle(packet, self._now_us * 1e-6, self.plant.state)
            for reply in replies:
                self.link.send(reply, self._now_us * 1e-6)
            decide = decide or commands
        if decide:
            self._decide()

    def _tick(self) -> None:
        state = self.plant.state
        self.battery.drain(TICK_US * 1e-6, state.thrust_norm, self.firmware.supervisor.can_fly)
        self.services.check_estop_watchdog(self._now_us * 1e-6)
        self._decide()

    def _decide(self) -> None:
        self._target = self.firmware.update(self._now_us * 1e-6, self.plant.state)

    def _telemetry_due(self, t_us: int) -> None:
        for payload in self.firmware.log.take_due(t_us, self.firmware.log_value):
            self.link.send(Packet(Port.LOG, CH_DATA, payload), t_us * 1e-6)

    def _flush_due(self, t_us: int) -> None:
        self.link.flush_due(t_us * 1e-6)
