"""The sign chain from our (T, roll, pitch, yaw) to the bytes cflib sends and to what the
firmware makes of them.

The firmware side is written here from the firmware's semantics, not from the module
under test: ``crtp_commander_rpyt.c`` (with ``stabModeYaw = 1``) takes the packet's
``<fffH`` as roll (right side down > 0), pitch (nose *up* > 0), absolute yaw
(counter-clockwise > 0) in degrees and the thrust command; the attitude is the
right-handed ZYX ``R = Rz(yaw) Ry(-pitch) Rx(roll)`` (Bitcraze's "pitch is inverted").
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from controllers.flatness import GRAVITY

pytest.importorskip("cflib", reason="the crazyflie backend needs cflib")
from cflib.crazyflie.commander import Commander  # noqa: E402 -- after pytest.importorskip

from links.crazyflie.setpoint import rpyt_from_flu, wrap_degrees  # noqa: E402 -- after pytest.importorskip
from links.crazyflie.thrust import CRAZYFLIE_21  # noqa: E402 -- after pytest.importorskip


class PacketRecorder:
    """Stands for a ``Crazyflie``: keeps what cflib's Commander would send."""

    def __init__(self) -> None:
        self.packets: list[tuple[int, int, bytes]] = []

    def send_packet(self, pk, *args, **kwargs) -> None:
        self.packets.append((pk.port, pk.channel, bytes(pk.data)))


def wire(thrust_m_s2: float, roll: float, pitch: float, yaw: float) -> tuple[int, int, bytes]:
    rec = PacketRecorder()
    sp = rpyt_from_flu(thrust_m_s2, roll, pitch, yaw, CRAZYFLIE_21)
    Commander(rec).send_setpoint(sp.roll_deg, sp.pitch_deg, sp.yaw_deg, sp.thrust)
    (packet,) = rec.packets
    return packet


def firmware_attitude(data: bytes) -> tuple[float, float, float, int]:
    roll, pitch_up, yaw, thrust = struct.unpack("<fffH", data)
    return roll, pitch_up, yaw, thrust


def thrust_direction(roll_deg: float, pitch_up_deg: float, yaw_deg: float) -> np.ndarray:
    r, p, y = np.radians([roll_deg, -pitch_up_deg, yaw_deg])
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx @ np.array([0.0, 0.0, 1.0])


def test_exact_bytes_of_a_known_setpoint():
    # 5 deg roll, 10 deg pitch (nose down), 20 deg yaw, hover thrust
    port, channel, data = wire(GRAVITY, math.radians(5), math.radians(10), math.radians(20))
    assert (port, channel) == (3, 0)
    expected = struct.pack("<fffH", 5.0, -10.0, 20.0, CRAZYFLIE_21.command(GRAVITY))
    assert data.hex() == expected.hex() == "0000a040000020c10000a041ba97"


def test_positive_pitch_accelerates_towards_plus_x():
    _, _, data = wire(GRAVITY, 0.0, math.radians(8), 0.0)
    roll, pitch_up, yaw, _ = firmware_attitude(data)
    assert pitch_up == pytest.approx(-8.0, abs=1e-5)  # the firmware sees nose down
    d = thrust_direction(roll, pitch_up, yaw)
    assert d[0] > 0.1 and abs(d[1]) < 1e-9


def test_positive_roll_accelerates_towards_minus_y():
    _, _, data = wire(GRAVITY, math.radians(8), 0.0, 0.0)
    roll, pitch_up, yaw, _ = firmware_attitude(data)
    assert roll == pytest.approx(8.0, abs=1e-5)
    d = thrust_direction(roll, pitch_up, yaw)
    assert d[1] < -0.1 and abs(d[0]) < 1e-9


def test_yaw_is_absolute_and_counter_clockwise_unchanged():
    for yaw_deg in (0.0, 30.0, -45.0, 170.0):
        _, _, data = wire(GRAVITY, 0.0, 0.0, math.radians(yaw_deg))
        assert firmware_attitude(data)[2] == pytest.approx(yaw_deg, abs=1e-4)
    # with yaw, pitch still tilts towards the body's forward axis
    _, _, data = wire(GRAVITY, 0.0, math.radians(8), math.radians(90))
    d = thrust_direction(*firmware_attitude(data)[:3])
    assert d[1] > 0.1 and abs(d[0]) < 1e-6  # body x = world +y at yaw 90 deg


def test_the_eq_drone_dyna_accelerations():
    # paper: x'' = T (cos phi sin theta cos psi + sin phi sin psi), y'' = T (cos phi sin
    # theta sin psi - sin phi cos psi), z'' = T cos phi cos theta - g
    T, phi, theta, psi = 11.0, math.radians(7), math.radians(-4), math.radians(35)
    _, _, data = wire(T, phi, theta, psi)
    roll, pitch_up, yaw, thrust = firmware_attitude(data)
    a = CRAZYFLIE_21.thrust_m_s2(thrust) * thrust_direction(roll, pitch_up, yaw)
    expected = T * np.array(
        [
            math.cos(phi) * math.sin(theta) * math.cos(psi) + math.sin(phi) * math.sin(psi),
            math.cos(phi) * math.sin(theta) * math.sin(psi) - math.sin(phi) * math.cos(psi),
            math.cos(phi) * math.cos(theta),
        ]
    )
    assert np.allclose(a, expected, atol=CRAZYFLIE_21.thrust_per_count_m_s2)


def test_zero_thrust_is_exactly_zero_on_the_wire():
    _, _, data = wire(0.0, 0.0, 0.0, 0.0)
    assert data[12:] == b"\x00\x00"


def test_yaw_wraps():
    assert wrap_degrees(190.0) == pytest.approx(-170.0)
    assert wrap_degrees(-180.0) == -180.0
    _, _, data = wire(GRAVITY, 0.0, 0.0, math.radians(350))
    assert firmware_attitude(data)[2] == pytest.approx(-10.0, abs=1e-4)
