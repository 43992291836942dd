"""The vehicle as a process: READY line with the real ports, SIGTERM/SIGINT end it cleanly,
and configuration errors that name the bad key."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import pytest

from groundstation.child_process import ChildProcess
from sitl.config import SitlConfigError, load_config
from tests.support.raw_gcs import RawGcs
from tests.support.waits import WAIT_S

ROOT = Path(__file__).resolve().parents[2]


def _start(*args: str) -> ChildProcess:
    """``python -m ARGS``, the way the station starts its children (own session, files)."""
    command = [sys.executable, "-m", *args]
    return ChildProcess(command, name=" ".join(args[:2]), env={"PYTHONPATH": str(ROOT)}).start()


def _ready(proc: ChildProcess) -> dict[str, str]:
    line = proc.read_line(WAIT_S)
    assert line.startswith("SITL READY "), (line, proc.stderr_tail())
    return dict(field.split("=", 1) for field in line.split()[2:])


@pytest.mark.parametrize(
    "entry,signum",
    [
        (("sitl",), signal.SIGTERM),
        (("groundstation", "sitl"), signal.SIGINT),
    ],
)
def test_ready_line_then_clean_exit_on_signal(entry, signum):
    proc = _start(
        *entry,
        "--profile",
        "ideal",
        "--mavlink",
        "udp:127.0.0.1:0",
        "--mocap-port",
        "0",
        "--lockstep",
    )
    try:
        fields = _ready(proc)
        kind, host, port = fields["mavlink"].split(":")
        assert (kind, host) == ("udp", "127.0.0.1") and int(port) > 0
        assert fields["mocap"].startswith("127.0.0.1:") and fields["clock"] == "lockstep"
        gcs = RawGcs(int(port))
        try:
            gcs.wait_for("HEARTBEAT", poke=gcs.heartbeat)
        finally:
            gcs.close()
        proc.send_signal(signum)
        assert proc.wait(WAIT_S) == 0
    finally:
        proc.kill()


def test_bad_option_is_a_one_line_error_with_exit_code_2(tmp_path):
    bad = tmp_path / "sitl.toml"
    bad.write_text("profile = 'ideal'\n[mocap]\nrate = 100\n")
    proc = _start("sitl", "--config", str(bad))
    assert proc.wait(WAIT_S) == 2
    assert "mocap.rate" in proc.stderr() and proc.stdout() == ""


def test_config_file_loads_and_unknown_keys_are_named(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text(
        "profile = 'ideal'\nlockstep = true\nmavlink = ['udp:127.0.0.1:0']\n"
        "[mocap]\nport = 0\ndropouts = [[1.0, 0.5]]\n"
        "[faults]\nmavlink_loss = 0.1\nwind_ned = [1, 0, 0]\n"
    )
    config = load_config(good)
    assert config.profile == "ideal" and config.mocap.dropouts == ((1.0, 0.5),)
    assert config.faults.wind_ned == (1.0, 0.0, 0.0)
    for text, key in [
        ("speed = 'fast'\n", "speed"),
        ("[wind]\nx = 1\n", "wind"),
        ("[faults]\nmavlink_loss = 2.0\n", "faults.mavlink_loss"),
        ("profile = 'hexa'\n", "profile"),
    ]:
        path = tmp_path / "bad.toml"
        path.write_text(text)
        with pytest.raises(SitlConfigError, match=key):
            load_config(path)


def test_a_renamed_config_key_names_its_new_name(tmp_path):
    path = tmp_path / "old.toml"
    path.write_text("[mocap]\nbody_name = 'cf2'\n")
    with pytest.raises(SitlConfigError, match=r"'mocap.body_name' is now 'mocap.body'"):
        load_config(path)
    path.write_text("[mocap]\nbody = 'cf2'\n")
    assert load_config(path).mocap.body == "cf2"
