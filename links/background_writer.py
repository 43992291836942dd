"""File writes off the caller's thread: a writer thread fed by a bounded queue.

Why: a ``write`` or ``flush`` of a log file on the 200 Hz loop's thread was seen taking
milliseconds on a loaded machine (the kernel's page cache, another process's I/O), and
the loop waited for it. The flight recorder's files and the link's ``.tlog`` hand their
bytes to a :class:`BackgroundWriter` instead: the caller formats (so a bad value is still
named on its own thread) and queues; the writer thread writes.

Guarantees:

* **Order**: each file receives its data in the order it was submitted (FIFO queue, one
  writer thread), so a file is byte-identical to what writing on the caller's thread
  would give.
* **Nothing lost**: when the queue is full, :meth:`BackgroundWriter.submit` waits for
  room (never drops) and counts the wait in :attr:`BackgroundWriter.full_waits`, which
  its owner reports.
* **Flushed**: the writer thread writes what it has and flushes the files it wrote at
  least every :data:`BATCH_PERIOD_S`; :meth:`BackgroundWriter.flush` waits until all
  submitted before it is with the operating system, and :meth:`BackgroundWriter.close`
  drains everything, flushes and ends the thread.
* **Errors are raised, not lost**: a write that fails on the writer thread (a full
  disk) is raised, naming the file, from the next ``submit``, ``flush`` or ``close``;
  that file gets nothing more (its data could not land in order), the others go on.

Batching: the writer takes everything queued at once and writes each file's part in one
``write`` (then sleeps :data:`BATCH_PERIOD_S`), so it wakes, and takes the GIL from the
loop, tens of times a second rather than once per frame.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import IO, Any

DEFAULT_CAPACITY = 4096
"""Items the queue holds before :meth:`BackgroundWriter.submit` waits (at 500 frames/s
of a ``.tlog``, eight seconds of a stalled disk)."""

BATCH_PERIOD_S = 0.01
"""The writer thread's pause after each batch (s): the longest a submitted item waits
before it is written, besides the write itself."""


class BackgroundWriteError(OSError):
    """A write on the writer thread failed; the message names the writer and the file."""


class _Marker:
    """A flush request (``done`` set once everything before it is flushed) or the stop."""

    def __init__(self, stop: bool = False) -> None:
        self.stop = stop
        self.done = threading.Event()


class BackgroundWriter:
    """Writes ``(file, data)`` items on its own thread, in order (module docstring).

    The files stay the caller's: opened before they are submitted to, closed after
    :meth:`close`.

    Parameters
    ----------
    name
        What it writes, for the thread's name and the errors (``"flight.tlog"``).
    capacity
        Items queued before :meth:`submit` waits (>= 1).
    batch_period_s
        The writer's pause after each batch (s, >= 0).
    """

    def __init__(
        self,
        name: str,
        capacity: int = DEFAULT_CAPACITY,
        batch_period_s: float = BATCH_PERIOD_S,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"capacity = {capacity!r} items: must be at least 1")
        if not batch_period_s >= 0.0:
            raise ValueError(f"batch_period_s = {batch_period_s!r} s: must be >= 0")
        self.name = name
        self.capacity = capacity
        self.batch_period_s = batch_period_s
        self.full_waits = 0
        """Submissions that found the queue full and waited for room (none was dropped)."""
        self.items_written = 0
        """Items the writer thread has written."""
        self._queue: queue.Queue[tuple[IO[Any], Any] | _Marker] = queue.Queue(capacity)
        self._count_lock = threading.Lock()
        self._error: BackgroundWriteError | None = None
        self._failed: dict[IO[Any], BackgroundWriteError] = {}  # the other files go on
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"writer-{name}", daemon=True)
        self._thread.start()

    def submit(self, file: IO[Any], data: Any) -> None:
        """Queue ``data`` (``str`` or ``bytes``, as ``file`` takes) for ``file``; waits
        for room when the queue is full (counted in :attr:`full_waits`).

        Raises
        ------
        BackgroundWriteError
            An earlier write failed (it names the file).
        ValueError
            After :meth:`close`.
        """
        self._check()
        item = (file, data)
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            with self._count_lock:
                self.full_waits += 1
            self._queue.put(item)

    def flush(self) -> None:
        """Wait until everything submitted before is written and flushed.

        Raises
        ------
        BackgroundWriteError
            A write failed (it names the file).
        ValueError
            After :meth:`close`.
        """
        self._check()
        marker = _Marker()
        self._queue.put(marker)
        while not marker.done.wait(0.5):
            if not self._thread.is_alive():
                raise BackgroundWriteError(f"{self.name}: the writer thread has ended")
        self._raise_error()

    def close(self) -> None:
        """Write and flush everything submitted, end the thread (idempotent).

        Raises
        ------
        BackgroundWriteError
            A write failed (it names the file); the thread has ended all the same.
        """
        if not self._closed:
            self._closed = True
            self._queue.put(_Marker(stop=True))
            self._thread.join()
        self._raise_error()

    def _check(self) -> None:
        self._raise_error()
        if self._closed:
            raise ValueError(f"{self.name}: the background writer is closed")

    def _raise_error(self) -> None:
        if self._error is not None:
            raise self._error

    # -- the writer thread ------------------------------------------------------------

    def _run(self) -> None:
        while True:
            batch = [self._queue.get()]
            while True:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            if self._write(batch):
                return
            time.sleep(self.batch_period_s)

    def _write(self, batch: list[tuple[IO[Any], Any] | _Marker]) -> bool:
        """Write a batch in order, each file's run of data in one ``write``; flush at
        every marker and at the end. True when the batch ends the thread."""
        parts: dict[IO[Any], list[Any]] = {}
        for item in batch:
            if isinstance(item, _Marker):
                self._write_out(parts)
                parts = {}
                item.done.set()
                if item.stop:
                    return True
                continue
            file, data = item
            parts.setdefault(file, []).append(data)
        self._write_out(parts)
        return False

    def _write_out(self, parts: dict[IO[Any], list[Any]]) -> None:
        for file, chunks in parts.items():
            if file in self._failed:
                continue  # its data after a failed write cannot land in order
            try:
                file.write(chunks[0][:0].join(chunks))
                file.flush()
            except Exception as exc:  # noqa: BLE001 - any failure must reach the caller
                where = getattr(file, "name", repr(file))
                error = BackgroundWriteError(f"{self.name}: writing {where} failed: {exc}")
                self._failed[file] = error
                if self._error is None:  # the caller is told the first
                    self._error = error
            else:
                self.items_written += len(chunks)


__all__ = ["BATCH_PERIOD_S", "DEFAULT_CAPACITY", "BackgroundWriteError", "BackgroundWriter"]
