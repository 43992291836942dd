"""A stand-in for ``cflib.crazyflie.Crazyflie``: cflib's own packet builders (Commander,
HighLevelCommander, Localization, Supervisor) on a recorder, so tests see the exact
bytes cflib would put on the wire, plus a small vehicle that answers the supervisor
(arming, bitfield, emergency stop) and echoes parameter writes."""

from __future__ import annotations

import struct
import threading
from types import SimpleNamespace

from cflib.crazyflie.commander import Commander
from cflib.crazyflie.extpos import Extpos
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crazyflie.localization import Localization
from cflib.crazyflie.supervisor import Supervisor
from cflib.utils.callbacks import Caller

from links.crazyflie.telemetry import ARMED, AUTO_ARM, CAN_ARM, CAN_FLY, HL_ACTIVE, LOCKED

IDLE_BRUSHED = CAN_ARM | ARMED | AUTO_ARM | CAN_FLY  # 0x000F: a brushed CF2.1 at rest

PARAMS = {
    "stabilizer.estimator": 0,
    "stabilizer.controller": 0,
    "flightmode.stabModeRoll": 1,
    "flightmode.stabModePitch": 1,
    "flightmode.stabModeYaw": 0,
    "locSrv.extPosStdDev": 0.01,
    "locSrv.extQuatStdDev": 4.5e-3,
    "kalman.resetEstimation": 0,
}
LOG_NAMES = {
    "stateEstimate.x",
    "stateEstimate.y",
    "stateEstimate.z",
    "stateEstimate.vx",
    "stateEstimate.vy",
    "stateEstimate.vz",
    "stateEstimate.qw",
    "stateEstimate.qx",
    "stateEstimate.qy",
    "stateEstimate.qz",
    "supervisor.info",
    "pm.vbat",
    "pm.state",
}


class _Toc:
    def __init__(self, names) -> None:
        self.names = names

    def get_element_by_complete_name(self, name):
        return SimpleNamespace(name=name) if name in self.names else None


class FakeParam:
    def __init__(self, values: dict[str, float]) -> None:
        self.values = dict(values)
        self.toc = _Toc(self.values)
        self.writes: list[tuple[str, float]] = []
        self._callbacks: list[tuple[str, str, object]] = []
        self.echo = True

    def add_update_callback(self, group=None, name=None, cb=None) -> None:
        self._callbacks.append((group, name, cb))

    def remove_update_callback(self, group, name=None, cb=None) -> None:
        self._callbacks.remove((group, name, cb))

    def set_value(self, complete_name: str, value) -> None:
        self.writes.append((complete_name, value))
        self.values[complete_name] = value
        if not self.echo:
            return
        group, _, name = complete_name.partition(".")
        for g, n, cb in list(self._callbacks):
            if g == group and n == name:
                cb(complete_name, str(value))


class FakeLog:
    def __init__(self, names) -> None:
        self.toc = _Toc(names)
        self.configs: list = []

    def add_config(self, conf) -> None:
        conf.cf = SimpleNamespace(link=None)  # start() then sends nothing
        self.configs.append(conf)

    def push(self, time_ms: int, values: dict[str, float]) -> None:
        """Deliver ``values`` as log data, split over the blocks that hold them."""
        for conf in self.configs:
            names = {v.name for v in conf.variables} | set(conf.default_fetch_as)
            part = {k: v for k, v in values.items() if k in names}
            if part:
                conf.data_received_cb.call(time_ms, part, conf)


class FakeDriver:
    def __init__(self) -> None:
        self.closed = False

    def close(self) -> None:
        self.closed = True


class FakeCrazyflie:
    """See the module docstring. ``connects``: whether ``open_link`` reaches
    ``fully_connected``; ``info``: the supervisor bitfield the vehicle reports."""

    def __init__(
        self,
        rw_cache=None,
        *,
        connects: bool = True,
        info: int = IDLE_BRUSHED,
        answers: bool = True,
    ) -> None:
        self.connected, self.fully_connected = Caller(), Caller()
        self.connection_failed, self.connection_lost = Caller(), Caller()
        self.disconnected, self.packet_received = Caller(), Caller()
        self.connects, self.info, self.answers = connects, info, answers
        self.sent: list[tuple[int, int, bytes]] = []
        self.link = None
        self.driver = FakeDriver()
        self.closed = False
        self.lock = threading.Lock()
        self.platform = SimpleNamespace(get_protocol_version=lambda: 12)
        self._port_callbacks: list[tuple[int, object]] = []
        self.link_statistics = SimpleNamespace(latency_updated=Caller())
        self.commander = Commander(self)
        self.high_level_commander = HighLevelCommander(self)
        self.loc = Localization(self)
        self.extpos = Extpos(self)
        self.supervisor = Supervisor(self)
        self.param = FakeParam(PARAMS)
        self.log = FakeLog(LOG_NAMES)

    # -- what cflib's Crazyflie offers ------------------------------------------------

    def add_port_callback(self, port: int, cb) -> None:
        self._port_callbacks.append((port, cb))

    def open_link(self, uri: str) -> None:
        self.uri = uri
        self.link = self.driver
        if self.connects:
            self.connected.call(uri)
            self.fully_connected.call(uri)

    def close_link(self) -> None:
        if self.link is not None:  # as cflib does: an all-zero legacy setpoint first
            self.commander.send_setpoint(0, 0, 0, 0)
            self.link.close()
            self.link = None
        self.closed = True
        self.disconnected.call(getattr(self, "uri", ""))

    def send_packet(self, pk, expected_reply=(), resend=False, timeout=0.2) -> None:
        packet = (pk.port, pk.channel, bytes(pk.data))
        with self.lock:
            self.sent.append(packet)
        self._vehicle(*packet)

    # -- the vehicle ------------------------------------------------------------------

    def deliver(self, port: int, channel: int, data: bytes) -> None:
        pk = SimpleNamespace(port=port, channel=channel, data=bytearray(data))
        self.packet_received.call(pk)
        for p, cb in list(self._port_callbacks):
            if p == port:
                cb(pk)

    def _vehicle(self, port: int, channel: int, data: bytes) -> None:
        if not self.answers:
            return
        if port == 9 and channel == 0 and data[:1] == b"\x0c":
            self.deliver(9, 0, b"\x8c" + struct.pack("<H", self.info))
        elif port == 9 and channel == 1 and data[:1] == b"\x01":
            arm = bool(data[1])
            ok = not (self.info & LOCKED)
            if ok:
                self.info = self.info | ARMED if arm else self.info & ~ARMED
            self.deliver(9, 1, bytes([0x81, ok, bool(self.info & ARMED)]))
        elif port == 9 and channel == 1 and data[:1] == b"\x03":
            self.info = (self.info | LOCKED) & ~(ARMED | CAN_FLY | CAN_ARM)
        elif port == 8 and data[:1] in (b"\x07", b"\x08", b"\x0c"):  # take-off, land, go_to
            self.info |= HL_ACTIVE

    def packets(self, port: int | None = None) -> list[tuple[int, int, bytes]]:
        with self.lock:
            return [p for p in self.sent if port is None or p[0] == port]
