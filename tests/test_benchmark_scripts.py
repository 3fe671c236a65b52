"""The scripts of ``benchmarks/`` run end to end on tiny inputs and print what they measure."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def test_open_loop_breakdown_prints_every_stage(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["open_loop_breakdown.py", "--num", "1", "--seed", "7", "--set", "tail.enabled=false"]
    monkeypatch.setattr(sys, "argv", argv)
    runpy.run_path(str(BENCHMARKS / "open_loop_breakdown.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "evaluated steps" in out and "selected kind:" in out
    for name in ("final", "selected", "top mode"):
        assert f"  {name} " in out and "+8 s: lon" in out


def test_tpi_breakdown_jumps_reproduce_the_tpi_metric() -> None:
    import numpy as np

    from gcpgp_opt.metrics.planning import temporal_plan_instability
    from gcpgp_opt.types import Trajectory

    mod = runpy.run_path(str(BENCHMARKS / "tpi_breakdown.py"))
    t = np.arange(81) * 0.1
    rng = np.random.default_rng(0)
    plans = []
    for i in range(6):  # plans 0.1 s apart along x, with jittered speeds and a lateral drift
        v = 5.0 + rng.normal(0.0, 0.3)
        x = 0.5 * i + v * t
        y = 0.02 * i * t + rng.normal(0.0, 0.05)
        plans.append(
            Trajectory(
                time_s=t, x=x, y=y, heading=np.zeros_like(t), velocity=np.full_like(t, v), acceleration=np.zeros_like(t)
            )
        )
    lon, lat = mod["end_jumps"](plans, 0.1)
    assert lon.shape == (5,) and np.abs(lon).max() > 0.1
    assert np.mean(np.hypot(lon, lat)) == pytest.approx(temporal_plan_instability(plans, 0.1), rel=1e-9)


def test_tpi_breakdown_prints_the_split(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(sys, "argv", ["tpi_breakdown.py", "--num", "1", "--seed", "7"])
    runpy.run_path(str(BENCHMARKS / "tpi_breakdown.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "plan pairs; TPI" in out and "kind kept" in out


def test_opt_step_timing_prints_every_stage_with_an_override(capsys: pytest.CaptureFixture[str]) -> None:
    main = runpy.run_path(str(BENCHMARKS / "opt_step_timing.py"))["main"]
    assert main(["--toy", "--iterations", "5", "--set", "tail.enabled=false"]) == 0
    out = capsys.readouterr().out
    assert "1 scenario(s), 4 steps" in out and "WHOLE STEP" in out and "predictor" in out
    assert "fallback steps:" in out and "violations steps:" in out
    assert main(["--toy", "--set", "tail.bogus=1"]) == 2
    assert "unknown key(s) bogus" in capsys.readouterr().err


def test_run_scaling_prints_wall_time_beside_the_single_worker_sum(capsys: pytest.CaptureFixture[str]) -> None:
    main = runpy.run_path(str(BENCHMARKS / "run_scaling.py"))["main"]
    argv = ["--planners", "idm", "--num-scenarios", "2", "--single", "1", "--max-iterations", "6", "--workers", "2"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "parallel run (--workers 2) on 2 scenarios, serial on 1" in out
    assert "single-worker sum s" in out and "(ideal 2)" in out
    idm = next(line for line in out.splitlines() if line.startswith("idm "))
    assert len(idm.split()) == 9  # name, sum, median 1w / Nw, ratio, p95 1w / Nw
    assert "scores of the 1 (planner, scenario) pairs of the serial run equal the parallel run's" in out
    assert main(["--planners", "no-such-planner", "--num-scenarios", "1"]) == 2
    assert "unknown planner(s) ['no-such-planner']" in capsys.readouterr().err


def test_suite_generation_prints_speed_cpu_time_and_rejections(capsys: pytest.CaptureFixture[str]) -> None:
    main = runpy.run_path(str(BENCHMARKS / "suite_generation.py"))["main"]
    assert main(["--num", "2", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "2 scenarios" in out and "scenarios/s" in out and "rejections:" in out
    assert "cpu time" in out and "load average" in out
    assert main(["--num", "0"]) == 2
