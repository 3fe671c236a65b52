"""gcpgp-opt planner: executed-plan properties, every fallback path with counts, a tiny closed-loop run."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from handbuilt import toy_scenario

from gcpgp_opt.metrics.aggregate import score_closed_loop
from gcpgp_opt.opt.candidates import CandidateKind
from gcpgp_opt.opt.planner import FALLBACK_STAGES, GCPGPOptPlanner, make_gcpgp_opt
from gcpgp_opt.opt.stages import FinalCheck, SmoothingStage
from gcpgp_opt.planners.base import PlannerInitialization, PlannerInput
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.types import AgentTracks, Trajectory
from solvers.status import SolveStatus

NO_PRED = {"predictor.enabled": False}


def _input(sc: Scenario, iteration: int = 0) -> PlannerInput:
    k = sc.num_history + iteration
    sl = slice(k - sc.num_history, k + 1)
    ag = sc.agents
    agents = AgentTracks(
        track_id=ag.track_id,
        agent_type=ag.agent_type,
        **{f: getattr(ag, f)[:, sl] for f in ("x", "y", "heading", "vx", "vy", "length", "width", "valid")},
    )
    return PlannerInput(
        iteration=iteration,
        time_s=iteration * sc.dt,
        ego_history=sc.ego.slice(sl),
        agent_history=agents,
        traffic_lights=sc.traffic_lights.at(k),
    )


def _planner(sc: Scenario, **options: Any) -> GCPGPOptPlanner:
    p = make_gcpgp_opt(**options)
    p.initialize(
        PlannerInitialization(map=sc.map, route=sc.route, mission_goal=sc.mission_goal, ego_params=sc.ego_params)
    )
    return p


def _check_trajectory(traj: Trajectory, sc: Scenario, planner: GCPGPOptPlanner, iteration: int = 0) -> None:
    cfg = planner.config
    assert traj.time_s.shape == (81,) and traj.time_s[-1] == pytest.approx(8.0) and traj.is_finite()
    assert np.all(traj.velocity >= 0.0)
    k0 = sc.num_history + iteration
    assert np.hypot(traj.x[0] - sc.ego.x[k0], traj.y[0] - sc.ego.y[k0]) < 0.05  # starts at the ego
    tol = 1.0 + cfg.limits.tolerance
    assert np.all(traj.acceleration <= cfg.limits.a_max_mps2 * tol)
    assert np.all(traj.acceleration >= cfg.limits.a_min_mps2 * tol)
    assert np.all(np.abs(np.diff(traj.acceleration)) / 0.1 <= cfg.limits.j_max_mps3 * tol)


def test_nominal_step_uses_every_stage_without_fallbacks() -> None:
    sc = toy_scenario()
    p = _planner(sc, **NO_PRED)
    traj = p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    _check_trajectory(traj, sc, p)
    for stage in ("path_qp", "speed_qp", "ruckig", "emergency_stop", "exception", "casadi"):
        assert rep[f"fallback.{stage}"] == 0.0, stage
    assert rep["fallback.predictor"] == 1.0  # predictor disabled -> rule-based candidates only
    assert all(rep[f"violations.{k}"] == 0.0 for k in ("lon_accel", "jerk", "lat_accel", "curvature"))
    for stage in ("features", "predictor", "candidates", "rollout", "scoring", "path_qp", "speed_qp", "ruckig"):
        assert rep[f"time_ms.{stage}"] >= 0.0
    assert p.last_candidates is not None
    assert not np.any(p.last_candidates.kind == int(CandidateKind.PREDICTOR))
    # following the 5 m/s lead 30 m ahead: the plan slows down and never reaches it
    lead_x = sc.agents.x[0, sc.num_history] + 5.0 * traj.time_s
    assert np.all(traj.x + sc.ego_params.front_length < lead_x - 2.25 - 1.0)


def test_trajectory_respects_limits_from_a_harsh_initial_state() -> None:
    sc = toy_scenario(ego_speed=14.0, lead_gap_m=12.0, lead_speed=0.0)  # stopped car close ahead
    p = _planner(sc, **NO_PRED)
    traj = p.compute_planner_trajectory(_input(sc))
    assert traj.is_finite() and np.all(traj.velocity >= 0.0)
    rep = p.step_report()
    assert rep["fallback.exception"] == 0.0
    assert traj.velocity[-1] < 14.0


class _Predictor:
    def __init__(self, fail: bool = False) -> None:
        self.fail = fail
        self.initialized = False

    def initialize(self, initialization: PlannerInitialization) -> None:
        self.initialized = True

    def predict_modes(self, current_input: PlannerInput) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.fail:
            raise RuntimeError("checkpoint missing")
        ego = current_input.ego_state
        times = np.arange(1, 17) * 0.5
        xs = [float(ego.x[0]) + v * times for v in (8.0, 4.0)]
        modes = np.stack([np.stack([x, np.zeros(16)], -1) for x in xs])
        return modes, np.array([0.8, 0.2]), times


def test_predictor_modes_become_candidates() -> None:
    sc = toy_scenario()
    pred = _Predictor()
    p = _planner(sc, predictor=pred)
    traj = p.compute_planner_trajectory(_input(sc))
    assert pred.initialized and p.step_report()["fallback.predictor"] == 0.0
    c = p.last_candidates
    assert c is not None
    # the two modes and their centreline twins (candidates.mode_centerline, shipped on)
    modes = np.flatnonzero(c.kind == int(CandidateKind.PREDICTOR))
    assert modes.size == 4 and np.allclose(c.probability[modes], [0.8, 0.2, 0.8, 0.2])
    assert np.all(np.isnan(c.offset_m[modes[:2]])) and np.allclose(c.offset_m[modes[2:]], 0.0)
    _check_trajectory(traj, sc, p)
    off = _planner(sc, predictor=_Predictor(), **{"candidates.mode_centerline": False})
    off.compute_planner_trajectory(_input(sc))
    assert off.last_candidates is not None
    assert int(np.sum(off.last_candidates.kind == int(CandidateKind.PREDICTOR))) == 2


def test_predictor_failure_falls_back_to_rule_based_proposals() -> None:
    sc = toy_scenario()
    p = _planner(sc, predictor=_Predictor(fail=True))
    traj = p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    assert rep["fallback.predictor"] == 1.0 and rep["fallback.exception"] == 0.0
    assert p.last_candidates is not None
    kinds = set(p.last_candidates.kind.tolist())
    assert int(CandidateKind.PREDICTOR) not in kinds and int(CandidateKind.RULE_BASED) in kinds
    _check_trajectory(traj, sc, p)


def test_unavailable_predictor_variant_is_an_error_unless_the_fallback_is_allowed() -> None:
    from gcpgp_opt.opt.planner import PredictorUnavailableError

    sc = toy_scenario()
    with pytest.raises(PredictorUnavailableError, match="no-such-predictor"):
        _planner(sc, **{"predictor.variant": "no-such-predictor"})
    p = _planner(sc, allow_predictor_fallback=True, **{"predictor.variant": "no-such-predictor"})
    p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    assert rep["fallback.predictor"] == 1.0 and rep["fallback.predictor_unavailable"] == 1.0


@pytest.mark.parametrize("crn", [True, False])
def test_common_random_numbers_reach_the_predictor(crn: bool) -> None:
    p = make_gcpgp_opt(**{"predictor.common_random_numbers": crn})
    pred = p._build_predictor()
    assert pred is not None and pred.resample_per_step is (not crn)


def test_path_qp_failure_uses_the_raw_candidate_path(monkeypatch: pytest.MonkeyPatch) -> None:
    from solvers import path_qp

    real = path_qp.PathQP.solve

    def infeasible(self: Any, prob: Any) -> Any:
        return dataclasses.replace(real(self, prob), status=SolveStatus.INFEASIBLE)

    monkeypatch.setattr(path_qp.PathQP, "solve", infeasible)
    sc = toy_scenario()
    p = _planner(sc, **NO_PRED)
    traj = p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    assert rep["fallback.path_qp"] == 1.0 and rep["fallback.exception"] == 0.0
    _check_trajectory(traj, sc, p)
    assert np.all(np.abs(traj.y) < 1.2)  # the raw candidate stays in its lane


def test_speed_qp_failure_uses_ruckig_cruise_or_stop(monkeypatch: pytest.MonkeyPatch) -> None:
    from solvers import speed_qp

    real = speed_qp.SpeedQP.solve

    def failed(self: Any, prob: Any, tolerance_scale: float = 1.0) -> Any:  # the relaxed retry fails as well
        return dataclasses.replace(real(self, prob, tolerance_scale), status=SolveStatus.MAX_ITER)

    monkeypatch.setattr(speed_qp.SpeedQP, "solve", failed)
    sc = toy_scenario()
    p = _planner(sc, **NO_PRED)
    traj = p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    assert rep["fallback.speed_qp"] == 1.0 and rep["fallback.ruckig"] == 0.0 and rep["fallback.exception"] == 0.0
    _check_trajectory(traj, sc, p)


def test_ruckig_error_gives_a_safe_stop(monkeypatch: pytest.MonkeyPatch) -> None:
    import ruckig

    from solvers import ruckig_profile

    def boom(*args: Any, **kwargs: Any) -> Any:
        raise ruckig.RuckigError("injected failure")

    monkeypatch.setattr(ruckig_profile.RuckigProfiler, "_calc", boom)
    sc = toy_scenario()
    p = _planner(sc, **NO_PRED)
    traj = p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    assert rep["fallback.ruckig"] == 1.0 and rep["fallback.exception"] == 0.0
    assert traj.is_finite() and np.all(traj.velocity >= 0.0) and traj.velocity[-1] == 0.0
    assert np.all(traj.acceleration >= p.config.limits.a_min_mps2 * (1 + p.config.limits.tolerance))


class _Refiner:
    """Stub refinement stage: shifts the QP plan left by ``dy`` [m] and scales its speed by ``v_scale``."""

    horizon = 40

    def __init__(self, ok: bool, dy: float = 0.0, v_scale: float = 1.0) -> None:
        self.ok, self.dy, self.v_scale = ok, dy, v_scale
        self.calls = 0
        self.last_v: np.ndarray | None = None

    def refine(self, state: Any, x: np.ndarray, y: np.ndarray, heading: np.ndarray, v: np.ndarray) -> Any:
        self.calls += 1
        n = self.horizon + 1
        self.last_v = v[:n].copy()
        ramp = np.clip(np.arange(n) / 10.0, 0.0, 1.0)  # start at the ego, reach dy after 1 s
        x0 = x[0] + np.cumsum(np.r_[0.0, np.diff(x[:n])]) * self.v_scale
        return self.ok, x0, y[:n] + self.dy * ramp, heading[:n], v[:n] * self.v_scale, np.zeros(n), "stub"


def test_casadi_failure_keeps_the_qp_result() -> None:
    sc = toy_scenario()
    base = _planner(sc, **NO_PRED).compute_planner_trajectory(_input(sc))
    ref = _Refiner(ok=False)
    p = _planner(sc, refiner=ref, **NO_PRED)
    traj = p.compute_planner_trajectory(_input(sc))
    assert ref.calls == 1 and p.step_report()["fallback.casadi"] == 1.0
    assert np.allclose(traj.x, base.x) and np.allclose(traj.velocity, base.velocity)


def test_casadi_runs_between_the_speed_qp_and_ruckig() -> None:
    sc = toy_scenario(lead_gap_m=None)
    base_p = _planner(sc, **NO_PRED)
    base = base_p.compute_planner_trajectory(_input(sc))
    # lateral: ruckig's executed plan follows the refined path (0.5 m left after 1 s, within the horizon)
    ref = _Refiner(ok=True, dy=0.5)
    # (the stub's kinked shift is far beyond the curvature limit: the safety gate is lifted for it)
    p = _planner(sc, refiner=ref, **NO_PRED, **{"safety.limit_factor": 100.0})
    traj = p.compute_planner_trajectory(_input(sc))
    assert ref.calls == 1 and p.step_report()["fallback.casadi"] == 0.0
    assert ref.last_v is not None and ref.last_v.shape == (41,)  # it got the QP plan's 4 s
    k = np.flatnonzero((traj.time_s >= 1.5) & (traj.time_s <= 3.5))
    dy = traj.y[k] - np.interp(traj.x[k], base.x, base.y)
    assert np.all(np.abs(dy - 0.5) < 0.1)
    _check_trajectory(traj, sc, p)
    # longitudinal: a refinement that drives at half the QP speed makes ruckig's executed plan slower
    slow = _planner(sc, refiner=_Refiner(ok=True, v_scale=0.5), **NO_PRED)
    traj_slow = slow.compute_planner_trajectory(_input(sc))
    assert slow.step_report()["fallback.casadi"] == 0.0
    assert traj_slow.x[40] - traj_slow.x[0] < 0.8 * (base.x[40] - base.x[0])
    _check_trajectory(traj_slow, sc, slow)


def test_casadi_enabled_without_a_usable_module_is_counted(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    real = importlib.import_module

    def no_casadi(name: str, *args: Any) -> Any:
        if name == "solvers.casadi_refine":
            raise ImportError("No module named 'solvers.casadi_refine'")
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", no_casadi)
    sc = toy_scenario()
    p = _planner(sc, **{"casadi.enabled": True}, **NO_PRED)
    traj = p.compute_planner_trajectory(_input(sc))
    assert p.step_report()["fallback.casadi"] == 1.0
    _check_trajectory(traj, sc, p)


def test_emergency_stop_when_every_candidate_collides() -> None:
    # a wall of stopped cars across both lanes right in front of a fast ego
    sc = toy_scenario(ego_speed=12.0, lead_gap_m=9.0, lead_speed=0.0)
    ag = sc.agents
    wall = AgentTracks(
        track_id=np.array([1, 2]),
        agent_type=np.repeat(ag.agent_type, 2),
        x=np.repeat(ag.x, 2, axis=0),
        y=np.stack([ag.y[0], ag.y[0] + 3.5]),
        heading=np.repeat(ag.heading, 2, axis=0),
        vx=np.repeat(ag.vx, 2, axis=0),
        vy=np.repeat(ag.vy, 2, axis=0),
        length=np.repeat(ag.length, 2, axis=0),
        width=np.repeat(ag.width, 2, axis=0),
        valid=np.repeat(ag.valid, 2, axis=0),
    )
    sc = dataclasses.replace(sc, agents=wall)
    p = _planner(sc, **NO_PRED)
    traj = p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    assert rep["fallback.emergency_stop"] == 1.0 and rep["fallback.exception"] == 0.0
    assert traj.velocity[-1] == 0.0 and np.all(np.diff(traj.velocity) <= 1e-9)
    lim = p.config.limits
    tol = 1 + lim.tolerance
    # an emergency stop brakes harder than the comfort limits, within the emergency ones (and is counted so)
    assert traj.acceleration.min() < lim.a_min_mps2 and np.all(traj.acceleration >= lim.emergency_a_min_mps2 * tol)
    assert np.all(np.abs(np.diff(traj.acceleration)) / 0.1 <= lim.emergency_j_max_mps3 * tol)
    assert all(rep[f"violations.{k}"] == 0.0 for k in ("lon_accel", "jerk", "lat_accel", "curvature"))


def test_previous_plan_is_reused_and_initial_state_comes_from_it() -> None:
    sc = toy_scenario(lead_gap_m=None)
    p = _planner(sc, **NO_PRED)
    p.compute_planner_trajectory(_input(sc, 0))
    p.compute_planner_trajectory(_input(sc, 1))
    assert p.last_candidates is not None
    assert int(np.sum(p.last_candidates.kind == int(CandidateKind.PREVIOUS))) == 1
    assert p.step_report()["init.replanned"] == 0.0  # the expert log stays close to the first plan


def test_tiny_closed_loop_run_completes_without_failures() -> None:
    sc = toy_scenario(num_iterations=40)
    planner = build_planner("gcpgp-opt", **NO_PRED)
    hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE)
    assert hist.error is None and hist.failures == []
    reps = hist.step_reports
    assert len(reps) == 40
    assert sum(r.get("fallback.exception", 0.0) for r in reps) == 0.0
    assert sum(r.get(f"violations.{k}", 0.0) for r in reps for k in ("lon_accel", "jerk", "lat_accel")) == 0.0
    assert set(FALLBACK_STAGES) <= {k[9:] for k in reps[-1] if k.startswith("fallback.")}
    res = score_closed_loop(hist)
    assert res.metrics["no_at_fault_collisions"] == 1.0 and res.metrics["drivable_area_compliance"] == 1.0
    assert res.score > 0.5


def test_only_the_most_probable_modes_are_kept() -> None:
    sc = toy_scenario()
    p = _planner(sc, predictor=_Predictor(), **{"predictor.max_modes": 1})
    p.compute_planner_trajectory(_input(sc))
    assert p.last_candidates is not None
    pred = p.last_candidates.kind == int(CandidateKind.PREDICTOR)
    assert int(pred.sum()) == 2 and np.allclose(p.last_candidates.probability[pred], 0.8)  # the mode + its twin


def test_failed_final_check_tries_the_next_candidates_then_stops(monkeypatch: pytest.MonkeyPatch) -> None:
    sc = toy_scenario()
    p = _planner(sc, **NO_PRED)
    calls: list[int] = []

    def never_ok(self: Any, plans: Any, *args: Any) -> list[bool]:
        calls.append(1)
        return [False] * len(plans)

    monkeypatch.setattr(FinalCheck, "__call__", never_ok)
    traj = p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    assert len(calls) == 1 + p.config.selector.max_retries
    assert rep["fallback.final_check"] == 1.0 and rep["fallback.emergency_stop"] == 1.0
    assert rep["selected.kind"] == float(CandidateKind.EMERGENCY)
    assert traj.velocity[-1] == 0.0 and np.all(traj.velocity >= 0.0)


def test_final_check_passes_on_a_free_road() -> None:
    sc = toy_scenario(lead_gap_m=None)
    p = _planner(sc, **NO_PRED)
    p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    assert rep["fallback.final_check"] == 0.0 and rep["fallback.emergency_stop"] == 0.0
    assert rep["time_ms.final_check"] > 0.0


def test_real_casadi_stage_refines_without_fallback() -> None:
    pytest.importorskip("casadi")
    sc = toy_scenario()
    p = _planner(sc, **{"casadi.enabled": True, "casadi.max_cpu_time_s": 1.0}, **NO_PRED)
    for it in range(3):
        traj = p.compute_planner_trajectory(_input(sc, it))
        assert p.step_report()["fallback.casadi"] == 0.0, p.last_error
        _check_trajectory(traj, sc, p, it)
    assert p.step_report()["time_ms.casadi"] > 0.0


def test_profile_knots_drop_touch_and_go_but_end_at_a_real_stop() -> None:
    from gcpgp_opt.opt.smoothing import SampledProfile, _profile_knots

    t = np.arange(81, dtype=np.float64) * 0.1
    knots = np.arange(1.0, 9.0)
    # slows to rest at 2 s, then drives on (touch and go): the standing knot is dropped
    v = np.interp(t, [0.0, 2.0, 3.0, 8.0], [2.0, 0.0, 1.0, 6.0])
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
    kt, s_k, v_k, _ = _profile_knots(SampledProfile(t, s, v, np.asarray(np.gradient(v, t), np.float64)), knots)
    assert 2.0 not in kt and kt[-1] == 8.0 and np.all(v_k > 0.05)
    # comes to rest at 3 s and stays: the chain ends there at (s_stop, 0, 0)
    v2 = np.interp(t, [0.0, 3.0, 8.0], [3.0, 0.0, 0.0])
    s2 = np.concatenate([[0.0], np.cumsum(0.5 * (v2[1:] + v2[:-1]) * 0.1)])
    kt2, s_k2, v_k2, a_k2 = _profile_knots(SampledProfile(t, s2, v2, np.asarray(np.gradient(v2, t), np.float64)), knots)
    assert kt2[-1] == 3.0 and v_k2[-1] == 0.0 and a_k2[-1] == 0.0
    assert s_k2[-1] == pytest.approx(s2[-1], abs=0.05)
    # a touch-and-go dip at 0.5 s, then a real stop at 6 s (seed-8 closed loop): the chain must end at the
    # second rest, never go back to the dip's station (a backwards knot made ruckig's position chain fail and
    # its velocity fallback undershoot v = 0, a jerk step of 4.6 m/s^3 when the stop was held)
    v3 = np.interp(t, [0.0, 0.4, 0.6, 2.0, 4.0, 6.0, 8.0], [0.5, 0.0, 0.0, 0.4, 0.8, 0.01, 0.01])
    s3 = np.concatenate([[0.0], np.cumsum(0.5 * (v3[1:] + v3[:-1]) * 0.1)])
    kt3, s_k3, v_k3, _ = _profile_knots(SampledProfile(t, s3, v3, np.asarray(np.gradient(v3, t), np.float64)), knots)
    assert kt3[-1] == 6.0 and v_k3[-1] == 0.0
    assert np.all(np.diff(s_k3) >= 0.0)
    assert s_k3[-1] == pytest.approx(s3[-1], abs=0.05)


def test_speed_qp_stays_feasible_when_the_limit_drops_below_an_accelerating_ego() -> None:
    from gcpgp_opt.opt.config import load_opt_config
    from gcpgp_opt.opt.smoothing import Smoother, SpeedPlan
    from gcpgp_opt.types import VehicleParameters

    cfg = load_opt_config()
    sm = Smoother(cfg, VehicleParameters())
    t = sm.t
    # ego at 5.66 m/s still accelerating at 0.96 m/s^2; the curve limit is 5.42 m/s 0.1 s ahead
    v_max = np.full(t.shape, 5.3)
    v_max[0] = 5.66
    inf = np.full(t.shape, np.inf)
    plan = SpeedPlan(t, v_max, inf, inf, np.full(t.shape, 5.3), 5.3 * t, None)
    out, fell_back = sm.speed.plan_speed(plan, (5.66, 0.96))
    assert not fell_back and out.result is not None
    sq = cfg.speed_qp
    assert np.all(np.diff(out.result.a) / 0.1 >= -sq.j_max_mps3 * 1.01)
    assert out.result.v[-1] <= 5.3 + 0.05  # it does slow down to the limit as fast as the jerk bound allows


def _straight_smoother(length_m: float) -> tuple[Any, Any, Any]:
    """(config, Smoother, ArcLength) on a straight reference of twice ``length_m``, the path on it (l = 0)."""
    from gcpgp_opt.opt.config import load_opt_config
    from gcpgp_opt.opt.smoothing import ArcLength, PathPlan, Smoother
    from gcpgp_opt.types import VehicleParameters
    from solvers.reference_path import ReferencePath

    cfg = load_opt_config()
    sm = Smoother(cfg, VehicleParameters())
    ref = ReferencePath.from_polyline(np.array([[0.0, 0.0], [2.0 * length_m, 0.0]]), ds=0.5)
    s = np.linspace(0.0, length_m, int(length_m / 10.0) + 1)
    zero = np.zeros_like(s)
    return cfg, sm, ArcLength.build(ref, PathPlan(s, zero, zero, zero), 0.0, length_m)


def test_profile_from_a_state_that_must_overshoot_standstill_is_softened_not_stopped_with_a_jump() -> None:
    # 0.89 m/s while braking at -4 m/s^2 (an emergency plan the controller did not follow): with j_max 3.3 the
    # deceleration cannot unwind before v = 0 (v0 < a0^2 / 2j); ruckig would stop with an acceleration jump
    from gcpgp_opt.opt.smoothing import SpeedPlan
    from solvers.speed_qp import SpeedQPResult

    cfg, sm, arc = _straight_smoother(100.0)
    t = sm.t
    inf = np.full(t.shape, np.inf)
    plan = SpeedPlan(t, np.full(t.shape, 5.0), inf, inf, np.full(t.shape, 1.0), 1.0 * t, None)
    out, fell_back = sm.speed.plan_speed(plan, (0.89, -4.0))
    assert not fell_back and isinstance(out.result, SpeedQPResult)
    prof, flags = sm.profile(out, (0.89, -4.0), arc)
    j_max = cfg.ruckig_limits()["j_max"]
    assert flags["ruckig"] == 0.0
    assert prof.a[0] == pytest.approx(-np.sqrt(2.0 * j_max * 0.89), rel=1e-6)
    assert np.all(np.abs(np.diff(prof.a)) / 0.1 <= j_max * 1.001)  # no jump at a standstill
    assert np.all(prof.v >= 0.0)


def test_single_limit_fallback_profiles_keep_the_curve_speed_limit() -> None:
    # ruckig profiles with one v_max (the cruise without a speed-QP solution, the position-interface stop that
    # replaces an overrunning profile) know no curve; a time-optimal stop even speeds up before braking (seed-8
    # closed loop: 5.7 m/s through a 0.14 1/m curve, 4.5 m/s^2 lateral). Their v_max is the lowest curve / legal
    # limit on the stretch they may drive.
    from gcpgp_opt.opt.smoothing import SpeedPlan

    _, sm, arc = _straight_smoother(200.0)
    t = sm.t
    limit_s = np.arange(0.0, 200.0, 1.0)
    limit_v = np.where((limit_s > 10.0) & (limit_s < 30.0), 3.0, 10.0)  # a curve 10-30 m ahead
    inf = np.full(t.shape, np.inf)
    v_ref = np.full(t.shape, 6.0)
    plan = SpeedPlan(t, np.full(t.shape, 10.0), inf, inf, v_ref, 6.0 * t, None, limit_s, limit_v)
    assert sm._speed_cap_until(plan, arc, 9.0, 10.0) == pytest.approx(10.0)  # the curve is beyond the stretch
    assert sm._speed_cap_until(plan, arc, 11.0, 10.0) == pytest.approx(3.0)  # it is on it
    assert sm._speed_cap_until(plan, arc, np.inf, 2.0) == pytest.approx(2.0)  # never above the given cap
    prof, flags = sm.profile(plan, (2.0, 0.0), arc)  # no QP result: the cruise fallback
    assert flags["ruckig"] == 0.0
    assert float(np.max(prof.v)) <= 3.0 + 1e-6
    assert np.all(prof.v >= 0.0)


def test_cruise_fallback_caps_its_speed_over_the_stretch_it_drives_not_the_st_minimum() -> None:
    # the ST upper bound varies in time (a crossing agent blocks 15 m for the first second only): its minimum
    # is no limit on how far the cruise goes, so the curve 30-50 m ahead must cap the cruise (seed-0 reactive
    # closed loop: 11 m/s through a 0.12 1/m curve after a failed speed QP)
    from gcpgp_opt.opt.smoothing import SpeedPlan

    _, sm, arc = _straight_smoother(200.0)
    t = sm.t
    limit_s = np.arange(0.0, 200.0, 1.0)
    limit_v = np.where((limit_s > 30.0) & (limit_s < 50.0), 3.0, 12.0)
    s_hi = np.where(t < 1.0, 15.0, np.inf)
    v_ref = np.full(t.shape, 10.0)
    plan = SpeedPlan(t, np.full(t.shape, 12.0), s_hi, s_hi, v_ref, 10.0 * t, None, limit_s, limit_v)
    prof, flags = sm.profile(plan, (5.0, 0.0), arc)
    assert flags["ruckig"] == 0.0
    in_curve = (prof.s > 30.0) & (prof.s < 50.0)
    assert float(np.max(prof.v[in_curve], initial=0.0)) <= 3.0 + 1e-6
    assert np.all(arc.to_station(prof.s) <= s_hi + sm.cfg.ruckig.st_tolerance_m)


def test_speed_qp_repasses_until_the_limit_holds_at_the_reached_stations() -> None:
    # v_max is indexed by time through the reference's stations: a 14 m/s reference reaches a 3 m/s curve 40-45 m
    # ahead early; a 12 m/s ego meets it later, when the time-indexed limit is high again. One re-solve with the
    # limit at the reached stations leaves 1.2 m/s over it (the previous code); the passes settle it
    from gcpgp_opt.opt.smoothing import SpeedPlan

    cfg, sm, _ = _straight_smoother(200.0)
    t = sm.t
    limit_s = np.arange(0.0, 200.0, 0.5)
    limit_v = np.where((limit_s > 40.0) & (limit_s < 45.0), 3.0, 14.0)
    s_ref = 14.0 * t
    v_max = np.interp(s_ref, limit_s, limit_v)  # the limit where the (fast) reference is
    inf = np.full(t.shape, np.inf)
    plan = SpeedPlan(t, v_max, inf, inf, np.full(t.shape, 12.0), s_ref, None, limit_s, limit_v)
    out, fell_back = sm.speed.plan_speed(plan, (12.0, 0.0))
    assert not fell_back and out.result is not None
    res = out.result
    sq = cfg.speed_qp
    floor = np.maximum(12.0 + 0.8 * sq.a_min_mps2 * t, 0.0)
    reached = np.maximum(np.interp(res.s, limit_s, limit_v), floor)
    assert np.all(res.v <= reached + 0.05)


def test_speed_qp_at_its_iteration_cap_is_solved_again_cold_with_relaxed_tolerances() -> None:
    from gcpgp_opt.opt.smoothing import SpeedPlan
    from solvers.status import SolveStatus

    _, sm, _ = _straight_smoother(200.0)
    t = sm.t
    inf = np.full(t.shape, np.inf)
    plan = SpeedPlan(t, np.full(t.shape, 10.0), inf, inf, np.full(t.shape, 8.0), 8.0 * t, None)
    calls: list[tuple[SolveStatus, float]] = []
    inner = sm.speed._speed_qp.solve

    def solve(prob: Any, tolerance_scale: float = 1.0) -> Any:
        res = inner(prob, tolerance_scale)
        if not calls:
            res = dataclasses.replace(res, status=SolveStatus.MAX_ITER)
        calls.append((res.status, tolerance_scale))
        return res

    sm.speed._speed_qp.solve = solve  # type: ignore[method-assign]
    out, fell_back = sm.speed.plan_speed(plan, (8.0, 0.0))
    assert calls == [(SolveStatus.MAX_ITER, 1.0), (SolveStatus.OPTIMAL, 10.0)]  # the retry: relaxed tolerances
    assert not fell_back and out.result is not None and out.result.status is SolveStatus.OPTIMAL


def test_replanning_starts_from_the_measured_speed_and_acceleration() -> None:
    sc = toy_scenario(lead_gap_m=None)
    p = _planner(sc, **NO_PRED)
    p.compute_planner_trajectory(_input(sc, 0))
    assert p._prev_traj is not None
    # a measurement far from the plan (the vehicle did not follow it): speed and acceleration are taken from it
    v, a, replanned = p._initial_state(0.1, float(p._prev_traj.x[1]), float(p._prev_traj.y[1]), 0.3, -1.2)
    assert replanned and (v, a) == (0.3, -1.2)
    v_plan = float(np.interp(0.1, p._prev_traj.time_s, p._prev_traj.velocity))
    v2, _, replanned2 = p._initial_state(0.1, float(p._prev_traj.x[1]), float(p._prev_traj.y[1]), v_plan, -1.2)
    assert not replanned2 and v2 == pytest.approx(v_plan)


def test_after_an_exception_the_next_step_starts_from_the_measured_state(monkeypatch: pytest.MonkeyPatch) -> None:
    sc = toy_scenario(lead_gap_m=None)
    p = _planner(sc, **NO_PRED)
    p.compute_planner_trajectory(_input(sc, 0))

    def boom(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("injected")

    monkeypatch.setattr(p, "_plan", boom)
    traj = p.compute_planner_trajectory(_input(sc, 1))
    assert p.step_report()["fallback.exception"] == 1.0 and "injected" in str(p.last_error)
    assert traj.is_finite() and np.all(np.diff(traj.velocity) <= 1e-9)  # a braking trajectory
    # the braking plan is a reflex like an emergency stop: no earlier speed-QP state survives it
    assert p._prev_emergency and p._prev_qp is None
    xy = (float(traj.x[1]), float(traj.y[1]))
    v_plan = float(np.interp(0.1, traj.time_s, traj.velocity))
    assert p._initial_state(0.2, *xy, v_plan, -0.4) == (v_plan, -0.4, True)


@pytest.mark.parametrize("speed", [0.0, 10.0])
def test_path_approaches_an_offset_candidate_without_a_swerve(speed: float) -> None:
    # PDM-style proposal 1 m to the left of the centreline from its first pose on, ego on the centreline: the
    # path must reach the offset along the smoothstep blend (>= 2.5 s of travel), not within a few metres
    from types import SimpleNamespace

    from gcpgp_opt.opt.config import load_opt_config
    from gcpgp_opt.opt.smoothing import ObjectsInFrame, Smoother
    from gcpgp_opt.types import VehicleParameters
    from solvers.reference_path import ReferencePath

    cfg = load_opt_config()
    sm = Smoother(cfg, VehicleParameters())
    ref = ReferencePath.from_polyline(np.array([[0.0, 0.0], [300.0, 0.0]]), ds=0.5)
    frame = SimpleNamespace(
        ref=ref, corridor_at=lambda s: (np.full(np.shape(s), -3.5), np.full(np.shape(s), 3.5))
    )  # plan_path only uses the reference and the corridor
    e = np.zeros((0, 81))
    none = ObjectsInFrame(e, e, e, e, e, e, np.zeros(0), np.zeros(0, bool), np.zeros(0, bool))
    cand_s = 10.0 + np.linspace(0.0, max(speed, 2.0) * 8.0, 81)
    path, fell_back = sm.path.plan_path(frame, 10.0, (0.0, 0.0, 0.0), cand_s, np.ones(81), none, speed)  # type: ignore[arg-type]
    assert not fell_back
    blend = max(cfg.path_qp.lateral_blend_min_m, cfg.path_qp.lateral_blend_s * speed)
    l, _, ddl = path.sample(10.0 + np.linspace(0.0, 60.0, 241))
    assert abs(float(path.sample(np.array([10.0 + 0.2 * blend]))[0][0])) < 0.25  # still near the ego's offset
    assert float(path.sample(np.array([10.0 + 1.5 * blend]))[0][0]) == pytest.approx(1.0, abs=0.1)
    assert float(np.max(np.abs(ddl))) * max(speed, 1.0) ** 2 < 1.5  # lateral acceleration of the manoeuvre


def test_after_an_emergency_stop_the_plan_restarts_from_the_measured_state() -> None:
    sc = toy_scenario(lead_gap_m=None)
    p = _planner(sc, **NO_PRED)
    p.compute_planner_trajectory(_input(sc, 0))
    assert p._prev_traj is not None and not p._prev_emergency
    v_plan = float(np.interp(0.1, p._prev_traj.time_s, p._prev_traj.velocity))
    xy = (float(p._prev_traj.x[1]), float(p._prev_traj.y[1]))
    assert p._initial_state(0.1, *xy, v_plan, 0.0)[2] is False  # on the plan: keep it
    p._prev_emergency = True  # the controller follows a hard stop with a lag: do not continue the stop plan
    assert p._initial_state(0.1, *xy, v_plan, -0.7) == (v_plan, -0.7, True)


def test_unsolvable_candidate_path_falls_back_to_the_centreline_not_to_its_raw_offsets(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # when no attempt on the candidate's offsets solves (OSQP hit its iteration cap on a jagged mode in seed-8
    # closed loop; the raw offsets then gave 1.5-2.6 1/m on the executed plan), the fallback is a QP path along
    # the centreline approached from the ego's offset, counted as a fallback; the raw offsets come last
    import dataclasses
    from types import SimpleNamespace

    from gcpgp_opt.opt.config import load_opt_config
    from gcpgp_opt.opt.smoothing import ObjectsInFrame, Smoother
    from gcpgp_opt.types import VehicleParameters
    from solvers.path_qp import PathQP
    from solvers.reference_path import ReferencePath
    from solvers.status import SolveStatus

    real_solve = PathQP.solve

    def solve(self: PathQP, prob: object) -> object:  # fails on anything but a centreline reference
        res = real_solve(self, prob)  # type: ignore[arg-type]
        if float(np.max(np.abs(prob.l_ref[5:]))) > 0.5:  # type: ignore[attr-defined]
            return dataclasses.replace(res, status=SolveStatus.MAX_ITER)
        return res

    monkeypatch.setattr(PathQP, "solve", solve)
    cfg = load_opt_config()
    sm = Smoother(cfg, VehicleParameters())
    e = np.zeros((0, 81))
    none = ObjectsInFrame(e, e, e, e, e, e, np.zeros(0), np.zeros(0, bool), np.zeros(0, bool))
    ref = ReferencePath.from_polyline(np.array([[0.0, 0.0], [400.0, 0.0]]), ds=0.5)
    frame = SimpleNamespace(ref=ref, corridor_at=lambda s: (np.full(np.shape(s), -3.5), np.full(np.shape(s), 3.5)))
    v = 5.0
    cand_s = np.asarray(5.0 + v * np.arange(81) * 0.1, dtype=np.float64)
    cand_l = 1.5 * np.sign(np.sin(cand_s))  # a jagged mode
    path, fb = sm.path.plan_path(frame, 5.0, (0.3, 0.0, 0.0), cand_s, cand_l, none, v)  # type: ignore[arg-type]
    assert fb and path.qp is not None  # counted as a fallback, but a QP solution
    _, _, _, kappa = ref.frenet_to_cartesian(path.s, path.l, path.dl, path.ddl)
    k_steer = np.tan(cfg.path_qp.max_steer_rad) / VehicleParameters().wheel_base
    assert np.max(np.abs(kappa)) <= k_steer * 1.05
    assert abs(float(path.l[-1])) < 0.05  # back on the centreline


def test_path_curvature_keeps_lateral_acceleration_at_speed_but_follows_the_road() -> None:
    from types import SimpleNamespace

    from gcpgp_opt.opt.config import load_opt_config
    from gcpgp_opt.opt.smoothing import ObjectsInFrame, Smoother
    from gcpgp_opt.types import VehicleParameters
    from solvers.reference_path import ReferencePath

    cfg = load_opt_config()
    sm = Smoother(cfg, VehicleParameters())
    e = np.zeros((0, 81))
    none = ObjectsInFrame(e, e, e, e, e, e, np.zeros(0), np.zeros(0, bool), np.zeros(0, bool))
    corridor = lambda s: (np.full(np.shape(s), -3.5), np.full(np.shape(s), 3.5))  # noqa: E731
    v = 12.0
    cand_s = np.asarray(5.0 + v * np.arange(81) * 0.1, dtype=np.float64)
    a_lat = cfg.path_qp.lat_accel_max_mps2
    # 1. straight road, the ego 0.8 m off the centreline heading 0.1 rad further away: the correction back to the
    # candidate's offset 0 keeps |kappa| <= a_lat / v^2
    straight = ReferencePath.from_polyline(np.array([[0.0, 0.0], [400.0, 0.0]]), ds=0.5)
    frame = SimpleNamespace(ref=straight, corridor_at=corridor)
    path, fb = sm.path.plan_path(frame, 5.0, (0.8, 0.1, 0.0), cand_s, np.zeros(81), none, v)  # type: ignore[arg-type]
    assert not fb
    _, _, _, kappa = straight.frenet_to_cartesian(path.s, path.l, path.dl, path.ddl)
    assert np.max(np.abs(kappa[1:])) * v**2 <= a_lat * 1.05
    # a heading error the bound cannot correct inside the corridor: the QP retries with the steering limit alone
    # (a QP path, not the raw candidate)
    path, fb = sm.path.plan_path(frame, 5.0, (1.5, 0.3, 0.0), cand_s, np.zeros(81), none, v)  # type: ignore[arg-type]
    assert not fb and path.qp is not None
    # 2. a curve sharper than a_lat / v^2 (R = 30 m: 4.8 m/s^2 at 12 m/s) is still followed (the speed QP slows)
    th = np.linspace(0.0, np.pi, 300)
    circle = ReferencePath.from_polyline(np.column_stack([30.0 * np.sin(th), 30.0 * (1.0 - np.cos(th))]), ds=0.5)
    path2, fb2 = sm.path.plan_path(
        SimpleNamespace(ref=circle, corridor_at=corridor),  # type: ignore[arg-type]
        5.0,
        (0.0, 0.0, 0.0),
        cand_s,
        np.zeros(81),
        none,
        v,
    )
    assert not fb2 and np.max(np.abs(path2.l)) < 0.2


def test_predictor_progress_reference_charges_only_progress_below_the_expected_mode() -> None:
    sc = toy_scenario()
    costs = {}
    for ref in ("best", "predictor"):
        p = _planner(sc, predictor=_Predictor(), **{"cost.progress_reference": ref})
        p.compute_planner_trajectory(_input(sc))
        assert p.last_candidates is not None and p.last_scores is not None
        modes = p.last_candidates.indices_of(CandidateKind.PREDICTOR)
        costs[ref] = p.last_scores.terms["progress"][modes]
        gate = p.last_scores.gate[modes]
    assert np.all(gate > 0)
    # the slow (4 m/s) mode pays less when the expected mode progress, not the fastest proposal, is the bar
    assert costs["predictor"][1] < costs["best"][1]
    assert costs["predictor"][0] == 0.0  # the fast mode is above the expected progress


class _SlowPredictor(_Predictor):
    """One certain mode slowing at 1.2 m/s^2: the expert-like tail the learned selection should pick."""

    def predict_modes(self, current_input: PlannerInput) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ego = current_input.ego_state
        times = np.arange(1, 17) * 0.5
        v0 = float(ego.velocity[0])
        x = float(ego.x[0]) + v0 * times - 0.6 * times**2
        return np.stack([x, np.zeros(16)], -1)[None], np.array([1.0]), times


def test_learned_tail_changes_only_the_plan_after_its_start() -> None:
    sc = toy_scenario()
    plans, reports = {}, {}
    for on in (False, True):
        p = _planner(
            sc,
            predictor=_SlowPredictor(),
            **{
                "tail.enabled": on,
                "tail.start_s": 3.0,
                "cost.progress_reference": "best",
            },
        )
        plans[on] = p.compute_planner_trajectory(_input(sc))
        reports[on] = p.step_report()
        _check_trajectory(plans[on], sc, p)
    assert reports[False]["tail.used"] == 0.0 and reports[True]["tail.used"] == 1.0
    assert reports[True]["tail.kind"] == float(CandidateKind.PREDICTOR)
    a, b = plans[False], plans[True]
    d = np.hypot(a.x - b.x, a.y - b.y)
    assert np.all(d[a.time_s <= 1.0] < 0.05)  # the driven part is the main selection's
    assert d[-1] > 5.0 and b.x[-1] < a.x[-1]  # the tail follows the slower expert-like mode


def test_decoupled_tail_is_returned_but_never_becomes_the_planners_own_plan() -> None:
    sc = toy_scenario()
    off = _planner(sc, predictor=_SlowPredictor(), **{"tail.enabled": False, "cost.progress_reference": "best"})
    plain = off.compute_planner_trajectory(_input(sc))
    on = _planner(
        sc,
        predictor=_SlowPredictor(),
        **{"tail.enabled": True, "tail.start_s": 3.0, "cost.progress_reference": "best"},
    )
    tailed = on.compute_planner_trajectory(_input(sc))
    _check_trajectory(tailed, sc, on)
    assert on.step_report()["tail.used"] == 1.0
    assert tailed.x[-1] < plain.x[-1] - 5.0  # the returned plan ends with the slower expert-like mode
    assert on._prev_traj is not None  # ... while the planner keeps the untailed plan as its own
    np.testing.assert_allclose(on._prev_traj.x, plain.x, atol=1e-6)


class _TwoModePredictor(_Predictor):
    """A constant-speed mode and a mode slowing at 1.2 m/s^2, with probabilities (p_slow, 1 - p_slow)."""

    def __init__(self, p_slow: float) -> None:
        self.p_slow = p_slow

    def predict_modes(self, current_input: PlannerInput) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ego = current_input.ego_state
        times = np.arange(1, 17) * 0.5
        v0 = float(ego.velocity[0])
        x_fast = float(ego.x[0]) + v0 * times
        x_slow = x_fast - 0.6 * times**2
        xy = np.stack([np.stack([x_slow, np.zeros(16)], -1), np.stack([x_fast, np.zeros(16)], -1)])
        return xy, np.array([self.p_slow, 1.0 - self.p_slow]), times


def test_tail_follows_the_most_probable_gated_in_mode() -> None:
    # both sides of p_slow = 0.5: the tail is the more probable mode's, not a blend of the two
    sc = toy_scenario()
    ends = {}
    for p_slow in (0.1, 0.4, 0.6, 0.9):
        p = _planner(sc, predictor=_TwoModePredictor(p_slow), **{"tail.enabled": True})
        traj = p.compute_planner_trajectory(_input(sc))
        _check_trajectory(traj, sc, p)
        assert p.step_report()["tail.used"] == 1.0
        ends[p_slow] = float(traj.x[-1])
    assert abs(ends[0.1] - ends[0.4]) < 0.5 and abs(ends[0.6] - ends[0.9]) < 0.5
    assert ends[0.4] - ends[0.6] > 5.0  # the modes' end points are 38 m apart; the driven part is shared


def test_tail_filter_smooths_redrawn_modes_but_keeps_a_steady_tail() -> None:
    p = make_gcpgp_opt(**{"tail.enabled": True, "tail.previous_weight": 0.8})
    t = np.arange(81) * 0.1
    frame = object()
    # 1. a steady 5 m/s tail, replanned every 0.1 s from the advancing ego: the filter changes nothing
    for i in range(5):
        steady = 0.5 * i + 5.0 * t
        out = p._tail_filter.filter(0.1 * i, frame, steady)  # type: ignore[arg-type]
        np.testing.assert_allclose(out, steady, atol=1e-9)
    # 2. re-drawn modes alternating between 4 and 6 m/s: the filtered end moves far less
    p2 = make_gcpgp_opt(**{"tail.enabled": True, "tail.previous_weight": 0.8})
    ends_raw, ends = [], []
    for i in range(20):
        raw = 5.0 * 0.1 * i + (4.0 if i % 2 else 6.0) * t
        ends_raw.append(raw[-1])
        ends.append(p2._tail_filter.filter(0.1 * i, frame, raw)[-1])  # type: ignore[arg-type]
    assert np.std(np.diff(ends[10:])) < 0.3 * np.std(np.diff(ends_raw[10:]))
    # 3. a rebuilt reference path restarts the filter
    fresh = 5.0 * t
    np.testing.assert_array_equal(p2._tail_filter.filter(2.0, object(), fresh), fresh)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="previous_weight"):
        make_gcpgp_opt(**{"tail.previous_weight": 1.0})


def test_tail_blend_follows_the_main_plan_then_the_tail() -> None:
    q = make_gcpgp_opt(**{"tail.enabled": True, "tail.start_s": 2.0, "tail.ramp_s": 1.0})
    t = np.arange(81) * 0.1
    main, tail = 10.0 * t, 5.0 * t
    blend = SmoothingStage(q.config, None, None, False).blend_tail  # type: ignore[arg-type]
    assert blend(main, None) is main
    # the plan ends where the tail ends; a tail behind makes the reference wait, never reverse
    out2 = blend(main, tail)
    assert np.allclose(out2[t <= 2.0], main[t <= 2.0])
    assert out2[-1] == pytest.approx(tail[-1]) and np.all(np.diff(out2) >= 0.0)


def test_tail_config_is_validated() -> None:
    with pytest.raises(ValueError, match="tail"):
        make_gcpgp_opt(**{"tail.start_s": 7.5, "tail.ramp_s": 1.0})
    with pytest.raises(ValueError, match="station_weight"):
        make_gcpgp_opt(**{"tail.station_weight": -1.0})
    with pytest.raises(ValueError, match="reference_rate_max_deviation_m"):
        make_gcpgp_opt(**{"path_qp.reference_rate_max_deviation_m": 0.0})


def test_tail_speed_qp_twin_exists_only_with_a_station_weight() -> None:
    from gcpgp_opt.opt.config import load_opt_config
    from gcpgp_opt.opt.smoothing import Smoother
    from gcpgp_opt.types import VehicleParameters

    on = Smoother(load_opt_config(), VehicleParameters())
    off = Smoother(load_opt_config(overrides={"tail.station_weight": 0.0}), VehicleParameters())
    assert on.speed._speed_qp_tail is not None and off.speed._speed_qp_tail is None


_TAIL = {"tail.enabled": True, "tail.start_s": 3.0, "cost.progress_reference": "best"}


def test_driven_plan_failing_the_check_is_replaced_by_its_tail_twin_when_that_passes(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # open loop seed 10: the driven plan failed the final check where the same candidate smoothed with the tail
    # passed; the old code then stopped hard for one step (a 16 m jump of the plan end each way)
    sc = toy_scenario()
    p = _planner(sc, predictor=_SlowPredictor(), **_TAIL)
    calls: list[int] = []

    def tail_only(self: Any, plans: Any, *args: Any) -> list[bool]:
        calls.append(len(plans))
        return [False] + [True] * (len(plans) - 1)

    monkeypatch.setattr(FinalCheck, "__call__", tail_only)
    traj = p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    assert calls == [2]  # one batched check of both plans, no retry
    assert rep["tail.driven"] == 1.0 and rep["tail.used"] == 1.0
    assert rep["fallback.final_check"] == 0.0 and rep["fallback.emergency_stop"] == 0.0
    assert p._prev_traj is not None  # the tail plan is the planner's own plan this step
    np.testing.assert_allclose(p._prev_traj.x, traj.x)
    _check_trajectory(traj, sc, p)


def _no_objects() -> Any:
    """An empty ObjectsInFrame on the 81-sample grid."""
    from gcpgp_opt.opt.smoothing import ObjectsInFrame

    e = np.zeros((0, 81))
    return ObjectsInFrame(e, e, e, e, e, e, np.zeros(0), np.zeros(0, bool), np.zeros(0, bool))


def _centreline_path(sm: Any, frame: Any, s0: float, cand_s: np.ndarray, v0: float) -> Any:
    """The path QP's plan along the straight test road for a candidate on the centreline, with no objects."""
    path, _ = sm.path.plan_path(frame, s0, (0.0, 0.0, 0.0), cand_s, np.zeros(81), _no_objects(), v0)
    return path


