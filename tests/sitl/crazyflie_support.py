"""The simulated Crazyflie as a child process, and a lockstep flight driven by real cflib.

:class:`CrazyflieSitl` starts ``python -m sitl --vehicle crazyflie`` on free loopback
ports, reads its READY line and always stops it (SIGTERM, then SIGKILL). :func:`fly`
streams the QTM frames with qtm-rt and calls ``answer(frame)`` on every frame; the
answer sends cflib packets (a setpoint last: the lockstep contract of
:mod:`sitl.crazyflie`). It returns the true positions the mocap stream published.
"""

from __future__ import annotations

import asyncio
import math
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
WAIT_S = 20.0


class CrazyflieSitl:
    """``with CrazyflieSitl("--lockstep") as sitl:``; ``sitl.uri`` is cflib's URI."""

    def __init__(self, *options: str) -> None:
        self.options = list(options)
        self.proc: subprocess.Popen | None = None
        self.fields: dict[str, str] = {}

    def __enter__(self) -> CrazyflieSitl:
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sitl",
                "--vehicle",
                "crazyflie",
                "--crtp-port",
                "0",
                "--mocap-port",
                "0",
                "--exit-with-parent",
                *self.options,
            ],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        line = self.proc.stdout.readline()
        if not line.startswith("SITL READY "):
            self.__exit__()
            raise AssertionError(f"no READY line: {line!r} {self.proc.stderr.read()}")
        self.fields = dict(f.split("=", 1) for f in line.split()[2:])
        return self

    @property
    def uri(self) -> str:
        return self.fields["crtp"]

    @property
    def mocap_port(self) -> int:
        return int(self.fields["mocap"].rsplit(":", 1)[1])

    def __exit__(self, *exc: object) -> None:
        proc = self.proc
        if proc is None:
            return
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(WAIT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.returncode = proc.returncode
        proc.stdout.close()
        proc.stderr.close()


@dataclass(frozen=True)
class Frame:
    """One mocap frame as the station sees it: time (µs), position (m) and yaw (degrees,
    counter-clockwise) in the z-up world."""

    time_us: int
    position_m: tuple[float, float, float]
    yaw_deg: float


async def _fly(port: int, answer: Callable[[Frame], None], end_s: float) -> list[Frame]:
    import qtm_rt  # the callers import-or-skip it

    connection = await qtm_rt.connect("127.0.0.1", port, timeout=WAIT_S)
    assert connection is not None, "no QTM connection"
    frames: list[Frame] = []
    done = asyncio.get_running_loop().create_future()

    def on_packet(packet) -> None:
        _, bodies = packet.get_6d()
        position, rotation = bodies[0]
        m = rotation.matrix  # column-major R_world_body: m[3 j + i] = R[i][j]
        frame = Frame(
            packet.timestamp,
            (position.x / 1000, position.y / 1000, position.z / 1000),
            math.degrees(math.atan2(m[1], m[0])),
        )
        frames.append(frame)
        if done.done():
            return
        try:
            answer(frame)
        except BaseException as exc:  # surface it now, not as a timeout
            done.set_exception(exc)
            return
        if frame.time_us * 1e-6 >= end_s:
            done.set_result(None)

    await connection.stream_frames(frames="allframes", components=["6d"], on_packet=on_packet)
    await asyncio.wait_for(done, 120.0)
    await connection.stream_frames_stop()
    connection.disconnect()
    return frames


def fly(port: int, answer: Callable[[Frame], None], end_s: float) -> list[Frame]:
    """Stream frames until simulation time ``end_s``, answering each with ``answer(frame)``."""
    return asyncio.run(_fly(port, answer, end_s))


def at(frames: list[Frame], t_s: float) -> Frame:
    """The first frame at or after ``t_s``."""
    return next(f for f in frames if f.time_us >= round(t_s * 1e6))
