"""The SITL's fault knobs used by this folder: parsed, validated, and doing what they say."""

from __future__ import annotations

import argparse
import math

import pytest

from sitl.cli import add_arguments, config_from_args
from sitl.config import SitlConfig, SitlConfigError, config_from_mapping
from sitl.mavlink_endpoint import MavlinkEndpoint, parse_uri


def parse(*argv: str) -> SitlConfig:
    """The SITL's configuration for command-line options ``argv``."""
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return config_from_args(parser.parse_args(list(argv)))


def test_the_knobs_reach_the_configuration() -> None:
    config = parse(
        "--mocap-glitch",
        "9:0.045:nan",
        "--mocap-glitch",
        "10:0.05:jump",
        "--mavlink-blackout",
        "9:2",
    )
    assert config.mocap.glitches == ((9.0, 0.045, "nan"), (10.0, 0.05, "jump"))
    assert config.faults.mavlink_blackouts == ((9.0, 2.0),)


@pytest.mark.parametrize(
    "argv",
    [
        ("--mocap-glitch", "9:0.1:smoke"),
        ("--mocap-glitch", "9:0.1"),
        ("--mavlink-blackout", "9"),
        ("--mavlink-blackout", "3:0"),
    ],
)
def test_a_bad_knob_is_a_usage_error(argv, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        parse(*argv)
    assert exc.value.code == 2 and argv[1] in capsys.readouterr().err


def test_the_toml_keys_are_validated() -> None:
    ok = config_from_mapping(
        {"mocap": {"glitches": [[1.0, 0.1, "jump"]]}, "faults": {"mavlink_blackouts": [[2.0, 1.0]]}}
    )
    assert ok.mocap.glitches == ((1.0, 0.1, "jump"),)
    with pytest.raises(SitlConfigError, match="mocap.glitches"):
        config_from_mapping({"mocap": {"glitches": [[1.0, 0.1, "smoke"]]}})
    with pytest.raises(SitlConfigError, match="faults.mavlink_blackouts"):
        config_from_mapping({"faults": {"mavlink_blackouts": [[2.0, 0.0]]}})


def test_a_blackout_drops_both_ways_and_counts() -> None:
    link = MavlinkEndpoint([parse_uri("udp:127.0.0.1:0")], blackouts=[(1.0, 2.0)])
    try:
        assert not link.blacked_out(0.999) and link.blacked_out(1.0)
        assert link.blacked_out(2.999) and not link.blacked_out(3.0)
        link.send(link.encoder.heartbeat_encode(2, 12, 0, 0, 0), 1.5)
        assert link.stats.blackout_out == 1 and link.stats.datagrams_out == 0
    finally:
        link.close()


def test_a_delayed_datagram_is_due_at_its_whole_microsecond() -> None:
    """The event loop asks at ``ceil(due * 1e6) * 1e-6``, which can be a rounding error
    below ``due``; the datagram must still go (it used to spin the SITL for ever)."""
    link = MavlinkEndpoint([parse_uri("udp:127.0.0.1:0")], latency_s=0.05)
    try:
        now = next(
            i * 1e-4
            for i in range(10_000)
            if math.ceil((i * 1e-4 + 0.05) * 1e6) * 1e-6 < i * 1e-4 + 0.05
        )
        link.send(link.encoder.heartbeat_encode(2, 12, 0, 0, 0), now)
        due = link.next_due_s()
        assert due is not None
        link.flush_due(math.ceil(due * 1e6) * 1e-6)
        assert link.next_due_s() is None
    finally:
        link.close()
