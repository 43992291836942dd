"""A longer fuzz campaign over the four inbound parsers (not part of the test suite).

Runs the generators of :mod:`tests.fuzzing` against the targets of
:mod:`tests.fuzz_targets` for ``--inputs`` inputs each (default 20 000), records every
failure instead of stopping, and prints per target how many inputs it tried and what
it found. Usage::

    .venv/bin/python scripts/fuzz_campaign.py [--inputs N] [--target NAME ...]
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

from hypothesis import HealthCheck, Phase, given, settings

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.fuzz_targets import QtmTarget, QualisysTarget, SitlTarget, StationTarget  # noqa: E402 -- after the sys.path set-up above
from tests.fuzzing import mavlink_datagram, qtm_client_bytes, qtm_data_payload  # noqa: E402 -- after the sys.path set-up above

TARGETS = {
    "station": (StationTarget, mavlink_datagram),
    "sitl": (SitlTarget, mavlink_datagram),
    "qtm": (QtmTarget, qtm_client_bytes),
    "qualisys": (QualisysTarget, qtm_data_payload),
}


def campaign(name: str, inputs: int) -> tuple[int, collections.Counter, dict[str, bytes], float]:
    """Feed ``inputs`` generated inputs to target ``name``; return tried, findings, examples."""
    make, strategy = TARGETS[name]
    target = make()
    tried = 0
    found: collections.Counter = collections.Counter()
    examples: dict[str, bytes] = {}
    start = time.monotonic()

    @settings(
        max_examples=inputs,
        deadline=None,
        database=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(strategy())
    def run(data: bytes) -> None:
        nonlocal tried, target
        tried += 1
        try:
            target.feed(data)
        except Exception as exc:  # a finding: record it, start a fresh target, go on
            key = f"{type(exc).__name__}: {str(exc)[:100]}"
            found[key] += 1
            examples.setdefault(key, data)
            target.close()
            target = make()

    try:
        run()
    finally:
        target.close()
    return tried, found, examples, time.monotonic() - start


def main() -> int:
    """Run the campaign; exit code 1 when anything was found."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inputs", type=int, default=20_000, help="inputs per target")
    parser.add_argument("--target", action="append", choices=sorted(TARGETS))
    args = parser.parse_args()
    total_found = 0
    for name in args.target or list(TARGETS):
        tried, found, examples, seconds = campaign(name, args.inputs)
        total_found += sum(found.values())
        print(
            f"{TARGETS[name][0].name:28s} tried {tried:7d} inputs in {seconds:6.1f} s: "
            f"{sum(found.values())} findings"
        )
        for key, count in found.most_common():
            print(f"    {count:6d} x {key}\n           e.g. {examples[key][:80]!r}")
    return 1 if total_found else 0


if __name__ == "__main__":
    raise SystemExit(main())