def _straight_frame_and_smoother(**overrides: Any) -> tuple[Any, Any, Any, Any]:
    from types import SimpleNamespace

    from gcpgp_opt.opt.config import load_opt_config
    from gcpgp_opt.opt.smoothing import Smoother
    from gcpgp_opt.types import VehicleParameters
    from solvers.reference_path import ReferencePath

    cfg = load_opt_config(overrides=overrides) if overrides else load_opt_config()
    prm = VehicleParameters()
    ref = ReferencePath.from_polyline(np.array([[0.0, 0.0], [300.0, 0.0]]), ds=0.5)
    frame = SimpleNamespace(
        ref=ref,
        corridor_at=lambda s: (np.full(np.shape(s), -3.5), np.full(np.shape(s), 3.5)),
        speed_limit_at=lambda s: np.full(np.shape(s), 15.0),
        connectors=[],
        route_end=False,
    )
    return cfg, prm, Smoother(cfg, prm), frame


def _merging_object(s_start: float, speed: float, t_merge: float) -> Any:
    """A car driving along the path at ``speed`` from station ``s_start``, in the next lane (l = 3.5 m) until
    ``t_merge`` [s] and on the path (l = 0) after it."""
    from gcpgp_opt.opt.smoothing import ObjectsInFrame

    t = np.arange(81) * 0.1
    one = np.ones((1, 81))
    lat = np.where(t < t_merge, 3.5, 0.0)[None]
    return ObjectsInFrame(
        (s_start + speed * t)[None], lat, 2.3 * one, one, speed * one, 0.0 * one,
        np.zeros(1), np.zeros(1, bool), np.zeros(1, bool),
    )  # fmt: skip


