"""What the Crazyflie link writes to the vehicle and asks it to log, each write confirmed.

On :meth:`~links.crazyflie.link.CrazyflieLink.connect` the link writes, each confirmed
by the vehicle's echo (:func:`set_param`; cflib never retries a lost reply):
``stabilizer.estimator = 2`` (Kalman: it fuses the external poses and gives the
high-level commander a position), ``stabilizer.controller = 1`` (PID, whose attitude
path takes the legacy setpoint), ``flightmode.stabModeRoll = stabModePitch =
stabModeYaw = 1`` (angles and an absolute yaw: :mod:`links.crazyflie.setpoint`),
``locSrv.extPosStdDev``, ``locSrv.extQuatStdDev`` (Bitcraze's mocap example: 8e-3 for
the quaternion) (:func:`connect_parameters`). Then it starts two log blocks at 20 Hz,
the estimate's position and velocity, and its attitude with the supervisor's bits and
the battery (:data:`STATE_BLOCK`, :data:`STATUS_BLOCK`; what they say:
:mod:`links.crazyflie.telemetry`). On :meth:`~links.crazyflie.link.CrazyflieLink.arm`
it resets the Kalman estimator and waits until the estimate meets the last pose sent
(:func:`reset_estimator`).

Why a module of its own: these are the vehicle's settings and the station's waits on
them, a list of names and values a reader checks against the firmware; the link
(:mod:`links.crazyflie.link`) only says when they happen.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

from links.clock import Clock
from links.crazyflie.cflib_driver import load_cflib
from links.crazyflie.deadline import POLL_S, Deadline
from links.crazyflie.telemetry import CrazyflieTelemetry
from links.mocap.pose import Pose
from links.vehicle import LinkError

STATE_BLOCK = (
    "stateEstimate.x",
    "stateEstimate.y",
    "stateEstimate.z",
    "stateEstimate.vx",
    "stateEstimate.vy",
    "stateEstimate.vz",
)
STATUS_BLOCK = (
    "stateEstimate.qw",
    "stateEstimate.qx",
    "stateEstimate.qy",
    "stateEstimate.qz",
    "supervisor.info",
    "pm.vbat",
    "pm.state",
    "pm.batteryLevel",
)
LOG_PERIOD_MS = 50
"""Both log blocks' period, ms (20 Hz)."""

REQUIRED_PARAMETERS = ("stabilizer.estimator", "flightmode.stabModeYaw")
"""Parameters without which the link refuses the vehicle (the others are skipped when
its firmware lacks them)."""


def connect_parameters(ext_pos_std_m: float, ext_quat_std: float) -> dict[str, float]:
    """The parameters written on connecting, in order (module docstring)."""
    return {
        "stabilizer.estimator": 2,
        "stabilizer.controller": 1,
        "flightmode.stabModeRoll": 1,
        "flightmode.stabModePitch": 1,
        "flightmode.stabModeYaw": 1,
        "locSrv.extPosStdDev": ext_pos_std_m,
        "locSrv.extQuatStdDev": ext_quat_std,
    }


def set_param(
    cf: Any,
    url: str,
    name: str,
    value: float,
    *,
    attempts: int,
    command_timeout_s: float,
    count_commands: Callable[[int], None],
) -> float:
    """Write ``name`` and wait for the vehicle's echo (``attempts`` writes, each waited
    for 4 ``command_timeout_s``); the echoed value. LinkError without an echo or with
    another value."""
    group, _, short = name.partition(".")
    echoed = threading.Event()
    got: list[float] = []

    def on_update(complete_name: str, text: str) -> None:
        got.append(float(text))
        echoed.set()

    cf.param.add_update_callback(group=group, name=short, cb=on_update)
    try:
        for _ in range(attempts):
            echoed.clear()
            cf.param.set_value(name, value)
            count_commands(1)
            if echoed.wait(command_timeout_s * 4):
                break
        else:
            raise LinkError(f"{url}: no echo of the parameter write {name} = {value}")
    finally:
        cf.param.remove_update_callback(group=group, name=short, cb=on_update)
    if not math.isclose(got[-1], float(value), rel_tol=1e-6, abs_tol=1e-9):
        raise LinkError(f"{url}: {name} = {value} written, vehicle says {got[-1]}")
    return got[-1]


def configure_vehicle(
    cf: Any,
    url: str,
    parameters: dict[str, float],
    write: Callable[[str, float], float],
    on_log: Callable[..., None],
    params_set: dict[str, float],
    log_configs: list[Any],
) -> None:
    """Write ``parameters`` with ``write`` (:func:`set_param`), each echoed value into
    ``params_set`` as it comes, then start the log blocks with ``on_log`` as their
    callback, each into ``log_configs``. LinkError when the vehicle lacks one of
    :data:`REQUIRED_PARAMETERS` or a write is not echoed."""
    toc = cf.param.toc
    for name, value in parameters.items():
        if toc.get_element_by_complete_name(name) is None:
            if name in REQUIRED_PARAMETERS:
                raise LinkError(f"{url}: the vehicle has no parameter {name}")
            continue
        params_set[name] = write(name, value)
    _, _, log_config_cls = load_cflib()
    for block, names in (("gs_state", STATE_BLOCK), ("gs_status", STATUS_BLOCK)):
        present = [n for n in names if cf.log.toc.get_element_by_complete_name(n)]
        if not present:
            continue
        conf = log_config_cls(name=block, period_in_ms=LOG_PERIOD_MS)
        for n in present:
            conf.add_variable(n)
        cf.log.add_config(conf)
        conf.data_received_cb.add_callback(on_log)
        conf.start()
        log_configs.append(conf)


def reset_estimator(
    cf: Any,
    write: Callable[[str, float], float],
    tracker: CrazyflieTelemetry,
    last_pose: Callable[[], Pose | None],
    clock: Clock,
    *,
    tolerance_m: float,
    timeout_s: float,
) -> bool:
    """``kalman.resetEstimation`` 1, 0; then wait until the estimate, logged after the
    reset, is within ``tolerance_m`` of the last pose sent (``last_pose``, read again
    as poses arrive). True at once without the parameter or a pose; False when the
    estimate is not there within ``timeout_s`` (either clock)."""
    if cf is None or cf.param.toc.get_element_by_complete_name("kalman.resetEstimation") is None:
        return True
    write("kalman.resetEstimation", 1)
    write("kalman.resetEstimation", 0)
    pose = last_pose()
    if pose is None:
        return True
    deadline = Deadline(clock, timeout_s)
    before = tracker.position_samples
    while not deadline.expired():
        pose = last_pose() or pose
        p = [tracker.value(f"stateEstimate.{a}") for a in "xyz"]
        fresh = tracker.position_samples > before  # logged after the reset
        if fresh and all(c is not None for c in p):
            error = math.dist(p, [float(c) for c in pose.position_m])
            if error <= tolerance_m:
                return True
        time.sleep(POLL_S)
    return False
