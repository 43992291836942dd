"""Qualisys QTM through the official ``qtm-rt`` SDK (asyncio, run on its own loop thread).

The body is chosen by name from ``get_parameters(["6d"])``; each 6D frame gives its
position in mm (converted to m here) and its rotation as a column-major 3x3 matrix
``R_world_body`` (converted to a quaternion). QTM's world is z-up and is ours by
definition (docs/architecture.md; :func:`links.frames.mocap_pose_to_world` is the
identity, whose checks :func:`pose_from_qtm` makes on floats). A body QTM does not track
comes as NaN: the pose is published with ``valid=False``; so is a matrix that is not a
rotation.

Every inbound packet passes :mod:`links.mocap.qtm_guard` before qtm-rt parses it: a
packet qtm-rt would raise or loop on (truncated, inconsistent component count or
sizes, unknown type), and a data packet without a 6D component, is counted in
:attr:`QualisysSource.packets_rejected` (the last reason in
:attr:`QualisysSource.last_rejection`) and dropped, and the stream goes on.

Thread model: :meth:`QualisysSource.connect` starts a thread running an asyncio loop;
the SDK's packet callback runs there and publishes into a :class:`PoseBuffer`, which
the control loop reads from its own thread (``latest`` / ``wait_next``).

Lockstep: the SITL publishes frame ``i`` and waits for its setpoint; stream
``"allframes"`` (the default) and answer each frame ``wait_next`` returns.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import math
import struct
import threading
import xml.etree.ElementTree as ET

import numpy as np

from links.clock import Clock, MonotonicClock
from links.mocap.buffer import BufferedSource, PoseBuffer
from links.mocap.pose import MocapBodyError, MocapError, Pose
from links.mocap.rotation import quaternion_from_columns, rotation_fault

try:
    import qtm_rt

    from links.mocap import qtm_guard
except ImportError:  # pragma: no cover -- qtm-rt is a core dependency
    qtm_rt = qtm_guard = None

_NAN3 = np.full(3, np.nan)
_NAN4 = np.full(4, np.nan)
ROTATION_TOLERANCE = 1e-3
"""Largest ``|R^T R - I|`` entry and ``|det R - 1|`` of a matrix taken for a rotation
(QTM sends float32, good to about 1e-7)."""


def body_names(parameters_xml: str | bytes) -> list[str]:
    """The 6DOF body names, in QTM's order, from ``get_parameters(["6d"])``'s XML."""
    root = ET.fromstring(parameters_xml)
    return [(body.findtext("Name") or "").strip() for body in root.iter("Body")]


def pose_from_qtm(t_s: float, frame: int, position_mm, matrix_col_major) -> Pose:
    """A :class:`Pose` from QTM's 6D body: mm and a column-major matrix; NaN is invalid.

    The mocap's world is ours (:func:`links.frames.mocap_pose_to_world`, the identity);
    its checks (finite, a unit quaternion) are made here on plain floats, because this
    runs for every frame and numpy's per-call overhead on a 3-vector is many times the
    arithmetic."""
    r = tuple(map(float, matrix_col_major))
    position = tuple(float(x) * 1e-3 for x in position_mm)
    if (
        len(position) != 3
        or not all(map(math.isfinite, position))
        or rotation_fault(r, ROTATION_TOLERANCE) is not None
    ):
        return Pose(t_s, frame, _NAN3, _NAN4, False)
    return Pose(t_s, frame, np.array(position), np.array(quaternion_from_columns(r)), True)


class QualisysSource(BufferedSource):
    """A :class:`links.mocap.pose.PoseSource` reading one body from QTM (or the SITL).

    Parameters
    ----------
    host, port
        QTM's address (the SITL prints its port in its READY line).
    body
        The 6DOF body's name in QTM.
    clock
        Where ``PoseSourceCounts.last_receive_s`` is read (the station's clock).
    frames_spec
        ``"allframes"`` (lockstep and full rate) or ``"frequency:N"``.
    version
        The QTM RT protocol version to ask for.
    """

    def __init__(
        self,
        host: str,
        port: int = 22223,
        body: str = "cf1",
        *,
        clock: Clock | None = None,
        frames_spec: str = "allframes",
        version: str = "1.25",
    ) -> None:
        if qtm_rt is None:
            raise MocapError("the Qualisys adapter needs qtm-rt (pip install qtm-rt)")
        self.host, self.port, self.body = host, int(port), body
        self.frames_spec, self.version = frames_spec, version
        self._buffer = PoseBuffer(clock or MonotonicClock())
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._connection = None
        self._index: int | None = None
        self._read: list[Pose] = []  # the poses of one read of the stream, on the loop thread
        self.last_error: str | None = None
        self.packets_rejected = 0
        """Packets dropped: refused by the guard, raised in qtm-rt or without a 6D component."""
        self.last_rejection: str | None = None
        """Why the last of them was dropped."""

    # -- PoseSource --------------------------------------------------------------------

    def connect(self, timeout_s: float) -> bool:
        """Connect, find the body, start streaming; False (``last_error`` says why) on
        failure or after ``timeout_s``. Raises :class:`~links.mocap.pose.MocapBodyError`
        when QTM has no body of that name (it lists the names it has)."""
        self.close()
        self._buffer.reopen()
        loop = asyncio.new_event_loop()
        self._loop = loop
        self._thread = threading.Thread(target=loop.run_forever, name="qtm-rt", daemon=True)
        self._thread.start()
        future = asyncio.run_coroutine_threadsafe(self._start(timeout_s), loop)
        try:
            future.result(timeout=timeout_s + 1.0)
        except (TimeoutError, concurrent.futures.TimeoutError):
            future.cancel()
            self.last_error = f"QTM at {self.host}:{self.port}: no stream within {timeout_s} s"
            self.close()
            return False
        except MocapError:
            self.close()
            raise
        except (OSError, ConnectionError, RuntimeError) as exc:
            self.last_error = f"QTM at {self.host}:{self.port}: {exc}"
            self.close()
            return False
        return True

    def close(self) -> None:
        """Stop the stream, disconnect and stop the loop thread (idempotent)."""
        loop, thread = self._loop, self._thread
        self._loop = self._thread = None
        if loop is not None:
            if self._connection is not None:
                stop = asyncio.run_coroutine_threadsafe(self._stop(), loop)
                try:
                    stop.result(timeout=2.0)
                except (concurrent.futures.TimeoutError, OSError, RuntimeError):
                    pass
            loop.call_soon_threadsafe(loop.stop)
        if thread is not None:
            thread.join(timeout=2.0)
        if loop is not None and not loop.is_running():
            loop.close()
        self._connection = None
        self._buffer.close()

    def make_protocol(self, loop: asyncio.AbstractEventLoop) -> qtm_guard.GuardedProtocol:
        """The guarded qtm-rt protocol a connection of this source reads through: its
        rejections count in :attr:`packets_rejected`; the packets it passes go to the
        SDK's parser, then (once streaming) to this source. One per connection."""
        return qtm_guard.GuardedProtocol(
            loop=loop,
            on_disconnect=self._on_disconnect,
            on_reject=self._reject,
            on_data_end=self._hand_over,
        )

    # -- on the loop thread ------------------------------------------------------------

    async def _start(self, timeout_s: float) -> None:
        loop = asyncio.get_running_loop()
        async with asyncio.timeout(timeout_s):
            connection = await qtm_guard.open_connection(
                self.host,
                self.port,
                lambda: self.make_protocol(loop),
                version=self.version,
                timeout=max(0.1, timeout_s),
            )
            self._connection = connection
            names = body_names(await connection.get_parameters(parameters=["6d"]))
            if self.body not in names:
                raise MocapBodyError(
                    f"QTM has no 6DOF body {self.body!r}; it has {names!r}", self.body, names
                )
            self._index = names.index(self.body)
            await connection.stream_frames(
                frames=self.frames_spec, components=["6d"], on_packet=self._on_packet
            )

    async def _stop(self) -> None:
        connection, self._connection = self._connection, None
        if connection is not None and connection.has_transport():
            try:
                await asyncio.wait_for(connection.stream_frames_stop(), 1.0)
            except (TimeoutError, OSError, qtm_rt.QRTCommandException):
                pass
            connection.disconnect()

    def _reject(self, reason: str) -> None:
        self.packets_rejected += 1
        self.last_rejection = reason

    def _on_packet(self, packet) -> None:
        # The guard has checked the framing and the 6D component, if there is one.
        try:
            t_s, frame = packet.timestamp * 1e-6, int(packet.framenumber)
            _, bodies = packet.get_6d()
        except (struct.error, TypeError, ValueError, IndexError, KeyError) as exc:
            self._reject(f"no readable 6D component ({type(exc).__name__}: {exc})")
            return
        if self._index is None or self._index >= len(bodies):
            pose = Pose(t_s, frame, _NAN3, _NAN4, False)
        else:
            position, rotation = bodies[self._index]
            pose = pose_from_qtm(t_s, frame, tuple(position), tuple(rotation.matrix))
        self._read.append(pose)

    def _hand_over(self) -> None:
        """The poses of one read go to the buffer together: one wake-up of the control
        loop per read (a lockstep SITL writes a control period's frames at once)."""
        poses, self._read = self._read, []
        self._buffer.publish_many(poses)

    def _on_disconnect(self, reason) -> None:
        if self._connection is not None:
            self.last_error = f"QTM disconnected: {reason}"
        self._buffer.close()
