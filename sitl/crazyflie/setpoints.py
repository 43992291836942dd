"""Commander packets into setpoints, as the firmware decodes them.

A :class:`Setpoint` mirrors the firmware's ``setpoint_t`` (``src/modules/interface/
stabilizer_types.h``): per axis a mode (disabled, absolute, velocity), values in the
firmware's units and conventions (z-up world, degrees, legacy pitch > 0 nose up, yaw
> 0 counter-clockwise), and the 16-bit thrust for the attitude modes.

- Legacy 3:0 ``<fffH`` roll, pitch, yaw, thrust (``crtp_commander_rpyt.c``): roll and
  pitch are angles (``flightmode.stabModeRoll/Pitch`` = 1, the default) or rates (0);
  yaw is a rate (``stabModeYaw`` = 0, default), taken *negated* ("legacy rate input is
  inverted"), or an absolute angle (1), not negated. Thrust below 1000 is 0, above
  60000 capped; the thrust lock is the commander's (:mod:`sitl.crazyflie.commander`).
  cflib's ``send_setpoint`` negates pitch before sending, so its pitch > 0 is nose down.
- Generic 7:0, byte 0 the type (``crtp_commander_generic.c``); the setpoint starts
  zeroed, so ``0`` stop and any type we do not fly give the null setpoint (motors off):
  7 position ``<ffff`` x, y, z m, yaw deg; 8 world velocity ``<ffff`` m/s, yaw rate deg/s;
  9 z-distance ``<ffff`` roll, pitch deg, yaw rate, z m; 10 hover ``<ffff`` body vx, vy,
  yaw rate, z; 11 manual ``<fffHB`` roll, pitch (deg, or deg/s when the last byte is
  1), yaw rate, thrust; 6 full state ``<9h I 3h``: position mm, velocity mm/s,
  acceleration mm/s^2, the attitude as a compressed quaternion (``quatcompress.h``),
  body rates: flown here as a position setpoint with feed-forward and the quaternion's
  yaw (the rates and the roll/pitch of the quaternion are left to the controller, as
  the firmware's PID controller does). Their yaw rates are not negated.

Every float must be finite, every packet exactly its size: otherwise
:class:`SetpointError` (the endpoint counts and drops it).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

from sitl.crazyflie.thrust_model import ThrustModel

TYPE_STOP, TYPE_FULL_STATE, TYPE_POSITION, TYPE_VELOCITY_WORLD = 0, 6, 7, 8
TYPE_ZDISTANCE, TYPE_HOVER, TYPE_MANUAL = 9, 10, 11
FLOWN_TYPES = frozenset(
    {
        TYPE_STOP,
        TYPE_FULL_STATE,
        TYPE_POSITION,
        TYPE_VELOCITY_WORLD,
        TYPE_ZDISTANCE,
        TYPE_HOVER,
        TYPE_MANUAL,
    }
)
"""Generic setpoint types the simulated firmware flies; the others are null setpoints."""

_RPYT = struct.Struct("<fffH")
_FOUR = struct.Struct("<ffff")
_MANUAL = struct.Struct("<fffHB")
_FULL_STATE = struct.Struct("<hhhhhhhhhIhhh")


class Mode(IntEnum):
    """``stab_mode_t``: how one axis of a setpoint is to be flown."""

    DISABLE = 0
    ABS = 1
    VELOCITY = 2


class SetpointError(ValueError):
    """A commander packet that is malformed (size) or hostile (a non-finite value)."""


@dataclass(frozen=True)
class Setpoint:
    """One firmware setpoint (units and signs: module docstring). Default: the null one."""

    thrust: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    roll_rate: float = 0.0
    pitch_rate: float = 0.0
    yaw_rate: float = 0.0
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acceleration: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """m/s^2, feed-forward of the position modes (the high-level commander's plan)."""
    mode_x: Mode = Mode.DISABLE
    mode_y: Mode = Mode.DISABLE
    mode_z: Mode = Mode.DISABLE
    mode_roll: Mode = Mode.DISABLE
    mode_pitch: Mode = Mode.DISABLE
    mode_yaw: Mode = Mode.DISABLE
    velocity_body: bool = False

    @property
    def is_null(self) -> bool:
        """True for the motors-off setpoint (nothing enabled, no thrust)."""
        return self == NULL

    @property
    def attitude_only(self) -> bool:
        """True when no position or velocity axis is enabled: thrust and attitude flown."""
        return self.mode_x == self.mode_y == self.mode_z == Mode.DISABLE


NULL = Setpoint()


def _finite(values: tuple[float, ...]) -> tuple[float, ...]:
    if not all(math.isfinite(v) for v in values):
        raise SetpointError(f"non-finite setpoint value in {values!r}")
    return values


def _unpack(layout: struct.Struct, data: bytes, what: str) -> tuple:
    if len(data) != layout.size:
        raise SetpointError(f"{what}: {len(data)} bytes, expected {layout.size}")
    return layout.unpack(data)


def decode_rpyt(
    data: bytes,
    model: ThrustModel,
    stab_roll_angle: bool = True,
    stab_pitch_angle: bool = True,
    stab_yaw_angle: bool = False,
    thrust_locked: bool = False,
) -> Setpoint:
    """The setpoint of a legacy 3:0 packet (the lock and the flight modes given)."""
    roll, pitch, yaw, raw = _unpack(_RPYT, data, "legacy setpoint")
    _finite((roll, pitch, yaw))
    thrust = 0 if thrust_locked or raw < model.rpyt_thrust_min else min(raw, model.rpyt_thrust_max)
    rp = {}
    if stab_roll_angle:
        rp.update(mode_roll=Mode.ABS, roll=roll)
    else:
        rp.update(mode_roll=Mode.VELOCITY, roll_rate=roll)
    if stab_pitch_angle:
        rp.update(mode_pitch=Mode.ABS, pitch=pitch)
    else:
        rp.update(mode_pitch=Mode.VELOCITY, pitch_rate=pitch)
    if stab_yaw_angle:
        rp.update(mode_yaw=Mode.ABS, yaw=yaw)
    else:
        rp.update(mode_yaw=Mode.VELOCITY, yaw_rate=-yaw)  # "legacy rate input is inverted"
    return Setpoint(thrust=float(thrust), **rp)


def decode_generic(data: bytes) -> Setpoint:
    """The setpoint of a generic 7:0 packet (type byte first)."""
    if not data:
        raise SetpointError("generic setpoint without a type byte")
    kind, body = data[0], data[1:]
    if kind == TYPE_POSITION:
        x, y, z, yaw = _finite(_unpack(_FOUR, body, "position setpoint"))
        return Setpoint(
            position=(x, y, z),
            yaw=yaw,
            mode_x=Mode.ABS,
            mode_y=Mode.ABS,
            mode_z=Mode.ABS,
            mode_yaw=Mode.ABS,
        )
    if kind == TYPE_VELOCITY_WORLD:
        vx, vy, vz, rate = _finite(_unpack(_FOUR, body, "velocity setpoint"))
        return Setpoint(
            velocity=(vx, vy, vz),
            yaw_rate=rate,
            mode_x=Mode.VELOCITY,
            mode_y=Mode.VELOCITY,
            mode_z=Mode.VELOCITY,
            mode_yaw=Mode.VELOCITY,
        )
    if kind == TYPE_ZDISTANCE:
        roll, pitch, rate, z = _finite(_unpack(_FOUR, body, "z-distance setpoint"))
        return Setpoint(
            roll=roll,
            pitch=pitch,
            yaw_rate=rate,
            position=(0.0, 0.0, z),
            mode_z=Mode.ABS,
            mode_roll=Mode.ABS,
            mode_pitch=Mode.ABS,
            mode_yaw=Mode.VELOCITY,
        )
    if kind == TYPE_HOVER:
        vx, vy, rate, z = _finite(_unpack(_FOUR, body, "hover setpoint"))
        return Setpoint(
            velocity=(vx, vy, 0.0),
            yaw_rate=rate,
            position=(0.0, 0.0, z),
            mode_x=Mode.VELOCITY,
            mode_y=Mode.VELOCITY,
            mode_z=Mode.ABS,
            mode_yaw=Mode.VELOCITY,
            velocity_body=True,
        )
    if kind == TYPE_MANUAL:
        roll, pitch, rate, thrust, is_rate = _unpack(_MANUAL, body, "manual setpoint")
        _finite((roll, pitch, rate))
        angles = (
            dict(
                mode_roll=Mode.VELOCITY, mode_pitch=Mode.VELOCITY, roll_rate=roll, pitch_rate=pitch
            )
            if is_rate
            else dict(mode_roll=Mode.ABS, mode_pitch=Mode.ABS, roll=roll, pitch=pitch)
        )
        return Setpoint(thrust=float(thrust), yaw_rate=rate, mode_yaw=Mode.VELOCITY, **angles)
    if kind == TYPE_FULL_STATE:
        values = _unpack(_FULL_STATE, body, "full-state setpoint")
        mm = [v / 1000.0 for v in values[:9]]
        qx, qy, qz, qw = decompress_quaternion(values[9])
        yaw = math.degrees(math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)))
        return Setpoint(
            position=tuple(mm[0:3]),
            velocity=tuple(mm[3:6]),
            acceleration=tuple(mm[6:9]),
            yaw=yaw,
            mode_x=Mode.ABS,
            mode_y=Mode.ABS,
            mode_z=Mode.ABS,
            mode_yaw=Mode.ABS,
        )
    return NULL  # stop, and the types not flown here: the zeroed setpoint


def decompress_quaternion(packed: int) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a quaternion packed as the firmware's ``quatcompress.h`` does:
    bits 31-30 the index of the largest component (taken positive), then for each other
    component, lowest index in the highest bits, a sign bit and a 9-bit magnitude in
    units of ``1 / (sqrt(2) * 511)``."""
    largest = packed >> 30
    q = [0.0, 0.0, 0.0, 0.0]
    squares = 0.0
    for i in (3, 2, 1, 0):
        if i == largest:
            continue
        magnitude, negative = packed & 0x1FF, (packed >> 9) & 1
        packed >>= 10
        q[i] = (-1.0 if negative else 1.0) * math.sqrt(0.5) * magnitude / 0x1FF
        squares += q[i] * q[i]
    q[largest] = math.sqrt(max(0.0, 1.0 - squares))
    return (q[0], q[1], q[2], q[3])
