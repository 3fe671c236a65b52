"""PDM-Closed: proposal generation, the scorer's gates on hand-built rollouts, emergency brake, output."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pytest

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.maps.route import route_from_lane_path
from gcpgp_opt.planners.base import PlannerInitialization, PlannerInput
from gcpgp_opt.planners.centerline import RoutePath
from gcpgp_opt.planners.forecast import ObjectForecast
from gcpgp_opt.planners.pdm_closed import PDMClosedConfig, PDMClosedPlanner, braking_trajectory
from gcpgp_opt.planners.pdm_scorer import PDMScorerConfig, ScoringContext, proposal_gates, score_proposals
from gcpgp_opt.sim.controller import BicycleRollout
from gcpgp_opt.types import AgentTracks, AgentType, EgoStates, MissionGoal, VehicleParameters

W = 3.5
PARAMS = VehicleParameters()
D = PARAMS.rear_axle_to_center


def road() -> LaneGraph:
    """Lane E (y = 0, eastbound, on route) next to lane Wb (y = 3.5, westbound, oncoming)."""
    lanes = {
        "E": lane_from_centerline("E", straight((0, 0), (300, 0)), W, roadblock_id="re", speed_limit_mps=10.0),
        "Wb": lane_from_centerline("Wb", straight((300, W), (0, W)), W, roadblock_id="rw", speed_limit_mps=10.0),
    }
    return LaneGraph(lanes=link_lanes(lanes))


def context(graph: LaneGraph) -> ScoringContext:
    cl = RoutePath.from_lanes(graph, ["E"])
    return ScoringContext.build(graph, cl, frozenset({"E"}), PARAMS)


def rollout_line(y: Sequence[float], v: Sequence[float], x0: float = 20.0, k: int = 41) -> BicycleRollout:
    """B straight eastbound constant-speed rollouts (rear axle at lateral y_b, speed v_b)."""
    t = np.arange(k) * 0.1
    yb = np.asarray(y, float)[:, None] * np.ones(k)
    vb = np.asarray(v, float)[:, None] * np.ones(k)
    xb = x0 + vb * t[None]
    z = np.zeros_like(xb)
    return BicycleRollout(time_s=t, x=xb, y=yb, heading=z, velocity=vb, acceleration=z, steering_angle=z, yaw_rate=z)


def objects(rows: Sequence[tuple[int, int, float, float, float, float]], k: int = 81) -> ObjectForecast:
    """Forecast of objects (id, type, x, y, heading, speed) 4.5 x 2 m, constant velocity."""
    t = np.arange(k) * 0.1
    r = np.asarray(rows, float).reshape(-1, 6)
    n = len(r)
    static = r[:, 1] == int(AgentType.STATIC)
    return ObjectForecast(
        time_s=t,
        track_id=r[:, 0].astype(np.int64),
        agent_type=r[:, 1].astype(np.int64),
        is_static=static,
        is_red_light=np.zeros(n, bool),
        x=r[:, 2:3] + (r[:, 5] * np.cos(r[:, 4]))[:, None] * t,
        y=r[:, 3:4] + (r[:, 5] * np.sin(r[:, 4]))[:, None] * t,
        heading=np.repeat(r[:, 4:5], k, axis=1),
        length=np.full(n, 4.5),
        width=np.full(n, 2.0),
        speed=np.where(static, 0.0, r[:, 5]),
    )


def no_objects() -> ObjectForecast:
    return objects([])


# ------------------------------------------------------------------------------------------------ scorer
def test_scorer_collision_with_stopped_car_is_zero() -> None:
    g = road()
    # proposal 0 drives into a stopped car at x = 45; proposal 1 is slow and stays clear (front <= 25 + 4.05 + 4)
    roll = rollout_line([0.0, 0.0], [8.0, 1.0])
    f = objects([(1, int(AgentType.VEHICLE), 45.0, 0.0, 0.0, 0.0)])
    sc = score_proposals(roll, f, context(g))
    assert sc.no_collision[0] == 0.0 and sc.total[0] == 0.0
    assert sc.time_to_collision_s[0] == pytest.approx((45.0 - 2.25 - 20.0 - 4.049) / 8.0, abs=0.11)
    assert sc.no_collision[1] == 1.0 and sc.total[1] > 0.0
    assert sc.best == 1


def test_scorer_static_object_collision_is_half() -> None:
    g = road()
    roll = rollout_line([0.0], [8.0])
    f = objects([(1, int(AgentType.STATIC), 40.0, 0.0, 0.0, 0.0)])
    assert score_proposals(roll, f, context(g)).no_collision[0] == 0.5


def test_scorer_rear_end_by_other_is_not_at_fault() -> None:
    g = road()
    roll = rollout_line([0.0], [2.0])
    f = objects([(1, int(AgentType.VEHICLE), 10.0, 0.0, 0.0, 8.0)])  # fast car from behind
    sc = score_proposals(roll, f, context(g))
    assert sc.no_collision[0] == 1.0


def test_scorer_offroad_is_zero() -> None:
    g = road()
    roll = rollout_line([0.0, -4.0], [5.0, 5.0])  # second proposal drives right of the road
    sc = score_proposals(roll, no_objects(), context(g))
    assert sc.drivable_area.tolist() == [1.0, 0.0]
    assert sc.total[1] == 0.0 and sc.total[0] == pytest.approx(1.0)


@pytest.mark.parametrize(("speed", "expected"), [(0.4, 1.0), (1.0, 0.5), (2.0, 0.0)])
def test_scorer_driving_direction_thresholds(speed: float, expected: float) -> None:
    """Driving in the oncoming lane for 4 s at 0.4 / 1.0 / 2.0 m/s = 1.6 / 4 / 8 m wrong-way distance."""
    g = road()
    roll = rollout_line([W], [speed])
    sc = score_proposals(roll, no_objects(), context(g))
    assert sc.driving_direction[0] == expected


def test_scorer_ttc_flags_closing_in_without_collision() -> None:
    g = road()
    # 8 m/s towards a stopped car whose rear is 0.3 m beyond the ego's front at the horizon end: no collision in
    # the 4 s, but the 0.9 s shifted footprint overlaps it
    x_front_end = 20.0 + 8.0 * 4.0 + PARAMS.front_length
    f = objects([(1, int(AgentType.VEHICLE), x_front_end + 0.3 + 2.25, 0.0, 0.0, 0.0)])
    sc = score_proposals(rollout_line([0.0], [8.0]), f, context(g))
    assert sc.no_collision[0] == 1.0 and sc.ttc[0] == 0.0
    far = objects([(1, int(AgentType.VEHICLE), x_front_end + 20.0, 0.0, 0.0, 0.0)])
    assert score_proposals(rollout_line([0.0], [8.0]), far, context(g)).ttc[0] == 1.0


def test_proposal_gates_equal_the_scorers_gates() -> None:
    """The gates-only path gives the scorer's gates: a collision (with its time), a static hit (0.5), an
    off-road and a wrong-way proposal, and a clear one, in one batch."""
    g = road()
    roll = rollout_line([0.0, 0.0, -4.0, W, 0.0], [8.0, 1.0, 5.0, 6.0, 3.0])
    f = objects([(1, int(AgentType.VEHICLE), 45.0, 0.0, 0.0, 0.0), (2, int(AgentType.STATIC), 40.0, W, 0.0, 0.0)])
    cfg = PDMScorerConfig()
    sc = score_proposals(roll, f, context(g), cfg, frozenset({7}))
    gates = proposal_gates(roll, f, context(g), cfg, frozenset({7}))
    for name in ("no_collision", "drivable_area", "driving_direction", "time_to_collision_s"):
        np.testing.assert_array_equal(getattr(gates, name), getattr(sc, name))
    assert gates.no_collision[0] == 0.0 and gates.drivable_area[2] == 0.0 and gates.driving_direction[3] == 0.0
    assert gates.no_collision[3] == 0.5  # the static object in the oncoming lane
    assert np.isinf(gates.time_to_collision_s[1]) and gates.no_collision[1] == 1.0


def test_scorer_ttc_counts_an_object_until_the_proposal_collides_with_it() -> None:
    # the proposal closes in on a slower lead car and hits it at about 3 s: the TTC infractions before the
    # contact still count (nuPlan excludes collided tracks from *later* checks only; excluding the track over the
    # whole horizon hid a crossing pedestrian, hit later from the side, from every proposal: seed-7 closed loop)
    g = road()
    roll = rollout_line([0.0], [8.0])
    gap = 4.0 * 3.0  # [m] closed at 4 m/s relative in 3 s
    x_lead = 20.0 + PARAMS.front_length + gap + 2.25  # lead centre (4.5 m long)
    sc = score_proposals(roll, objects([(1, int(AgentType.VEHICLE), x_lead, 0.0, 0.0, 4.0)]), context(g))
    assert sc.no_collision[0] == 0.0 and sc.time_to_collision_s[0] == pytest.approx(3.0, abs=0.11)
    assert sc.ttc[0] == 0.0
    assert sc.time_to_ttc_infraction_s[0] < sc.time_to_collision_s[0] - 0.5


def _turning_away() -> ObjectForecast:
    """A car ahead-left heading south across the ego lane at 5 m/s whose forecast turns east at once (y = 3)."""
    f = objects([(1, int(AgentType.VEHICLE), 27.0, 3.0, 0.0, 5.0)])
    heading = f.heading.copy()
    heading[:, 0] = -0.5 * np.pi  # pointing across the ego lane now; along its lane from the next sample on
    return dataclasses.replace(f, heading=heading)


def test_scorer_ttc_constant_velocity_projection_follows_the_current_heading() -> None:
    """nuPlan's TTC carries an object on at its current heading: the car pointing across the lane counts, though its
    forecast turns away (``ttc_projection: constant_velocity``); the forecast projection misses it."""
    g = road()
    roll = rollout_line([0.0], [3.0])
    f = _turning_away()
    by_forecast = score_proposals(roll, f, context(g), PDMScorerConfig(ttc_projection="forecast"))
    by_cv = score_proposals(roll, f, context(g), PDMScorerConfig(ttc_projection="constant_velocity"))
    assert by_forecast.no_collision[0] == 1.0 and by_cv.no_collision[0] == 1.0
    assert by_forecast.ttc[0] == 1.0
    assert by_cv.ttc[0] == 0.0 and by_cv.time_to_ttc_infraction_s[0] == 0.0
    both = score_proposals(roll, f, context(g), PDMScorerConfig(ttc_projection="both"))
    assert both.ttc[0] == 0.0  # an infraction under either projection counts
    # a stopped ego is never a TTC infraction (nuPlan: ego speed <= 0.005 m/s)
    cv = PDMScorerConfig(ttc_projection="constant_velocity")
    still = score_proposals(rollout_line([0.0], [0.0]), f, context(g), cv)
    assert still.ttc[0] == 1.0


@pytest.mark.parametrize("gap", [0.3, 20.0])
def test_scorer_ttc_projections_agree_on_constant_velocity_forecasts(gap: float) -> None:
    g = road()
    x_front_end = 20.0 + 8.0 * 4.0 + PARAMS.front_length
    for f in (
        objects([(1, int(AgentType.VEHICLE), x_front_end + gap + 2.25, 0.0, 0.0, 0.0)]),
        objects([(2, int(AgentType.VEHICLE), 20.0 + PARAMS.front_length + 12.0 + 2.25, 0.0, 0.0, 4.0)]),
    ):
        roll = rollout_line([0.0], [8.0])
        a = score_proposals(roll, f, context(g), PDMScorerConfig(ttc_projection="forecast"))
        b = score_proposals(roll, f, context(g), PDMScorerConfig(ttc_projection="constant_velocity"))
        assert a.ttc[0] == b.ttc[0] and a.time_to_ttc_infraction_s[0] == b.time_to_ttc_infraction_s[0]


def test_scorer_progress_normalised_by_best() -> None:
    g = road()
    sc = score_proposals(rollout_line([0.0, 0.0, 0.0], [2.0, 4.0, 8.0]), no_objects(), context(g))
    assert sc.progress == pytest.approx([0.25, 0.5, 1.0], abs=1e-6)
    assert sc.progress_m[2] == pytest.approx(32.0, abs=1e-6)
    # all standing still: every gated proposal gets full progress (< 0.1 m rule)
    sc0 = score_proposals(rollout_line([0.0, -4.0], [0.0, 0.0]), no_objects(), context(g))
    assert sc0.progress.tolist() == [1.0, 0.0]


def test_scorer_config_validation() -> None:
    with pytest.raises(ValueError):
        PDMScorerConfig(direction_compliant_m=7.0)
    with pytest.raises(ValueError):
        PDMScorerConfig(weight_progress=0.0, weight_ttc=0.0, weight_comfort=0.0)
    with pytest.raises(ValueError, match="ttc_projection"):
        PDMScorerConfig(ttc_projection="lane")


# ------------------------------------------------------------------------------------------------ planner
def _history(x: float, v: float, n: int = 21) -> EgoStates:
    t = (np.arange(n) - (n - 1)) * 0.1
    return EgoStates.from_kinematics(t, x + v * t, np.zeros(n), np.zeros(n), np.full(n, v))


def _agents(rows: Sequence[tuple[int, int, float, float, float, float, float]], n: int = 21) -> AgentTracks:
    """(id, type, x, y, speed, length, width) eastbound objects."""
    if not rows:
        return AgentTracks.empty(n)
    r = np.asarray(rows, float)
    t = (np.arange(n) - (n - 1)) * 0.1
    rep = lambda a: np.repeat(a[:, None], n, axis=1)  # noqa: E731
    return AgentTracks(
        track_id=r[:, 0].astype(np.int64),
        agent_type=r[:, 1].astype(np.int64),
        x=r[:, 2:3] + r[:, 4:5] * t,
        y=rep(r[:, 3]),
        heading=np.zeros((len(r), n)),
        vx=rep(r[:, 4]),
        vy=np.zeros((len(r), n)),
        length=rep(r[:, 5]),
        width=rep(r[:, 6]),
        valid=np.ones((len(r), n), bool),
    )


def _planner(g: LaneGraph, **options: float) -> PDMClosedPlanner:
    p = PDMClosedPlanner(**options)  # type: ignore[arg-type]
    route = route_from_lane_path(g, ["E"])
    p.initialize(PlannerInitialization(map=g, route=route, mission_goal=MissionGoal(290.0, 0.0)))
    return p


def test_planner_proposals_shape_and_output() -> None:
    g = road()
    p = _planner(g)
    traj = p.compute_planner_trajectory(
        PlannerInput(
            iteration=0, time_s=0.0, ego_history=_history(20.0, 5.0), agent_history=_agents([]), traffic_lights={}
        )
    )
    assert p.last_proposals is not None and p.last_rollout is not None and p.last_scores is not None
    assert p.last_proposals.x.shape == (15, 81)
    assert p.last_rollout.x.shape == (15, 41)
    assert p.last_scores.total.shape == (15,)
    assert sorted(set(np.round(p.last_proposals.target_speed, 6))) == [2.0, 4.0, 6.0, 8.0, 10.0]
    assert traj.time_s[-1] == pytest.approx(8.0) and len(traj.time_s) == 81
    # +1 m offset to the left drives into the oncoming lane's area but stays drivable; -1 m leaves the road
    assert np.all(p.last_scores.drivable_area[p.last_proposals.path_index == 0] == 0.0)
    best = p.last_scores.best
    assert p.last_proposals.path_index[best] == 1  # the centreline
    assert p.last_proposals.target_speed[best] == pytest.approx(10.0)
    rep = p.step_report()
    assert rep["emergency_brake"] == 0.0 and {"time_ms.simulate", "time_ms.score"} <= set(rep)


def test_planner_slows_behind_stopped_car() -> None:
    g = road()
    p = _planner(g)
    ag = _agents([(1, int(AgentType.VEHICLE), 45.0, 0.0, 0.0, 4.5, 2.0)])
    traj = p.compute_planner_trajectory(
        PlannerInput(iteration=0, time_s=0.0, ego_history=_history(20.0, 5.0), agent_history=ag, traffic_lights={})
    )
    assert traj.x[-1] + PARAMS.front_length < 45.0 - 2.25 and traj.velocity[-1] < 0.3
    assert p.last_scores is not None and p.last_scores.no_collision[p.last_scores.best] == 1.0


def test_emergency_brake_triggers_when_collision_is_imminent() -> None:
    g = road()
    ag = _agents([(1, int(AgentType.STATIC), 20.0 + PARAMS.front_length + 0.6 + 0.5, 0.0, 0.0, 1.0, 8.0)])
    p = _planner(g)
    traj = p.compute_planner_trajectory(
        PlannerInput(iteration=0, time_s=0.0, ego_history=_history(20.0, 4.5), agent_history=ag, traffic_lights={})
    )
    assert p.step_report()["emergency_brake"] == 1.0
    assert np.all(np.diff(traj.velocity) <= 1e-9) and traj.velocity[-1] == 0.0
    assert np.all(traj.y == 0.0) and np.all(traj.heading == 0.0)
    # the same situation above 5 m/s: no emergency brake (PDM's rule)
    p2 = _planner(g)
    p2.compute_planner_trajectory(
        PlannerInput(iteration=0, time_s=0.0, ego_history=_history(20.0, 7.0), agent_history=ag, traffic_lights={})
    )
    assert p2.step_report()["emergency_brake"] == 0.0


def test_braking_trajectory_limits() -> None:
    cfg = PDMClosedConfig()
    tr = braking_trajectory(0.0, 0.0, 0.5, 10.0, 0.0, cfg)
    assert tr.acceleration.min() >= cfg.brake_accel_min - 1e-12
    assert tr.velocity[-1] == pytest.approx(0.0, abs=1e-3)
    assert np.allclose(np.arctan2(np.diff(tr.y), np.diff(tr.x))[tr.velocity[1:] > 0.01], 0.5)


def test_config_validation() -> None:
    with pytest.raises(ValueError):
        PDMClosedConfig(num_output_steps=40, num_scored_steps=60)
    with pytest.raises(ValueError):
        PDMClosedConfig(target_fractions=())
    assert PDMClosedPlanner(accel_max=2.0).config.accel_max == 2.0
