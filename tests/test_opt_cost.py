"""gcpgp-opt cost: every gate on both sides of its threshold, monotone weighted terms."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcpgp_opt.opt.config import CostConfig, GateConfig, PredictorConfig
from gcpgp_opt.opt.cost import (
    TERMS,
    CandidateInputs,
    combine,
    consistency_cost,
    margin_collision_gate,
    mode_probability_cost,
    progress_cost,
    progress_reference,
    route_deviation_cost,
    score_candidates,
    speed_limit_cost,
)
from gcpgp_opt.planners.centerline import RoutePath
from gcpgp_opt.planners.forecast import ObjectForecast
from gcpgp_opt.planners.pdm_scorer import ScoringContext
from gcpgp_opt.sim.controller import BicycleRollout
from gcpgp_opt.types import AgentType, VehicleParameters

P = VehicleParameters()
T = 41
TIME: np.ndarray[Any, np.dtype[np.float64]] = np.arange(T, dtype=np.float64) * 0.1


def _forecast(x: float, y: float, heading: float = 0.0, speed: float = 0.0, static: bool = False) -> ObjectForecast:
    xs = x + speed * np.cos(heading) * TIME
    ys = y + speed * np.sin(heading) * TIME
    return ObjectForecast(
        time_s=TIME,
        track_id=np.array([7]),
        agent_type=np.array([int(AgentType.STATIC if static else AgentType.VEHICLE)]),
        is_static=np.array([static]),
        is_red_light=np.array([False]),
        x=xs[None],
        y=ys[None],
        heading=np.full((1, T), heading),
        length=np.array([4.0]),
        width=np.array([2.0]),
        speed=np.array([speed]),
    )


def _straight(k: int, v: float, y0: float = 0.0) -> tuple[np.ndarray, ...]:
    x = np.tile(v * TIME, (k, 1))
    return x, np.full((k, T), y0), np.zeros((k, T)), np.full((k, T), v)


@pytest.mark.parametrize(("clearance", "gate"), [(0.29, 0.0), (0.31, 1.0)])
def test_margin_gate_lateral_both_sides(clearance: float, gate: float) -> None:
    # object beside the path: ego half width + object half width + clearance
    y_obj = P.width / 2 + 1.0 + clearance
    x, y, h, v = _straight(1, 5.0)
    fc = _forecast(x=P.rear_axle_to_center, y=y_obj, speed=5.0)  # drives alongside, centres level
    g, first = margin_collision_gate(x, y, h, v, P, fc, margin_m=0.3, num_samples=T)
    assert g[0] == gate
    assert (first[0] >= 0) == (gate == 0.0)


@pytest.mark.parametrize(("clearance", "gate"), [(0.29, 0.0), (0.31, 1.0)])
def test_margin_gate_ahead_both_sides(clearance: float, gate: float) -> None:
    # a stopped object ahead; the ego stops with its front bumper `clearance` before the object's rear
    x, y, h, v = _straight(1, 0.0)
    v[:] = 1.0  # moving (a stopped ego never counts), but held in place for the test
    front = P.front_length
    fc = _forecast(x=front + clearance + 2.0, y=0.0)
    g, _ = margin_collision_gate(x, y, h, v, P, fc, margin_m=0.3, num_samples=T)
    assert g[0] == gate


def test_margin_gate_ignores_objects_behind_and_a_stopped_ego() -> None:
    x, y, h, v = _straight(1, 1.0)
    v[:] = 1.0
    behind = _forecast(x=-P.rear_length - 2.0 - 0.1, y=0.0)
    assert margin_collision_gate(x, y, h, v, P, behind, 0.3, T)[0][0] == 1.0
    x2, y2, h2, v2 = _straight(1, 0.0)  # standing still, object 0.1 m ahead
    ahead = _forecast(x=P.front_length + 2.1, y=0.0)
    assert margin_collision_gate(x2, y2, h2, v2, P, ahead, 0.3, T)[0][0] == 1.0
    v2[:] = 1.0
    assert margin_collision_gate(x2, y2, h2, v2, P, ahead, 0.3, T)[0][0] == 0.0


def test_margin_gate_horizon() -> None:
    # an object reached only after 2 s: outside a 1 s horizon, inside a 3 s one
    x, y, h, v = _straight(1, 10.0)
    fc = _forecast(x=P.front_length + 25.0, y=0.0)
    assert margin_collision_gate(x, y, h, v, P, fc, 0.3, 11)[0][0] == 1.0
    assert margin_collision_gate(x, y, h, v, P, fc, 0.3, 31)[0][0] == 0.0


def test_progress_cost_monotone_and_gated() -> None:
    p = np.array([10.0, 20.0, 30.0, 40.0])
    c = progress_cost(p, np.ones(4), 0.1)
    assert np.all(np.diff(c) < 0) and c[-1] == 0.0
    c2 = progress_cost(p, np.array([1.0, 1.0, 1.0, 0.0]), 0.1)  # the gated-out best does not normalise
    assert c2[2] == 0.0 and c2[3] == 1.0
    assert np.all(progress_cost(np.zeros(3), np.ones(3), 0.1) == 0.0)


def test_progress_reference_is_the_expected_mode_progress() -> None:
    p = np.array([10.0, 30.0, 20.0, 40.0])  # two modes (10 m, 30 m), two rule-based proposals
    modes = np.array([True, True, False, False])
    prob = np.array([0.75, 0.25, 0.1, 0.1])
    ref = progress_reference(p, np.ones(4), prob, modes, 0.1)
    assert ref == pytest.approx(0.75 * 10.0 + 0.25 * 30.0)  # 15 m
    c = progress_cost(p, np.ones(4), 0.1, ref)
    assert c[0] == pytest.approx(1.0 - 10.0 / 15.0)
    assert c[1] == 0.0 and c[2] == 0.0 and c[3] == 0.0  # at least the expected progress: no cost, no bonus
    # floor: never below min_fraction x the best gated progress (a stalled prediction does not make stopping free)
    assert progress_reference(p, np.ones(4), prob, modes, 0.5) == pytest.approx(20.0)
    # a gated-out mode does not count; no gated-in mode or no mask -> None (the best normalises)
    gate = np.array([0.0, 1.0, 1.0, 1.0])
    assert progress_reference(p, gate, prob, modes, 0.1) == pytest.approx(30.0)
    assert progress_reference(p, np.array([0.0, 0.0, 1.0, 1.0]), prob, modes, 0.1) is None
    assert progress_reference(p, np.ones(4), prob, None, 0.1) is None
    # a reference above the best never lowers the bar below the best
    assert np.allclose(progress_cost(p, np.ones(4), 0.1, 100.0), progress_cost(p, np.ones(4), 0.1))


def test_progress_reference_config_is_validated() -> None:
    with pytest.raises(ValueError, match="progress_reference"):
        CostConfig(progress_reference="expert")
    with pytest.raises(ValueError, match="min_fraction"):
        CostConfig(progress_reference="predictor", progress_reference_min_fraction=0.0)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 50.0), st.floats(0.0, 50.0))
def test_more_progress_never_costs_more(a: float, b: float) -> None:
    c = progress_cost(np.array([a, b, 60.0]), np.ones(3), 0.1)
    if a >= b:
        assert c[0] <= c[1] + 1e-12
    else:
        assert c[0] >= c[1] - 1e-12


def test_weighted_score_monotone_in_every_term() -> None:
    w = {n: 1.0 for n in TERMS}
    base = {n: np.array([0.3, 0.3]) for n in TERMS}
    for n in TERMS:
        terms = {k: v.copy() for k, v in base.items()}
        terms[n][1] = 0.6  # candidate 1 worse in exactly one term
        _, score = combine({"g": np.ones(2)}, terms, w)
        assert score[0] > score[1], n
    gate, score = combine({"g": np.array([1.0, 0.0]), "h": np.array([0.5, 1.0])}, base, w)
    assert gate.tolist() == [0.5, 0.0] and score[1] == 0.0


def test_speed_limit_route_probability_consistency_terms() -> None:
    v = np.array([[10.0] * 5, [11.0] * 5, [30.0] * 5])
    c = speed_limit_cost(v, np.full((3, 5), 10.0), 0.1, 2.23)
    assert c[0] == 0.0 and 0 < c[1] < 1 and c[2] == 1.0
    assert speed_limit_cost(v, np.full((3, 5), np.inf), 0.1, 2.23).tolist() == [0.0, 0.0, 0.0]
    r = route_deviation_cost(np.array([[0.0, 0.0], [1.0, -1.0], [5.0, 5.0]]), 2.0)
    assert r.tolist() == [0.0, 0.5, 1.0]
    m = mode_probability_cost(np.array([1.0, 0.1, 1e-6]), 1e-3)
    assert m[0] == 0.0 and 0 < m[1] < 1 and m[2] == 1.0
    prev = np.stack([np.arange(4.0), np.zeros(4)], axis=1)
    prev[3] = np.nan
    x = np.array([np.arange(4.0), np.arange(4.0) + 1.5])
    cc = consistency_cost(x, np.zeros((2, 4)), prev, 3.0)
    assert cc[0] == 0.0 and cc[1] == pytest.approx(0.5)
    assert consistency_cost(x, np.zeros((2, 4)), None, 3.0).tolist() == [0.0, 0.0]


def _context() -> tuple[ScoringContext, RoutePath]:
    from handbuilt import toy_scenario

    sc = toy_scenario(lead_gap_m=None)
    cl = RoutePath.from_lanes(sc.map, ["r1", "r2"])
    return ScoringContext.build(sc.map, cl, sc.route.on_route_lane_ids, P), cl


def _rollout(y: np.ndarray, v: float) -> BicycleRollout:
    k = y.shape[0]
    x = 20.0 + np.tile(v * TIME, (k, 1))
    z = np.zeros((k, T))
    return BicycleRollout(TIME, x, y, z, np.full((k, T), v), z.copy(), z.copy(), z.copy())


def test_score_candidates_drivable_gate_both_sides() -> None:
    ctx, _ = _context()
    # the map spans y in [-1.75, 5.25]; a corner 0.05 m inside vs 0.3 m outside the right edge
    y_in = -1.75 + P.width / 2 + 0.05
    y_out = -1.75 + P.width / 2 - 0.3
    roll = _rollout(np.array([[y_in] * T, [y_out] * T]), 5.0)
    empty = _forecast(1000.0, 1000.0).select(np.zeros(0, int))
    inputs = CandidateInputs(np.ones(2), np.full((2, T), 15.0), roll.y.copy())
    s = score_candidates(roll, inputs, empty, ctx, GateConfig(), CostConfig(), PredictorConfig())
    assert s.gates["drivable"].tolist() == [1.0, 0.0]
    assert s.score[0] > 0 and s.score[1] == 0.0


def test_score_candidates_at_fault_gate_and_progress_preference() -> None:
    ctx, _ = _context()
    roll = _rollout(np.zeros((2, T)), 8.0)
    roll2 = _rollout(np.zeros((1, T)), 4.0)
    both = BicycleRollout(
        TIME,
        *(
            np.concatenate([getattr(roll, f), getattr(roll2, f)])
            for f in ("x", "y", "heading", "velocity", "acceleration", "steering_angle", "yaw_rate")
        ),
    )
    empty = _forecast(1000.0, 1000.0).select(np.zeros(0, int))
    inputs = CandidateInputs(np.ones(3), np.full((3, T), 15.0), np.zeros((3, T)))
    s = score_candidates(both, inputs, empty, ctx, GateConfig(), CostConfig(), PredictorConfig())
    assert s.score[0] > s.score[2]  # more progress, all else equal -> better
    # a stopped car 20 m ahead: the fast candidates hit it at fault, the slow one stops short of it
    blocker = _forecast(x=20.0 + P.rear_axle_to_center + 20.0, y=0.0)
    s2 = score_candidates(both, inputs, blocker, ctx, GateConfig(), CostConfig(), PredictorConfig())
    assert s2.gates["at_fault"][0] == 0.0 and s2.score[0] == 0.0
    assert np.isfinite(s2.time_to_collision_s[0])


def _two_lanes() -> Any:
    from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
    from gcpgp_opt.maps.lane_graph import LaneGraph

    lanes = {
        "a": lane_from_centerline("a", straight((-50, 0), (150, 0)), 3.5, left_neighbor="b"),
        "b": lane_from_centerline("b", straight((-50, 3.5), (150, 3.5)), 3.5, right_neighbor="a"),
    }
    return LaneGraph(lanes=link_lanes(lanes))


@pytest.mark.parametrize(("ego_y", "static", "gate"), [(0.0, False, 1.0), (1.2, False, 0.0), (0.0, True, 0.0)])
def test_margin_gate_applies_the_lateral_at_fault_rule(ego_y: float, static: bool, gate: float) -> None:
    # an object beside the ego, 0.2 m inside the 0.3 m margin: a moving vehicle there (e.g. drifting over from
    # the next lane) is not the ego's fault while the ego stays inside its lane; it is when the ego straddles
    # the lane boundary, and a static object always counts
    graph = _two_lanes()
    x, y, h, v = _straight(1, 5.0, y0=ego_y)
    speed = 0.0 if static else 5.0
    fc = _forecast(x=P.rear_axle_to_center, y=ego_y + P.width / 2 + 1.0 + 0.1, speed=speed, static=static)
    if static:
        x[:] = 0.0  # the ego is held beside the static object (moving speed, as in the ahead test)
    assert margin_collision_gate(x, y, h, v, P, fc, 0.3, T, graph=graph)[0][0] == gate
    assert margin_collision_gate(x, y, h, v, P, fc, 0.3, T)[0][0] == 0.0  # without a graph every touch counts


def test_margin_gate_front_touch_counts_inside_the_lane() -> None:
    graph = _two_lanes()
    x, y, h, v = _straight(1, 5.0)
    fc = _forecast(x=P.front_length + 2.0 + 5.0, y=0.0, speed=2.0)  # a slower lead 5 m ahead, closed in on
    assert margin_collision_gate(x, y, h, v, P, fc, 0.3, T, graph=graph)[0][0] == 0.0


def test_rescored_progress_keeps_gates_and_the_other_terms() -> None:
    from gcpgp_opt.opt.cost import CandidateScores, with_progress_reference

    k = 3
    gates = {
        "at_fault": np.array([1.0, 1.0, 0.0]),
        "margin": np.ones(k),
        "drivable": np.ones(k),
        "direction": np.ones(k),
    }
    terms = {n: np.zeros(k) for n in TERMS}
    prog = np.array([10.0, 20.0, 30.0])
    terms["progress"] = progress_cost(prog, gates["at_fault"], 0.1)
    terms["mode_probability"] = np.array([0.0, 0.5, 0.0])
    cfg = CostConfig()
    w = {n: float(getattr(cfg.weights, n)) for n in TERMS}
    gate, score = combine(gates, terms, w)
    sc = CandidateScores(score, 1 - score, gate, gates, terms, prog, np.full(k, np.inf))
    out = with_progress_reference(sc, np.array([1.0, 0.1, 0.1]), np.array([True, False, False]), cfg, 0.4)
    assert np.array_equal(out.gate, sc.gate) and out.score[2] == 0.0
    assert (
        out.terms["progress"][0] == 0.0 and out.terms["progress"][1] == 0.0
    )  # reference: 10 m (mode) -> floor 0.4 x 20 m
    assert np.array_equal(out.terms["mode_probability"], terms["mode_probability"])
    assert out.score[0] > sc.score[0] and out.score[0] > out.score[1]  # the mode now wins on probability


@pytest.mark.parametrize(("start_x", "gate"), [(-P.rear_length - 2.5, 1.0), (P.front_length + 2.5, 0.0)])
def test_margin_gate_classifies_a_contact_at_its_onset(start_x: float, gate: float) -> None:
    """A faster follower whose forecast drives through the ego touches it first from behind: the whole contact
    is a rear collision (gate 1). The same object starting ahead of a faster ego is hit by the ego's front."""
    x, y, h, v = _straight(1, 8.0)
    speed = 14.0 if start_x < 0 else 2.0  # the follower overtakes through the ego; the lead is caught up with
    fc = _forecast(x=start_x, y=0.0, speed=speed)
    assert margin_collision_gate(x, y, h, v, P, fc, 0.3, T)[0][0] == gate


def test_ttc_term_counts_a_car_pointing_across_the_lane_whose_forecast_turns_away() -> None:
    """The TTC term checks both the forecast pose and nuPlan's projection (the object's pose now carried on at its
    heading): a car pointing across the ego lane counts though its forecast turns back along its lane (a cut-in that
    a lane-following forecast returns to its lane), as the benchmark's TTC metric counts it."""
    from tests.test_pdm_closed import _turning_away, context, road, rollout_line

    g = road()
    inputs = CandidateInputs(np.ones(1), np.full((1, 41), 15.0), np.zeros((1, 41)))
    cfgs = (GateConfig(), CostConfig(), PredictorConfig())
    f = _turning_away()
    crossing = score_candidates(rollout_line([0.0], [3.0]), inputs, f, context(g), *cfgs)
    assert crossing.terms["ttc"][0] == 1.0 and crossing.gates["at_fault"][0] == 1.0
    away = dataclasses.replace(f, heading=np.zeros_like(f.heading))  # along its lane now as well
    clear = score_candidates(rollout_line([0.0], [3.0]), inputs, away, context(g), *cfgs)
    assert clear.terms["ttc"][0] == 0.0
