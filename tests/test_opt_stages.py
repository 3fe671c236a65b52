"""gcpgp-opt stages called on their own, the typed step report and ``GCPGPOptPlanner.from_yaml``."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from handbuilt import toy_scenario

from gcpgp_opt.config import ConfigError
from gcpgp_opt.opt.candidates import CandidateKind
from gcpgp_opt.opt.config import DEFAULT_CONFIG_PATH, load_opt_config
from gcpgp_opt.opt.planner import GCPGPOptPlanner
from gcpgp_opt.opt.report import FALLBACK_STAGES, VIOLATIONS, SelectionSummary, StepReport
from gcpgp_opt.opt.stages import Executed, Features, SafetyGate, Selected
from gcpgp_opt.planners.base import PlannerInitialization
from tests.test_opt_planner import NO_PRED, _input, _planner


def test_from_yaml_takes_nested_and_dotted_overrides() -> None:
    p = GCPGPOptPlanner.from_yaml(overrides={"cost": {"weights": {"progress": 2.0}}, "casadi.enabled": False})
    assert p.config.cost.weights.progress == 2.0
    assert p.config.cost.weights.ttc == load_opt_config().cost.weights.ttc  # siblings keep the file's values
    assert GCPGPOptPlanner.from_yaml(DEFAULT_CONFIG_PATH).config == load_opt_config()
    q = GCPGPOptPlanner.from_yaml(None, {"tail": {"enabled": False}}, allow_predictor_fallback=True)
    assert not q.config.tail.enabled and q.allow_predictor_fallback
    with pytest.raises(ConfigError, match="w_progress"):
        GCPGPOptPlanner.from_yaml(overrides={"cost": {"w_progress": 2.0}})
    with pytest.raises(ConfigError):
        GCPGPOptPlanner.from_yaml(overrides={"tail": {"start_s": -1.0}})


def test_step_report_is_typed_and_flattens_for_the_benchmark() -> None:
    sc = toy_scenario(lead_gap_m=None)
    p = _planner(sc, **NO_PRED)
    p.compute_planner_trajectory(_input(sc))
    rep = p.last_report
    assert isinstance(rep, StepReport) and isinstance(rep.selected, SelectionSummary)
    assert rep.fallbacks["predictor"] and not rep.fallbacks["emergency_stop"]
    flat = p.step_report()
    assert flat == rep.as_flat_dict()
    assert {f"fallback.{k}" for k in FALLBACK_STAGES} <= set(flat)
    assert {f"violations.{k}" for k in VIOLATIONS} <= set(flat)
    assert flat["selected.kind"] == float(rep.selected.kind) and flat["time_ms.total"] > 0.0
    assert all(isinstance(v, float) for v in flat.values())
    brake = StepReport.exception().as_flat_dict()
    assert brake["fallback.exception"] == 1.0 and brake["fallback.emergency_stop"] == 1.0
    assert not any(k.startswith(("violations.", "selected.")) for k in brake)


def test_step_report_validates_its_keys() -> None:
    with pytest.raises(ValueError, match="FALLBACK_STAGES"):
        StepReport({"predictor": True})
    with pytest.raises(ValueError, match="VIOLATIONS"):
        StepReport(dict.fromkeys(FALLBACK_STAGES, False), {"jerk": False})
    with pytest.raises(ValueError, match="time_ms"):
        StepReport(dict.fromkeys(FALLBACK_STAGES, False), None, {"total": float("nan")})


def test_tail_twin_reuses_the_path_qp(monkeypatch: pytest.MonkeyPatch) -> None:
    """The same candidate smoothed again with the learned tail takes the first smoothing's path (the tail changes
    only the speed reference): no second path QP, the same lateral plan, a different speed profile."""
    sc = toy_scenario(lead_gap_m=None)
    p = _planner(sc, **NO_PRED)
    f = p._features(_input(sc))
    cands = p._candidates(f, None)
    sel = p._selection.run(f, cands, None)
    first = p._smoothing.smooth(f, cands, sel.index, False, (f.speed, 0.0))
    path_qp = p._smoothing.smoother.path
    calls: list[int] = []
    orig = path_qp.plan_path
    monkeypatch.setattr(path_qp, "plan_path", lambda *a, **k: calls.append(1) or orig(*a, **k))
    tail_s = f.s0 + 0.5 * f.speed * f.t_grid  # a slower tail
    twin = p._smoothing.smooth(f, cands, sel.index, False, (f.speed, 0.0), tail_s, first.path)
    assert not calls and twin.path is first.path
    assert not np.allclose(twin.plan.velocity, first.plan.velocity)
    p._smoothing.smooth(f, cands, sel.index, False, (f.speed, 0.0), tail_s)
    assert calls == [1]  # without the path given, it is solved


def test_stages_run_one_by_one_on_a_toy_scene() -> None:
    sc = toy_scenario(lead_gap_m=None)
    p = _planner(sc, **NO_PRED)
    inp = _input(sc)
    f = p._features(inp)
    assert isinstance(f, Features) and f.t_grid.shape == (81,) and abs(f.l0) < 0.5
    cands = p._candidates(f, None)
    assert int((cands.kind == int(CandidateKind.EMERGENCY)).sum()) == 1
    sel = p._selection.run(f, cands, None)
    assert isinstance(sel, Selected) and not sel.emergency and sel.scores.score[sel.index] > 0
    assert set(sel.timings) == {"rollout", "scoring"}
    smoothed = p._smoothing.smooth(f, cands, sel.index, False, (f.speed, 0.0))
    assert smoothed.plan.t.shape == (81,) and smoothed.flags["path_qp"] == 0.0
    assert p._execution.check([smoothed.plan], f) == [True]  # a free road keeps every gate
    ex = p._execution.run(f, cands, sel, (f.speed, 0.0))
    assert isinstance(ex, Executed) and ex.index == sel.index and not ex.stopped and not ex.final_check_failed
    # the emergency stop stage alone: a braking profile to standstill
    e = int(np.flatnonzero(cands.kind == int(CandidateKind.EMERGENCY))[0])
    stop = p._smoothing.smooth(f, cands, e, True, (f.speed, 0.0))
    assert stop.qp_result is None and stop.plan.velocity[-1] == pytest.approx(0.0, abs=1e-6)


def test_features_validate_their_shapes() -> None:
    sc = toy_scenario(lead_gap_m=None)
    p = GCPGPOptPlanner.from_yaml(overrides=NO_PRED)
    p.initialize(
        PlannerInitialization(map=sc.map, route=sc.route, mission_goal=sc.mission_goal, ego_params=sc.ego_params)
    )
    f = p._features(_input(sc))
    with pytest.raises(ValueError, match="t_grid"):
        dataclasses.replace(f, t_grid=np.zeros((2, 2)))


def _straight_plan(speed: float, heading: float = 0.0, curvature: float = 0.0) -> Any:
    """A constant-speed plan along the toy road's reference (+x at y = 0) from x = 20 m."""
    from gcpgp_opt.opt.composition import ComposedPlan

    t = np.arange(81) * 0.1
    x = 20.0 + speed * t
    n = t.shape[0]
    h, k, v = np.full(n, heading), np.full(n, curvature), np.full(n, speed)
    return ComposedPlan(t, x, np.zeros(n), h, k, v, np.zeros(n), x)


