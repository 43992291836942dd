"""``gs constraints``: Table II rows, JSON, plot, cache and one-line errors with exit code 2."""

import json
import subprocess
import sys

import pytest

from controllers.constraint_sets import SetOptions
from controllers.limits import InputLimits
from groundstation.cli.main import main
from groundstation.set_cache import cache_key, cached_constraint_set


def _json(capsys, *args):
    assert main(["constraints", "--json", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_rows_carry_ours_and_the_papers_values(tmp_path, capsys):
    out = _json(capsys, "--cache-dir", str(tmp_path))
    rows = {r["set"]: r for r in out["sets"]}
    assert set(rows) == {"sv", "pv", "bv", "inscribed", "yaw"}
    assert rows["bv"]["paper_volume"] == 17.39
    assert rows["bv"]["volume"] == pytest.approx(17.39, rel=0.01)
    assert rows["sv"]["paper_inequalities"] == 20
    assert rows["inscribed"]["paper_volume"] is None
    assert rows["inscribed"]["inequalities"] <= 20 < rows["inscribed"]["volume"]
    assert out["v_tilde_volume"] == pytest.approx(240.31, abs=0.01)


def test_second_call_is_cached_and_a_changed_input_is_not(tmp_path, capsys):
    first = _json(capsys, "--set", "sv", "--cache-dir", str(tmp_path))["sets"][0]
    second = _json(capsys, "--set", "sv", "--cache-dir", str(tmp_path))["sets"][0]
    changed = _json(capsys, "--set", "sv", "--margin", "0.02", "--cache-dir", str(tmp_path))
    assert not first["cached"] and second["cached"]
    assert second["volume"] == first["volume"]
    assert not changed["sets"][0]["cached"]


def test_cache_key_covers_every_input():
    base = cache_key("sv", InputLimits(), SetOptions())
    assert cache_key("sv", InputLimits(thrust_max=19.63), SetOptions()) != base
    assert cache_key("sv", InputLimits(), SetOptions(n0=3)) != base
    assert cache_key("sv", InputLimits(), SetOptions(ends="points")) != base
    assert cache_key("pv", InputLimits(), SetOptions()) != base


def test_a_corrupt_cache_entry_is_recomputed_and_reported(tmp_path):
    first = cached_constraint_set("bv", InputLimits(), SetOptions(), tmp_path)
    first.path.write_bytes(b"not an npz file")
    again = cached_constraint_set("bv", InputLimits(), SetOptions(), tmp_path)
    assert not again.cached and "unreadable" in again.note
    assert again.polytope.volume == pytest.approx(first.polytope.volume)
    assert cached_constraint_set("bv", InputLimits(), SetOptions(), tmp_path).cached


def test_table_output_and_plot(tmp_path, capsys):
    plot = tmp_path / "sets.png"
    assert main(["constraints", "--cache-dir", str(tmp_path), "--plot", str(plot)]) == 0
    out = capsys.readouterr().out
    assert "122.57" in out and "inscribed" in out
    assert plot.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--roll-max-deg", "95"], "roll_max_rad"),
        (["--thrust-max", "9.0"], "thrust_max"),
        (["--generators", "1,0,1;0,1,1;0,0,0"], "rank 2"),
        (["--v-int", "0,0,12"], "v_int"),
        (["--n0", "0"], "--n0"),
    ],
)
def test_bad_parameters_give_one_line_and_exit_code_2(tmp_path, args, named):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "constraints",
            "--set",
            "sv",
            "--cache-dir",
            str(tmp_path),
            *args,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], proc.stderr
