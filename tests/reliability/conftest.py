"""The fleet: the fault flights of ``gs run --sitl``, flown once per session, two at a time.

The real-time flights (mocap dropouts: a lockstep station does not tick while no frame
comes, so a dropout must be lived in real time) mostly wait on the wall clock; they fly
side by side while the lockstep flights, which each keep one core busy, fly one after
another. Every test of :mod:`tests.reliability.test_faults` reads the flights it needs.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.reliability.flights import FlightRun, waypoints_4s, waypoints_8s, write

DROPOUT_START_S = 9.0
"""Simulation time of every injected fault: inside the reference's motion (tracking
starts near t = 3 s; the 4 s reference then hovers 5 s at its start, the 8 s one 2 s)."""

LOSS_OPTIONS = ["--sitl-option=--mavlink-loss=0.2", "--sitl-option=--mavlink-latency=0.05"]
LOSSY_LOCKSTEP = "--sitl-option=--lockstep-timeout=0.025"
"""For the lossy flight: a command waits up to 0.5 s of wall clock for its ack, with the
loop blocked (docs/reliability.md); at 25 ms a frame, three failed attempts let the
simulation run 0.6 s ahead, less than the 1 s pose timeout. Lower, the simulation would
outrun a blocked station; higher, every lost setpoint would cost more wall clock."""
FAST_LOCKSTEP = "--sitl-option=--lockstep-timeout=0.01"
"""A lost setpoint holds the SITL's frame for ``--lockstep-timeout`` of wall clock; 10 ms
(instead of 0.5 s) keeps a lossy flight to seconds. The vehicle then applies its last
target for that frame, as a real one would."""


LOSSY_ATTEMPTS = 3
"""Flights of the lossy scenario at most, when the take-off handshake fails."""


def fleet_specs(root: Path) -> dict[str, FlightRun]:
    """Every scenario's flight (see ``docs/reliability.md``)."""
    ref4, ref8 = str(waypoints_4s(root)), str(waypoints_8s(root))
    short = str(write(root / "short.toml", "[flight]\nhover_s = 0.5\n"))
    # 20 % loss: at 1 Hz a single lost HEARTBEAT ages it past the default 1.5 s timeout,
    # so the lossy pair uses MAVLink's "five heartbeats" rule (docs/reliability.md).
    lossy_toml = "[flight]\nhover_s = 0.5\n[safety]\nheartbeat_timeout_s = 5.0\n"
    lossy = str(write(root / "lossy.toml", lossy_toml))
    t0 = DROPOUT_START_S
    runs = [
        FlightRun("clean", ["--ref", ref8, "--config", lossy], root),
        FlightRun("lossy", ["--ref", ref8, "--config", lossy, *LOSS_OPTIONS, LOSSY_LOCKSTEP],
                  root),  # fmt: skip
        FlightRun("bad_poses", ["--ref", ref4, "--config", short,
                                f"--sitl-option=--mocap-glitch={t0}:0.045:nan",
                                f"--sitl-option=--mocap-glitch={t0 + 1.0}:0.045:jump"], root),
        FlightRun("blackout", ["--ref", ref4, "--config", short, FAST_LOCKSTEP,
                               f"--sitl-option=--mavlink-blackout={t0}:2"], root),
        FlightRun("dropout_short", ["--ref", ref8, "--config", short,
                                    f"--sitl-option=--mocap-dropout={t0}:0.3"], root,
                  lockstep=False),
        FlightRun("dropout_long", ["--ref", ref8, "--config", short,
                                   f"--sitl-option=--mocap-dropout={t0}:2"], root,
                  lockstep=False),
    ]  # fmt: skip
    return {run.name: run for run in runs}


def reached_tracking(run: FlightRun) -> bool:
    """Whether the flight got as far as tracking."""
    return any(e.get("phase_to") == "tracking" for e in run.events)


@pytest.fixture(scope="session")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, FlightRun]]:
    """Every fleet flight, flown and finished (each bounded by its timeout)."""
    runs = fleet_specs(tmp_path_factory.mktemp("fleet"))
    realtime = [r.start() for r in runs.values() if not r.lockstep]
    try:
        for run in runs.values():
            if run.lockstep:
                run.start().wait()
        for attempt in range(2, LOSSY_ATTEMPTS + 1):
            lossy = runs["lossy"]
            if lossy.returncode == 0 or reached_tracking(lossy):
                break
            # Before take-off, commands cross the 20 % loss with 3 attempts each and block
            # the loop meanwhile (docs/reliability.md: "What the tests found"); a flight
            # that fails there says nothing about flying through loss, so it is flown
            # again, and the failed tries are reported.
            runs[f"lossy_try_{attempt - 1}"] = lossy
            runs["lossy"] = FlightRun(f"lossy_{attempt}", lossy.args, lossy.root).start().wait()
        for run in realtime:
            run.wait()
        yield runs
    finally:
        for run in runs.values():
            if run.process is not None and run.process.poll() is None:
                run.process.kill()
                run.process.communicate()
