"""`benchmarks/forecast_accuracy.py`: analytic cases (constant speed, constant acceleration) and the CLI."""

from __future__ import annotations

import dataclasses
import runpy
from pathlib import Path

import numpy as np
import pytest
from handbuilt import toy_scenario

from gcpgp_opt.opt.config import load_opt_config
from gcpgp_opt.scenarios.scenario import Scenario

_SCRIPT = runpy.run_path(str(Path(__file__).resolve().parents[1] / "benchmarks" / "forecast_accuracy.py"))
evaluate, main = _SCRIPT["evaluate"], _SCRIPT["main"]


def _accelerating_lead(accel: float) -> Scenario:
    sc = toy_scenario(num_iterations=40)
    ag = sc.agents
    t = (np.arange(ag.num_steps) - sc.num_history) * sc.dt  # [s] 0 at iteration 0
    x0, v0 = float(ag.x[0, sc.num_history]), float(ag.vx[0, sc.num_history])
    v = np.maximum(v0 + accel * t, 0.5)
    x = x0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * sc.dt)])
    x = x - x[sc.num_history] + x0
    agents = dataclasses.replace(ag, x=x[None], vx=v[None], vy=np.zeros_like(v)[None])
    return dataclasses.replace(sc, agents=agents)


def test_a_constant_speed_lead_is_forecast_exactly() -> None:
    fc = load_opt_config().forecast
    for mode in ("constant_velocity", "lane_following"):
        r = evaluate([toy_scenario(num_iterations=40)], fc, mode, 5)
        assert r["pairs_2s"] > 0
        assert r["ade_1s_m"] == pytest.approx(0.0, abs=1e-6) and r["ade_3s_m"] == pytest.approx(0.0, abs=1e-6)
        assert r["flicker_mean_m"] == pytest.approx(0.0, abs=1e-6)


def test_the_decaying_acceleration_forecast_tracks_an_accelerating_lead() -> None:
    fc = load_opt_config().forecast
    sc = _accelerating_lead(1.0)
    cv = evaluate([sc], fc, "constant_velocity", 5)
    ca = evaluate([sc], dataclasses.replace(fc, accel_decay_s=2.0), "lane_following", 5)
    # constant speed is 0.5 a t^2 = 0.5 m behind at 1 s (exactly, for every step)
    assert cv["ade_1s_m"] == pytest.approx(0.5, abs=0.02)
    # the forecast's acceleration decays (tau 2 s) while the lead's does not: behind by
    # 0.5 t^2 - tau (t - tau (1 - exp(-t / tau))) = 0.074 m at 1 s and 0.528 m at 2 s (constant speed: 0.5 / 2.0)
    for t, ade in ((1.0, "ade_1s_m"), (2.0, "ade_2s_m")):
        gap = 0.5 * t**2 - 2.0 * (t - 2.0 * (1.0 - np.exp(-t / 2.0)))
        assert ca[ade] == pytest.approx(gap, abs=0.01), ade
    assert cv["ade_2s_m"] == pytest.approx(2.0, abs=0.05)


def test_cli_prints_one_row_per_variant(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--num-scenarios", "1", "--seed", "3", "--stride", "20", "--variant", "ca2:accel_decay_s=2.0"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out[1:]] == ["constant_velocity", "shipped", "ca2"]
    assert all("ADE 1/2/3 s" in line for line in out[1:])
