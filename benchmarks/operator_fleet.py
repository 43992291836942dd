"""The control server's cost of a fleet: one fleet snapshot against N vehicles' own.

The server thread of a fleet (:mod:`groundstation.fleet.operator`) sends, at the
snapshot rate, one :class:`~groundstation.operator.protocol.FleetSnapshot` holding every
vehicle's :class:`~groundstation.operator.protocol.StateSnapshot`; the baseline is what
N single-vehicle servers would send together: N state snapshots, one line each. Both
are built from the same typed state (each vehicle's snapshot with ``--samples`` plot
samples, 20 = a 100 Hz loop at 5 snapshots per second) and timed side by side in one
run, interleaved, for N = 1, 3, 8:

* ``encode``: building the fleet message (or not) and ``encode_line``, per broadcast, ms;
* ``decode``: the client's ``decode_server_message`` of what one broadcast sent, ms;
* ``bytes``: what one broadcast puts on the socket;
* ``ratio``: fleet / N singles, for each (1.0: a fleet costs what its vehicles would).

The best of ``--repeats`` rounds of ``--count`` broadcasts each (the minimum is the
least disturbed by a loaded machine; the ratios are what to compare across machines).
Prints a table, writes ``benchmarks/results/operator_fleet.json``. Finishes in well
under a minute. Not part of the test suite::

    python benchmarks/operator_fleet.py [--count 200] [--repeats 5] [--samples 20]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import sys
import time
from pathlib import Path

from groundstation.flight.supervisor import Phase
from groundstation.operator.protocol import (
    Battery,
    ControllerState,
    EstimateState,
    EventRecord,
    FleetSnapshot,
    FleetVehicleState,
    LinkState,
    MocapState,
    Samples,
    StateSnapshot,
    TimingState,
    decode_server_message,
    encode_line,
)

RESULTS = Path(__file__).parent / "results" / "operator_fleet.json"


def vehicle_state(k: int, samples: int) -> StateSnapshot:
    """A hovering vehicle's snapshot, ``samples`` plot samples and one event in it."""
    x = 1.2 * k
    rows = [(0.01 * i, (x, 0.0, 1.0), (x, 0.0, 1.0), (9.81, 0.01, -0.01)) for i in range(samples)]
    return StateSnapshot(
        seq=1,
        t_s=12.34,
        phase=Phase.HOVER,
        segment="hover",
        segment_time_s=1.5,
        segment_finished=False,
        vehicle_in_control=False,
        ticks=1234,
        link=LinkState(
            connected=True,
            heartbeat_age_s=0.2,
            mode="OFFBOARD",
            armed=True,
            landed_state="IN_AIR",
            battery=Battery(16.2, 0.8),
            messages_received=12345,
            bad_frames=0,
            setpoints_sent=1234,
            setpoints_refused=0,
            commands_sent=4,
        ),
        mocap=MocapState(pose_age_s=0.004, poses_rejected=0, frames=2345, rate_hz=100.0),
        estimate=EstimateState((x, 0.0, 1.0), (0.0, 0.0, 0.0), 0.0),
        reference_m=(x, 0.0, 1.0),
        error_m=0.003,
        controller=ControllerState("fbmpc", "paper", 100.0, 0, "solved", (9.81, 0.01, -0.01)),
        timing=TimingState(0.0012, 0.0031, 0.0035, 0.0004, 0),
        events=(EventRecord(12.0, Phase.TAKEOFF, Phase.HOVER, "at height"),),
        samples=Samples(
            first_seq=1000,
            t_s=tuple(r[0] for r in rows),
            position_m=tuple(r[1] for r in rows),
            reference_m=tuple(r[2] for r in rows),
            u=tuple(r[3] for r in rows),
        ),
    )


def best_ms(fn, count: int) -> float:
    """Time of one call of ``fn`` over ``count`` calls, ms."""
    t0 = time.perf_counter()
    for _ in range(count):
        fn()
    return (time.perf_counter() - t0) / count * 1e3


def measure(n: int, count: int, repeats: int, samples: int) -> dict:
    """Encode and decode times, and bytes, of a fleet of ``n`` and of ``n`` singles."""
    states = [vehicle_state(k, samples) for k in range(n)]
    names = [f"v{k + 1}" for k in range(n)]

    def fleet_encode() -> bytes:
        vehicles = tuple(FleetVehicleState(name, s) for name, s in zip(names, states, strict=True))
        return encode_line(FleetSnapshot(seq=1, t_s=12.34, ticks=1234, vehicles=vehicles))

    def singles_encode() -> list[bytes]:
        return [encode_line(dataclasses.replace(s, snapshots_dropped=0)) for s in states]

    fleet_line, single_lines = fleet_encode(), singles_encode()
    assert decode_server_message(fleet_line).vehicles[-1].state == states[-1]  # a round trip
    times: dict[str, list[float]] = {k: [] for k in ("fe", "se", "fd", "sd")}
    for _ in range(repeats):  # interleaved: both see the same machine
        times["fe"].append(best_ms(fleet_encode, count))
        times["se"].append(best_ms(singles_encode, count))
        times["fd"].append(best_ms(lambda: decode_server_message(fleet_line), count))
        times["sd"].append(
            best_ms(lambda: [decode_server_message(line) for line in single_lines], count)
        )
    fe, se, fd, sd = (min(times[k]) for k in ("fe", "se", "fd", "sd"))
    fb, sb = len(fleet_line), sum(len(line) for line in single_lines)
    return {
        "vehicles": n,
        "encode_ms": {"fleet": fe, "singles": se, "ratio": fe / se},
        "decode_ms": {"fleet": fd, "singles": sd, "ratio": fd / sd},
        "bytes": {"fleet": fb, "singles": sb, "ratio": fb / sb},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--count", type=int, default=200, help="broadcasts per round")
    parser.add_argument("--repeats", type=int, default=5, help="rounds (the best is kept)")
    parser.add_argument("--samples", type=int, default=20, help="plot samples per vehicle")
    parser.add_argument("--fleets", default="1,3,8", help="fleet sizes, comma-separated")
    args = parser.parse_args(argv)
    sizes = [int(x) for x in args.fleets.split(",")]
    rows = [measure(n, args.count, args.repeats, args.samples) for n in sizes]
    print(
        f"{'N':>3} | {'encode ms fleet/singles (ratio)':>34} | "
        f"{'decode ms fleet/singles (ratio)':>34} | {'bytes fleet/singles (ratio)':>30}"
    )
    for r in rows:
        e, d, b = r["encode_ms"], r["decode_ms"], r["bytes"]
        print(
            f"{r['vehicles']:>3} | {e['fleet']:10.3f} / {e['singles']:8.3f} ({e['ratio']:5.2f}) "
            f"     | {d['fleet']:10.3f} / {d['singles']:8.3f} ({d['ratio']:5.2f})      | "
            f"{b['fleet']:9d} / {b['singles']:9d} ({b['ratio']:5.3f})"
        )
    assert all(math.isfinite(r["encode_ms"]["ratio"]) for r in rows)
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(
        json.dumps(
            {
                "args": vars(args),
                "python": sys.version,
                "machine": platform.machine(),
                "rows": rows,
            },
            indent=2,
        )
    )
    print(f"written {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
