"""The suite-wide audit (:mod:`tests.support.audit`) itself: an inner pytest session with
the plugin, whose tests do on purpose what the audit exists to catch.

The inner session runs in a subprocess of its own (``pytester.runpytest_subprocess``),
so its refusals and binds are its own; it is given no tally directory, so its process
writes no dump into this test's.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from links.vehicle import BOUNDARY_TALLY_DIR_ENV

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[2]

OFFENDERS = """
import math
import socket

import pytest

from links.vehicle import SetpointLimits, check_setpoint

BOX = SetpointLimits(thrust_max=19.62, roll_max_rad=0.3, pitch_max_rad=0.3)


def test_refuses_a_nan_unmarked():
    assert check_setpoint(BOX, math.nan, 0.0, 0.0, 0.0) is not None


@pytest.mark.bad_setpoints("offers a NaN on purpose")
def test_refuses_a_nan_marked():
    assert check_setpoint(BOX, math.nan, 0.0, 0.0, 0.0) is not None


def test_binds_every_interface_unmarked():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("0.0.0.0", 0))


@pytest.mark.binds_non_loopback("binds 0.0.0.0 on purpose")
def test_binds_every_interface_marked():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("0.0.0.0", 0))
"""

VACUOUS = """
import json
import os
from pathlib import Path

from links import vehicle  # a module of the station's: the audit counts this as flying


def test_a_sitl_received_setpoints_the_station_never_checked():
    record = {"role": "sitl", "pid": 1, "argv": ["sitl"], "received": 5, "non_finite": 0,
              "thrust_out_of_range": 0, "not_unit_quaternion": 0}
    directory = Path(os.environ[vehicle.BOUNDARY_TALLY_DIR_ENV])
    (directory / "sitl-1.json").write_text(json.dumps(record))
"""


@pytest.fixture
def inner(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> pytest.Pytester:
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    monkeypatch.delenv(BOUNDARY_TALLY_DIR_ENV, raising=False)
    monkeypatch.setenv("TMPDIR", str(pytester.path))  # where a failed audit keeps its dumps
    return pytester


def test_a_refusal_or_an_off_loopback_bind_fails_its_test_unless_marked(inner) -> None:
    inner.makepyfile(test_offenders=OFFENDERS)
    result = inner.runpytest_subprocess("-p", "tests.support.audit", "-p", "no:cacheprovider")
    # the audit fails a test in its fixture's teardown: an error after a passed call
    result.assert_outcomes(passed=4, errors=2)
    result.stdout.fnmatch_lines(
        [
            "*ERROR at teardown of test_refuses_a_nan_unmarked*",
            "boundary audit: the station refused 1 non-finite and 0 outside-U setpoint(s)*",
            "*ERROR at teardown of test_binds_every_interface_unmarked*",
            "bind audit: inet socket(s) bound off loopback: bind(('0.0.0.0', 0))*",
        ]
    )
    assert "1 in tests marked binds_non_loopback" in result.stdout.str()


def test_a_flight_with_no_setpoint_checked_fails_the_session(inner) -> None:
    inner.makepyfile(test_vacuous=VACUOUS)
    result = inner.runpytest_subprocess("-p", "tests.support.audit", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1)
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    result.stdout.fnmatch_lines(["FAILED boundary audit: 1 test(s) flew the station*vacuous"])
