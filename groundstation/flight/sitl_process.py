"""The bundled SITL vehicle as a child process on free loopback ports.

``gs run --sitl`` starts ``python -m sitl`` with port 0 for MAVLink and mocap, reads the
``SITL READY ...`` line it prints once every socket is bound, and learns the real ports
from it, so two runs can share a machine. :class:`SitlProcess` is a context manager that
always stops the child (SIGTERM, then SIGKILL after a grace), also on an exception.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass


class SitlError(RuntimeError):
    """The SITL child did not start, or died; the message carries its last output."""


@dataclass(frozen=True)
class SitlEndpoints:
    """Where the running SITL listens (from its READY line)."""

    mavlink_url: str  # for the station: "udpout:127.0.0.1:PORT"; a Crazyflie's cflib URI
    mocap_host: str
    mocap_port: int
    fields: dict[str, str]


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
        kind, host, port = uri.split(":")
        station = {"udp": "udpout", "udpout": "udpin"}[kind]
        mocap_host, mocap_port = fields["mocap"].rsplit(":", 1)
        return SitlEndpoints(f"{station}:{host}:{int(port)}", mocap_host, int(mocap_port), fields)
    except (KeyError, StopIteration, ValueError) as exc:
        raise SitlError(f"cannot read the SITL's endpoints from {line.strip()!r}") from exc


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
        self.process: subprocess.Popen[bytes] | None = None
        self.endpoints: SitlEndpoints | None = None
        # Files, not pipes: a child that writes more than a pipe holds would block.
        self._stdout = tempfile.TemporaryFile()
        self._stderr = tempfile.TemporaryFile()

    def __enter__(self) -> SitlProcess:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def start(self) -> SitlEndpoints:
        """Start the child and wait for its READY line."""
        args = [sys.executable, "-m", "sitl", "--exit-with-parent"]
        if not _has_option(self.options, "--mavlink"):
            args += ["--mavlink", "udp:127.0.0.1:0"]
        if not _has_option(self.options, "--mocap-port"):
            args += ["--mocap-port", "0"]
        args += self.options
        self.process = subprocess.Popen(
            args,
            stdin=subprocess.DEVNULL,
            stdout=self._stdout,
            stderr=self._stderr,
            start_new_session=True,  # a Ctrl-C at the terminal reaches the station only
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        line = self._read_line(self.ready_timeout_s)
        self.endpoints = parse_ready_line(line)
        return self.endpoints

    def alive(self) -> bool:
        """Whether the child is still running."""
        return self.process is not None and self.process.poll() is None

    def stop(self, grace_s: float = 5.0) -> int | None:
        """SIGTERM, then SIGKILL after ``grace_s``; returns the exit code (idempotent)."""
        proc = self.process
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(grace_s)
        return proc.returncode

    def stderr_tail(self, size: int = 2000) -> str:
        """The last ``size`` characters the child wrote to standard error."""
        self._stderr.seek(0, os.SEEK_END)
        self._stderr.seek(max(0, self._stderr.tell() - size))
        return self._stderr.read().decode(errors="replace")

    def _read_line(self, timeout_s: float) -> str:
        assert self.process is not None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._stdout.seek(0)
            text = self._stdout.read().decode(errors="replace")
            if "\n" in text:
                return text.split("\n", 1)[0]
            if self.process.poll() is not None:
                break
            time.sleep(0.02)  # polling a file for the child's first line
        self.stop()
        raise SitlError(
            f"the SITL did not get ready within {timeout_s} s: {self.stderr_tail().strip()}"
        )


def _has_option(options: Sequence[str], name: str) -> bool:
    """Whether ``name`` is among ``options`` (``--name VALUE`` or ``--name=VALUE``)."""
    return any(o == name or o.startswith(name + "=") for o in options)
