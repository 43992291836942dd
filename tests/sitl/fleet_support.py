"""Raw peers of the fleet SITL: a MAVLink peer per vehicle, a raw QTM RT client, a
lockstep driver, and a fleet running in a thread.

The QTM client parses the wire format itself (from QTM's RT protocol, not from the
server's packing code), so a test reads what any client would read.
"""

from __future__ import annotations

import math
import socket
import struct
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from groundstation.child_process import ChildProcess
from sitl import quaternion as quat
from sitl.fleet import FleetSimulation
from sitl.fleet_config import FleetConfig
from tests.support.raw_gcs import RawGcs
from tests.support.sim import SimulationThread
from tests.support.waits import WAIT_S

ROOT = Path(__file__).resolve().parents[2]

Plan = Callable[[float], tuple[tuple[float, float, float, float], float]]
"""Simulation time (s) -> (q_ned_frd, thrust 0..1) for one vehicle."""


class FleetPeer(RawGcs):
    """A raw MAVLink peer of one vehicle, addressing its system id."""

    def __init__(self, vehicle_port: int, vehicle_system_id: int) -> None:
        super().__init__(vehicle_port, target_system=vehicle_system_id)

    def drain(self) -> None:
        """Read every datagram waiting (into :attr:`received`) without blocking."""
        while self.recv(0.0001):
            pass

    def arm_offboard(self) -> None:
        """Stream, arm, switch to offboard (at the frozen t = 0)."""
        self.attitude(quat.IDENTITY, 0.0, time_boot_ms=0)
        assert self.command(400, 1) == 0
        assert self.command(176, 129, 6) == 0


@dataclass(frozen=True)
class Frame:
    """One QTM data packet: time, number, each body's position (mm, z-up world)."""

    t_us: int
    number: int
    positions_mm: tuple[tuple[float, float, float], ...]
    raw: bytes

    def tracked(self, index: int) -> bool:
        return all(math.isfinite(c) for c in self.positions_mm[index])


class RawQtm:
    """A QTM RT 1.25 client over one TCP socket (little endian), blocking with a bound."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=WAIT_S)
        self._buf = b""
        kind, _ = self._packet()  # "QTM RT Interface connected"
        assert kind == 1

    def close(self) -> None:
        self.sock.close()

    def send(self, text: str) -> None:
        payload = text.encode() + b"\0"
        self.sock.sendall(struct.pack("<II", 8 + len(payload), 1) + payload)

    def _packet(self) -> tuple[int, bytes]:
        while True:
            if len(self._buf) >= 8:
                size, kind = struct.unpack_from("<II", self._buf)
                if len(self._buf) >= size:
                    payload, self._buf = self._buf[8:size], self._buf[size:]
                    return kind, payload
            data = self.sock.recv(65536)
            assert data, "the QTM server closed the connection"
            self._buf += data

    def parameters_xml(self) -> str:
        self.send("getparameters 6d")
        kind, payload = self._packet()
        assert kind == 2, payload
        return payload.rstrip(b"\0").decode()

    def stream(self) -> None:
        self.send("streamframes allframes 6d")

    def stop(self) -> None:
        self.send("streamframes stop")

    def next_frame(self) -> Frame:
        while True:
            kind, payload = self._packet()
            if kind == 3:
                break
        t_us, number, _components = struct.unpack_from("<qII", payload)
        _size, component = struct.unpack_from("<II", payload, 16)
        assert component == 5  # 6D
        count, _, _ = struct.unpack_from("<ihh", payload, 24)
        positions = tuple(
            struct.unpack_from("<3f", payload, 32 + 48 * i)  # <3f9f per body
            for i in range(count)
        )
        return Frame(t_us, number, positions, payload)


def fly_fleet(
    qtm: RawQtm, plans: Mapping[FleetPeer, Plan], until_s: float, first_frame: bool = True
) -> list[Frame]:
    """Stream and answer every frame for every peer with its plan until ``until_s``."""
    if first_frame:
        qtm.stream()
    frames = []
    while True:
        frame = qtm.next_frame()
        frames.append(frame)
        t_s = frame.t_us * 1e-6
        for peer, plan in plans.items():
            q, thrust = plan(t_s)
            peer.attitude(q, thrust, time_boot_ms=frame.t_us // 1000)
            peer.drain()
        if t_s >= until_s:
            return frames


class RunningFleet(SimulationThread):
    """A :class:`FleetSimulation` running in a thread; stopped and joined by :meth:`close`."""

    def __init__(self, config: FleetConfig, record_trajectory: bool = False) -> None:
        super().__init__(FleetSimulation(config, record_trajectory=record_trajectory), "sitl-fleet")

    def port(self, k: int) -> int:
        """Vehicle ``k``'s MAVLink port (k = 1..N)."""
        return int(self.sim.vehicles[k - 1].link.bound_uris()[0].rsplit(":", 1)[1])


def armed_after_statustext(peer: FleetPeer, text: str) -> list[bool]:
    """The armed flag of every HEARTBEAT the peer received after the first STATUSTEXT
    holding ``text`` (empty if there was none)."""
    out: list[bool] | None = None
    for m in peer.received:
        if out is None:
            if m.get_type() == "STATUSTEXT" and text in m.text:
                out = []
        elif m.get_type() == "HEARTBEAT":
            out.append(bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))
    return out or []


def start_sitl_process(
    *args: str, entry: tuple[str, ...] = ("sitl",)
) -> tuple[ChildProcess, dict[str, str]]:
    """``python -m sitl ARGS`` (or ``-m ENTRY ARGS``) as the station starts its children;
    its READY line's fields."""
    command = [sys.executable, "-m", *entry, *args]
    proc = ChildProcess(command, name="sitl fleet", env={"PYTHONPATH": str(ROOT)}).start()
    line = proc.read_line(WAIT_S)
    assert line.startswith("SITL READY "), (line, proc.stderr_tail())
    return proc, dict(field.split("=", 1) for field in line.split()[2:])
