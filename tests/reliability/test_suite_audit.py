"""The suite-wide audit (:mod:`tests.support.audit`) itself: an inner pytest session with
the plugin, whose tests do on purpose what the audit exists to catch.

The inner session runs in a subprocess of its own (``pytester.runpytest_subprocess``),
so its refusals and binds are its own; it is given no tally directory, so its process
writes no dump into this test's. Each runs serially and under pytest-xdist (``-n 2``, as
``make test`` runs): the workers' audits add up on the controller to the serial lines.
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
    for name in ("PYTEST_XDIST_WORKER", "PYTEST_XDIST_WORKER_COUNT", "PYTEST_XDIST_TESTRUNUID"):
        monkeypatch.delenv(name, raising=False)  # this test's own worker, if any
    return pytester


SERIAL_AND_PARALLEL = pytest.mark.parametrize("workers", [(), ("-n", "2")], ids=["serial", "xdist"])


INNER_PLUGINS = ("-p", "tests.support.audit", "-p", "no:cacheprovider", "-p", "no:hypothesispytest")
"""The inner session's plugins: the audit; not Hypothesis's, which none of its tests use
and which costs each xdist worker about a second and a half of start-up."""


def run_inner(inner: pytest.Pytester, *args: str) -> pytest.RunResult:
    return inner.runpytest_subprocess(*INNER_PLUGINS, *args)


@SERIAL_AND_PARALLEL
def test_a_refusal_or_an_off_loopback_bind_fails_its_test_unless_marked(inner, workers) -> None:
    inner.makepyfile(test_offenders=OFFENDERS)
    result = run_inner(inner, *workers)
    # the audit fails a test in its fixture's teardown: an error after a passed call
    result.assert_outcomes(passed=4, errors=2)
    # each error with its message; the two in either order (workers finish as they do)
    result.stdout.fnmatch_lines(
        [
            "*ERROR at teardown of test_refuses_a_nan_unmarked*",
            "boundary audit: the station refused 1 non-finite and 0 outside-U setpoint(s)*",
        ]
    )
    result.stdout.fnmatch_lines(
        [
            "*ERROR at teardown of test_binds_every_interface_unmarked*",
            "bind audit: inet socket(s) bound off loopback: bind(('0.0.0.0', 0))*",
        ]
    )
    assert "1 in tests marked binds_non_loopback" in result.stdout.str()


@SERIAL_AND_PARALLEL
def test_a_flight_with_no_setpoint_checked_fails_the_session(inner, workers) -> None:
    inner.makepyfile(test_vacuous=VACUOUS)
    result = run_inner(inner, *workers)
    result.assert_outcomes(passed=1)
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    result.stdout.fnmatch_lines(["FAILED boundary audit: 1 test(s) flew the station*vacuous"])


COUNTED_A = """
import json
import os
from pathlib import Path

from links.vehicle import BOUNDARY_TALLY_DIR_ENV, SetpointLimits, check_setpoint

BOX = SetpointLimits(thrust_max=19.62, roll_max_rad=0.3, pitch_max_rad=0.3)


def test_the_station_checks_three_setpoints():
    for _ in range(3):
        assert check_setpoint(BOX, 9.81, 0.0, 0.0, 0.0) is None


def test_a_station_and_a_sitl_child_report():
    directory = Path(os.environ[BOUNDARY_TALLY_DIR_ENV])
    station = {"role": "station", "pid": 7, "argv": ["gs"], "checked": 5,
               "refused_non_finite": 0, "refused_outside_u": 0}
    sitl = {"role": "sitl", "pid": 8, "argv": ["sitl"], "received": 4, "non_finite": 0,
            "thrust_out_of_range": 0, "not_unit_quaternion": 0}
    (directory / "station-7.json").write_text(json.dumps(station))
    (directory / "sitl-8.json").write_text(json.dumps(sitl))
"""

COUNTED_B = """
import socket

import pytest

from links.vehicle import SetpointLimits, check_setpoint

BOX = SetpointLimits(thrust_max=19.62, roll_max_rad=0.3, pitch_max_rad=0.3)


def test_binds_two_loopback_sockets():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a, socket.socket() as b:
        a.bind(("127.0.0.1", 0))
        b.bind(("127.0.0.1", 0))


@pytest.mark.bad_setpoints("offers a setpoint outside U on purpose")
def test_refuses_a_thrust_outside_u_marked():
    assert check_setpoint(BOX, 100.0, 0.0, 0.0, 0.0) is not None
"""


def audit_lines(checked, tests, children, marked, received, binds) -> list[str]:
    """The audit's two summary lines for a clean session with these counts."""
    return [
        f"boundary audit: {checked} setpoints checked by the station in {tests} tests "
        f"({children} child processes reported), 0 refused outside the {marked} marked "
        f"tests; SITLs received {received} setpoints, 0 invalid outside marked tests",
        f"bind audit: {binds} inet sockets bound in the test process, 0 off loopback "
        "(0 in tests marked binds_non_loopback)",
    ]


@pytest.mark.parametrize(
    ("workers", "times"),
    [((), 1), (("-n", "2"), 1), (("-n", "2", "--dist", "each"), 2)],
    ids=["serial", "xdist-load", "xdist-each"],
)
def test_the_summary_adds_up_every_workers_counts(inner, workers, times) -> None:
    """Serially: 3 + 5 (a child) + 1 (refused, marked) checked in 3 tests, 2 children, 4
    received, 2 sockets. Split over two workers the sum is the same; with every test run
    on each of two workers (``--dist each``) each count doubles."""
    inner.makepyfile(test_counted_a=COUNTED_A, test_counted_b=COUNTED_B)
    result = run_inner(inner, *workers)
    result.assert_outcomes(passed=4 * times)
    assert result.ret == pytest.ExitCode.OK
    expected = audit_lines(9 * times, 3 * times, 2 * times, times, 4 * times, 2 * times)
    printed = [line for line in result.stdout.lines if line.startswith(("boundary", "bind"))]
    assert printed == expected


CRASH = """
import os


def test_the_worker_dies():
    os._exit(3)
"""


def test_a_worker_that_dies_before_sending_its_counts_fails_the_session(inner) -> None:
    inner.makepyfile(test_crash=CRASH)
    result = run_inner(inner, "-n", "2")
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    result.stdout.fnmatch_lines(
        ["FAILED boundary audit: worker gw* ended without sending its counts*"]
    )
