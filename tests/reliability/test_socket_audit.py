"""Every inet socket of a running ``gs run --sitl`` and of its SITL is bound to loopback.

The in-process bind audit (``tests/support/audit.py``) sees the test process only; the main
test here looks at the two real processes from outside, while both are alive: each
socket descriptor in ``/proc/<pid>/fd`` is matched by inode against the kernel's tables
(``/proc/net/{tcp,tcp6,udp,udp6}``), and every local address must be loopback. The
others pin the explicit binds of the two ``udpout`` senders (station and SITL): a
loopback peer, by address or by name, gets a loopback socket.
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import signal
import struct
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from groundstation.child_process import ChildProcess
from groundstation.operator.client import ControlClient
from links.transport import UdpTransport, parse_address
from sitl.mavlink_endpoint import MavlinkEndpoint, parse_uri
from tests.support.processes import start_station

CONNECT_TIMEOUT_S = 30.0
READY_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 30.0
TABLES = ("tcp", "tcp6", "udp", "udp6")


@dataclass(frozen=True)
class InetSocket:
    """One inet socket a process holds."""

    pid: int
    table: str
    local: str
    port: int
    remote: str

    @property
    def loopback(self) -> bool:
        address = ipaddress.ip_address(self.local)
        mapped = getattr(address, "ipv4_mapped", None)
        return address.is_loopback or (mapped is not None and mapped.is_loopback)

    def __str__(self) -> str:
        return f"pid {self.pid} {self.table} {self.local}:{self.port} -> {self.remote}"


def decode_address(text: str) -> tuple[str, int]:
    """``/proc/net``'s ``0100007F:3039`` (words in host byte order) as ``(host, port)``."""
    hex_host, hex_port = text.split(":")
    words = [int(hex_host[i : i + 8], 16) for i in range(0, len(hex_host), 8)]
    raw = struct.pack(f"={len(words)}I", *words)  # 4 bytes for IPv4, 16 for IPv6
    return str(ipaddress.ip_address(raw)), int(hex_port, 16)


def kernel_sockets() -> dict[int, tuple[str, str, int, str]]:
    """Every inet socket of this network namespace by inode: ``(table, host, port, remote)``."""
    out = {}
    for table in TABLES:
        path = Path("/proc/net") / table
        if not path.exists():  # no IPv6 in this kernel
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            host, port = decode_address(fields[1])
            remote_host, remote_port = decode_address(fields[2])
            out[int(fields[9])] = (table, host, port, f"{remote_host}:{remote_port}")
    return out


def socket_inodes(pid: int) -> set[int]:
    """The inodes of the sockets process ``pid`` holds open."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[len("socket:[") : -1]))
    return inodes


def inet_sockets(pid: int) -> list[InetSocket]:
    """The inet sockets process ``pid`` holds (unix sockets are left out)."""
    table = kernel_sockets()
    return [
        InetSocket(pid, *table[inode]) for inode in sorted(socket_inodes(pid)) if inode in table
    ]


def children(pid: int) -> list[int]:
    """The child processes of ``pid``, from every thread's ``children`` list."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out.extend(int(c) for c in (task / "children").read_text().split())
        except OSError:  # the thread ended meanwhile
            continue
    return out


@pytest.fixture
def socket_dir() -> Iterator[Path]:
    # a short path: sun_path holds 104-108 bytes, pytest's tmp_path can be long
    with tempfile.TemporaryDirectory(prefix="gs-sa-", dir="/tmp") as d:
        yield Path(d)


def cmdline(pid: int) -> bytes | None:
    """The command line of process ``pid``; None once it is gone."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return None


def stop(proc: ChildProcess) -> None:
    """End the run as an operator would (SIGINT), by force if it does not end."""
    proc.send_signal(signal.SIGINT)
    if proc.wait(STOP_TIMEOUT_S) is None:
        proc.kill()


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost"])
def test_the_stations_udpout_socket_binds_to_loopback_for_a_loopback_vehicle(host):
    transport = UdpTransport(parse_address(f"udpout:{host}:14550"))
    try:
        assert transport.local_address().startswith("127.0.0.1:")
    finally:
        transport.close()


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost"])
def test_the_sitls_udpout_socket_binds_to_loopback_for_a_loopback_peer(host):
    endpoint = MavlinkEndpoint([parse_uri(f"udpout:{host}:14540")])
    try:
        [sock] = endpoint.sockets
        assert sock.getsockname()[0] == "127.0.0.1"
    finally:
        endpoint.close()


@pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="reads /proc/<pid>/fd and /proc/net (Linux)"
)
@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_a_station_and_its_sitl_bind_every_inet_socket_to_loopback(socket_dir, tmp_path, backend):
    if backend == "mavsdk":
        pytest.importorskip("mavsdk.asyncio", reason="the MAVSDK backend needs mavsdk>=4")
    path = socket_dir / "c.sock"
    args = ["run", "--sitl", "--manual", "--quiet", "--link-backend", backend]
    station = start_station([*args, "--log-dir", tmp_path, "--control-socket", path])
    client = ControlClient(path)
    sitls: dict[int, bytes | None] = {}
    try:
        client.connect(CONNECT_TIMEOUT_S)
        ready = client.wait_for(
            lambda s: s.link.connected and s.mocap.pose_age_s is not None,
            READY_TIMEOUT_S,
        )
        assert ready is not None, "the station never had both its link and its mocap"
        sitls = {pid: cmdline(pid) for pid in children(station.pid)}
        assert len(sitls) == 1, f"the station should have one child, its SITL: {sitls}"
        held = {pid: inet_sockets(pid) for pid in [station.pid, *sitls]}
        listing = "\n".join(str(s) for sockets in held.values() for s in sockets)
        print(listing)
        for pid, sockets in held.items():
            tables = {s.table for s in sockets}
            assert {"udp", "tcp"} <= tables, f"pid {pid} has no UDP and TCP socket:\n{listing}"
        off = [s for sockets in held.values() for s in sockets if not s.loopback]
        assert not off, "inet sockets bound off loopback:\n" + "\n".join(map(str, off))
    finally:
        client.close()
        stop(station)
        for pid, started_as in sitls.items():  # the station stops its SITL; make sure
            if started_as is not None and cmdline(pid) == started_as:  # the same process
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
