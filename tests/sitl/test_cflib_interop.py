"""The real, unmodified cflib against the simulated Crazyflie (a child process).

Connection and telemetry in real time; flights in lockstep, judged on the plant's true
state as the QTM stream publishes it (z-up world, read by qtm-rt), never on the link's
own conversions. Times asserted are simulation times (log timestamps, frame times).
"""

from __future__ import annotations

import math
import threading
import time

import pytest

pytest.importorskip("cflib", reason="cflib not installed (pip install '.[crazyflie]')")
pytest.importorskip("qtm_rt", reason="qtm-rt not installed")

import cflib.crtp  # noqa: E402 -- needs pyusb and libusb-package: an error, not a skip
from cflib.crazyflie import Crazyflie  # noqa: E402 -- after pytest.importorskip
from cflib.crazyflie.log import LogConfig  # noqa: E402 -- after pytest.importorskip
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie  # noqa: E402 -- after pytest.importorskip

from sitl.profiles import PROFILES  # noqa: E402 -- ditto
from tests.sitl.crazyflie_support import CrazyflieSitl, Frame, at, fly  # noqa: E402 -- ditto

HOVER = 38840
"""Thrust command that hovers a 29 g Crazyflie 2.1 (sitl.crazyflie.thrust_model)."""
LOCKED = 0x0040
WAIT_S = 20.0
LOCKSTEP = (
    "--lockstep",
    "--lockstep-timeout",
    "1.0",
    "--mocap-noise",
    "0",
    "--mocap-rot-noise",
    "0",
)
"""A flight: lockstep, no mocap noise (the crazyflie profile's plant otherwise)."""


@pytest.fixture(scope="module", autouse=True)
def drivers() -> None:
    cflib.crtp.init_drivers()


def _connect(uri: str) -> SyncCrazyflie:
    return SyncCrazyflie(uri, cf=Crazyflie(rw_cache=None))


