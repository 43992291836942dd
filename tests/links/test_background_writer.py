"""The writer thread behind the logs: order, nothing lost when full, flush, close, errors;
and the ``.tlog`` written through it."""

from __future__ import annotations

import io
import os
import struct
import threading
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from links.background_writer import BackgroundWriteError, BackgroundWriter
from links.tlog import TlogWriter
from tests.support.waits import WAIT_S, wait_until

needs_dev_full = pytest.mark.skipif(
    not os.path.exists("/dev/full"), reason="no /dev/full to make a write fail"
)


class GatedFile(io.BytesIO):
    """A file whose writes wait for ``gate``: the writer thread stalls inside a write."""

    def __init__(self) -> None:
        super().__init__()
        self.gate = threading.Event()
        self.entered = threading.Event()

    def write(self, data: bytes) -> int:  # type: ignore[override]
        self.entered.set()
        assert self.gate.wait(WAIT_S), "the test never opened the gate"
        return super().write(data)


def test_items_from_several_threads_arrive_complete_and_each_in_order() -> None:
    out = io.BytesIO()
    writer = BackgroundWriter("test", capacity=3, batch_period_s=0.0)
    n, producers = 400, 4

    def produce(k: int) -> None:
        for i in range(n):
            writer.submit(out, b"%d:%d\n" % (k, i))

    threads = [threading.Thread(target=produce, args=(k,)) for k in range(producers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    writer.close()
    lines = out.getvalue().decode().splitlines()
    assert len(lines) == n * producers and writer.items_written == n * producers
    for k in range(producers):
        mine = [int(line.split(":")[1]) for line in lines if line.startswith(f"{k}:")]
        assert mine == list(range(n)), k


def test_a_full_queue_waits_and_is_counted_and_loses_nothing() -> None:
    gated = GatedFile()
    writer = BackgroundWriter("test", capacity=2, batch_period_s=0.0)
    writer.submit(gated, b"0")
    assert gated.entered.wait(WAIT_S)  # the writer holds item 0 inside its write
    writer.submit(gated, b"1")
    writer.submit(gated, b"2")  # the queue is full now
    late = threading.Thread(target=writer.submit, args=(gated, b"3"))
    late.start()
    wait_until(lambda: writer.full_waits == 1, WAIT_S, "the third submission to wait")
    assert late.is_alive()  # it waits for room, it does not drop
    gated.gate.set()
    late.join(WAIT_S)
    writer.close()
    assert gated.getvalue() == b"0123" and writer.full_waits == 1


def test_flush_waits_until_everything_before_is_with_the_os(tmp_path: Path) -> None:
    path = tmp_path / "f.txt"
    with open(path, "w") as file:
        writer = BackgroundWriter(
            "test", batch_period_s=1.0
        )  # a long pause: flush must not wait it out
        writer.submit(file, "a\n")
        writer.flush()
        assert path.read_text() == "a\n"
        writer.submit(file, "b\n")
        writer.submit(file, "c\n")
        writer.flush()
        assert path.read_text() == "a\nb\nc\n"
        writer.close()


def test_close_writes_out_everything_and_then_refuses(tmp_path: Path) -> None:
    path = tmp_path / "f.bin"
    with open(path, "wb") as file:
        writer = BackgroundWriter("test", batch_period_s=0.05)
        for i in range(1000):
            writer.submit(file, i.to_bytes(2, "big"))
        writer.close()
        writer.close()
    assert path.read_bytes() == b"".join(i.to_bytes(2, "big") for i in range(1000))
    with pytest.raises(ValueError, match="test: the background writer is closed"):
        writer.submit(io.BytesIO(), b"x")


@needs_dev_full
def test_a_failed_write_is_raised_naming_the_file_and_never_hangs_the_caller() -> None:
    with open("/dev/full", "wb", buffering=0) as full:
        writer = BackgroundWriter("full-disk", capacity=2, batch_period_s=0.0)
        writer.submit(full, b"x")
        with pytest.raises(BackgroundWriteError, match="full-disk: writing /dev/full failed"):
            writer.flush()
        with pytest.raises(BackgroundWriteError, match="/dev/full"):
            writer.submit(full, b"y")
        with pytest.raises(BackgroundWriteError, match="/dev/full"):
            writer.close()


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="capacity = 0"):
        BackgroundWriter("test", capacity=0)
    with pytest.raises(ValueError, match="batch_period_s = nan"):
        BackgroundWriter("test", batch_period_s=float("nan"))


def _frames(n: int, system: int) -> list[bytes]:
    encoder = mavlink.MAVLink(None, srcSystem=system, srcComponent=1)
    return [
        encoder.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, i, 0).pack(
            encoder
        )
        for i in range(n)
    ]


def test_tlog_is_the_stamped_frames_in_order_and_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "flight.tlog"
    frames = _frames(300, system=7)
    stamps = [1.7e9 + 0.001 * i for i in range(300)]
    tlog = TlogWriter(path)
    for frame, t in zip(frames, stamps, strict=True):
        tlog.write(frame, t)
    tlog.flush()
    expected = b"".join(
        struct.pack(">Q", int(t * 1e6)) + f for f, t in zip(frames, stamps, strict=True)
    )
    assert path.read_bytes() == expected  # flushed: all there before the close
    tlog.close()
    tlog.write(frames[0], stamps[0])  # after close: not written
    assert path.read_bytes() == expected and tlog.records == 300
    log = mavutil.mavlink_connection(str(path))
    seen = []
    while (msg := log.recv_match(type="HEARTBEAT")) is not None:
        seen.append(msg.custom_mode)
    assert seen == list(range(300))


def test_tlog_frames_written_at_once_are_the_same_file_as_written_each(tmp_path: Path) -> None:
    frames = _frames(30, system=3)
    each, together = TlogWriter(tmp_path / "each.tlog"), TlogWriter(tmp_path / "together.tlog")
    for frame in frames:
        each.write(frame, 1.7e9)
    together.write_many(frames[:10], 1.7e9)
    together.write_many([], 1.7e9)  # an empty datagram's: nothing
    together.write_many(frames[10:], 1.7e9)
    each.close()
    together.close()
    together.write_many(frames, 1.7e9)  # after close: not written
    assert (tmp_path / "together.tlog").read_bytes() == (tmp_path / "each.tlog").read_bytes()
    assert together.records == each.records == 30


def test_tlog_from_two_threads_keeps_each_threads_order(tmp_path: Path) -> None:
    path = tmp_path / "flight.tlog"
    tlog = TlogWriter(path)
    sources = {1: _frames(200, system=1), 2: _frames(200, system=2)}
    threads = [
        threading.Thread(target=lambda fs=fs: [tlog.write(f, 1.7e9) for f in fs])
        for fs in sources.values()
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    tlog.close()
    log = mavutil.mavlink_connection(str(path))
    seen: dict[int, list[int]] = {1: [], 2: []}
    while (msg := log.recv_match(type="HEARTBEAT")) is not None:
        seen[msg.get_srcSystem()].append(msg.custom_mode)
    assert seen == {1: list(range(200)), 2: list(range(200))}
    assert tlog.records == 400


@needs_dev_full
def test_tlog_close_raises_a_failed_write(tmp_path: Path) -> None:
    link = tmp_path / "flight.tlog"
    link.symlink_to("/dev/full")
    tlog = TlogWriter(link)
    tlog.write(_frames(1, system=1)[0], 1.7e9)
    with pytest.raises(BackgroundWriteError, match="flight.tlog: writing .*flight.tlog failed"):
        tlog.close()
