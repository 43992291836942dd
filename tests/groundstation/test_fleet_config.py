"""The fleet file: [[vehicle]] tables over shared sections; errors name the vehicle and key."""

from __future__ import annotations

import re

import numpy as np
import pytest

from controllers.references import get_reference
from groundstation.cli.main import main
from groundstation.config import ConfigError, StationConfig, config_from_dict, load_config
from groundstation.config.fleet_file import fleet_from_dict, is_fleet_file, load_fleet
from groundstation.controller_factory import input_limits
from groundstation.flight.segments import SegmentFactory
from groundstation.flight.sitl_process import (
    SitlError,
    SitlVehicle,
    parse_fleet_vehicles,
    parse_ready_line,
)

FLEET = """
[controller]
set = "yaw"

[reference]
name = "ref3"

[fleet]
min_separation_m = 0.4
on_failsafe = "land"

[[vehicle]]
name = "v1"

[[vehicle]]
name = "v2"
offset_m = [1.0, 0.0, 0.0]
set = "sv"
thrust_max = 15.0
[vehicle.safety]
pose_timeout_s = 0.5

[[vehicle]]
name = "v3"
body = "cf3"
system_id = 7
reference = "ref1"
controller = "pwampc"
url = "udpout:127.0.0.1:14600"
"""


def test_an_unreadable_fleet_file_is_refused_naming_it_and_why(tmp_path):
    missing = tmp_path / "missing.toml"
    with pytest.raises(
        ConfigError, match=rf"cannot read fleet file {re.escape(str(missing))}: No such file"
    ):
        load_fleet(missing)
    broken = tmp_path / "broken.toml"
    broken.write_text('[[vehicle]]\nname = "v1\n')
    with pytest.raises(
        ConfigError, match=rf"fleet file {re.escape(str(broken))} is not valid TOML: "
    ):
        load_fleet(broken)


def test_vehicles_take_the_shared_sections_and_override_them(tmp_path):
    path = tmp_path / "fleet.toml"
    path.write_text(FLEET)
    assert is_fleet_file(path)
    fleet = load_fleet(path)
    assert fleet.names == ["v1", "v2", "v3"]
    v1, v2, v3 = (v.config for v in fleet.vehicles)
    assert fleet.shared.fleet.min_separation_m == 0.4 and v1.fleet.on_failsafe == "land"
    # shared defaults, and the table's own position as its system id
    assert (v1.reference.name, v1.controller.set, v1.vehicle.system_id) == ("ref3", "yaw", 1)
    assert (v1.mocap.body, v1.safety.pose_timeout_s) == (
        "v1",
        StationConfig().safety.pose_timeout_s,
    )
    # per-vehicle keys and a whole section overridden
    assert (v2.controller.set, v2.vehicle.thrust_max, v2.vehicle.system_id) == ("sv", 15.0, 2)
    assert v2.safety.pose_timeout_s == 0.5 and fleet.vehicles[1].offset_m == (1.0, 0.0, 0.0)
    assert (v3.mocap.body, v3.vehicle.system_id, v3.reference.name) == ("cf3", 7, "ref1")
    assert (v3.controller.name, v3.link.url) == ("pwampc", "udpout:127.0.0.1:14600")
    assert v3.controller.set == "yaw" and v3.link.backend == "pymavlink"


def test_a_single_vehicle_file_loads_unchanged_and_a_fleet_file_is_not_one(tmp_path):
    single = tmp_path / "one.toml"
    single.write_text('[vehicle]\nsystem_id = 3\n[reference]\nname = "ref2"\n')
    config = load_config(single)
    assert config.vehicle.system_id == 3 and config.reference.name == "ref2"
    assert not is_fleet_file(single)
    fleet = tmp_path / "fleet.toml"
    fleet.write_text(FLEET)
    with pytest.raises(ConfigError, match=r"fleet file .*gs run --fleet"):
        load_config(fleet)


