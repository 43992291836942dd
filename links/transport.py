"""Byte transports under a MAVLink link, from a connection string.

Connection strings (pymavlink's spelling):

- ``udpin:HOST:PORT`` (also ``udp:HOST:PORT``): listen on HOST:PORT and reply to
  whoever sent the last datagram (for a vehicle that sends to us, e.g. PX4's
  ``udpout`` or the SITL's ``--mavlink udpout:...``).
- ``udpout:HOST:PORT``: send to HOST:PORT from a free local port (for a vehicle that
  listens, e.g. the SITL's default ``udp:127.0.0.1:14550``; we speak first). The port
  is bound explicitly: on ``127.0.0.1`` when HOST is a loopback address (``localhost``
  too), so nothing off this machine can reach it; on every interface only for a
  vehicle configured off this machine (where an unbound sender would be bound anyway).
- ``tcp:HOST:PORT``: a TCP client.
- ``/dev/ttyXXX:BAUD`` or ``serial:/dev/ttyXXX:BAUD``: a serial port (through ``pyserial``,
  a dependency of the station).

UDP keeps datagram boundaries (:attr:`Transport.datagrams` is True): the link resets
its parser at each one, so a junk datagram cannot swallow the good ones after it
(one that starts with 0xFD would leave pymavlink's parser waiting for the length
its header declares). TCP and serial are byte streams.
"""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

from links.vehicle import LinkError

MAX_DATAGRAM = 65535


@dataclass(frozen=True)
class LinkAddress:
    """A parsed connection string: ``kind`` is udpin, udpout, tcp or serial."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_address(text: str) -> LinkAddress:
    """Parse a connection string; raises :class:`LinkError` naming a malformed one."""
    raw = text.strip()
    if raw.startswith("serial:"):
        raw = raw[len("serial:") :]
    if raw.startswith("/dev/") or raw.upper().startswith("COM"):
        device, sep, baud = raw.rpartition(":")
        if not sep or not baud.isdigit() or int(baud) <= 0:
            raise LinkError(
                f"serial address {text!r}: expected DEVICE:BAUD, e.g. /dev/ttyACM0:57600"
            )
        return LinkAddress("serial", device=device, baud=int(baud))
    parts = raw.split(":")
    kinds = {"udp": "udpin", "udpin": "udpin", "udpout": "udpout", "tcp": "tcp"}
    if len(parts) != 3 or parts[0] not in kinds or not parts[1]:
        raise LinkError(
            f"link address {text!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, "
            "tcp:HOST:PORT or /dev/DEVICE:BAUD"
        )
    try:
        port = int(parts[2])
    except ValueError:
        raise LinkError(f"link address {text!r}: port {parts[2]!r} is not a number") from None
    kind = kinds[parts[0]]
    if not (0 <= port <= 65535) or (port == 0 and kind != "udpin"):
        raise LinkError(f"link address {text!r}: port {port} is out of range")
    return LinkAddress(kind, host=parts[1], port=port)


def sender_bind_host(peer_host: str) -> str:
    """Where a UDP socket that sends to ``peer_host`` binds (see the module docstring).

    ``127.0.0.1`` when ``peer_host`` is, or resolves to, a loopback address; else
    ``0.0.0.0``, the peer having been configured off this machine. An unresolvable
    name keeps ``0.0.0.0`` (its writes then fail and return False).
    """
    try:
        loopback = ipaddress.ip_address(socket.gethostbyname(peer_host)).is_loopback
    except (OSError, ValueError):
        loopback = False
    return "127.0.0.1" if loopback else "0.0.0.0"


class Transport:
    """An open byte transport; see :func:`open_transport`."""

    datagrams: bool = False

    def fileno(self) -> int:
        """The descriptor to ``select`` on for reading."""
        raise NotImplementedError

    def read(self) -> list[bytes]:
        """Whatever is waiting (one item per datagram for UDP); [] when nothing is."""
        raise NotImplementedError

    def write(self, data: bytes) -> bool:
        """Send ``data``; False when there is nowhere to send it yet or the send failed."""
        raise NotImplementedError

    def close(self) -> None:
        """Close it (idempotent)."""
        raise NotImplementedError

    def local_address(self) -> str:
        """Where it is bound, ``HOST:PORT`` (``""`` for serial)."""
        return ""


class _SocketTransport(Transport):
    """What a transport over one socket (``self._sock``) does the same way."""

    _sock: socket.socket

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()

    def local_address(self) -> str:
        host, port = self._sock.getsockname()[:2]
        return f"{host}:{port}"


class UdpTransport(_SocketTransport):
    """UDP in (listen, reply to the last sender) or out (send to a fixed peer)."""

    datagrams = True

    def __init__(self, address: LinkAddress) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if address.kind == "udpin":
                self._sock.bind((address.host, address.port))
                self._peer: tuple[str, int] | None = None
                self._fixed = False
            else:
                self._sock.bind((sender_bind_host(address.host), 0))
                self._peer, self._fixed = (address.host, address.port), True
            self._sock.setblocking(False)
        except OSError as exc:
            self._sock.close()
            raise LinkError(f"link address {address}: {exc.strerror or exc}") from exc

    def read(self) -> list[bytes]:
        out = []
        while True:
            try:
                data, peer = self._sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:  # ICMP port unreachable after a send to a closed port
                continue
            if not self._fixed:
                self._peer = peer
            out.append(data)

    def write(self, data: bytes) -> bool:
        if self._peer is None:
            return False
        try:
            self._sock.sendto(data, self._peer)
        except OSError:
            return False
        return True


class TcpTransport(_SocketTransport):
    """A TCP client connected within ``timeout_s``."""

    def __init__(self, address: LinkAddress, timeout_s: float) -> None:
        try:
            self._sock = socket.create_connection(
                (address.host, address.port), timeout=max(0.01, timeout_s)
            )
        except OSError as exc:
            raise LinkError(f"link address {address}: {exc.strerror or exc}") from exc
        self._sock.setblocking(False)

    def read(self) -> list[bytes]:
        try:
            data = self._sock.recv(MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            return []
        return [data] if data else []

    def write(self, data: bytes) -> bool:
        try:
            self._sock.sendall(data)
        except OSError:
            return False
        return True


class SerialTransport(Transport):
    """A serial port through ``pyserial``."""

    def __init__(self, address: LinkAddress) -> None:
        try:
            import serial  # a dependency, imported only for serial links
        except ImportError:
            raise LinkError(
                f"serial link {address}: pyserial is not installed (pip install pyserial)"
            ) from None
        try:
            self._port = serial.Serial(address.device, address.baud, timeout=0)
        except (OSError, serial.SerialException) as exc:
            raise LinkError(f"serial link {address}: {exc}") from exc

    def fileno(self) -> int:
        return self._port.fileno()

    def read(self) -> list[bytes]:
        data = self._port.read(self._port.in_waiting or 1)
        return [bytes(data)] if data else []

    def write(self, data: bytes) -> bool:
        try:
            self._port.write(data)
        except OSError:
            return False
        return True

    def close(self) -> None:
        self._port.close()


def open_transport(address: LinkAddress, timeout_s: float) -> Transport:
    """Open the transport for ``address`` (TCP connects within ``timeout_s``)."""
    if address.kind in ("udpin", "udpout"):
        return UdpTransport(address)
    if address.kind == "tcp":
        return TcpTransport(address, timeout_s)
    return SerialTransport(address)
