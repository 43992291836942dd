"""What a tick knew, as the flight log's columns (:class:`~groundstation.logs.recorder.TickRecord`).

The parts a tick may lack (no segment yet, no estimate, no pose, no controller step)
give no columns: the record's defaults say "unknown" for them.
"""

from __future__ import annotations

from collections.abc import Iterable

from controllers.interface import ControlResult
from groundstation.estimation.estimator import Estimate
from links.mocap.pose import Pose


def measured_columns(
    reference: tuple[Iterable[float], Iterable[float]] | None,
    est: Estimate | None,
    pose: Pose | None,
    pose_age_s: float | None,
    result: ControlResult | None,
) -> dict[str, object]:
    """The columns of the reference (position, velocity), the estimate, the last pose and
    its age, and the controller's step, for the parts that are there."""
    fields: dict[str, object] = {}
    if reference is not None:
        fields |= _named(("ref_x", "ref_y", "ref_z"), reference[0])
        fields |= _named(("ref_vx", "ref_vy", "ref_vz"), reference[1])
    if est is not None:
        fields |= _named(("est_x", "est_y", "est_z"), est.position)
        fields |= _named(("est_vx", "est_vy", "est_vz"), est.velocity)
        fields |= _named(("est_dx", "est_dy", "est_dz"), est.disturbance)
        fields["yaw"] = est.yaw_rad
    if pose is not None:
        fields["pose_t"] = pose.t_s
        fields |= _named(("pose_x", "pose_y", "pose_z"), pose.position_m)
        fields |= _named(("pose_qw", "pose_qx", "pose_qy", "pose_qz"), pose.q_wxyz)
    if pose_age_s is not None:
        fields["pose_age"] = pose_age_s
    if result is not None:
        fields |= _named(("v1", "v2", "v3"), result.v)
        fields |= {
            "solve_time_s": result.solve_time_s,
            "step_time_s": result.step_time_s,
            "status": result.status.value,
            "iterations": result.iterations,
            "fallback": bool(result.fallback),
        }
    return fields


def _named(names: tuple[str, ...], values: Iterable[float]) -> dict[str, float]:
    """``{name: value}`` for the columns of one vector (position, quaternion, ...)."""
    return {name: float(x) for name, x in zip(names, values, strict=True)}
