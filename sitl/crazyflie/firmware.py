"""The simulated Crazyflie's on-board loop: estimate, commander, supervisor, controller.

A pure class, time in and motor command out, like :class:`sitl.px4_modes.Commander`
for the PX4 vehicle. Each :meth:`Firmware.update` is one pass of the firmware's
stabilizer loop (``src/modules/src/stabilizer.c``): the commander's setpoint (with the
high-level commander's when it has priority), the supervisor's update and override,
then the controller, whose 16-bit thrust becomes the plant's normalised thrust through
the thrust model (:mod:`sitl.crazyflie.thrust_model`).

Attitude: roll and pitch setpoints are angles (or rates, integrated here), the yaw an
angle or a rate (integrated); the plant's own attitude response stands in for the
firmware's attitude and rate PIDs.

Estimate: attitude and velocity are the plant's true ones (a well-tuned Kalman filter
on an IMU). The position is the true one, shifted by the error of the latest external
position (6:0 ``send_extpos``, 6:1 ``send_extpose``): ``estimate = extpos + (true now -
true when it came)``, i.e. the external position propagated with the true motion, so a
station that sends its mocap in the wrong frame makes the high-level commander fly
wrong, as a real one would. Without any external position the estimate is the true
position. It does not depend on ``stabilizer.estimator``.
"""

from __future__ import annotations

from sitl import quaternion as quat
from sitl.battery import Battery
from sitl.crazyflie import frames
from sitl.crazyflie.commander import Commander
from sitl.crazyflie.high_level import HighLevelCommander, PlannerState
from sitl.crazyflie.log_blocks import LogBlocks
from sitl.crazyflie.log_variables import LOG_VARIABLES
from sitl.crazyflie.params import ParamTable
from sitl.crazyflie.position_control import Estimate, control
from sitl.crazyflie.setpoints import Mode, Setpoint
from sitl.crazyflie.supervisor import Conditions, Supervisor
from sitl.crazyflie.thrust_model import ThrustModel
from sitl.dynamics import AttitudeTarget, PlantState, VehicleProfile

LOW_VOLTAGE_V = 3.2
"""``pm.state`` 3 (low power) below this (platform_defaults_cf2.h ``DEFAULT_BAT_LOW_VOLTAGE``)."""
CRITICAL_VOLTAGE_V = 3.0
KALMAN_VARIANCE = 1e-5
"""m^2, ``kalman.varPX/PY/PZ``: a settled filter (cflib's reset_estimator waits for it)."""


