"""The bundled SITL vehicle as a child process on free loopback ports.

``gs run --sitl`` starts ``python -m sitl`` with port 0 for MAVLink and mocap, reads the
``SITL READY ...`` line it prints once every socket is bound, and learns the real ports
from it, so two runs can share a machine. :class:`SitlProcess` is a context manager that
always stops the child, also on an exception. Kill semantics
(:mod:`groundstation.child_process`): its own session, SIGTERM then SIGKILL after 5 s,
and ``--exit-with-parent`` so that it never outlives the station.
"""

from __future__ import annotations

import json
import socket
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from groundstation.child_process import ChildError, ChildProcess, StopPolicy
from groundstation.errors import FlightError

if TYPE_CHECKING:
    from groundstation.config import StationConfig

FLEET_REPORT = "SITL FLEET REPORT "
"""How the fleet SITL's last line starts: its JSON report follows."""

SITL_STOP = StopPolicy(timeout_s=5.0, kill_group=False)
"""SIGTERM, 5 s, then SIGKILL of the SITL alone (it starts no children)."""


class SitlError(ChildError):
    """The SITL child did not start, or died; the message carries its last output."""


@dataclass(frozen=True)
class SitlVehicle:
    """One vehicle of a fleet SITL (its READY line's ``vehicles=`` field)."""

    body: str
    """Its rigid body's name in the mocap stream."""
    mavlink_url: str
    """For the station: ``udpout:127.0.0.1:PORT`` for the SITL's ``udp:`` listener."""
    system_id: int


@dataclass(frozen=True)
class SitlEndpoints:
    """Where the running SITL listens (from its READY line)."""

    mavlink_url: str  # for the station: "udpout:127.0.0.1:PORT"; a Crazyflie's cflib URI
    mocap_host: str
    mocap_port: int
    fields: dict[str, str]
    vehicles: tuple[SitlVehicle, ...] = ()
    """A fleet SITL's vehicles (``--vehicles N``), in order; empty for one vehicle."""


def _station_url(uri: str) -> str:
    """The station's URL for a SITL's MAVLink URI: its ``udp:`` listener is reached with
    ``udpout:``; a SITL sending to a listener (``udpout:``, for MAVSDK) is heard with
    ``udpin:`` on the same address."""
    kind, host, port = uri.split(":")
    station = {"udp": "udpout", "udpout": "udpin"}[kind]
    return f"{station}:{host}:{int(port)}"


def parse_fleet_vehicles(field: str) -> tuple[SitlVehicle, ...]:
    """``v1@udp:127.0.0.1:40001#1,v2@...`` (a fleet SITL's ``vehicles=``) into vehicles."""
    vehicles = []
    for item in field.split(","):
        try:
            body, rest = item.split("@", 1)
            uri, system_id = rest.rsplit("#", 1)
            vehicles.append(SitlVehicle(body, _station_url(uri), int(system_id)))
        except (KeyError, ValueError) as exc:
            raise SitlError(
                f"cannot read a vehicle from {item!r} of the SITL's vehicles= field "
                "(BODY@URI#SYSID)"
            ) from exc
    return tuple(vehicles)


def parse_ready_line(line: str) -> SitlEndpoints:
    """The endpoints in ``SITL READY mavlink=udp:H:P[,...] mocap=H:P ...``."""
    if not line.startswith("SITL READY"):
        raise SitlError(f"unexpected first line from the SITL: {line.strip()!r}")
    fields = dict(item.split("=", 1) for item in line.split()[2:] if "=" in item)
    try:
        if "crtp" in fields:  # --vehicle crazyflie: the link's URL is cflib's udp:// URI
            mocap_host, mocap_port = fields["mocap"].rsplit(":", 1)
            return SitlEndpoints(fields["crtp"], mocap_host, int(mocap_port), fields)
        uris = fields["mavlink"].split(",")
        # The SITL listening (udp:) is reached with udpout:; the SITL sending to a
        # listener (udpout:, for MAVSDK) is heard with udpin: on the same address.
        uri = next((u for u in uris if u.startswith("udp:")), uris[0])
        mocap_host, mocap_port = fields["mocap"].rsplit(":", 1)
        vehicles = parse_fleet_vehicles(fields["vehicles"]) if "vehicles" in fields else ()
        return SitlEndpoints(_station_url(uri), mocap_host, int(mocap_port), fields, vehicles)
    except (KeyError, StopIteration, ValueError) as exc:
        raise SitlError(f"cannot read the SITL's endpoints from {line.strip()!r}") from exc


def sitl_command(options: Sequence[str]) -> list[str]:
    """``python -m sitl --exit-with-parent`` with ``options``, on free loopback ports
    (MAVLink ``udp:127.0.0.1:0`` and mocap port 0) unless ``options`` name them."""
    args = [sys.executable, "-m", "sitl", "--exit-with-parent"]
    if not _has_option(options, "--mavlink"):
        args += ["--mavlink", "udp:127.0.0.1:0"]
    if not _has_option(options, "--mocap-port"):
        args += ["--mocap-port", "0"]
    return args + list(options)


