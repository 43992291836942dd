"""Any system libmotioncapture speaks (Vicon, OptiTrack, Qualisys, VRPN, NOKOV, ...).

An optional extra: the ``motioncapture`` package (``pip install motioncapture``).
Importing this module works without it; constructing :class:`MotionCaptureSource`
raises :class:`links.mocap.pose.MocapError` saying how to install it.

The binding's ``connect`` and ``waitForNextFrame`` block (some backends forever,
when no server answers), so both run on the source's own thread and
:meth:`MotionCaptureSource.connect` waits for it at most ``timeout_s``. A connect that
never returns leaves that daemon thread behind; it holds no lock of ours.

The binding gives neither a timestamp nor a frame number: ``t_s`` is the station
clock at receipt and ``frame`` counts the frames received. Positions are metres and
rotations quaternions already; the mocap's world frame is ours by definition
(checked by :func:`links.frames.mocap_pose_to_world`). A body missing from a frame,
or with non-finite values, is published with ``valid=False``.
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Mapping

import numpy as np

from links import frames
from links.clock import Clock, MonotonicClock
from links.mocap.buffer import BufferedSource, PoseBuffer
from links.mocap.pose import MocapError, Pose

_NAN3 = np.full(3, np.nan)
_NAN4 = np.full(4, np.nan)


def load_motioncapture():
    """The ``motioncapture`` module; raises :class:`MocapError` when it is not installed."""
    try:
        return importlib.import_module("motioncapture")
    except ImportError:
        raise MocapError(
            "the libmotioncapture adapter needs the optional 'motioncapture' "
            "package: pip install motioncapture"
        ) from None


class MotionCaptureSource(BufferedSource):
    """A :class:`links.mocap.pose.PoseSource` over libmotioncapture.

    Parameters
    ----------
    system_type
        libmotioncapture's name: ``"vicon"``, ``"optitrack"``, ``"qualisys"``,
        ``"vrpn"``, ``"mock"``...
    body
        The rigid body's name.
    options
        The backend's settings, e.g. ``{"hostname": "192.168.1.10"}``.
    clock
        Stamps each pose (``t_s``) and ``last_receive_s``.
    """

    def __init__(
        self,
        system_type: str,
        body: str,
        options: Mapping[str, str] | None = None,
        *,
        clock: Clock | None = None,
    ) -> None:
        self._module = load_motioncapture()
        self.system_type, self.body = system_type, body
        self.options = {str(k): str(v) for k, v in (options or {}).items()}
        self._clock = clock or MonotonicClock()
        self._buffer = PoseBuffer(self._clock)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._connected = threading.Event()
        self.last_error: str | None = None

    def connect(self, timeout_s: float) -> bool:
        """Connect on the source's thread and start reading; False after ``timeout_s``
        or when the backend fails (``last_error`` says why)."""
        self.close()
        self._buffer.reopen()
        self._stop.clear()
        self._connected.clear()
        self.last_error = None
        self._thread = threading.Thread(
            target=self._run, name=f"mocap-{self.system_type}", daemon=True
        )
        self._thread.start()
        if not self._connected.wait(max(0.0, timeout_s)) or self.last_error is not None:
            if self.last_error is None:
                self.last_error = (
                    f"{self.system_type} {self.options!r}: no connection within {timeout_s} s"
                )
            self._stop.set()
            return False
        return True

    def close(self) -> None:
        """Stop reading (the thread ends after its current frame; idempotent)."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=1.0)
        self._buffer.close()

    def _run(self) -> None:
        try:
            mocap = self._module.connect(self.system_type, self.options)
        except Exception as exc:  # the binding raises bare RuntimeErrors
            self.last_error = f"{self.system_type} {self.options!r}: {exc}"
            self._connected.set()
            return
        self._connected.set()
        frame = 0
        while not self._stop.is_set():
            try:
                mocap.waitForNextFrame()
                bodies = mocap.rigidBodies
            except Exception as exc:
                self.last_error = f"{self.system_type}: {exc}"
                self._buffer.close()
                return
            frame += 1
            self._buffer.publish(self._pose(frame, bodies.get(self.body)))

    def _pose(self, frame: int, body) -> Pose:
        t_s = self._clock.now()
        if body is None:
            return Pose(t_s, frame, _NAN3, _NAN4, False)
        r = body.rotation
        try:
            position, q = frames.mocap_pose_to_world(
                np.asarray(body.position, dtype=float), [r.w, r.x, r.y, r.z]
            )
        except frames.FrameError:
            return Pose(t_s, frame, _NAN3, _NAN4, False)
        return Pose(t_s, frame, position, q, True)