def test_speed_bounds_follow_a_merging_object_behind_it() -> None:
    cfg, prm, sm, frame = _straight_frame_and_smoother()
    t = np.arange(81) * 0.1
    s0, v = 5.0, 10.0
    cand_s = s0 + v * t  # keeps 10 m/s: it would run into the car merging 25 m ahead at 8 m/s
    path = _centreline_path(sm, frame, s0, cand_s, v)
    obj = _merging_object(30.0, 8.0, 1.5)
    b = sm.speed.speed_bounds(frame, path, s0, v, cand_s, np.full(81, v), obj, set())
    sq = cfg.speed_qp
    rear = 30.0 + 8.0 * t - 2.3 - s0  # the car's rear relative to the ego rear axle
    on = t >= 1.5
    # behind it at the lead gap from its entry on (and before it, behind where it enters: s never decreases)
    want = rear - prm.front_length - sq.standstill_gap_m - sq.time_gap_s * 8.0
    np.testing.assert_allclose(b.s_hi[on], want[on], atol=1e-9)
    assert np.all(b.s_hi[~on] == pytest.approx(want[on][0]))
    assert np.all(np.diff(b.s_hi) >= -1e-9)  # rises with the car


def test_speed_bounds_leave_a_merging_object_to_the_gates_when_it_cannot_be_followed() -> None:
    _, _, sm, frame = _straight_frame_and_smoother()
    t = np.arange(81) * 0.1
    s0, v = 5.0, 15.0
    cand_s = s0 + v * t
    path = _centreline_path(sm, frame, s0, cand_s, v)
    # slow car cutting in 14 m ahead at 0.5 s: the configured braking can neither stay behind it nor stop before it
    close = sm.speed.speed_bounds(frame, path, s0, v, cand_s, np.full(81, v), _merging_object(19.0, 2.0, 0.5), set())
    assert np.all(np.isinf(close.s_hi))
    # the same car cutting in farther ahead can be followed: bounded
    far = sm.speed.speed_bounds(frame, path, s0, v, cand_s, np.full(81, v), _merging_object(70.0, 2.0, 0.5), set())
    assert np.isfinite(far.s_hi).any()