@pytest.mark.parametrize(("delta", "ok"), [(-0.01, True), (0.01, False)])
def test_safety_gate_heading_against_the_route_on_both_sides_of_its_threshold(delta: float, ok: bool) -> None:
    sc = toy_scenario(lead_gap_m=None)
    p = _planner(sc, **NO_PRED)
    f = p._features(_input(sc))
    limit = p.config.safety.max_heading_error_rad
    verdict = SafetyGate(p.config)(f, _straight_plan(10.0, heading=limit + delta))
    assert verdict.heading_ok is ok and verdict.limits_ok
    assert verdict.heading_error_rad == pytest.approx(limit + delta, abs=1e-6)
    assert SafetyGate(p.config)(f, _straight_plan(10.0)).ok  # along the route
    assert SafetyGate(p.config)(f, _straight_plan(0.2, heading=np.pi)).ok  # standing: nothing to check


@pytest.mark.parametrize(("scale", "ok"), [(0.99, True), (1.01, False)])
def test_safety_gate_dynamic_limits_on_both_sides_of_the_factor(scale: float, ok: bool) -> None:
    sc = toy_scenario(lead_gap_m=None)
    p = _planner(sc, **NO_PRED)
    f = p._features(_input(sc))
    lim, factor = p.config.limits, p.config.safety.limit_factor
    gate = SafetyGate(p.config)
    fast = gate(f, _straight_plan(lim.v_max_mps * factor * scale))  # speed
    assert fast.limits_ok is ok and fast.limit_ratio == pytest.approx(factor * scale)
    v = 10.0  # lateral acceleration v^2 k, curvature below its own limit
    k = lim.lat_accel_max_mps2 * factor * scale / v**2
    assert k < lim.curvature_max_1pm
    assert gate(f, _straight_plan(v, curvature=k)).limits_ok is ok
    slow = 2.0  # curvature of a slow plan
    assert gate(f, _straight_plan(slow, curvature=lim.curvature_max_1pm * factor * scale)).limits_ok is ok
    with pytest.raises(ValueError, match="limit_factor"):
        GCPGPOptPlanner.from_yaml(overrides={"safety": {"limit_factor": 0.9}})
    with pytest.raises(ValueError, match="max_heading_error_rad"):
        GCPGPOptPlanner.from_yaml(overrides={"safety": {"max_heading_error_rad": 4.0}})


