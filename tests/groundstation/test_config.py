"""The TOML configuration: defaults fly, errors name the key and value, the default file loads."""

import pytest

from groundstation.cli.main import main
from groundstation.config import ConfigError, StationConfig, config_from_dict, load_config


def test_the_commented_default_file_loads_back_to_the_defaults(tmp_path, capsys):
    assert main(["config", "--print-default"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "default.toml"
    path.write_text(text)
    assert load_config(path) == StationConfig()
    assert "# deg, phi_max" in text  # every key carries its comment


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"nope": {}}, "unknown section [nope]"),
        ({"safety": {"pose_timeout": 1.0}}, "unknown key [safety].pose_timeout"),
        ({"safety": {"pose_timeout_s": -1.0}}, "[safety].pose_timeout_s = -1.0"),
        ({"vehicle": {"roll_max_deg": 95}}, "[vehicle].roll_max_deg = 95.0"),
        ({"vehicle": {"thrust_max": 9.0}}, "must exceed g"),
        ({"controller": {"name": "lqr"}}, "[controller].name = 'lqr'"),
        ({"controller": {"offset_free": "yes"}}, "must be true or false"),
        ({"safety": {"geofence_min_m": [0, 0]}}, "must have 3 entries"),
        ({"safety": {"geofence_min_m": [3, 0, 0]}}, "is not below"),
        ({"controller": {"lag_s": -0.1}}, "[controller].lag_s = -0.1"),
        ({"controller": {"horizon_s": 100}}, "[controller].horizon_s = 100.0"),
        ({"controller": {"rate_hz": -1}}, "[controller].rate_hz = -1.0"),
    ],
)
def test_bad_values_are_errors_that_name_them(data, message):
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    assert message in str(err.value)


def test_ints_are_accepted_for_floats_and_replace_validates():
    cfg = config_from_dict({"flight": {"hover_s": 3}})
    assert cfg.flight.hover_s == 3.0 and isinstance(cfg.flight.hover_s, float)
    with pytest.raises(ConfigError, match="hover_s"):
        cfg.replace("flight", hover_s=-1.0)


def test_check_command_gives_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[link]\nbackend = 'serialx'\n")
    assert main(["config", "--check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[link].backend = 'serialx'" in err[0]
    broken = tmp_path / "broken.toml"
    broken.write_text("[link\n")
    assert main(["config", "--check", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