class LogRecorder:
    """One log block's samples: ``(timestamp_ms, {name: value})``."""

    def __init__(self, cf: Crazyflie, names: list[str], period_ms: int) -> None:
        self.samples: list[tuple[int, dict[str, float]]] = []
        self._lock = threading.Lock()
        self.config = LogConfig(name="test", period_in_ms=period_ms)
        for name in names:
            self.config.add_variable(name)
        self.config.data_received_cb.add_callback(self._on_data)
        cf.log.add_config(self.config)
        self.config.start()

    def _on_data(self, timestamp: int, data: dict[str, float], _config: LogConfig) -> None:
        with self._lock:
            self.samples.append((timestamp, dict(data)))

    def wait_for(self, predicate, timeout_s: float = WAIT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if predicate(self.samples):
                    return
            time.sleep(0.01)  # polling another thread's list, not pacing the simulation
        raise AssertionError(f"log condition not met; last samples {self.samples[-3:]}")


def test_cflib_connects_fully_reads_and_writes_params_and_logs_at_the_period():
    sitl = CrazyflieSitl()
    with sitl, _connect(sitl.uri) as scf:
        cf = scf.cf
        scf.wait_for_params()
        assert scf.is_params_updated() and cf.platform.get_protocol_version() == 12
        assert cf.param.get_value("flightmode.stabModeYaw") == "0"
        assert cf.param.get_value("stabilizer.stop") == "0"
        done = threading.Event()
        cf.param.add_update_callback(
            group="flightmode", name="stabModeYaw", cb=lambda name, value: done.set()
        )
        cf.param.set_value("flightmode.stabModeYaw", 1)
        assert done.wait(WAIT_S) and cf.param.get_value("flightmode.stabModeYaw") == "1"
        names = [
            "stateEstimate.x",
            "stateEstimate.y",
            "stateEstimate.z",
            "stateEstimate.vz",
            "pm.vbat",
            "pm.state",
            "supervisor.info",
        ]
        log = LogRecorder(cf, names, period_ms=50)
        log.wait_for(lambda s: len(s) >= 12)
        stamps = [t for t, _ in log.samples]
        assert all(b - a == 50 for a, b in zip(stamps, stamps[1:], strict=False)), stamps
        _, first = log.samples[0]
        assert 3.3 < first["pm.vbat"] <= 4.2 and first["pm.state"] == 0
        # on the ground, armed by itself (brushed CF2.1), can fly, HL idle: 0x020E
        assert first["supervisor.info"] == 0x020E and first["stateEstimate.z"] == 0.0
        assert cf.supervisor.read_bitfield() == 0x020E
        log.config.stop()
    assert sitl.returncode == 0  # SIGTERM ends it cleanly
    assert sitl.fields["vehicle"] == "crazyflie" and sitl.uri.startswith("udp://127.0.0.1:")


def _thrust(tilt_deg: float) -> int:
    return round(HOVER / math.cos(math.radians(tilt_deg)))


def test_lockstep_flight_thrust_lock_climb_attitude_signs_and_emergency_stop():
    """One lockstep flight; the station's meaning of roll and pitch (z-up world, pitch > 0
    accelerates to +x, roll > 0 to -y), sent with cflib's ``send_setpoint``."""
    with CrazyflieSitl(*LOCKSTEP) as sitl, _connect(sitl.uri) as scf:
        cf = scf.cf
        scf.wait_for_params()
        log = LogRecorder(cf, ["supervisor.info", "stabilizer.thrust"], period_ms=10)

        def answer(frame: Frame) -> None:
            t = frame.time_us * 1e-6
            if t < 0.3:
                cf.commander.send_setpoint(0, 0, 0, 45000)  # locked: no thrust
            elif t < 0.4:
                cf.commander.send_setpoint(0, 0, 0, 0)  # unlocks
            elif t < 0.9:
                cf.commander.send_setpoint(0, 0, 0, 48000)  # above hover: climbs
            elif t < 1.4:
                cf.commander.send_setpoint(0, 0, 0, HOVER)
            elif t < 1.9:
                cf.commander.send_setpoint(0, 5.0, 0, _thrust(5.0))  # pitch forward
            elif t < 2.4:
                cf.commander.send_setpoint(5.0, 0, 0, _thrust(5.0))  # roll right
            else:
                if t < 2.41:
                    cf.supervisor.send_emergency_stop()
                cf.commander.send_setpoint(0, 0, 0, HOVER)  # ignored: stopped for good

        frames = fly(sitl.mocap_port, answer, end_s=2.8)
        log.config.stop()

    def pos(t: float) -> tuple[float, float, float]:
        return at(frames, t).position_m

    def vel(t: float) -> tuple[float, ...]:
        return tuple((a - b) / 0.01 for a, b in zip(pos(t), pos(t - 0.01), strict=True))

    assert pos(0.3)[2] == 0.0, "thrust was not locked"
    assert pos(0.9)[2] > 0.1, "no climb above hover thrust"
    z_hover = pos(1.4)[2]
    assert z_hover > 0.2
    dx_pitch = pos(1.9)[0] - pos(1.4)[0]
    dy_pitch = pos(1.9)[1] - pos(1.4)[1]
    assert dx_pitch > 0.02 and abs(dy_pitch) < 0.1 * dx_pitch, (dx_pitch, dy_pitch)
    dvx_roll, dvy_roll = (vel(2.4)[i] - vel(2.0)[i] for i in (0, 1))
    assert pos(2.4)[1] - pos(1.9)[1] < -0.02 and dvy_roll < -0.2, dvy_roll
    assert abs(dvx_roll) < 0.2 * abs(dvy_roll), (dvx_roll, dvy_roll)
    # emergency stop: motors off, the vehicle falls, the supervisor is locked
    az = (vel(2.75)[2] - vel(2.55)[2]) / 0.2  # once the motors (72 ms lag) have spun down
    assert az < -0.9 * 9.81 and pos(2.75)[2] > 0.0, az
    stopped = [(t, d) for t, d in log.samples if t >= 2450]
    assert stopped and all(d["stabilizer.thrust"] == 0 for _, d in stopped)
    assert all(d["supervisor.info"] & LOCKED for t, d in stopped if t >= 2430)


def test_commander_watchdog_levels_out_after_half_a_second_and_locks_after_two():
    with CrazyflieSitl(*LOCKSTEP) as sitl, _connect(sitl.uri) as scf:
        cf = scf.cf
        scf.wait_for_params()
        log = LogRecorder(
            cf, ["ctrltarget.roll", "supervisor.info", "stabilizer.thrust"], period_ms=10
        )
        answered: list[float] = []

        def answer(frame: Frame) -> None:
            t = frame.time_us * 1e-6
            answered.append(t)
            if t < 0.1:
                cf.commander.send_setpoint(0, 0, 0, 0)
            elif t < 0.6:
                cf.commander.send_setpoint(0, 0, 0, 45000)
            else:
                cf.commander.send_setpoint(3.0, 0, 0, _thrust(3.0))

        # After the last answered frame the stream stops: the vehicle runs on in real
        # time with no setpoint; its watchdog counts in simulation time.
        fly(sitl.mocap_port, answer, end_s=1.0)
        last_ms = round(answered[-1] * 1000)
        log.wait_for(lambda s: s and s[-1][0] > last_ms + 2100)
        # after the lock, setpoints are taken but the motors stay off
        cf.commander.send_setpoint(0, 0, 0, 0)
        cf.commander.send_setpoint(0, 0, 0, 45000)
        log.wait_for(lambda s: s[-1][0] > last_ms + 2400)
        log.config.stop()
    samples = [(t - last_ms, d) for t, d in log.samples if t > last_ms]
    level = next(t for t, d in samples if d["ctrltarget.roll"] == 0.0)
    assert level == 510  # age > 0.5 s at the first 10 ms tick after it
    assert all(
        d["ctrltarget.roll"] == pytest.approx(3.0) and d["stabilizer.thrust"] > 0
        for t, d in samples
        if t < 510
    )
    assert all(d["stabilizer.thrust"] > 0 for t, d in samples if 510 <= t <= 2000)
    off = next(t for t, d in samples if d["stabilizer.thrust"] == 0)
    locked = next(t for t, d in samples if d["supervisor.info"] & LOCKED)
    assert off == 2010 and locked == 2020, (off, locked)  # ExceptFreeFall, then Locked
    assert all(
        d["stabilizer.thrust"] == 0 and d["supervisor.info"] & LOCKED
        for t, d in samples
        if t >= 2020
    )


def test_yaw_rate_is_clockwise_for_send_setpoint_and_absolute_yaw_is_counter_clockwise():
    with CrazyflieSitl(*LOCKSTEP) as sitl, _connect(sitl.uri) as scf:
        cf = scf.cf
        scf.wait_for_params()
        switched = threading.Event()

        def answer(frame: Frame) -> None:
            t = frame.time_us * 1e-6
            if t < 0.05:
                cf.commander.send_setpoint(0, 0, 0, 0)
            elif t < 0.5:
                cf.commander.send_setpoint(0, 0, 0, 45000)
            elif t < 1.5:
                cf.commander.send_setpoint(0, 0, 30.0, HOVER)  # 30 deg/s, cflib's sense
            else:
                if not switched.is_set():
                    switched.set()
                    cf.param.set_value("flightmode.stabModeYaw", 1)  # yaw is an angle now
                cf.commander.send_setpoint(0, 0, 45.0, HOVER)

        frames = fly(sitl.mocap_port, answer, end_s=2.6)
    assert at(frames, 0.5).yaw_deg == pytest.approx(0.0, abs=1e-6)
    # 30 deg/s for 1 s through the profile's attitude response (a dead time d, then a
    # first-order lag tau): the ramp ends 30 * (1 - d - tau (1 - exp(-(1 - d) / tau))) in.
    profile = PROFILES["crazyflie"]
    d, tau = profile.attitude_delay_s, profile.attitude_time_constant_s
    reached = 30.0 * (1.0 - d - tau * (1.0 - math.exp(-(1.0 - d) / tau)))
    assert at(frames, 1.5).yaw_deg == pytest.approx(-reached, abs=1.5)  # clockwise from above
    assert at(frames, 2.6).yaw_deg == pytest.approx(45.0, abs=1.0)  # counter-clockwise


def test_high_level_take_off_go_to_and_land_on_external_poses():
    """The Bitcraze mocap recipe: every frame forwarded as an external pose, the
    high-level commander flying; each frame answered last by the HL command due, or by
    ``send_notify_setpoint_stop`` (the lockstep contract's item 4)."""
    with CrazyflieSitl(*LOCKSTEP) as sitl, _connect(sitl.uri) as scf:
        cf = scf.cf
        scf.wait_for_params()
        log = LogRecorder(
            cf,
            ["supervisor.info", "stateEstimate.x", "stateEstimate.y", "stateEstimate.z"],
            period_ms=100,
        )
        hl = cf.high_level_commander

        def answer(frame: Frame) -> None:
            t = frame.time_us * 1e-6
            cf.extpos.send_extpose(*frame.position_m, 0.0, 0.0, 0.0, 1.0)
            if frame.time_us == 100_000:
                hl.takeoff(0.5, 2.0)
            elif frame.time_us == 3_000_000:
                hl.go_to(0.3, -0.2, 0.5, 0.0, 1.5)
            elif frame.time_us == 5_000_000:
                hl.land(0.0, 2.0)
            else:
                cf.commander.send_notify_setpoint_stop()
            return t

        frames = fly(sitl.mocap_port, answer, end_s=7.6)
        log.config.stop()
    assert at(frames, 0.1).position_m == (0.0, 0.0, 0.0)
    assert at(frames, 2.5).position_m[2] == pytest.approx(0.5, abs=0.03)
    assert at(frames, 4.9).position_m == pytest.approx((0.3, -0.2, 0.5), abs=0.03)
    assert at(frames, 7.6).position_m[2] < 0.01
    flying = [d["supervisor.info"] for t, d in log.samples if 500 <= t <= 6900]
    assert flying and all(info & 0x0110 == 0x0110 for info in flying)  # flying, HL active
    _, last = log.samples[-1]
    assert last["supervisor.info"] & 0x0100 == 0  # landed: the planner is idle
    assert last["stateEstimate.x"] == pytest.approx(0.3, abs=0.03)