def test_speed_bounds_yield_before_a_fast_merging_object_that_cannot_be_followed_at_the_lead_gap() -> None:
    cfg, prm, sm, frame = _straight_frame_and_smoother()
    t = np.arange(81) * 0.1
    s0, v0 = 5.0, 5.0
    cand_s = s0 + 8.0 * t  # the candidate speeds up to 8 m/s: it meets the car where it merges
    path = _centreline_path(sm, frame, s0, cand_s, v0)
    # a 12 m/s car merging at 1 s, its rear then 17 m ahead: behind it at the lead gap (2 + 12 m) is out of reach,
    # a stop before its entry point (2 m margin) is not
    b = sm.speed.speed_bounds(frame, path, s0, v0, cand_s, np.full(81, 8.0), _merging_object(12.3, 12.0, 1.0), set())
    stop = 17.0 - prm.front_length - cfg.speed_qp.crossing_margin_m
    assert float(np.min(b.s_hi)) == pytest.approx(stop, abs=1e-6)


def _lane_object(s_start: float, speed: float, accel: float = 0.0) -> Any:
    """A car on the path (l = 0) forecast along it at ``speed`` from station ``s_start`` (half length 2.3 m),
    measured accelerating at ``accel`` [m/s^2] now."""
    from gcpgp_opt.opt.smoothing import ObjectsInFrame

    t = np.arange(81) * 0.1
    one = np.ones((1, 81))
    return ObjectsInFrame(
        (s_start + speed * t)[None], 0.0 * one, 2.3 * one, one, speed * one, 0.0 * one,
        np.full(1, accel), np.zeros(1, bool), np.zeros(1, bool),
    )  # fmt: skip


