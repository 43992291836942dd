"""The fleet's directory: its name, what it holds, a vehicle's log inside it."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

import pytest

from groundstation.fleet.log import FleetLog, is_fleet_directory, read_fleet_meta
from groundstation.logs.recorder import FlightLogError, FlightRecorder

START = datetime(2024, 5, 17, 14, 3, 9)


def test_two_fleet_flights_in_one_second_get_their_own_directories(tmp_path: Path) -> None:
    names = []
    for k in range(3):
        with FleetLog.open(tmp_path / "logs", {"k": k}, now=START) as log:
            names.append(log.directory.name)
            assert is_fleet_directory(log.directory)
            assert read_fleet_meta(log.directory)["k"] == k
    assert names == ["fleet-20240517-140309", "fleet-20240517-140309-2", "fleet-20240517-140309-3"]


def test_a_vehicle_directory_named_twice_is_refused_naming_it(tmp_path: Path) -> None:
    with FleetLog.open(tmp_path, {}, now=START) as log:
        with FlightRecorder.open(log.directory, {}, name="v1") as rec:
            assert rec.directory == log.directory / "v1"
        with pytest.raises(FlightLogError, match=r"v1: exists already"):
            FlightRecorder.open(log.directory, {}, name="v1")


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full to make a write fail")
def test_a_failed_write_ends_the_fleet_events_not_the_caller_and_close_says_so(
    tmp_path: Path,
) -> None:
    directory = tmp_path / "fleet"
    directory.mkdir()
    (directory / "events.jsonl").symlink_to("/dev/full")  # a full disk for the events
    log = FleetLog(directory, open(directory / "events.jsonl", "w"))
    log.event(0.0, "separation", vehicles=["v1", "v2"])  # the fleet's loop goes on
    assert "events.jsonl failed" in (log.failure or "") and "No space left" in log.failure
    log.event(0.1, "pause")
    log.event(0.2, "resume")
    assert log.lost == 2
    with pytest.raises(FlightLogError, match=r"No space left.*end there \(2 events after it"):
        log.close()
    log.close()  # idempotent
