"""``gs eval --profile rotorpy``: FB-MPC against rotorpy's Crazyflie in-process, and our
identified ``crazyflie`` profile against it in closed loop (the paper's Ref. 1-4)."""

from __future__ import annotations

import importlib.util
import json
import sys

import pytest

from groundstation.cli.main import main
from groundstation.evaluation.closed_loop import RunSpec, run_closed_loop

needs_rotorpy = pytest.mark.skipif(
    importlib.util.find_spec("rotorpy") is None,
    reason="rotorpy (the optional extra [rotorpy]) is not installed",
)

AGREEMENT = 0.25
"""The identified profile's RMS tracking error may differ from rotorpy's by this
fraction (measured: within 4 % on every reference)."""


@needs_rotorpy
def test_gs_eval_flies_rotorpy(capsys) -> None:
    assert main(["eval", "--ref", "ref1", "--profile", "rotorpy", "--duration", "4", "--json"]) == 0
    (run,) = json.loads(capsys.readouterr().out)
    assert run["spec"]["profile"] == "rotorpy" and run["state_source"] == "estimator"
    assert run["metrics"]["rms_total_m"] < 0.02 and run["metrics"]["outside_u"] == 0


@needs_rotorpy
@pytest.mark.parametrize("ref", ["ref1", "ref2", "ref3", "ref4"])
def test_identified_profile_tracks_as_rotorpy(ref: str) -> None:
    ours = run_closed_loop(RunSpec(ref, "fbmpc", "sv", "crazyflie"))
    theirs = run_closed_loop(RunSpec(ref, "fbmpc", "sv", "rotorpy"))
    ratio = ours.metrics.rms_total_m / theirs.metrics.rms_total_m
    print(
        f"{ref}: crazyflie {1e3 * ours.metrics.rms_total_m:.2f} mm, rotorpy "
        f"{1e3 * theirs.metrics.rms_total_m:.2f} mm"
    )
    assert abs(ratio - 1.0) < AGREEMENT


def test_gs_eval_without_rotorpy_names_the_extra(monkeypatch, capsys) -> None:
    monkeypatch.setitem(sys.modules, "sitl.rotorpy_plant", None)  # as if rotorpy were absent
    assert main(["eval", "--ref", "ref1", "--profile", "rotorpy", "--duration", "1"]) == 2
    assert "fbmpc-groundstation[rotorpy]" in capsys.readouterr().err