@pytest.mark.parametrize(
    ("tables", "message"),
    [
        (
            [{"name": "v1"}, {"name": "v2", "bdoy": "x"}],
            'vehicle "v2": unknown key "bdoy"; known: backend, body,',
        ),
        ([{"name": "v1"}, {"name": "v1"}], 'vehicle "v1": key "name" = \'v1\' is also vehicle #1'),
        (
            [{"name": "a", "body": "b"}, {"name": "b"}],
            'vehicle "b": key "body" = \'b\' is also vehicle #1\'s \\("a"\\)',
        ),
        (
            [{"name": "a", "system_id": 2}, {"name": "b"}],
            'vehicle "b": key "system_id" = 2 is also vehicle #1',
        ),
        ([{"name": "v1", "set": "q"}], 'vehicle "v1": key "set" = \'q\': choose one of sv,'),
        ([{"name": "v1", "offset_m": [1, 2]}], 'vehicle "v1": key "offset_m" .*3 entries'),
        ([{"name": "v1", "offset_m": [1, 2, "x"]}], 'vehicle "v1": key "offset_m"'),
        (
            [{"name": "v1", "thrust_max": 1.0}],
            'vehicle "v1": key "thrust_max" = 1.0: must exceed g',
        ),
        ([{"name": "v1", "system_id": 300}], 'vehicle "v1": key "system_id" = 300'),
        (
            [{"name": "v1", "controller": {"sett": "sv"}}],
            r'vehicle "v1": unknown key \[controller\].sett',
        ),
        (
            [{"name": "v1", "safety": {"pose_timeout_s": -1}}],
            r'vehicle "v1": \[safety\].pose_timeout_s = -1.0: must be a positive',
        ),
        ([{"name": "v1", "log": {"dir": "x"}}], 'vehicle "v1": unknown key "log"'),
        ([{"body": "x"}], r'\[\[vehicle\]\] #1: key "name" = None'),
        ([{"name": "v 1"}], r'vehicle "v 1": key "name" = \'v 1\': give a name'),
        (["v1"], r"\[\[vehicle\]\] #1 must be a table"),
        ([], r"at least one \[\[vehicle\]\]"),
    ],
)
def test_a_bad_fleet_file_is_refused_naming_the_vehicle_and_the_key(tables, message):
    with pytest.raises(ConfigError, match=message):
        fleet_from_dict({"vehicle": tables})


def test_a_bad_fleet_section_is_refused_naming_the_key():
    with pytest.raises(ConfigError, match=r"\[fleet\].on_failsafe = 'stay'"):
        fleet_from_dict({"vehicle": [{"name": "v1"}], "fleet": {"on_failsafe": "stay"}})
    with pytest.raises(ConfigError, match=r"\[fleet\].min_separation_m = 0.0"):
        config_from_dict({"fleet": {"min_separation_m": 0.0}})


def test_gs_run_refuses_a_bad_fleet_file_with_exit_2_naming_vehicle_and_key(tmp_path, capsys):
    path = tmp_path / "fleet.toml"
    path.write_text('[[vehicle]]\nname = "v1"\n[[vehicle]]\nname = "v2"\nbdoy = "v2"\n')
    assert main(["run", "--fleet", str(path), "--sitl", "--lockstep"]) == 2
    err = capsys.readouterr().err
    assert 'vehicle "v2": unknown key "bdoy"' in err and len(err.strip().splitlines()) == 1


def test_an_offset_moves_the_reference_and_nothing_else():
    config = StationConfig().replace("reference", name="ref3")
    limits = input_limits(config)
    plain = SegmentFactory(config, limits, None)
    moved = SegmentFactory(config, limits, None, (1.0, -0.5, 0.25))
    base = get_reference("ref3")
    t = np.linspace(0.0, base.duration_s, 37)
    a, b = plain.reference.sample(t), moved.reference.sample(t)
    np.testing.assert_allclose(b.position - a.position, np.tile([1.0, -0.5, 0.25], (37, 1)))
    np.testing.assert_array_equal(b.velocity, a.velocity)
    np.testing.assert_array_equal(b.acceleration, a.acceleration)
    assert moved.preset == plain.preset and moved.sample_time_s == plain.sample_time_s
    assert plain.reference is not moved.reference and plain.reference.name == "ref3"


def test_the_fleet_sitls_ready_line_gives_every_vehicles_endpoint_and_system_id():
    line = (
        "SITL READY mavlink=udp:127.0.0.1:40001 mocap=127.0.0.1:22223 profile=crazyflie "
        "clock=lockstep seed=0 vehicles=v1@udp:127.0.0.1:40001#1,cf2@udp:127.0.0.1:40002#2"
    )
    ep = parse_ready_line(line)
    assert ep.mavlink_url == "udpout:127.0.0.1:40001"
    assert ep.vehicles == (
        SitlVehicle("v1", "udpout:127.0.0.1:40001", 1),
        SitlVehicle("cf2", "udpout:127.0.0.1:40002", 2),
    )
    assert parse_ready_line(line.split(" vehicles=")[0]).vehicles == ()
    with pytest.raises(SitlError, match="'v3@udp:127.0.0.1:9' of the SITL's vehicles="):
        parse_fleet_vehicles("v3@udp:127.0.0.1:9")
