"""Mocap adapters behind one :class:`links.mocap.pose.PoseSource` interface.

:mod:`links.mocap.qualisys` (the official ``qtm-rt`` SDK; also how the station reads
the SITL's emulated stream), :mod:`links.mocap.libmotioncapture` (the optional
``motioncapture`` binding: Vicon, OptiTrack, VRPN, Qualisys...), :mod:`links.mocap.replay`
(a recorded flight log).
"""

from links.mocap.pose import MocapError, Pose, PoseSource, PoseSourceCounts

__all__ = ["MocapError", "Pose", "PoseSource", "PoseSourceCounts"]