@pytest.mark.parametrize("recovery", [0.0, 4.0])
def test_speed_bounds_a_close_lead_keeps_its_current_gap(recovery: float) -> None:
    cfg, prm, sm, frame = _straight_frame_and_smoother(**{"speed_qp.gap_recovery_s": recovery})
    sq = cfg.speed_qp
    t = np.arange(81) * 0.1
    s0, v = 20.0, 10.0
    cand_s = s0 + v * t
    path = _centreline_path(sm, frame, s0, cand_s, v)
    gap_now = 5.0  # bumper gap; the full gap at 10 m/s is 2 m + 1 s x 10 m/s = 12 m
    lead = _lane_object(s0 + prm.front_length + gap_now + 2.3, 10.0)
    b = sm.speed.speed_bounds(frame, path, s0, v, cand_s, np.full(81, v), lead, set())
    full = sq.standstill_gap_m + sq.time_gap_s * 10.0
    gap = full if recovery == 0 else np.minimum(full, gap_now + (full - gap_now) * np.clip(t / recovery, 0, 1))
    want = gap_now + 10.0 * t - gap  # the lead's rear bumper gap now, driving on, minus the gap kept
    np.testing.assert_allclose(b.s_hi, np.maximum(want, 0.0), atol=1e-9)  # (never behind the ego's station)
    assert bool(np.all(want >= -1e-9)) == (recovery > 0)  # no braking to restore the gap at once


