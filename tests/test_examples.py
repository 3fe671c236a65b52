"""The examples in ``examples/`` run as a user starts them, on tiny inputs (2 scenarios, 8 iterations)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from tests.conftest import REPO_ROOT

EXAMPLES = REPO_ROOT / "examples"
TINY = ["--max-iterations", "8"]


def _example(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_examples_readme_names_existing_files() -> None:
    text = (EXAMPLES / "README.md").read_text()
    scripts = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert scripts == ["closed_loop_commonroad.py", "compare_planners.py", "my_planner.py"]
    assert all(f"examples/{s}" in text for s in scripts)


def test_closed_loop_commonroad_writes_gif(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("commonroad")
    from PIL import Image

    from tests.test_commonroad import EGO_ID, PED_ID, write_synthetic_commonroad

    ex = _example("closed_loop_commonroad")
    xml = write_synthetic_commonroad(tmp_path / "ZAM_Synthetic-1.xml")
    out = tmp_path / "run.gif"
    assert ex.main([str(xml), "--ego", str(EGO_ID), "--out", str(out), *TINY]) == 0
    with Image.open(out) as gif:
        assert gif.n_frames == 8
    printed = capsys.readouterr().out
    assert "CLS-NR" in printed and f"(ego {EGO_ID})" in printed
    assert ex.main([str(xml), "--ego", str(PED_ID), "--out", str(tmp_path / "ped.gif")]) == 2  # one line, no GIF
    assert "cannot be the ego" in capsys.readouterr().out and not (tmp_path / "ped.gif").exists()


def test_closed_loop_commonroad_origin_label() -> None:
    ex = _example("closed_loop_commonroad")
    assert ex.origin_of({"origin.learned": 0.0, "origin.rule_based": 1.0, "origin.emergency": 0.0}) == "rule-based"
    assert ex.origin_of({"origin.learned": 1.0}) == "GC-PGP mode"
    assert ex.origin_of({}) == "-"


def test_recording_planner_exposes_candidates_and_forecasts() -> None:
    import gcpgp_opt as g

    ex = _example("closed_loop_commonroad")
    scenario = g.load_suite("synthetic-intersections", 1, 12)[0]
    planner = ex.RecordingPlanner.from_yaml()
    assert planner.last_candidate_paths is None and planner.last_forecast_paths is None
    history = g.simulate(scenario, planner, g.SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=3)
    assert len(planner.steps) == history.num_iterations == 3
    candidates, forecasts = planner.steps[-1]
    assert candidates.shape[0] == planner.last_report.selected.num_candidates and candidates.shape[2] == 2
    assert forecasts.ndim == 3 and forecasts.shape[1:] == candidates.shape[1:]
    assert np.all(np.isfinite(candidates)) and not candidates.flags.writeable


def test_compare_planners_prints_table_and_draws_scores(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cmp"
    args = ["--planners", "idm,gcpgp-opt", "--num", "2", "--out", str(out), *TINY]
    assert _example("compare_planners").main(args) == 0
    printed = capsys.readouterr().out
    assert "CLS-NR" in printed and "idm" in printed and "gcpgp-opt" in printed
    assert (out / "scores.png").stat().st_size > 1000 and (out / "summary.json").exists()


def test_my_planner_runs_beside_the_built_in_ones(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import gcpgp_opt as g

    ex = _example("my_planner")
    out = tmp_path / "mine"
    assert ex.main(["--planners", "idm,gcpgp-opt", "--num", "2", "--out", str(out), *TINY]) == 0
    assert ex.main(["--planners", "idm", "--num", "1", "--out", str(out), *TINY]) == 0  # registered once per process
    printed = capsys.readouterr().out
    assert "constant-speed" in printed and "gcpgp-opt" in printed
    assert "constant-speed" in g.available_planners() and (out / "summary.json").exists()


def test_constant_speed_planner_follows_the_route_at_the_current_speed() -> None:
    import gcpgp_opt as g

    ex = _example("my_planner")
    scenario = g.load_suite("synthetic-intersections", 1, 12)[0]
    history = g.simulate(scenario, ex.ConstantSpeedPlanner(), g.SimulationMode.OPEN_LOOP, max_iterations=2)
    traj = history.trajectories[0]
    assert not history.failed and traj.duration_s >= 8.0 - 1e-9
    step = np.hypot(np.diff(traj.x), np.diff(traj.y))  # chords: at most the 0.1 s of arc length driven
    assert traj.velocity[0] > 1.0 and np.all(traj.velocity == traj.velocity[0])
    assert np.all(step <= traj.velocity[0] * 0.1 + 1e-6) and np.median(step) == pytest.approx(traj.velocity[0] * 0.1)
