"""The backends the conformance suites run against: adding one is adding one entry.

A vehicle link is tried against its own SITL child (started and stopped by the suite's
fixture), a pose source against whatever streams it poses. Each entry says how to start
its counterpart and how to make the object under test; the suites' test bodies only
ever see :class:`links.vehicle.VehicleLink` and :class:`links.mocap.pose.PoseSource`.

A new vehicle link needs a SITL option that serves it (its endpoint is then in the
READY line: ``sitl.endpoints.fields``) and a ``make_link`` that builds it from the
running SITL with the box :data:`tests.support.lockstep.LIMITS`; the tests use only the
protocol's calls and ``Telemetry``'s fields (modes by PX4's names).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from groundstation.flight.sitl_process import SitlProcess
from links.mocap.pose import PoseSource
from links.vehicle import VehicleLink
from tests.support.lockstep import LIMITS
from tests.support.ports import free_udp_port


@dataclass(frozen=True)
class LinkBackend:
    """One :class:`VehicleLink` implementation under the suite.

    Attributes
    ----------
    name
        The test id.
    sitl_options
        ``() -> options`` of its ``python -m sitl`` (called per test: fresh ports).
    make_link
        ``(running SITL) -> link`` (not yet connected), with the box ``LIMITS``.
    requires
        A module to import first; the backend's tests are skipped, with the reason,
        without it.
    """

    name: str
    sitl_options: Callable[[], list[str]]
    make_link: Callable[[SitlProcess], VehicleLink]
    requires: str | None = None


def _pymavlink(sitl: SitlProcess) -> VehicleLink:
    from links.mavlink_link import MavlinkLink

    return MavlinkLink(sitl.endpoints.mavlink_url, limits=LIMITS)


def _mavsdk(sitl: SitlProcess) -> VehicleLink:
    from links.mavsdk_link import MavsdkLink

    return MavsdkLink(sitl.endpoints.mavlink_url, limits=LIMITS)


def _crazyflie(sitl: SitlProcess) -> VehicleLink:
    from links.crazyflie.link import CrazyflieLink
    from links.crazyflie.thrust import CRAZYFLIE_21

    # the box U within what a Crazyflie 2.1 makes (the link refuses a larger T_max)
    limits = dataclasses.replace(LIMITS, thrust_max=CRAZYFLIE_21.thrust_max_m_s2)
    return CrazyflieLink(sitl.endpoints.mavlink_url, limits=limits)


VEHICLE_LINKS = [
    # lockstep: frozen at t = 0 until a mocap client streams, so every command is
    # answered at once and nothing depends on the machine's load
    LinkBackend("pymavlink", lambda: ["--lockstep", "--profile", "ideal"], _pymavlink),
    # MAVSDK stamps and re-sends setpoints itself, so it flies in real time; the SITL
    # sends to MAVSDK's udpin listener, as PX4's SITL does
    LinkBackend(
        "mavsdk",
        lambda: ["--profile", "ideal", "--mavlink", f"udpout:127.0.0.1:{free_udp_port()}"],
        _mavsdk,
        requires="mavsdk.asyncio",
    ),
    # the SITL as a Crazyflie over CRTP/UDP, in real time: its log blocks (the link's
    # telemetry) stream only while simulated time runs
    LinkBackend(
        "crazyflie",
        lambda: ["--vehicle", "crazyflie", "--crtp-port", "0", "--profile", "ideal"],
        _crazyflie,
        requires="cflib",
    ),
]


@dataclass(frozen=True)
class PoseBackend:
    """One :class:`PoseSource` implementation under the suite.

    Attributes
    ----------
    name
        The test id.
    make_source
        ``(start_sitl, directory) -> source`` (not yet connected): ``start_sitl(*options)``
        starts a SITL child stopped at teardown; ``directory`` is the test's own.
    requires
        A module to import first; skipped, with the reason, without it.
    """

    name: str
    make_source: Callable[[Callable[..., SitlProcess], Path], PoseSource]
    requires: str | None = None


BODY = "drone7"
"""Not the default body name, so that a source reading the default cannot pass."""


def _qualisys(start_sitl: Callable[..., SitlProcess], directory: Path) -> PoseSource:
    from links.mocap.qualisys import QualisysSource

    # lockstep with nobody answering: each frame waits 10 ms for a setpoint, then goes
    sitl = start_sitl("--lockstep", "--lockstep-timeout", "0.01", "--mocap-body", BODY)
    return QualisysSource(sitl.endpoints.mocap_host, sitl.endpoints.mocap_port, BODY)


def _replay(start_sitl: Callable[..., SitlProcess], directory: Path) -> PoseSource:
    from links.mocap.replay import COLUMNS, ReplaySource

    path = directory / "flight.csv"
    rows = [(0.01 * i, 0.1 * i, 0.0, 0.4, 1.0, 0.0, 0.0, 0.0) for i in range(50)]
    path.write_text(",".join(COLUMNS) + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))
    return ReplaySource(path)


def _libmotioncapture(start_sitl: Callable[..., SitlProcess], directory: Path) -> PoseSource:
    from links.mocap.libmotioncapture import MotionCaptureSource

    options = {"rate": "100", "rigid_bodies": f"{BODY}(1,2,3,1,0,0,0)"}
    return MotionCaptureSource("mock", BODY, options)


POSE_SOURCES = [
    PoseBackend("qualisys", _qualisys),
    PoseBackend("replay", _replay),
    PoseBackend("libmotioncapture", _libmotioncapture, requires="motioncapture"),
]