class SitlProcess:
    """A running ``python -m sitl``; use as ``with SitlProcess([...]) as sitl:``.

    Parameters
    ----------
    options
        Extra options for ``python -m sitl`` (``--lockstep``, ``--profile``...). MAVLink
        and mocap ports are always 0 on 127.0.0.1 unless given here.
    ready_timeout_s
        How long to wait for the READY line.
    """

    def __init__(self, options: Sequence[str] = (), ready_timeout_s: float = 20.0) -> None:
        self.options = list(options)
        self.ready_timeout_s = ready_timeout_s
        self.child = ChildProcess(sitl_command(self.options), name="the SITL", policy=SITL_STOP)
        self.endpoints: SitlEndpoints | None = None

    def __enter__(self) -> SitlProcess:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    @property
    def process(self):
        """The child's :class:`subprocess.Popen` (its ``pid``, ``returncode``)."""
        return self.child.process

    def launch(self) -> None:
        """Start the child without waiting for it: :meth:`start` then reads its READY
        line, so a caller can do its own work while the SITL starts (0.2-0.3 s)."""
        try:
            self.child.start()
        except ChildError as exc:
            raise SitlError(str(exc)) from None

    def start(self) -> SitlEndpoints:
        """Start the child (unless :meth:`launch` did) and wait for its READY line."""
        if self.child.process is None:
            self.launch()
        try:
            line = self.child.read_line(self.ready_timeout_s)
        except ChildError as exc:
            raise SitlError(str(exc)) from None
        self.endpoints = parse_ready_line(line)
        return self.endpoints

    def alive(self) -> bool:
        """Whether the child is still running."""
        return self.child.alive()

    def stop(self, grace_s: float = SITL_STOP.timeout_s) -> int | None:
        """SIGTERM, then SIGKILL after ``grace_s``; returns the exit code (idempotent)."""
        return self.child.stop(timeout_s=grace_s)

    def fleet_report(self) -> dict | None:
        """A fleet SITL's ``SITL FLEET REPORT {json}`` (collisions, minimum separation),
        printed when it exits; ``None`` before, or from a single-vehicle SITL."""
        for line in reversed(self.child.stdout().splitlines()):
            if line.startswith(FLEET_REPORT):
                try:
                    return json.loads(line[len(FLEET_REPORT) :])
                except json.JSONDecodeError as exc:
                    raise SitlError(f"the SITL's fleet report is not JSON: {line!r}") from exc
        return None

    def stderr_tail(self, size: int = 2000) -> str:
        """The last ``size`` characters the child wrote to standard error."""
        return self.child.stderr_tail(size)


def _has_option(options: Sequence[str], name: str) -> bool:
    """Whether ``name`` is among ``options`` (``--name VALUE`` or ``--name=VALUE``)."""
    return any(o == name or o.startswith(name + "=") for o in options)


SITL_LOCKSTEP_TIMEOUT_S = 2.0
"""How long the SITL holds a frame for the station's answer (wall s; its own default is
0.5). A loaded machine can pause the station for longer than 0.5 s; a frame released
without its answer lets the simulation run ahead of the station, whose link then looks
lost in simulated time (seen as a 'vehicle link lost' hover in tests at load average
10). Below the station's own stall bound (``pacing.LOCKSTEP_STALL_S``); a
``--sitl-option=--lockstep-timeout=...`` after it still wins."""


@dataclass(frozen=True)
class SitlRequest:
    """The bundled SITL a flight starts (``gs run --sitl``'s options)."""

    profile: str = "crazyflie"
    """The simulated vehicle's profile (``sitl.dynamics.PROFILES``)."""
    seed: int = 0
    """The simulation's noise seed."""
    lockstep: bool = False
    """Step the simulation with the station (deterministic; tests and batch)."""
    lockstep_every_frame: bool = False
    """In lockstep, have the SITL wait for an answer at every mocap frame (its own
    default, the old contract) instead of only at the station's control instants
    (``--lockstep-control-hz``, the frames between streamed): for comparisons."""
    extra_options: tuple[str, ...] = ()
    """More SITL options, as on its command line (``--mavlink-loss=0.2``)."""


def sitl_options(
    request: SitlRequest, config: StationConfig, control_hz: float | None = None
) -> list[str]:
    """The SITL's command-line options for ``request``.

    In lockstep the SITL is told the station's control rate ``control_hz`` (exactly, as
    ``repr`` of the float), so it waits only at the control frames, unless the request
    asks for every frame, ``control_hz`` is None or the vehicle is a Crazyflie. MAVSDK
    listens (``udpin``) for a vehicle that sends to it, as with PX4's SITL, so for that
    backend the SITL is told to send to a free local port.
    """
    options = ["--profile", request.profile, "--seed", str(request.seed)]
    if request.lockstep:
        if config.link.backend == "mavsdk":
            raise FlightError(
                "--lockstep needs the pymavlink link: MAVSDK stamps and "
                "re-sends setpoints itself, so it cannot echo frame times"
            )
        options += ["--lockstep", "--lockstep-timeout", f"{SITL_LOCKSTEP_TIMEOUT_S:g}"]
        # The Crazyflie's lockstep answers every frame (sitl.crazyflie, rule 3): the
        # external poses sent between control frames must reach it on time.
        sparse = not request.lockstep_every_frame and config.link.backend != "crazyflie"
        if control_hz is not None and sparse:
            options += ["--lockstep-control-hz", repr(control_hz)]
    if config.link.backend == "mavsdk":
        options += ["--mavlink", f"udpout:127.0.0.1:{free_udp_port()}"]
    if config.link.backend == "crazyflie":  # the SITL as a Crazyflie, CRTP over UDP
        options += ["--vehicle", "crazyflie", "--crtp-port", "0"]
    if config.link.signing_key_file:  # the bundled vehicle shares the station's key
        options += ["--signing-key-file", config.link.signing_key_file]
    elif config.link.signing_passphrase:
        options += ["--signing-passphrase", config.link.signing_passphrase]
    return options + list(request.extra_options)


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def launch_sitl(request: SitlRequest, config: StationConfig, control_hz: float) -> SitlProcess:
    """The SITL of ``request`` for a station of ``config`` ticking at ``control_hz``,
    launched (:meth:`SitlProcess.launch`): its READY line is for :meth:`SitlProcess.start`
    to read, and the caller must stop it."""
    process = SitlProcess(sitl_options(request, config, control_hz))
    process.launch()
    return process
