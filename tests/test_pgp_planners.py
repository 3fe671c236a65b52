"""PGP planners: frame conversion, trajectory conversion, fallbacks, selection rules, factories."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from gcpgp_opt.planners.base import PlannerInitialization, PlannerInput
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.predict.checkpoint import CheckpointMeta, save_checkpoint
from gcpgp_opt.predict.features import FeatureConfig
from gcpgp_opt.predict.model import PGPConfig, PGPModel
from gcpgp_opt.predict.planners import (
    MODE_TIMES_S,
    ModePrediction,
    PGPPlanner,
    ego_to_map,
    make_filter_on_route,
    make_gcpgp,
    make_pgp,
    mode_to_trajectory,
    stop_trajectory,
)
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.sim.simulator import check_trajectory
from gcpgp_opt.types import AgentTracks, EgoStates

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def ego_state(x: float = 0.0, y: float = 0.0, h: float = 0.0, v: float = 5.0) -> EgoStates:
    return EgoStates.from_kinematics([0.0], [x], [y], [h], [v])


def planner_input(scenario: Scenario, iteration: int, ego: EgoStates | None = None) -> PlannerInput:
    k = scenario.index_of_iteration(iteration)
    sl = slice(k - scenario.num_history, k + 1)
    hist = scenario.ego.slice(sl) if ego is None else ego
    agents = AgentTracks(
        track_id=scenario.agents.track_id,
        agent_type=scenario.agents.agent_type,
        **{
            f: getattr(scenario.agents, f)[:, sl] for f in ("x", "y", "heading", "vx", "vy", "length", "width", "valid")
        },
    )
    return PlannerInput(iteration, iteration * 0.1, hist, agents, scenario.traffic_lights.at(k))


@pytest.fixture(scope="module")
def checkpoint_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    model = PGPModel(PGPConfig())
    path = tmp_path_factory.mktemp("ck") / "model.pt"
    save_checkpoint(path, model, FeatureConfig(), CheckpointMeta(variant="pgp"))
    return path


def _init(scenario: Scenario) -> PlannerInitialization:
    return PlannerInitialization(scenario.map, scenario.route, scenario.mission_goal, scenario.ego_params)


# ------------------------------------------------------------------ geometry
def test_ego_to_map_rotation_and_translation() -> None:
    pts = np.array([[1.0, 0.0], [0.0, 2.0]])
    out = ego_to_map(pts, 10.0, 5.0, np.pi / 2)
    assert np.allclose(out, [[10.0, 6.0], [8.0, 5.0]])


def test_mode_to_trajectory_constant_velocity_straight() -> None:
    h = 0.3
    ego = ego_state(2.0, 1.0, h, 6.0)
    xy = np.stack([2.0 + 6.0 * MODE_TIMES_S * np.cos(h), 1.0 + 6.0 * MODE_TIMES_S * np.sin(h)], -1)
    traj = mode_to_trajectory(xy, MODE_TIMES_S, ego)
    assert check_trajectory(traj) is None
    assert traj.time_s[0] == 0.0 and np.allclose(np.diff(traj.time_s), 0.1)
    assert traj.duration_s >= 8.0 - 1e-9
    assert traj.x[0] == 2.0 and traj.y[0] == 1.0 and traj.heading[0] == pytest.approx(h)
    assert np.allclose(traj.velocity, 6.0, atol=1e-6)
    assert np.allclose(traj.heading, h, atol=1e-6)
    assert np.allclose(traj.acceleration, 0.0, atol=1e-5)
    at = traj.interpolate(MODE_TIMES_S)
    assert np.allclose(at.xy(), xy, atol=1e-6)


def test_mode_to_trajectory_stationary_holds_heading() -> None:
    ego = ego_state(0.0, 0.0, 1.0, 0.0)
    jitter = np.random.default_rng(0).normal(0, 0.01, (16, 2))
    traj = mode_to_trajectory(jitter, MODE_TIMES_S, ego)
    assert np.allclose(traj.heading, 1.0)
    assert traj.velocity[0] == 0.0


def test_stop_trajectory_straight_and_along_path() -> None:
    ego = ego_state(0.0, 0.0, 0.0, 9.0)
    traj = stop_trajectory(ego, None, decel=3.0)
    assert check_trajectory(traj) is None
    assert traj.x[-1] == pytest.approx(9.0**2 / 6.0)  # stops after v^2 / 2a = 13.5 m
    assert traj.velocity[-1] == 0.0 and traj.velocity[0] == 9.0
    assert np.all(np.diff(traj.velocity) <= 1e-12)
    # along a path 2 m to the left: starts at the ego, converges to the path
    path = np.stack([np.linspace(-10, 100, 111), np.full(111, 2.0)], -1)
    tp = stop_trajectory(ego, path, decel=3.0)
    assert (tp.x[0], tp.y[0]) == (0.0, 0.0)
    assert tp.y[-1] == pytest.approx(2.0, abs=0.7)  # 13.5 m of the 10 m blend done
    with pytest.raises(ValueError):
        stop_trajectory(ego, None, decel=0.0)


# ------------------------------------------------------------------ planner
def test_pgp_planner_step_returns_valid_trajectory(checkpoint_path: Path, small_scenario: Scenario) -> None:
    planner = build_planner("pgp", checkpoint=str(checkpoint_path))
    assert isinstance(planner, PGPPlanner)
    planner.initialize(_init(small_scenario))
    inp = planner_input(small_scenario, 3)
    traj, runtime = planner.compute_trajectory(inp)
    assert check_trajectory(traj) is None
    assert np.allclose(np.diff(traj.time_s), 0.1) and traj.duration_s >= 8.0 - 1e-9
    ego = inp.ego_state
    assert (traj.x[0], traj.y[0], traj.heading[0]) == (ego.x[0], ego.y[0], ego.heading[0])
    rep = planner.step_report()
    assert rep["fallback.features"] == 0.0 and rep["fallback.model"] == 0.0
    assert rep["time_ms.features"] > 0 and rep["time_ms.model"] > 0
    pred = planner.predict_modes(inp)
    assert pred.modes_xy.shape == (10, 16, 2) and pred.probs.shape == (10,) and pred.times_s.shape == (16,)
    assert pred.probs.sum() == pytest.approx(1.0)
    # deterministic per (seed, iteration)
    again = planner.predict_modes(inp)
    assert np.array_equal(pred.modes_xy, again.modes_xy)
    other = make_pgp(checkpoint=str(checkpoint_path), seed=1)
    other.initialize(_init(small_scenario))
    assert not np.array_equal(other.predict_modes(inp).modes_xy, pred.modes_xy)


def test_common_random_numbers_reuse_the_draws_across_steps(checkpoint_path: Path, small_scenario: Scenario) -> None:
    # the same input at two iterations: re-seeded per step (the paper's inference) the sampled modes differ;
    # with resample_per_step off both steps draw the same uniforms and latents, so the modes are identical
    inp = planner_input(small_scenario, 3)
    later = replace(inp, iteration=9)
    modes = {}
    for per_step in (True, False):
        planner = build_planner("gcpgp", checkpoint=str(checkpoint_path), resample_per_step=per_step)
        assert isinstance(planner, PGPPlanner) and planner.resample_per_step is per_step
        planner.initialize(_init(small_scenario))
        modes[per_step] = (planner.predict_modes(inp).modes_xy, planner.predict_modes(later).modes_xy)
    assert not np.array_equal(*modes[True])
    assert np.array_equal(*modes[False])


def test_feature_failure_falls_back_to_a_counted_stop(checkpoint_path: Path, small_scenario: Scenario) -> None:
    planner = make_gcpgp(checkpoint=str(checkpoint_path))
    planner.initialize(_init(small_scenario))
    far = EgoStates.from_kinematics(
        np.arange(21) * 0.1, np.full(21, 500.0), np.full(21, 500.0), np.zeros(21), np.full(21, 5.0)
    )
    traj = planner.compute_planner_trajectory(planner_input(small_scenario, 3, ego=far))
    assert check_trajectory(traj) is None
    assert planner.step_report()["fallback.features"] == 1.0
    assert traj.velocity[-1] == 0.0 and traj.x[0] == 500.0


def test_model_failure_falls_back(checkpoint_path: Path, small_scenario: Scenario) -> None:
    planner = make_pgp(checkpoint=str(checkpoint_path))
    planner.initialize(_init(small_scenario))
    with torch.no_grad():
        planner.model.decoder.out.bias.fill_(float("nan"))
    traj = planner.compute_planner_trajectory(planner_input(small_scenario, 0))
    assert check_trajectory(traj) is None
    assert planner.step_report()["fallback.model"] == 1.0
    # the fallback follows the route lane (A0 at y = 0, heading 0)
    assert np.allclose(traj.y, 0.0, atol=1e-6) and np.all(np.diff(traj.x) >= -1e-9)


def test_filter_on_route_selection(checkpoint_path: Path, small_scenario: Scenario) -> None:
    planner = make_filter_on_route(checkpoint=str(checkpoint_path))
    assert isinstance(build_planner("filter-on-route", checkpoint=str(checkpoint_path)), PGPPlanner)
    planner.initialize(_init(small_scenario))
    modes = np.zeros((3, 16, 2))
    modes[:, -1] = [[60.0, -40.0], [100.0, 4.0], [100.0, 30.0]]  # off route (S), on route (B2), off map
    probs = np.array([0.6, 0.3, 0.1])
    pred = ModePrediction(modes, probs, MODE_TIMES_S)
    assert planner.select_mode(pred) == 1
    modes2 = modes.copy()
    modes2[1, -1] = [100.0, 12.0]  # 8.5 m left of B2: outside 5 m
    assert planner.select_mode(ModePrediction(modes2, probs, MODE_TIMES_S)) == 1  # the closest one
    assert make_pgp(checkpoint=str(checkpoint_path)).select_mode(pred) == 0


def test_factories_and_errors(checkpoint_path: Path, tmp_path: Path) -> None:
    for name in ("pgp", "gcpgp", "filter-on-route", "hard-mask-train"):
        p = build_planner(name, checkpoint=str(checkpoint_path))
        assert isinstance(p, PGPPlanner) and p.name == name
    assert make_gcpgp(checkpoint=str(checkpoint_path)).route_conditioning == "hard"
    with pytest.raises(ValueError, match="beta"):
        build_planner("soft-mask", checkpoint=str(checkpoint_path))  # pgp weights have no soft-mask beta
    with pytest.raises(FileNotFoundError):
        build_planner("pgp", checkpoint=str(tmp_path / "missing.pt"))
    with pytest.raises(RuntimeError, match="initialize"):
        build_planner("pgp", checkpoint=str(checkpoint_path)).compute_planner_trajectory(None)  # type: ignore[arg-type]
    model = PGPModel(PGPConfig())
    with pytest.raises(ValueError, match="node feature"):
        PGPPlanner(model, replace(FeatureConfig(), use_route_feature=True))