@pytest.mark.parametrize(("speed", "fires"), [(30.0, False), (60.0, True), (100.0, True)])  # 100: the case
def test_planner_brakes_when_the_plan_breaks_the_limits_after_smoothing(speed: float, fires: bool) -> None:
    sc = toy_scenario(lead_gap_m=None, ego_speed=speed, speed_limit=11.0)
    p = _planner(sc, **NO_PRED)
    traj = p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    assert rep.get("fallback.safety_limits", 0.0) == (1.0 if fires else 0.0)
    assert "fallback.safety_heading" not in rep
    if fires:
        assert rep["fallback.emergency_stop"] == 1.0 and not any(k.startswith("violations.") for k in rep)
        assert np.all(np.diff(traj.velocity) <= 1e-9) and p._prev_emergency  # a straight braking trajectory
        assert np.allclose(traj.heading, traj.heading[0])


def test_planner_brakes_for_a_reversed_heading_ego() -> None:
    # the route frame is built on a first step along the route; the ego then heads against it
    sc = toy_scenario(lead_gap_m=None, ego_speed=8.0)
    p = _planner(sc, **NO_PRED)
    p.compute_planner_trajectory(_input(sc, 0))
    inp = _input(sc, 1)
    p.compute_planner_trajectory(inp)
    assert "fallback.safety_heading" not in p.step_report()  # the same step, heading along the route
    q = _planner(sc, **NO_PRED)
    q.compute_planner_trajectory(_input(sc, 0))
    ego = inp.ego_history
    reversed_ego = dataclasses.replace(ego, heading=ego.heading + np.pi)
    traj = q.compute_planner_trajectory(dataclasses.replace(inp, ego_history=reversed_ego))
    rep = q.step_report()
    assert rep["fallback.safety_heading"] == 1.0 and rep["fallback.emergency_stop"] == 1.0
    assert np.all(np.diff(traj.velocity) <= 1e-9) and np.allclose(np.cos(traj.heading - reversed_ego.heading[-1]), 1.0)
    assert float(np.hypot(traj.x[-1] - traj.x[0], traj.y[-1] - traj.y[0])) < 10.0  # stops, never 40 m the wrong way
