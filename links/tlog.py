"""A ``.tlog`` of MAVLink traffic in pymavlink's standard format.

Each record is an 8-byte big-endian timestamp (µs since the Unix epoch, wall clock,
as MAVProxy and QGroundControl write it) followed by one raw MAVLink frame.
``pymavlink.mavutil.mavlink_connection(path)`` reads it back, MAVExplorer plots it.
Only whole, good frames are written, so a reader stays in sync.

The records are written by a :class:`~links.background_writer.BackgroundWriter`, not on
the thread that sends or receives the frame: the link sends setpoints from the control
loop's thread, which must not wait for the disk. The stamp is taken when the frame is
handed over, so the file is the same as if it had been written there.
"""

from __future__ import annotations

import contextlib
import struct
import threading
import time
from pathlib import Path

from links.background_writer import BackgroundWriteError, BackgroundWriter

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append frames to a ``.tlog`` on a writer thread, in order; thread-safe.

    Parameters
    ----------
    path
        The file (created, with its parent directories; truncated if it exists).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # closed by close()
        self._writer = BackgroundWriter(self.path.name)
        self._lock = threading.Lock()
        self._closed = False
        self.records = 0

    @property
    def queue_full_waits(self) -> int:
        """Frames that waited for room in the writer's queue (none is dropped)."""
        return self._writer.full_waits

    def write(self, frame: bytes, time_s: float | None = None) -> None:
        """Append one frame stamped ``time_s`` (Unix time, s; now when None); a frame
        after :meth:`close` is not written.

        Raises
        ------
        links.background_writer.BackgroundWriteError
            An earlier write of the file failed (it names the file).
        """
        stamp = int((time.time() if time_s is None else time_s) * 1e6)
        record = _STAMP.pack(stamp) + bytes(frame)
        with self._lock:  # the order of the records is the order of their stamps' counts
            if self._closed:
                return
            self._writer.submit(self._file, record)
            self.records += 1

    def write_many(self, frames: list[bytes], time_s: float | None = None) -> None:
        """Append ``frames`` in order, each stamped ``time_s`` (now when None), handed to
        the writer at once: the frames of one datagram, which arrived together. The
        file is what :meth:`write` of each would give (but for the stamps' microseconds).

        Raises
        ------
        links.background_writer.BackgroundWriteError
            An earlier write of the file failed (it names the file).
        """
        if not frames:
            return
        stamp = _STAMP.pack(int((time.time() if time_s is None else time_s) * 1e6))
        records = b"".join(stamp + bytes(frame) for frame in frames)
        with self._lock:
            if self._closed:
                return
            self._writer.submit(self._file, records)
            self.records += len(frames)

    def flush(self) -> None:
        """Wait until every frame written so far is with the operating system."""
        with self._lock:
            if not self._closed:
                self._writer.flush()

    def close(self) -> None:
        """Write out every frame, flush and close (idempotent).

        Raises
        ------
        links.background_writer.BackgroundWriteError
            A write of the file failed (it names the file); the file is closed anyway.
        """
        with self._lock:
            self._closed = True
            try:
                self._writer.close()
            except BackgroundWriteError:
                with contextlib.suppress(OSError):  # its buffer holds what failed: closed anyway
                    self._file.close()
                raise
            self._file.close()
