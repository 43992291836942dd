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
