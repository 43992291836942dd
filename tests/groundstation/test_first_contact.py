"""First contact with a real system: a link or a pose source that cannot be opened.

Each case is the real command line (``python -m groundstation run --config FILE``) in a
subprocess; each must end with exit code 1 and one line on standard error that names
the configuration key and what to check, no traceback, and nothing armed (the link
never opened, or the flight's ``.tlog`` holds no arm command and its log no tick). The
causes no test machine can produce (a busy or forbidden serial port, a name that does
not resolve) are table-tested on :func:`~groundstation.flight.first_contact.link_open_failure`.
"""

from __future__ import annotations

import errno
import json
import socket
import subprocess
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from groundstation.config import LinkConfig
from groundstation.flight.first_contact import link_open_failure
from groundstation.flight.sitl_process import SitlProcess
from groundstation.logs.recorder import EVENTS_FILE, TICKS_FILE, TLOG_FILE
from links.mavlink_link import MavlinkLink
from links.vehicle import LinkError
from tests.support.lockstep import LIMITS
from tests.support.ports import closed_tcp_port
from tests.support.processes import gs_command
from tests.support.waits import WAIT_S

RUN_TIMEOUT_S = 60.0


def gs_run_fails(tmp_path: Path, config: str, *options: str) -> tuple[str, Path]:
    """Run ``gs run --config`` with ``config``; assert it failed as first contact must.

    Returns the one error line and the flight directory.
    """
    path = tmp_path / "station.toml"
    path.write_text(config)
    logs = tmp_path / "logs"
    args = ["run", "--config", str(path), "--log-dir", str(logs), "--control-socket", "off"]
    proc = subprocess.run(
        gs_command(*args, "--quiet", *options),
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
    )
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("gs run:")]
    errors = [line for line in lines if line.startswith("gs run: error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], proc.stderr
    [flight] = sorted(logs.glob("flight-*"))
    return errors[0], flight


def assert_nothing_armed(flight: Path, link_opened: bool) -> None:
    """No control tick recorded, no event but the link's stream requests to a vehicle
    that answered (connect_link logs them), and (once the link opened) no arm command
    on the wire, from the flight's ``.tlog``."""
    events = [json.loads(line) for line in (flight / EVENTS_FILE).read_text().splitlines()]
    assert [e for e in events if e["kind"] != "stream_request"] == [], events
    assert len((flight / TICKS_FILE).read_text().splitlines()) <= 1  # the header
    tlog = flight / TLOG_FILE
    assert tlog.exists() == link_opened
    if not link_opened:
        return
    log = mavutil.mavlink_connection(str(tlog))
    while (msg := log.recv_match(type="COMMAND_LONG")) is not None:
        assert msg.command != mavlink.MAV_CMD_COMPONENT_ARM_DISARM, msg


def test_a_tcp_port_nobody_listens_on(tmp_path: Path) -> None:
    url = f"tcp:127.0.0.1:{closed_tcp_port()}"
    error, flight = gs_run_fails(tmp_path, f'[link]\nurl = "{url}"\n')
    assert error == (
        f'gs run: error: [link].url = "{url}": connection refused; '
        "is the vehicle's MAVLink TCP server running, on that port?"
    )
    assert_nothing_armed(flight, link_opened=False)


def test_a_serial_device_that_is_not_there(tmp_path: Path) -> None:
    url = "/dev/ttyUSB-gs-test-absent:57600"  # not /dev/ttyUSB0: a developer's radio may be
    error, flight = gs_run_fails(tmp_path, f'[link]\nurl = "{url}"\n')
    assert error.startswith(f'gs run: error: [link].url = "{url}": no such device; ')
    assert "plugged in" in error
    assert_nothing_armed(flight, link_opened=False)


def test_a_vehicle_that_does_not_answer(tmp_path: Path) -> None:
    url = f"udpout:127.0.0.1:{closed_tcp_port()}"  # nothing there on UDP either
    error, flight = gs_run_fails(tmp_path, f'[link]\nurl = "{url}"\nconnect_timeout_s = 0.5\n')
    assert error.startswith(
        f'gs run: error: [link].url = "{url}": no vehicle HEARTBEAT within 0.5 s '
        "([link].connect_timeout_s); "
    )
    assert_nothing_armed(flight, link_opened=True)


def test_a_qtm_body_the_mocap_does_not_have(tmp_path: Path) -> None:
    # gs run --sitl starts the SITL, whose QTM server streams body "cf1" only
    error, flight = gs_run_fails(tmp_path, '[mocap]\nbody = "drone42"\n', "--sitl", "--lockstep")
    assert error.startswith('gs run: error: [mocap].body = "drone42": QTM at 127.0.0.1:')
    assert 'has no rigid body of that name (it has "cf1")' in error
    assert_nothing_armed(flight, link_opened=True)


def test_a_mocap_that_does_not_answer(tmp_path: Path, sitl, closing) -> None:
    vehicle: SitlProcess = sitl("--profile", "ideal")
    port = closed_tcp_port()
    config = (
        f'[link]\nurl = "{vehicle.endpoints.mavlink_url}"\n'
        f'[mocap]\nhost = "127.0.0.1"\nport = {port}\nconnect_timeout_s = 1.0\n'
    )
    error, flight = gs_run_fails(tmp_path, config)
    assert error.startswith(f'gs run: error: [mocap].host = "127.0.0.1", [mocap].port = {port}: ')
    assert "is QTM running" in error
    assert_nothing_armed(flight, link_opened=True)
    link = closing(MavlinkLink(vehicle.endpoints.mavlink_url, limits=LIMITS))
    assert link.connect(WAIT_S) and not link.telemetry().armed  # the vehicle agrees


def _link_error(cause: OSError) -> LinkError:
    try:
        raise LinkError("the transport's own words") from cause
    except LinkError as exc:
        return exc


def test_each_cause_names_the_key_and_what_to_check() -> None:
    serial = LinkConfig(url="/dev/ttyACM0:921600")
    cases = [
        (serial, OSError(errno.EACCES, "denied"), "permission denied; is your user in the dialout"),
        (serial, OSError(errno.EBUSY, "busy"), "the device is busy; is another program"),
        (
            LinkConfig(url="udpin:0.0.0.0:14550"),
            OSError(errno.EADDRINUSE, "in use"),
            "the port is in use; is another ground station",
        ),
        (
            LinkConfig(url="tcp:vehicle.invalid:5760"),
            socket.gaierror(socket.EAI_NONAME, "Name or service not known"),
            "cannot resolve the host name (Name or service not known); is it spelled right?",
        ),
        (
            LinkConfig(url="tcp:10.0.0.2:5760", connect_timeout_s=3.0),
            TimeoutError("timed out"),
            "no answer within 3.0 s ([link].connect_timeout_s); is the host reachable",
        ),
    ]
    for link, cause, says in cases:
        line = link_open_failure(link, _link_error(cause))
        assert line.startswith(f'[link].url = "{link.url}": {says}'), line
