"""Lockstep throughput of the fleet SITL against the single vehicle, side by side.

Each case flies ``--seconds`` of simulation time in lockstep, every frame answered for
every vehicle by a raw peer in this process (one UDP socket per vehicle, one raw QTM
client, :mod:`tests.sitl.fleet_support`): the single vehicle
(:class:`sitl.simulation.Simulation`, the baseline) and fleets of 1, 3 and 5 vehicles
(:class:`sitl.fleet.FleetSimulation`). The cases run interleaved, ``--repeat`` times,
and the table gives the median wall time per frame and its ratio to the single
vehicle's in the same run (under load, read the ratios, not the times). The peer's own
work (N setpoints per frame) is part of every case, as a station's would be. Under a
minute with the defaults. Not part of the test suite; from the repository root::

    python -m benchmarks.fleet_sitl [--seconds 2] [--repeat 3]

Writes benchmarks/results/fleet_sitl.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from sitl import quaternion as quat
from sitl.config import MocapConfig, SitlConfig
from sitl.fleet_config import fleet_config
from tests.sitl.fleet_support import FleetPeer, RawQtm, RunningFleet, fly_fleet
from tests.support.sim import RunningSim

RESULTS = Path(__file__).resolve().parent / "results" / "fleet_sitl.json"
CASES = ("single", 1, 3, 5)


def hover(t_s: float) -> tuple[tuple[float, float, float, float], float]:
    return quat.IDENTITY, 0.6 if t_s < 0.5 else 0.5


def fly_once(case: str | int, seconds: float) -> float:
    """Wall seconds per frame of one lockstep flight of ``case``."""
    world = SitlConfig(mavlink=("udp:127.0.0.1:0",), mocap=MocapConfig(port=0), lockstep=True)
    if case == "single":
        running = RunningSim(world)
        ports = [running.mavlink_port]
    else:
        running = RunningFleet(fleet_config(world, case))
        ports = [running.port(k) for k in range(1, case + 1)]
    peers = [FleetPeer(port, k) for k, port in enumerate(ports, start=1)]
    qtm = None
    try:
        for peer in peers:
            peer.arm_offboard()
        qtm = RawQtm(running.mocap_port)
        start = time.perf_counter()
        frames = fly_fleet(qtm, dict.fromkeys(peers, hover), seconds)
        wall = time.perf_counter() - start
        qtm.stop()
    finally:
        if qtm is not None:
            qtm.close()
        for peer in peers:
            peer.close()
        running.close()
    return wall / len(frames)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="simulation time per flight")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    per_frame: dict[str, list[float]] = {str(c): [] for c in CASES}
    for _ in range(args.repeat):
        for case in CASES:
            per_frame[str(case)].append(fly_once(case, args.seconds))
    base = statistics.median(per_frame["single"])
    rows = []
    print(f"{'case':>8} {'vehicles':>8} {'ms/frame':>9} {'x single':>9} {'x single/vehicle':>17}")
    for case in CASES:
        n = 1 if case == "single" else case
        ms = statistics.median(per_frame[str(case)]) * 1e3
        ratio = ms / (base * 1e3)
        rows.append(
            {"case": str(case), "vehicles": n, "ms_per_frame": ms, "ratio_to_single": ratio}
        )
        print(f"{case!s:>8} {n:>8} {ms:>9.3f} {ratio:>9.2f} {ratio / n:>17.2f}")
    RESULTS.write_text(
        json.dumps({"seconds": args.seconds, "repeat": args.repeat, "rows": rows}, indent=2)
    )


if __name__ == "__main__":
    main()