@pytest.mark.parametrize(
    ("accel", "gap_now", "on", "braking"),
    [(-0.5, 10.0, True, False), (-2.0, 10.0, True, True), (-2.0, 20.0, True, False), (-2.0, 10.0, False, False)],
)
def test_speed_bounds_a_close_lead_measured_braking_past_the_threshold_brakes_on_for_the_horizon(
    accel: float, gap_now: float, on: bool, braking: bool
) -> None:
    cfg, prm, sm, frame = _straight_frame_and_smoother(**{"speed_qp.lead_braking": on, "speed_qp.gap_recovery_s": 0.0})
    sq = cfg.speed_qp
    s0, v = 20.0, 10.0
    # -0.5 is below the threshold, -2.0 past it; a 10 m gap is inside the braking headway at 10 m/s, 20 m outside
    assert sq.lead_brake_min_mps2 == 1.0
    assert 10.0 < sq.standstill_gap_m + sq.lead_brake_headway_s * v < 20.0
    t = np.arange(81) * 0.1
    cand_s = s0 + v * t
    path = _centreline_path(sm, frame, s0, cand_s, v)
    lead = _lane_object(s0 + prm.front_length + gap_now + 2.3, 10.0, accel)
    b = sm.speed.speed_bounds(frame, path, s0, v, cand_s, np.full(81, v), lead, set())
    if braking:  # brakes at 2 m/s^2 for the horizon, then keeps the speed it reached
        tb = np.minimum(t, sq.lead_brake_horizon_s)
        v_lead = 10.0 - 2.0 * tb
        travel = 10.0 * tb - tb**2 + v_lead * (t - tb)
        want = gap_now + travel - (sq.standstill_gap_m + sq.time_gap_s * v_lead)
    else:  # constant speed
        want = gap_now + 10.0 * t - (sq.standstill_gap_m + sq.time_gap_s * 10.0)
    np.testing.assert_allclose(b.s_hi, np.maximum(want, 0.0), atol=1e-9)


