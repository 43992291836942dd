"""Table III presets (tab:paras)."""

from __future__ import annotations

import pytest

from controllers.errors import ParameterError
from controllers.fbmpc import FBMPC
from controllers.presets import PRESETS, get_preset
from controllers.pwampc import PWAMPC
from tests.controllers.controller_fixtures import B_V, SinusoidReference


def test_every_reference_has_both_controllers() -> None:
    assert sorted(PRESETS) == sorted(
        f"ref{i}-{c}" for i in range(1, 5) for c in ("fbmpc", "pwampc")
    )


@pytest.mark.parametrize(
    ("name", "Q", "R", "ts", "Np"),
    [
        ("ref1-fbmpc", (35, 35, 50, 5, 5, 5), (1, 1, 1), 0.1, 20),
        ("ref1-pwampc", (35, 35, 50, 5, 5, 5), (5, 75, 75), 0.1, 20),
        ("ref2-fbmpc", (50, 50, 50, 5, 5, 5), (5, 5, 5), 0.25, 20),
        ("ref2-pwampc", (50, 50, 50, 5, 5, 5), (5, 75, 75), 0.25, 20),
        ("ref3-fbmpc", (180, 180, 180, 10, 10, 10), (5, 5, 5), 0.2, 10),
        ("ref3-pwampc", (50, 50, 50, 5, 5, 5), (5, 80, 80), 0.2, 10),
        ("ref4-fbmpc", (90, 90, 90, 5, 5, 5), (5, 5, 5), 0.25, 20),
        ("ref4-pwampc", (35, 35, 50, 5, 5, 5), (5, 75, 75), 0.25, 20),
    ],
)
def test_values_are_table_iii(name, Q, R, ts, Np) -> None:
    preset = get_preset(name)
    assert preset.Q_diag == Q and preset.R_diag == R
    assert preset.ts == ts and preset.horizon == Np
    assert preset.Q.shape == (6, 6) and preset.R.shape == (3, 3)
    assert get_preset(*name.split("-")) is preset


def test_unknown_preset_is_named_with_the_known_ones() -> None:
    with pytest.raises(ParameterError, match="'ref5-fbmpc'.*ref1-fbmpc"):
        get_preset("ref5", "fbmpc")


def test_controllers_build_from_presets() -> None:
    ref = SinusoidReference()
    fb = FBMPC.from_preset(get_preset("ref3-fbmpc"), ref, B_V)
    assert fb.horizon == 10 and fb.sample_time_s == 0.2
    pwa = PWAMPC.from_preset(get_preset("ref3-pwampc"), ref, n_points=5)
    assert pwa.horizon == 10
    with pytest.raises(ParameterError, match="not an FB-MPC preset"):
        FBMPC.from_preset(get_preset("ref3-pwampc"), ref, B_V)
    with pytest.raises(ParameterError, match="not a PWA-MPC preset"):
        PWAMPC.from_preset(get_preset("ref3-fbmpc"), ref)


def test_retimed_keeps_the_preview_when_asked() -> None:
    from controllers.presets import retimed

    p = get_preset("ref3-fbmpc")  # ts 0.2 s, Np 10: a 2 s preview
    assert retimed(p) == p
    faster = retimed(p, rate_hz=25.0)
    assert (faster.ts, faster.horizon) == (0.04, 10)  # rate_hz alone: 0.4 s of preview
    kept = retimed(p, rate_hz=25.0, horizon_s=p.ts * p.horizon)
    assert (kept.ts, kept.horizon, kept.Q_diag, kept.R_diag) == (0.04, 50, p.Q_diag, p.R_diag)
    assert retimed(p, horizon_s=1.0).horizon == 5
    with pytest.raises(ParameterError, match="horizon_s"):
        retimed(p, horizon_s=-1.0)
    with pytest.raises(ParameterError, match="Np = 2500"):
        retimed(p, rate_hz=500.0, horizon_s=5.0)
