"""A ``.tlog`` of MAVLink traffic in pymavlink's standard format.

Each record is an 8-byte big-endian timestamp (µs since the Unix epoch, wall clock,
as MAVProxy and QGroundControl write it) followed by one raw MAVLink frame.
``pymavlink.mavutil.mavlink_connection(path)`` reads it back, MAVExplorer plots it.
Only whole, good frames are written, so a reader stays in sync.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append frames to a ``.tlog``, flushed per record; thread-safe.

    Parameters
    ----------
    path
        The file (created, with its parent directories; truncated if it exists).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # closed by close()
        self._lock = threading.Lock()
        self.records = 0

    def write(self, frame: bytes, time_s: float | None = None) -> None:
        """Append one frame stamped ``time_s`` (Unix time, s; now when None)."""
        stamp = int((time.time() if time_s is None else time_s) * 1e6)
        with self._lock:
            if self._file.closed:
                return
            self._file.write(_STAMP.pack(stamp) + bytes(frame))
            self._file.flush()
            self.records += 1

    def close(self) -> None:
        """Flush and close (idempotent)."""
        with self._lock:
            self._file.close()