@pytest.mark.parametrize(("v0", "horizon", "t_brake"), [(10.0, 1.5, 1.5), (2.0, 1.5, 1.0), (10.0, math.inf, 5.0)])
def test_braking_shortfall_brakes_for_the_horizon_or_to_a_stop_whichever_is_first(
    v0: float, horizon: float, t_brake: float
) -> None:
    from gcpgp_opt.opt.speed_plan import _braking_shortfall

    t = np.linspace(0.0, 8.0, 81)
    lost, v = _braking_shortfall(t, v0, -2.0, horizon)
    v_end = v0 - 2.0 * t_brake
    np.testing.assert_allclose(v, np.where(t < t_brake, v0 - 2.0 * t, v_end), atol=1e-9)
    tb = np.minimum(t, t_brake)
    np.testing.assert_allclose(lost, v0 * t - (v0 * tb - tb**2 + v_end * (t - tb)), atol=1e-9)
    assert np.all(np.diff(lost) >= -1e-12)  # the lead only ever falls further behind its constant-speed forecast


def _route_end_frame(extension_m: float) -> Any:
    """RouteFrame of a 100 m straight one-lane route that ends with its lane."""
    from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
    from gcpgp_opt.maps.lane_graph import LaneGraph
    from gcpgp_opt.opt.smoothing import RouteFrame
    from gcpgp_opt.planners.centerline import RoutePath

    lanes = {"E": lane_from_centerline("E", straight((0, 0), (100, 0)), 3.5, roadblock_id="re", speed_limit_mps=15.0)}
    graph = LaneGraph(lanes=link_lanes(lanes))
    cl = RoutePath.from_lanes(graph, ["E"])
    return RouteFrame.build(graph, cl, {"E"}, 0.5, 15.0, "re", extension_m=extension_m)


def test_route_frame_extends_the_reference_straight_past_a_route_end_and_keeps_the_end_station() -> None:
    plain = _route_end_frame(0.0)
    longer = _route_end_frame(40.0)
    assert plain.route_end and longer.route_end
    assert plain.end_s == pytest.approx(plain.ref.length)
    assert longer.end_s == pytest.approx(plain.end_s, abs=0.05)
    assert longer.ref.length == pytest.approx(plain.ref.length + 40.0, abs=0.6)
    x, y, h, _ = longer.ref.interpolate(np.array([longer.end_s + 30.0]))
    assert (float(x[0]), float(y[0]), float(h[0])) == pytest.approx((130.0, 0.0, 0.0), abs=0.05)  # straight on
    assert longer.grid_s[-1] <= longer.end_s + 1e-9  # the corridor is the mapped lane's only
    lo, hi = longer.corridor_at(np.array([longer.end_s + 20.0]))
    assert float(hi[0] - lo[0]) == pytest.approx(3.5, abs=0.1)  # and carries on past the end


def _route_end_bounds(d_end: float, v0: float, **overrides: Any) -> Any:
    """Speed bounds on the straight test road when the route ends ``d_end`` [m] ahead of the front bumper's stop
    point (front length and stop margin included)."""
    cfg, prm, sm, frame = _straight_frame_and_smoother(**overrides)
    s0 = 5.0
    frame.route_end = True
    frame.end_s = s0 + prm.front_length + cfg.speed_qp.stop_margin_m + d_end
    t = np.arange(81) * 0.1
    cand_s = s0 + v0 * t
    path = _centreline_path(sm, frame, s0, cand_s, v0)
    return cfg, sm.speed.speed_bounds(frame, path, s0, v0, cand_s, np.full(81, v0), _no_objects(), set())


def test_route_end_stop_is_planned_only_once_it_needs_the_configured_deceleration() -> None:
    cfg, _ = _route_end_bounds(1.0, 10.0)
    sq = cfg.speed_qp
    need = 10.0**2 / (2 * sq.route_end_decel_mps2) + 10.0 * sq.route_end_decel_mps2 / sq.j_max_mps3
    _, far = _route_end_bounds(need + 1.0, 10.0)  # farther than the stop at route_end_decel_mps2 needs
    assert np.all(np.isinf(far.s_hi))  # the road is taken to go on
    _, near = _route_end_bounds(need - 1.0, 10.0)
    assert float(np.max(near.s_hi)) == pytest.approx(need - 1.0)  # the stop before the end is planned
    _, always = _route_end_bounds(need + 50.0, 10.0, **{"speed_qp.route_end_decel_mps2": 0.0})
    assert float(np.max(always.s_hi)) == pytest.approx(need + 50.0)  # 0: planned at any distance


def _path_setup(half_width_m: float) -> tuple[object, object, object, object]:
    from types import SimpleNamespace

    from gcpgp_opt.opt.config import load_opt_config
    from gcpgp_opt.opt.smoothing import ObjectsInFrame, Smoother
    from gcpgp_opt.types import VehicleParameters
    from solvers.reference_path import ReferencePath

    cfg = load_opt_config()
    sm = Smoother(cfg, VehicleParameters())
    e = np.zeros((0, 81))
    none = ObjectsInFrame(e, e, e, e, e, e, np.zeros(0), np.zeros(0, bool), np.zeros(0, bool))
    ref = ReferencePath.from_polyline(np.array([[0.0, 0.0], [400.0, 0.0]]), ds=0.5)
    w = half_width_m
    frame = SimpleNamespace(ref=ref, corridor_at=lambda s: (np.full(np.shape(s), -w), np.full(np.shape(s), w)))
    return cfg, sm, frame, none


@pytest.mark.parametrize("heading_off", [0.0, 0.06])
def test_path_lateral_correction_at_speed_stays_under_the_executed_lateral_limit(heading_off: float) -> None:
    # a 125 m curve at 16 m/s (2.0 m/s^2), the ego 0.8 m outside the centreline heading further out: the road's
    # curvature + kappa_margin would allow 4.6 m/s^2 for the correction, above limits.lat_accel_max_mps2; the
    # margin is capped there, and the candidate's offset 0 is still reached
    from solvers.reference_path import ReferencePath

    cfg, sm, _, none = _path_setup(3.5)
    th = np.linspace(0.0, 1.5, 400)
    curve = ReferencePath.from_polyline(np.column_stack([125.0 * np.sin(th), 125.0 * (1.0 - np.cos(th))]), ds=0.5)
    frame = SimpleNamespace(ref=curve, corridor_at=lambda s: (np.full(np.shape(s), -3.5), np.full(np.shape(s), 3.5)))
    v = 16.0
    cand_s = np.asarray(5.0 + v * np.arange(81) * 0.1, dtype=np.float64)
    init = (-0.8, -heading_off, 0.0)  # outside of the left-hand curve
    path, fb = sm.path.plan_path(frame, 5.0, init, cand_s, np.zeros(81), none, v)  # type: ignore[attr-defined]
    assert not fb
    _, _, _, kappa = curve.frenet_to_cartesian(path.s, path.l, path.dl, path.ddl)
    assert float(np.max(np.abs(kappa))) * v**2 <= cfg.limits.lat_accel_max_mps2 * 1.02  # type: ignore[attr-defined]
    assert abs(float(path.l[-1])) < 0.1


@pytest.mark.parametrize(("exit_step", "passes"), [(15, False), (30, True)])
def test_final_check_leaves_a_late_drivable_area_exit_to_replanning(exit_step: int, passes: bool) -> None:
    # the final check's drivable gate covers selector.final_check_horizon_s (2 s = 21 samples): a roll-out whose
    # front corners leave the drivable area at sample 30 (3 s) passes it, one leaving at sample 15 does not
    from types import SimpleNamespace

    import shapely

    from gcpgp_opt.opt.config import load_opt_config
    from gcpgp_opt.opt.stages import corners_on_drivable
    from gcpgp_opt.types import VehicleParameters

    cfg = load_opt_config()
    params = VehicleParameters()
    n = cfg.selector.rollout_steps + 1
    x = np.linspace(0.0, 40.0, n)[None, :]
    area = shapely.box(-10.0, -2.0, float(x[0, exit_step]), 2.0)  # the road ends under the front bumper there
    shapely.prepare(area)
    roll = SimpleNamespace(x=x, y=np.zeros_like(x), heading=np.zeros_like(x))
    ctx = SimpleNamespace(drivable_area=area, ego_params=params)
    near = int(round(cfg.selector.final_check_horizon_s / cfg.dt_s)) + 1
    assert corners_on_drivable(roll, ctx, n)[0] == 0.0  # type: ignore[arg-type]  # the whole roll-out leaves it
    assert bool(corners_on_drivable(roll, ctx, near)[0] == 1.0) is passes  # type: ignore[arg-type]


@pytest.mark.parametrize("drift", [0.03, 0.05])
def test_a_lateral_drift_at_speed_is_corrected_under_the_lateral_acceleration_bound(drift: float) -> None:
    # the ego 1.5 m off a straight lane's centre (outside its corridor) drifting farther out at 16 m/s, as in a
    # recorded lane change: the corridor leaves the reach of the lateral-acceleration bound, so the correction
    # back to the centre is planned under it, not at the steering limit (a sharp swerve the safety gate refuses)
    from gcpgp_opt.opt.path_plan import reachable_offset

    cfg, sm, frame, none = _path_setup(1.75)
    v = 16.0
    cand_s = np.asarray(5.0 + v * np.arange(81) * 0.1, dtype=np.float64)
    path, fb = sm.path.plan_path(frame, 5.0, (1.5, drift, 0.0), cand_s, np.zeros(81), none, v)  # type: ignore[attr-defined]
    assert not fb
    _, _, _, kappa = frame.ref.frenet_to_cartesian(path.s, path.l, path.dl, path.ddl)  # type: ignore[attr-defined]
    assert float(np.max(np.abs(kappa))) * v**2 <= cfg.path_qp.lat_accel_max_mps2 * 1.02  # type: ignore[attr-defined]
    assert abs(float(path.l[-1])) < 0.1
    d = np.linspace(0.0, 60.0, 121)
    e = reachable_offset(d, 0.01, 0.005)
    assert np.all(np.diff(e) >= 0.0) and np.all(e <= 0.01 * d**3 / 6.0 + 1e-12)  # below the jerk-only reach
    np.testing.assert_allclose(np.diff(e, 2)[-10:] / 0.5**2, 0.005, rtol=1e-6)  # then the curvature bound held


