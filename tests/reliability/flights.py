"""Helpers of the fault scenarios: flights of ``gs run --sitl`` in subprocesses, read back.

A :class:`FlightRun` is one ``gs run`` command line with its own log directory; the
scenario's test starts it, waits for it with a bound, and reads the flight log, its
events and its ``.tlog`` afterwards. :func:`assert_setpoints_safe` is the check every
flight of the folder passes: no refused setpoint, every setpoint sent finite and inside
``U`` (from the flight log), and every ``SET_ATTITUDE_TARGET`` on the wire (the ``.tlog``)
finite, with a thrust in [0, 1] and roll and pitch inside the limits.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from controllers.input_sets import in_u
from groundstation.child_process import ChildProcess
from groundstation.logs.reader import FlightLog, read_flight_log
from groundstation.logs.report import limits_from_meta
from tests.support.processes import finish, gs_command, start_station

FLIGHT_TIMEOUT_S = 120.0
"""Wall-clock bound on any one flight of this folder (they take 3 to 20 s)."""

TILT_TOLERANCE_RAD = 1e-5
"""Slack on roll and pitch read back from the float32 quaternion on the wire."""


def write(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` and return the path."""
    path.write_text(text)
    return path


def waypoints_4s(directory: Path) -> Path:
    """A 4 s way-point reference (flown at 4 Hz with a 5 s lead-in hover)."""
    return write(directory / "ref4.csv", "t,x,y,z\n0,0,0,0.4\n2,0.3,0,0.5\n4,0.3,0.3,0.4\n")


def waypoints_8s(directory: Path) -> Path:
    """An 8 s way-point reference (flown at 10 Hz with a 2 s lead-in hover)."""
    return write(
        directory / "ref8.csv",
        "t,x,y,z\n0,0,0,0.4\n2,0.3,0,0.5\n4,0.3,0.3,0.4\n6,0,0.3,0.5\n8,0,0,0.4\n",
    )


@dataclass
class FlightRun:
    """One ``gs run --sitl`` in a subprocess; :meth:`start`, then :meth:`wait`.

    Parameters
    ----------
    name
        The scenario's name (also the log directory's).
    args
        ``gs run`` options after ``--sitl --quiet --log-dir DIR --control-socket off``.
    root
        Where the log directory is made.
    lockstep
        Whether to add ``--lockstep``.
    env
        Environment variables set for the station (and its SITL) on top of this one's.
    """

    name: str
    args: list[str]
    root: Path
    lockstep: bool = True
    env: dict[str, str] = field(default_factory=dict)
    process: ChildProcess | None = None
    stdout: str = ""
    stderr: str = ""
    returncode: int | None = None
    _log: FlightLog | None = field(default=None, repr=False)

    @property
    def log_dir(self) -> Path:
        """The directory passed as ``--log-dir``."""
        return self.root / self.name

    def arguments(self) -> list[str]:
        """The ``gs`` arguments, ``run --sitl ...``."""
        args = ["run", "--sitl", "--quiet", "--log-dir", str(self.log_dir)]
        args += ["--control-socket", "off", *self.args]
        return args + (["--lockstep"] if self.lockstep else [])

    def command(self) -> list[str]:
        """The command line."""
        return gs_command(*self.arguments())

    def start(self) -> FlightRun:
        """Start the station (which starts its SITL)."""
        self.process = start_station(self.arguments(), name=f"flight {self.name}", env=self.env)
        return self

    def wait(self, timeout_s: float = FLIGHT_TIMEOUT_S) -> FlightRun:
        """Wait for the station's exit (stopped, SIGTERM then SIGKILL, past ``timeout_s``)."""
        assert self.process is not None, "start() first"
        self.returncode, stopped = finish(self.process, timeout_s)
        self.stdout, self.stderr = self.process.stdout(), self.process.stderr()
        if stopped:
            self.stderr += f"\n[test] flight {self.name} stopped after {timeout_s} s"
        return self

    @property
    def flight(self) -> Path:
        """The one flight directory the run wrote."""
        flights = sorted(self.log_dir.glob("flight-*"))
        assert len(flights) == 1, (self.name, self.stderr[-3000:])
        return flights[0]

    @property
    def log(self) -> FlightLog:
        """The flight log (read once)."""
        if self._log is None:
            self._log = read_flight_log(self.flight)
        return self._log

    @property
    def events(self) -> list[dict]:
        """The flight's events, in order."""
        return self.log.events

    @property
    def outcome(self) -> dict:
        """The outcome event: how the flight ended (the last event but for the results of
        actions that ended while the flight closed)."""
        after = list(reversed(self.events))
        last = next((e for e in after if e["kind"] == "outcome"), None)
        assert last is not None, (self.name, self.events[-1])
        assert all(e["kind"] in ("action", "vehicle") for e in after[: after.index(last)])
        return last

    def column(self, name: str) -> np.ndarray:
        """One column of the flight log."""
        return np.asarray(self.log[name])

    def supervisor_reasons(self) -> list[tuple[float, str, str, str]]:
        """``(t, phase_from, phase_to, reason)`` of every supervisor event."""
        return [
            (e["t"], e["phase_from"], e["phase_to"], e["reason"])
            for e in self.events
            if e["kind"] == "supervisor"
        ]


