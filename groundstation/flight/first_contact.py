"""First contact with a real system: what to tell the operator when the link or the pose
source cannot be opened.

Each failure is one line that names the configuration key and its value, says what went
wrong, and what to check, e.g.::

    [link].url = "tcp:127.0.0.1:9": connection refused; is the vehicle's MAVLink TCP
    server running, on that port?

The cause is read from the exception's chain (the ``OSError`` behind a
:class:`links.vehicle.LinkError`, pyserial's ``SerialException`` being one), by its
``errno``, so the wording does not depend on the platform's message text.
"""

from __future__ import annotations

import errno
import json
import socket

from groundstation.config import LinkConfig, MocapConfig
from links.mocap.pose import MocapBodyError
from links.transport import parse_address
from links.vehicle import LinkError

_LINK_CAUSES: dict[tuple[str, int], tuple[str, str]] = {
    ("tcp", errno.ECONNREFUSED): (
        "connection refused",
        "is the vehicle's MAVLink TCP server running, on that port?",
    ),
    ("tcp", errno.ETIMEDOUT): ("no answer", "is the host reachable from this machine?"),
    ("tcp", errno.EHOSTUNREACH): ("host unreachable", "is this machine on the vehicle's network?"),
    ("tcp", errno.ENETUNREACH): (
        "network unreachable",
        "is this machine on the vehicle's network?",
    ),
    ("serial", errno.ENOENT): (
        "no such device",
        "is the radio or the autopilot plugged in (ls /dev/serial/by-id)?",
    ),
    ("serial", errno.EACCES): (
        "permission denied",
        "is your user in the dialout group (sudo usermod -aG dialout $USER, then log in again)?",
    ),
    ("serial", errno.EBUSY): (
        "the device is busy",
        "is another program (QGroundControl, MAVProxy) using it?",
    ),
    ("udpin", errno.EADDRINUSE): (
        "the port is in use",
        "is another ground station (QGroundControl, MAVProxy) listening on it?",
    ),
    ("udpin", errno.EADDRNOTAVAIL): (
        "not an address of this machine",
        "listen on 0.0.0.0 or on one of this machine's addresses",
    ),
}

_OPEN_HINTS = {
    "udpin": "is the address one of this machine's, and the port free?",
    "udpout": "is the host name right?",
    "tcp": "is the vehicle's MAVLink TCP server running, on that port?",
    "serial": "is the radio or the autopilot plugged in (ls /dev/serial/by-id), and is your "
    "user in the dialout group?",
}
"""What to check when a link did not open and the cause carries no ``errno`` (MAVSDK's
errors)."""

_SILENT_HINTS = {
    "udpin": "is the vehicle on, and sending MAVLink to this port?",
    "udpout": "is the vehicle on, and listening for MAVLink at that address?",
    "tcp": "is the vehicle on, and its MAVLink TCP server running on that port?",
    "serial": "is the vehicle on, is MAVLink enabled on that port, and is the baud rate right?",
}


def quoted(value: object) -> str:
    """``value`` as it is written in the TOML file (strings in double quotes)."""
    return json.dumps(value) if isinstance(value, str) else str(value)


def _kind(url: str) -> str:
    try:
        return parse_address(url).kind
    except LinkError:
        return "malformed"


def link_open_failure(link: LinkConfig, exc: BaseException) -> str:
    """The line for a link that could not be opened (``exc``: a :class:`LinkError`)."""
    key = f"[link].url = {quoted(link.url)}"
    cause = exc.__cause__
    if isinstance(cause, socket.gaierror):
        return f"{key}: cannot resolve the host name ({cause.strerror}); is it spelled right?"
    if isinstance(cause, TimeoutError) and cause.errno is None:
        return (
            f"{key}: no answer within {link.connect_timeout_s} s ([link].connect_timeout_s); "
            "is the host reachable from this machine?"
        )
    if isinstance(cause, OSError) and cause.errno is not None:
        known = _LINK_CAUSES.get((_kind(link.url), cause.errno))
        if known is not None:
            return f"{key}: {known[0]}; {known[1]}"
        return f"{key}: {cause.strerror or cause}"
    hint = _OPEN_HINTS.get(_kind(link.url))
    return f"{key}: {exc}" if hint is None or "pip install" in str(exc) else f"{key}: {exc}; {hint}"


def link_silent(link: LinkConfig) -> str:
    """The line for a link that opened but heard no vehicle HEARTBEAT in time."""
    hint = _SILENT_HINTS.get(_kind(link.url), "is the vehicle on?")
    return (
        f"[link].url = {quoted(link.url)}: no vehicle HEARTBEAT within "
        f"{link.connect_timeout_s} s ([link].connect_timeout_s); {hint}"
    )


def mocap_open_failure(mocap: MocapConfig, exc: BaseException) -> str:
    """The line for a pose source that could not be made or connected (``exc``: a
    :class:`links.mocap.pose.MocapError`)."""
    if isinstance(exc, MocapBodyError):
        names = ", ".join(quoted(n) for n in exc.available) or "none"
        return (
            f"[mocap].body = {quoted(mocap.body)}: {_system(mocap)} has no rigid body of that "
            f"name (it has {names}); is the body defined, and named so, in its project?"
        )
    if mocap.source == "replay":
        return f"[mocap].replay_file = {quoted(mocap.replay_file)}: {exc}"
    if mocap.source == "motioncapture" and "pip install" in str(exc):
        return f"[mocap].source = {quoted(mocap.source)}: {exc}"
    return f"{_where(mocap)}: {exc}; {_mocap_hint(mocap)}"


def mocap_silent(mocap: MocapConfig, why: str | None) -> str:
    """The line for a pose source whose connect returned False (``why``: its last error)."""
    if mocap.source == "replay":
        return f"[mocap].replay_file = {quoted(mocap.replay_file)}: no poses in it"
    what = why or f"no connection within {mocap.connect_timeout_s} s"
    return f"{_where(mocap)}: {what}; {_mocap_hint(mocap)}"


def _system(mocap: MocapConfig) -> str:
    if mocap.source == "qualisys":
        return f"QTM at {mocap.host}:{mocap.port}"
    return f"{mocap.system_type} at {mocap.host}"


def _where(mocap: MocapConfig) -> str:
    if mocap.source == "qualisys":
        return f"[mocap].host = {quoted(mocap.host)}, [mocap].port = {mocap.port}"
    return f"[mocap].system_type = {quoted(mocap.system_type)}, [mocap].host = {quoted(mocap.host)}"


def _mocap_hint(mocap: MocapConfig) -> str:
    if mocap.source == "qualisys":
        return "is QTM running with real-time output on, at that address and port (22223)?"
    return f"is the {mocap.system_type} server running, and reachable from this machine?"
