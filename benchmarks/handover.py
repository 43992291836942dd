"""The GIL hand-over of a pose from a receiver thread to the control loop, in isolation.

The station's loop waits in :meth:`links.mocap.buffer.PoseBuffer.wait_next` while the
mocap adapter's thread publishes; the pose is the loop's once the loop's thread holds
the GIL again. This measures that hand-over (``Pose.received_s`` to the moment
``wait_next`` returns) with no sockets and no SITL, in one process, so the effect of
the interpreter alone shows:

* a receiver thread publishes a pose every ``--period`` s after ~0.1 ms of Python work
  (qtm-rt's parse and the pose's conversion);
* a link thread wakes every 2 ms for ~0.2 ms of Python work (the MAVLink receive
  thread parsing telemetry);
* with ``busy``, one more thread runs Python without blocking (what a UI or any
  CPU-bound work in the station's interpreter would be: the control socket serialising
  snapshots for a client comes closest);
* the loop takes each pose, then does ~0.5 ms of Python work (its tick).

Each case is flown at CPython's default switch interval (5 ms) and at
``--switch-interval``, the cases interleaved and repeated (``--repeat``), so a load
that comes and goes falls on all of them. Prints hand-over p50, p99 and max (ms) and
the ratios to the default interval of the same case; writes
``benchmarks/results/handover.json``. About ``4 x repeat x --seconds`` s (24 s by
default)::

    python benchmarks/handover.py [--seconds 3] [--repeat 2] [--switch-interval 0.0005]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from links.clock import MonotonicClock
from links.mocap.buffer import PoseBuffer
from links.mocap.pose import Pose

OUT = Path(__file__).parent / "results" / "handover.json"
DEFAULT_SWITCH_INTERVAL_S = 0.005
"""CPython's default ``sys.getswitchinterval()``."""


def python_work(seconds: float) -> None:
    """Hold the GIL in Python bytecode for about ``seconds``."""
    end = time.perf_counter() + seconds
    x = 0
    while time.perf_counter() < end:
        x += 1


def fly(seconds: float, period_s: float, busy: bool, switch_interval_s: float) -> np.ndarray:
    """Hand-over times (s) of one case."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(switch_interval_s)
    buffer = PoseBuffer(MonotonicClock())
    stop = threading.Event()
    zeros, unit = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])

    def receiver() -> None:
        frame, next_s = 0, time.perf_counter()
        while not stop.is_set():
            next_s += period_s
            time.sleep(max(0.0, next_s - time.perf_counter()))
            python_work(1e-4)
            frame += 1
            buffer.publish(Pose(next_s, frame, zeros, unit, True))

    def link() -> None:
        while not stop.is_set():
            time.sleep(0.002)
            python_work(2e-4)

    def spinner() -> None:
        while not stop.is_set():
            python_work(0.01)

    threads = [threading.Thread(target=receiver), threading.Thread(target=link)]
    if busy:
        threads.append(threading.Thread(target=spinner))
    handovers: list[float] = []
    try:
        for t in threads:
            t.start()
        last, end = 0, time.perf_counter() + seconds
        while time.perf_counter() < end:
            pose = buffer.wait_next(last, 0.05)
            if pose is None:
                continue
            handovers.append(time.perf_counter() - pose.received_s)
            last = pose.frame
            python_work(5e-4)
    finally:
        stop.set()
        for t in threads:
            t.join()
        sys.setswitchinterval(previous)
    return np.asarray(handovers)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("\n", " "))
    parser.add_argument("--seconds", type=float, default=3.0, help="s per case (default 3)")
    parser.add_argument("--period", type=float, default=0.005, help="s between poses (200 Hz)")
    parser.add_argument(
        "--switch-interval",
        type=float,
        default=0.0005,
        help="s, the interval tried against the default 5 ms (default 0.0005)",
    )
    parser.add_argument("--repeat", type=int, default=2, help="rounds of the cases (default 2)")
    parser.add_argument("--out", type=Path, default=OUT, help="the JSON result")
    args = parser.parse_args()
    if not 0.0 < args.switch_interval <= 1.0:
        parser.error(f"--switch-interval {args.switch_interval!r} s is not in (0, 1]")
    if args.seconds <= 0.0 or args.period <= 0.0 or args.repeat < 1:
        parser.error("--seconds and --period must be positive and --repeat at least 1")
    samples: dict[tuple[bool, float], list[np.ndarray]] = {}
    intervals = (DEFAULT_SWITCH_INTERVAL_S, args.switch_interval)
    for _ in range(args.repeat):
        for busy in (False, True):
            for interval in intervals:
                h = fly(args.seconds, args.period, busy, interval)
                samples.setdefault((busy, interval), []).append(h)
    rows: list[dict[str, Any]] = []
    for (busy, interval), runs in samples.items():
        h = np.concatenate(runs) * 1e3
        rows.append(
            {
                "busy_thread": busy,
                "switch_interval_s": interval,
                "poses": int(h.size),
                "p50_ms": float(np.percentile(h, 50)),
                "p99_ms": float(np.percentile(h, 99)),
                "max_ms": float(h.max()),
            }
        )
    print(f"{'busy':>5} {'interval ms':>11} {'poses':>6} {'p50':>6} {'p99':>6} {'max':>6}")
    for r in rows:
        print(
            f"{r['busy_thread']!s:>5} {r['switch_interval_s'] * 1e3:>11.2f} {r['poses']:>6d} "
            f"{r['p50_ms']:>6.3f} {r['p99_ms']:>6.3f} {r['max_ms']:>6.2f}"
        )
    print(f"\nat {args.switch_interval * 1e3:g} ms over 5 ms, same case: p99 ratio")
    by_case = {(r["busy_thread"], r["switch_interval_s"]): r for r in rows}
    ratios = {}
    for busy in (False, True):
        ratio = by_case[(busy, intervals[1])]["p99_ms"] / by_case[(busy, intervals[0])]["p99_ms"]
        ratios["busy" if busy else "quiet"] = ratio
        print(f"  {'busy thread' if busy else 'no busy thread':>14}: {ratio:.3f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "benchmark": "handover",
                "seconds": args.seconds,
                "repeat": args.repeat,
                "load_average": os.getloadavg(),
                "python": platform.python_version(),
                "results": rows,
                "p99_ratios": ratios,
            },
            indent=2,
        )
        + "\n"
    )
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