class Firmware:
    """One simulated Crazyflie's firmware.

    Parameters
    ----------
    model : ThrustModel
        Command to force.
    profile : VehicleProfile
        The plant's profile (its ``thrust_max`` and ``thrust_gain`` turn force into the
        plant's normalised thrust, so the true acceleration is the model's).
    battery : Battery
        The simulated battery (``pm.*``).
    auto_arm : bool
        Arm on passing the pre-flight checks (a brushed CF2.1); False: wait for a request.
    """

    def __init__(
        self, model: ThrustModel, profile: VehicleProfile, battery: Battery, auto_arm: bool = True
    ) -> None:
        self.model, self.profile, self.battery = model, profile, battery
        self.params = ParamTable()
        self.log = LogBlocks(LOG_VARIABLES)
        self.high_level = HighLevelCommander()
        self.commander = Commander(model, self.high_level)
        self.supervisor = Supervisor(auto_arm=auto_arm)
        self.thrust_command = 0.0
        self.attitude_target_deg = (0.0, 0.0, 0.0)
        """The attitude the controller flies (roll, legacy pitch, yaw; ``ctrltarget.*``)."""
        self.thrust_clipped = 0
        """Updates whose force exceeded what the plant's profile can produce."""
        self.extpos_count = 0
        self._offset = (0.0, 0.0, 0.0)
        self._last_s: float | None = None
        self._yaw_deg: float | None = None
        self._roll_deg = 0.0
        self._pitch_deg = 0.0
        self._state: PlantState | None = None
        self._accel_flu = (0.0, 0.0, 0.0)
        self._last_velocity: tuple[float, float, float] | None = None

    # -- inputs -------------------------------------------------------------------------

    def on_external_position(
        self, position_flu: tuple[float, float, float], state: PlantState
    ) -> None:
        """An external position (z-up world, m) received now."""
        true = frames.flu_from_ned(state.position_ned)
        self._offset = tuple(a - b for a, b in zip(position_flu, true, strict=True))
        self.extpos_count += 1

    def estimate(self, state: PlantState) -> Estimate:
        """The on-board estimate of ``state`` (see the module docstring)."""
        true = frames.flu_from_ned(state.position_ned)
        position = tuple(a + b for a, b in zip(true, self._offset, strict=True))
        yaw = frames.legacy_euler_deg(state.q_ned_frd)[2]
        return Estimate(position, frames.flu_from_ned(state.velocity_ned), yaw)

    # -- the loop -----------------------------------------------------------------------

    def update(self, now_s: float, state: PlantState) -> AttitudeTarget:
        """One stabilizer pass at ``now_s``; returns what the plant's motors get."""
        dt = 0.0 if self._last_s is None else max(0.0, now_s - self._last_s)
        self._last_s = now_s
        if dt > 0.0 and self._last_velocity is not None:
            v = frames.flu_from_ned(state.velocity_ned)
            self._accel_flu = tuple(
                (a - b) / dt for a, b in zip(v, self._last_velocity, strict=True)
            )
        if dt > 0.0 or self._last_velocity is None:
            self._last_velocity = frames.flu_from_ned(state.velocity_ned)
        self._state = state
        self.commander.tick(now_s)
        self.supervisor.update(
            now_s,
            Conditions(
                motors_above_idle=self.model.motor_force_n(self.thrust_command) > 0.0,
                setpoint_age_s=self.commander.age_s(now_s),
                body_z_up=body_up(state.q_ned_frd),
                stop_param=self.params.value("stabilizer.stop") != 0,
                tumble_check=self.params.value("supervisor.tmblChckEn") != 0,
            ),
        )
        setpoint = self.supervisor.override(self.commander.setpoint)
        return self._control(setpoint, state, dt)

    def _control(self, sp: Setpoint, state: PlantState, dt: float) -> AttitudeTarget:
        est = self.estimate(state)
        if sp.attitude_only:
            roll, pitch, thrust = sp.roll, sp.pitch, sp.thrust
        else:
            cmd = control(sp, est, self.model, self.profile.g)
            roll, pitch, thrust = cmd.roll_deg, cmd.pitch_deg, cmd.thrust
        running = thrust > 0.0 and self.supervisor.can_fly
        if not running or self._yaw_deg is None:
            self._yaw_deg = est.yaw_deg
        if sp.mode_yaw == Mode.ABS:
            self._yaw_deg = sp.yaw
        elif sp.mode_yaw == Mode.VELOCITY:
            self._yaw_deg += sp.yaw_rate * dt
        self._roll_deg = (
            self._roll_deg + sp.roll_rate * dt if sp.mode_roll == Mode.VELOCITY else roll
        )
        self._pitch_deg = (
            self._pitch_deg + sp.pitch_rate * dt if sp.mode_pitch == Mode.VELOCITY else pitch
        )
        if not running:
            self._roll_deg = self._pitch_deg = 0.0
            thrust = 0.0
        self.thrust_command = thrust
        full = self.profile.thrust_max * self.profile.thrust_gain
        thrust_norm = self.model.acceleration(thrust) / full
        if thrust_norm > 1.0:
            self.thrust_clipped += 1
            thrust_norm = 1.0
        self.attitude_target_deg = (self._roll_deg, self._pitch_deg, self._yaw_deg)
        q = frames.q_ned_from_legacy_deg(self._roll_deg, self._pitch_deg, self._yaw_deg)
        return AttitudeTarget(q, thrust_norm)

    # -- what it reports ----------------------------------------------------------------

    def supervisor_info(self, now_s: float) -> int:
        """``supervisor.info`` now."""
        hl = self.high_level
        return self.supervisor.info(
            hl.active, hl.finished(now_s), hl.state == PlannerState.DISABLED
        )

    def log_value(self, name: str) -> float:
        """The current value of log variable ``group.name`` (0 before the first update)."""
        s = self._state
        now_s = self._last_s or 0.0
        if name.startswith("stateEstimate.") or name.startswith("stabilizer."):
            if s is None:
                return 0.0
            est = self.estimate(s)
            key = name.split(".", 1)[1]
            euler = dict(
                zip(("roll", "pitch", "yaw"), frames.legacy_euler_deg(s.q_ned_frd), strict=True)
            )
            if key in euler:
                return euler[key]
            if key == "thrust":
                return self.thrust_command
            q = frames.quaternion_flu(s.q_ned_frd)
            table = {
                "x": est.position[0],
                "y": est.position[1],
                "z": est.position[2],
                "vx": est.velocity[0],
                "vy": est.velocity[1],
                "vz": est.velocity[2],
                "ax": self._accel_flu[0] / self.profile.g,
                "ay": self._accel_flu[1] / self.profile.g,
                "az": self._accel_flu[2] / self.profile.g,
                "qw": q[0],
                "qx": q[1],
                "qy": q[2],
                "qz": q[3],
            }
            return table[key]
        v = self.battery.voltage_v
        sup = self.supervisor
        table = {
            "pm.vbat": v,
            "pm.vbatMV": v * 1000.0,
            "pm.state": 4 if v < CRITICAL_VOLTAGE_V else 3 if v < LOW_VOLTAGE_V else 0,
            "pm.batteryLevel": self.battery.fraction * 100.0,
            "supervisor.info": self.supervisor_info(now_s),
            "sys.canfly": sup.can_fly,
            "sys.isFlying": sup.is_flying,
            "sys.isTumbled": sup.tumbled,
            "kalman.varPX": KALMAN_VARIANCE,
            "kalman.varPY": KALMAN_VARIANCE,
            "kalman.varPZ": KALMAN_VARIANCE,
            "ctrltarget.roll": self.attitude_target_deg[0],
            "ctrltarget.pitch": self.attitude_target_deg[1],
            "ctrltarget.yaw": self.attitude_target_deg[2],
        }
        return float(table[name])


def body_up(q_ned_frd: quat.Quaternion) -> float:
    """The up-component of the body's z axis (1 level, -1 upside down)."""
    _, x, y, _ = q_ned_frd
    return 1.0 - 2.0 * (x * x + y * y)