def event_time(event: dict) -> float:
    """An event's station time (s)."""
    return float(event["t"])


def assert_setpoints_safe(log: FlightLog, wire: bool = True) -> dict[str, int]:
    """No setpoint refused, none non-finite or outside ``U`` sent; the counts checked.

    ``wire``: also check the ``.tlog`` (a MAVLink flight; a Crazyflie's link keeps none,
    and the simulated Crazyflie judges every setpoint it receives in the suite's audit).

    Returns
    -------
    dict
        ``ticks_sent`` (ticks whose setpoint left, from the flight log) and
        ``wire_setpoints`` (``SET_ATTITUDE_TARGET`` messages in the ``.tlog``).
    """
    limits, _ = limits_from_meta(log.meta)
    sent = np.asarray(log["sent"], dtype=bool)
    refused = np.asarray(log["refused"], dtype=bool)
    assert not refused.any(), f"{int(refused.sum())} setpoints refused at the link"
    u = np.column_stack([np.asarray(log[c], dtype=float) for c in ("thrust", "roll", "pitch")])
    u_sent = u[sent]
    assert np.all(np.isfinite(u_sent)), "a non-finite setpoint was sent"
    assert np.all(in_u(u_sent, limits, tol=1e-9)), "a setpoint outside U was sent"
    on_wire = 0
    if not wire:
        return {"ticks_sent": int(sent.sum()), "wire_setpoints": on_wire}
    tlog = mavutil.mavlink_connection(str(log.tlog_path))
    while (msg := tlog.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        on_wire += 1
        w, x, y, z = (float(c) for c in msg.q)
        assert all(math.isfinite(c) for c in (w, x, y, z, msg.thrust)), msg
        assert 0.0 <= msg.thrust <= 1.0, msg
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        assert abs(roll) <= limits.roll_max_rad + TILT_TOLERANCE_RAD, msg
        assert abs(pitch) <= limits.pitch_max_rad + TILT_TOLERANCE_RAD, msg
    return {"ticks_sent": int(sent.sum()), "wire_setpoints": on_wire}


def downlink_loss(log: FlightLog, system_id: int = 1) -> tuple[int, int]:
    """``(received, missing)`` vehicle messages, from the sequence numbers in the ``.tlog``."""
    tlog = mavutil.mavlink_connection(str(log.tlog_path))
    received = missing = 0
    last = None
    while (msg := tlog.recv_match()) is not None:
        if msg.get_srcSystem() != system_id or msg.get_type() == "BAD_DATA":
            continue
        seq = msg.get_seq()
        if last is not None:
            missing += (seq - last - 1) % 256
        last = seq
        received += 1
    return received, missing


def meta_of(flight: Path) -> dict:
    """The flight's ``meta.json``."""
    return json.loads((flight / "meta.json").read_text())
