r"""The station's ``(T, roll, pitch, yaw)`` as a Crazyflie legacy attitude setpoint.

Which packet
------------
The legacy roll/pitch/yaw/thrust setpoint, CRTP port 3 channel 0, that cflib's
``Commander.send_setpoint(roll, pitch, yawrate, thrust)`` sends as ``<fffH``. It is the
one attitude packet with a 16-bit thrust and, with the parameter
``flightmode.stabModeYaw = 1`` (ANGLE), an *absolute* yaw: firmware
``crtp_commander_rpyt.c`` then sets ``mode.yaw = modeAbs``, ``attitude.yaw = yaw``
(degrees, not negated), and ``controller_pid.c`` takes it as the desired yaw. The
generic commander's attitude packets have a yaw *rate* only (types 9 and 11), so they
cannot carry the commanded yaw without an integrator of ours. The link sets
``flightmode.stabModeRoll = stabModePitch = 1`` (ANGLE, the default) and
``stabModeYaw = 1`` on connecting (:mod:`links.crazyflie.link`).

The sign chain (tested in ``tests/links/test_crazyflie_setpoint.py``)
--------------------------------------------------------------------
Ours: world and body FLU, ZYX Euler angles, positive pitch tilts the nose down and
accelerates towards +x, positive roll lowers the right side and accelerates towards -y,
positive yaw is counter-clockwise seen from above.

=========  ====================  ===========================  ===========================
axis       ours (rad)            cflib ``send_setpoint`` arg  firmware ``setpoint.attitude``
=========  ====================  ===========================  ===========================
roll       :math:`\phi`          ``roll = deg(phi)``          ``roll = deg(phi)``
                                 (sent unchanged)             (> 0 right side down)
pitch      :math:`\theta`        ``pitch = deg(theta)``       ``pitch = -deg(theta)``
                                 (cflib sends ``-pitch``)     (> 0 nose *up*)
yaw        :math:`\psi`          ``yawrate = deg(psi)``       ``yaw = deg(psi)``, absolute
                                 (sent unchanged)             (> 0 counter-clockwise)
thrust     :math:`T` m/s^2       ``thrust = c``               ``thrust = c`` (0 if locked
                                 (:mod:`thrust`)              or < 1000; <= 60000)
=========  ====================  ===========================  ===========================

- Roll: the firmware's roll is right-handed about x (``kalman_core.c`` logs it
  unchanged); Bitcraze's coordinate-system page
  (https://www.bitcraze.io/documentation/system/platform/cf2-coordinate-system/) and
  forum (t=4805: "Roll: positive when lifting the left wing") agree with ours.
- Pitch: the firmware's attitude pitch is left-handed, positive nose up
  (``kalman_core.c``: ``.pitch = -pitch * RAD_TO_DEG``, "legacy CF2 body coordinate
  system, where pitch is inverted"), and cflib's ``send_setpoint`` packs ``-pitch``
  (``cflib/crazyflie/commander.py``). The two negations cancel: our pitch in degrees
  goes into ``send_setpoint`` as it is, and a positive value tilts the nose down.
- Yaw: with ``stabModeYaw = 1`` the packet's third float is the absolute yaw, which
  cflib passes unchanged (it negates nothing but pitch). With the default
  ``stabModeYaw = 0`` the same float would be a yaw *rate*, negated by the firmware
  ("legacy rate input is inverted"): this module is only right with the parameter set.

The value of ``yaw`` is wrapped into ``[-180, 180)`` degrees (the firmware's
``capAngle`` would wrap it too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from links.crazyflie.thrust import ThrustModel


@dataclass(frozen=True)
class RpytSetpoint:
    """The arguments of cflib's ``Commander.send_setpoint`` (module docstring).

    Attributes
    ----------
    roll_deg, pitch_deg
        cflib's roll and pitch, deg (cflib negates the pitch on the wire).
    yaw_deg
        The absolute yaw, deg, passed as cflib's ``yawrate`` argument.
    thrust
        The 16-bit thrust command.
    """

    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    thrust: int


def wrap_degrees(angle_deg: float) -> float:
    """``angle_deg`` wrapped into ``[-180, 180)``."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def rpyt_from_flu(
    thrust_m_s2: float, roll_rad: float, pitch_rad: float, yaw_rad: float, model: ThrustModel
) -> RpytSetpoint:
    """The legacy setpoint for our ``(T, roll, pitch, yaw)`` on the vehicle ``model``.

    Raises :class:`links.crazyflie.thrust.ThrustError` when ``T`` is beyond the model.
    """
    return RpytSetpoint(
        roll_deg=math.degrees(roll_rad),
        pitch_deg=math.degrees(pitch_rad),
        yaw_deg=wrap_degrees(math.degrees(yaw_rad)),
        thrust=model.command(thrust_m_s2),
    )


ZERO_THRUST = RpytSetpoint(0.0, 0.0, 0.0, 0)
"""The all-zero legacy setpoint: it opens the firmware's thrust lock."""
