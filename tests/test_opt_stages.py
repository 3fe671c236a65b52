"""gcpgp-opt stages called on their own, the typed step report and ``GCPGPOptPlanner.from_yaml``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gcpgp_opt.config import ConfigError
from gcpgp_opt.opt.bench import toy_scenario
from gcpgp_opt.opt.candidates import CandidateKind
from gcpgp_opt.opt.config import DEFAULT_CONFIG_PATH, load_opt_config
from gcpgp_opt.opt.planner import GCPGPOptPlanner
from gcpgp_opt.opt.report import FALLBACK_STAGES, VIOLATIONS, SelectionSummary, StepReport
from gcpgp_opt.opt.stages import Executed, Features, Selected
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
    assert p._execution.check([smoothed.plan], f, 1.0) == [True]  # a free road keeps every gate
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
