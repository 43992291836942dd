"""Where the control socket lives, and binding it safely (mode 0600, private directory)."""

from __future__ import annotations

import os
import socket
import stat
from pathlib import Path


class ControlSocketError(RuntimeError):
    """The control socket cannot be served at that path; the message says why."""


def default_socket_path(pid: int | None = None) -> Path:
    """A per-run path: ``$XDG_RUNTIME_DIR/fbmpc-gs/run-PID.sock``, else under ``/tmp``.

    The directory is made private (0700) when created here; ``gs tui --attach`` can
    find a running flight by globbing ``run-*.sock`` in it.
    """
    base = os.environ.get("XDG_RUNTIME_DIR")
    directory = Path(base) / "fbmpc-gs" if base else Path("/tmp") / f"fbmpc-gs-{os.getuid()}"
    return directory / f"run-{os.getpid() if pid is None else pid}.sock"


def socket_path(choice: str) -> Path | str | None:
    """Where ``--control-socket CHOICE`` serves: None for ``off``, the per-run path
    (:func:`default_socket_path`) for ``auto``, else the path given."""
    if choice == "off":
        return None
    return default_socket_path() if choice == "auto" else choice


def bind_socket(path: Path) -> socket.socket:
    """A listening Unix socket at ``path``, mode 0600, its directory private if new.

    Raises
    ------
    ControlSocketError
        The path is too long, its directory writable by anyone, something else is
        there, another process serves it, or the bind failed.
    """
    if len(os.fsencode(path)) >= 104:  # sun_path is 104 bytes on macOS, 108 on Linux
        raise ControlSocketError(f"control socket path too long ({path})")
    directory = path.parent
    if not directory.exists():
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    mode = directory.stat().st_mode
    if mode & 0o002 and not mode & stat.S_ISVTX:
        raise ControlSocketError(f"{directory} is writable by anyone: not for a socket")
    if path.exists() or path.is_symlink():
        if not stat.S_ISSOCK(path.lstat().st_mode):
            raise ControlSocketError(f"{path} exists and is not a socket")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        probe.settimeout(0.5)
        try:
            probe.connect(str(path))
        except OSError:
            path.unlink()  # stale: nobody serves it
        else:
            raise ControlSocketError(f"{path} is served by another process")
        finally:
            probe.close()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.bind(str(path))
        os.chmod(path, 0o600)
        sock.listen(8)
    except OSError as exc:
        sock.close()
        raise ControlSocketError(f"cannot serve the control socket at {path}: {exc}") from exc
    return sock


__all__ = ["ControlSocketError", "bind_socket", "default_socket_path"]