def test_shipped_reference_fit_removes_centimetre_wiggles_of_a_recorded_lane() -> None:
    """A straight lane whose centreline wiggles by 8 mm every 8 m (NGSIM US-101: curvature +-0.005 1/m a few metres
    apart, 1.6 m/s^2 at 18 m/s, between the path QP's knots): under the old rate bound (0.01 1/m^2) the
    interpolating spline is kept and a plan along it at 30 m/s breaks the lateral-acceleration limit; the shipped
    bound refits it within the rate-only deviation cap, to under a third of its curvature."""
    from gcpgp_opt.opt.config import GCPGPOptConfig
    from solvers.reference_path import ReferencePath

    cfg = GCPGPOptConfig()
    pq = cfg.path_qp
    x = np.arange(0.0, 400.0, 0.5)
    pts = np.column_stack([x, 0.008 * np.sin(2 * np.pi * x / 8.0)])

    def fit(rate: float) -> ReferencePath:
        return ReferencePath.from_polyline(
            pts, cfg.reference_ds_m, 0.2, pq.reference_max_deviation_m, rate, pq.reference_rate_max_deviation_m
        )

    raw = fit(1.0)  # a rate bound the wiggle never reaches: the interpolating spline
    raw_rate = float(np.abs(raw.dcurvature).max())
    assert pq.reference_max_curvature_rate_1pm2 < raw_rate < 0.01
    assert 30.0**2 * float(np.abs(fit(0.01).curvature).max()) > cfg.limits.lat_accel_max_mps2
    shipped = fit(pq.reference_max_curvature_rate_1pm2)
    assert 0 < shipped.fit_deviation_m <= pq.reference_rate_max_deviation_m
    assert float(np.abs(shipped.curvature).max()) < 0.35 * float(np.abs(raw.curvature).max())


def _command_step(cfg: Any, res: Any, v_m: float, a_m: float) -> float:
    """[m/s^2] the LQR's acceleration command (``command_gain`` x the speed change to the look-ahead knot) minus
    the measured acceleration."""
    sq = cfg.speed_qp
    k = int(round(sq.command_lookahead_s / cfg.dt_s))
    return float(sq.command_gain * (res.v[k] - v_m) / sq.command_lookahead_s - a_m)


def test_command_window_keeps_the_controllers_command_within_the_step_of_the_measured_acceleration() -> None:
    # a recorded start at 14 m/s still accelerating at 1.2 m/s^2, a candidate that slows to 10 m/s: the QP's own
    # jerk-limited profile asks the controller for a 1.5 m/s^2 lower command at once (its 1 s look-ahead), which
    # the acceleration lag turns into a 5 m/s^3 jerk of the driven ego
    from gcpgp_opt.opt.smoothing import SpeedPlan

    cfg, sm, _ = _straight_smoother(200.0)
    t = sm.t
    inf = np.full(t.shape, np.inf)
    plan = SpeedPlan(t, np.full(t.shape, 20.0), inf, inf, np.full(t.shape, 10.0), 10.0 * t, None)
    free, fb_free = sm.speed.plan_speed(plan, (14.0, 1.2))
    held, fb_held = sm.speed.plan_speed(plan, (14.0, 1.2), measured=(14.0, 1.2))
    assert not fb_free and not fb_held and free.result is not None and held.result is not None
    step_max = cfg.speed_qp.command_step_max_mps2
    assert _command_step(cfg, free.result, 14.0, 1.2) < -step_max - 0.3
    assert _command_step(cfg, held.result, 14.0, 1.2) >= -step_max - 1e-3
    assert held.result.v[-1] < 10.5  # it still slows down to the candidate's speed
    off = dataclasses.replace(cfg, speed_qp=dataclasses.replace(cfg.speed_qp, command_window=False))
    from gcpgp_opt.opt.smoothing import Smoother
    from gcpgp_opt.types import VehicleParameters

    plain, _ = Smoother(off, VehicleParameters()).speed.plan_speed(plan, (14.0, 1.2), measured=(14.0, 1.2))
    assert plain.result is not None and np.allclose(plain.result.v, free.result.v, atol=1e-6)


def test_command_window_gives_way_to_a_hard_station_bound() -> None:
    # a stop 41 m ahead at 14 m/s: reachable at -3 m/s^2, not when the first second may only brake at ~1 m/s^2
    from gcpgp_opt.opt.smoothing import SpeedPlan

    cfg, sm, _ = _straight_smoother(200.0)
    sm.speed._speed_qp_soft = None  # the hard bound only
    t = sm.t
    s_hi = np.full(t.shape, 41.0)
    plan = SpeedPlan(t, np.full(t.shape, 20.0), s_hi, s_hi, np.full(t.shape, 14.0), 14.0 * t, None)
    out, fell_back = sm.speed.plan_speed(plan, (14.0, 0.0), measured=(14.0, 0.0))
    assert not fell_back and out.result is not None
    assert float(np.max(out.result.s)) <= 41.0 + 1e-2
    assert _command_step(cfg, out.result, 14.0, 0.0) < -cfg.speed_qp.command_step_max_mps2  # the window gave way


@pytest.mark.parametrize("gap_loss_m, kept", [(0.0, False), (10.0, True)])
def test_a_softened_station_bound_keeps_the_window_only_within_the_gap_loss(gap_loss_m: float, kept: bool) -> None:
    # 3 m inside the desired gap of a 14 m/s lead (a recorded close follower): the hard QP is infeasible, the
    # softened one brakes to open the gap; the window costs some of that gap
    from gcpgp_opt.opt.smoothing import Smoother, SpeedPlan
    from gcpgp_opt.types import VehicleParameters

    cfg, _, _ = _straight_smoother(200.0)
    cfg = dataclasses.replace(cfg, speed_qp=dataclasses.replace(cfg.speed_qp, command_gap_loss_m=gap_loss_m))
    sm = Smoother(cfg, VehicleParameters())
    t = sm.t
    s_hi = -3.0 + 14.0 * t
    plan = SpeedPlan(t, np.full(t.shape, 20.0), s_hi, s_hi, np.full(t.shape, 14.0), 14.0 * t, None)
    out, fell_back = sm.speed.plan_speed(plan, (14.0, 0.0), measured=(14.0, 0.0))
    assert not fell_back and out.result is not None
    in_window = _command_step(cfg, out.result, 14.0, 0.0) >= -cfg.speed_qp.command_step_max_mps2 - 1e-3
    assert in_window is kept


@pytest.mark.parametrize("a_measured, a_start", [(1.8, 1.8), (2.6, 2.0)])
def test_a_start_above_the_qp_acceleration_bound_keeps_the_measured_acceleration_up_to_the_limit(
    a_measured: float, a_start: float
) -> None:
    # a recorded ego accelerating at 1.8 m/s^2 (above the speed QP's 1.2): a plan that starts at 1.2 asks the
    # controller for a step down at once; only the executed-plan limit (2.0) cuts the start
    from gcpgp_opt.opt.smoothing import SpeedPlan

    cfg, sm, arc = _straight_smoother(200.0)
    assert cfg.speed_qp.a_max_mps2 < 1.8 < cfg.limits.a_max_mps2 < 2.6
    t = sm.t
    inf = np.full(t.shape, np.inf)
    plan = SpeedPlan(t, np.full(t.shape, 20.0), inf, inf, np.full(t.shape, 12.0), 12.0 * t, None)
    out, fell_back = sm.speed.plan_speed(plan, (12.0, a_measured), measured=(12.0, a_measured))
    assert not fell_back and out.result is not None
    assert out.result.a[0] == pytest.approx(a_start)
    prof, flags = sm.profile(out, (12.0, a_measured), arc)
    assert flags["ruckig"] == 0.0
    assert prof.a[0] == pytest.approx(a_start, abs=1e-6)
    assert float(np.max(prof.a)) <= cfg.limits.a_max_mps2 + 1e-6


@pytest.mark.parametrize("window, comfortable", [(True, True), (False, False)])
def test_a_start_that_must_slow_down_from_a_recorded_acceleration_stays_comfortable_with_the_window(
    window: bool, comfortable: bool
) -> None:
    # closed loop: 14 m/s on an 11 m/s road, the recorded start still accelerating at 1.4 m/s^2 (dev egos such as
    # NGSIM_US101_16_607); without the window the LQR's first commands drop by ~1.5 m/s^2 at once
    from gcpgp_opt.metrics.comfort import COMFORT_BOUNDS, comfort_signals

    sc = toy_scenario(ego_speed=14.0, lead_gap_m=None, speed_limit=11.0, num_iterations=30)
    ego = dataclasses.replace(sc.ego, acceleration=np.full(sc.ego.acceleration.shape, 1.4))
    sc = dataclasses.replace(sc, ego=ego)
    planner = build_planner("gcpgp-opt", overrides={**NO_PRED, "speed_qp.command_window": window})
    h = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE)
    lon_jerk = comfort_signals(h.ego, sc.ego_params)["lon_jerk"]
    lo, hi = COMFORT_BOUNDS["lon_jerk"]
    assert bool(np.all((lon_jerk > lo) & (lon_jerk < hi))) is comfortable
    assert h.ego.velocity[-1] < 13.0  # it slows down towards the limit either way
