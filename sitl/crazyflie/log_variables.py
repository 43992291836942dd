"""The simulated firmware's log TOC: names and types as the firmware's.

Sources (bitcraze/crazyflie-firmware): ``stateEstimate.*`` and ``stabilizer.*``
(``src/modules/src/stabilizer.c``: position m, velocity m/s, acceleration in g,
roll/pitch/yaw in degrees in the "legacy CF2 body coordinate system, where pitch is
inverted", the quaternion, the thrust command on the 0..65535 scale); ``pm.*``
(``src/hal/src/pm_stm32f4.c``: ``vbat`` V, ``vbatMV`` mV, ``state`` 0 battery,
1 charging, 2 charged, 3 low power, 4 shutdown, ``batteryLevel`` %);
``supervisor.info`` and ``sys.*`` (``src/modules/src/supervisor.c``);
``kalman.varPX/PY/PZ`` (``estimator_kalman.c``; cflib's ``utils/reset_estimator.py``
reads them); ``ctrltarget.roll/pitch/yaw`` (``controller_pid.c``: the attitude the
controller flies, degrees, after the supervisor's override).
Values: :meth:`sitl.crazyflie.firmware.Firmware.log_value`.
"""

from __future__ import annotations

from sitl.crazyflie.toc import LOG_FLOAT, LOG_INT8, LOG_UINT8, LOG_UINT16, Variable


def _floats(group: str, names: str) -> list[Variable]:
    return [Variable(group, n, LOG_FLOAT) for n in names.split()]


LOG_VARIABLES: tuple[Variable, ...] = (
    *_floats("stateEstimate", "x y z vx vy vz ax ay az roll pitch yaw qx qy qz qw"),
    *_floats("stabilizer", "roll pitch yaw thrust"),
    Variable("pm", "vbat", LOG_FLOAT),
    Variable("pm", "vbatMV", LOG_UINT16),
    Variable("pm", "state", LOG_INT8),
    Variable("pm", "batteryLevel", LOG_UINT8),
    Variable("supervisor", "info", LOG_UINT16),
    Variable("sys", "canfly", LOG_UINT8),
    Variable("sys", "isFlying", LOG_UINT8),
    Variable("sys", "isTumbled", LOG_UINT8),
    *_floats("kalman", "varPX varPY varPZ"),
    *_floats("ctrltarget", "roll pitch yaw"),
)
"""The log TOC, in TOC order."""
