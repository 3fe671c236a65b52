"""IDM planner (+ MOBIL) and the shared centreline / forecast helpers, on hand-built maps.

Closed-loop checks use *perfect tracking*: the next ego state is the planned trajectory at +0.1 s, so the
planner's behaviour is tested without the simulator's tracker.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.maps.route import Route, route_from_lane_path
from gcpgp_opt.planners.base import PlannerInitialization, PlannerInput
from gcpgp_opt.planners.centerline import (
    RoutePath,
    lane_dijkstra,
    route_lane_sequence,
    split_at_lane_changes,
)
from gcpgp_opt.planners.forecast import constant_velocity_forecast, red_light_forecast
from gcpgp_opt.planners.idm_planner import IDMPlanner, IDMPlannerConfig, idm_rollout, resample_rollout
from gcpgp_opt.sim.idm import IDMParameters
from gcpgp_opt.types import AgentTracks, AgentType, EgoStates, MissionGoal, TrafficLightStatus, VehicleParameters

W = 3.5
PARAMS = VehicleParameters()
Row = tuple[int, int, float, float, float, float, float, float]  # id, type, x, y, heading, speed, length, width


def two_lane_road(length: float = 200.0) -> LaneGraph:
    """Lanes A (y = 0) and B (y = 3.5) side by side in roadblock r1; A continues into A2 (other roadblock)."""
    lanes = {
        "A": lane_from_centerline(
            "A",
            straight((0, 0), (length, 0)),
            W,
            left_neighbor="B",
            roadblock_id="r1",
            speed_limit_mps=15.0,
            successors=("A2",),
        ),
        "B": lane_from_centerline(
            "B",
            straight((0, W), (length, W)),
            W,
            right_neighbor="A",
            roadblock_id="r1",
            speed_limit_mps=15.0,
            successors=("B2",),
        ),
        "A2": lane_from_centerline("A2", straight((length, 0), (length + 100, 0)), W, roadblock_id="r2x"),
        "B2": lane_from_centerline("B2", straight((length, W), (length + 100, W)), W, roadblock_id="r2"),
    }
    return LaneGraph(lanes=link_lanes(lanes))


def ego_history(x: float, y: float, h: float, v: float, t_now: float = 0.0, n: int = 21) -> EgoStates:
    t = t_now + (np.arange(n) - (n - 1)) * 0.1
    dt = t - t_now
    return EgoStates.from_kinematics(t, x + v * np.cos(h) * dt, y + v * np.sin(h) * dt, np.full(n, h), np.full(n, v))


def agent_history(rows: Sequence[Row], n: int = 21) -> AgentTracks:
    if not rows:
        return AgentTracks.empty(n)
    r = np.asarray(rows, np.float64)
    dt = (np.arange(n) - (n - 1)) * 0.1
    vx, vy = r[:, 5] * np.cos(r[:, 4]), r[:, 5] * np.sin(r[:, 4])
    rep = lambda a: np.repeat(a[:, None], n, axis=1)  # noqa: E731
    return AgentTracks(
        track_id=r[:, 0].astype(np.int64),
        agent_type=r[:, 1].astype(np.int64),
        x=r[:, 2:3] + vx[:, None] * dt,
        y=r[:, 3:4] + vy[:, None] * dt,
        heading=rep(r[:, 4]),
        vx=rep(vx),
        vy=rep(vy),
        length=rep(r[:, 6]),
        width=rep(r[:, 7]),
        valid=np.ones((len(r), n), bool),
    )


def drive(
    planner: IDMPlanner,
    graph: LaneGraph,
    route: Route,
    start: tuple[float, float, float, float],
    steps: int,
    agents_at: Callable[[float], Sequence[Row]] = lambda t: (),
    lights_at: Callable[[float], dict[str, TrafficLightStatus]] = lambda t: {},
) -> np.ndarray:
    """Perfect-tracking closed loop; returns (steps + 1, 4) rear-axle [x, y, heading, v]."""
    planner.initialize(PlannerInitialization(map=graph, route=route, mission_goal=MissionGoal(0.0, 0.0)))
    x, y, h, v = start
    out = [(x, y, h, v)]
    for i in range(steps):
        t = i * 0.1
        inp = PlannerInput(
            iteration=i,
            time_s=t,
            ego_history=ego_history(x, y, h, v, t),
            agent_history=agent_history(agents_at(t)),
            traffic_lights=lights_at(t),
        )
        traj = planner.compute_planner_trajectory(inp)
        assert traj.is_finite() and traj.duration_s >= 8.0 - 1e-9
        nxt = traj.interpolate([0.1, 0.2])
        x, y, h, v = float(nxt.x[0]), float(nxt.y[0]), float(nxt.heading[0]), float(nxt.velocity[0])
        out.append((x, y, h, v))
    return np.asarray(out)


def front_x(states: np.ndarray) -> np.ndarray:
    return states[:, 0] + PARAMS.front_length * np.cos(states[:, 2])


# ------------------------------------------------------------------------------------------------ helpers
def test_lane_dijkstra_fallback_is_deepest_cheapest() -> None:
    g = two_lane_road()
    path, reached = lane_dijkstra(g, "A", {"B2"}, allowed={"A", "A2", "B", "B2"}, lane_changes=False)
    assert not reached and path == ["A", "A2"]
    path, reached = lane_dijkstra(g, "A", {"B2"}, allowed={"A", "A2", "B", "B2"}, lane_changes=True)
    assert reached and path == ["A", "B", "B2"]
    assert split_at_lane_changes(g, path) == [["A"], ["B", "B2"]]


def test_route_lane_sequence_starts_from_containing_lane() -> None:
    g = two_lane_road()
    route = route_from_lane_path(g, ["A", "B", "B2"])
    assert route_lane_sequence(g, route, (20.0, W), 0.0) == ["B", "B2"]
    assert route_lane_sequence(g, route, (20.0, 0.0), 0.0, lane_changes=True) == ["A", "B", "B2"]


@settings(max_examples=40, deadline=None)
@given(
    s=st.floats(0.0, 150.0),
    lat=st.floats(-5.0, 5.0),
    radius=st.floats(15.0, 80.0),
)
def test_route_path_projection_roundtrip(s: float, lat: float, radius: float) -> None:
    phi = np.linspace(0, np.pi, 200)
    pts = np.stack([radius * np.sin(phi), radius - radius * np.cos(phi)], axis=-1)  # left half circle
    path = RoutePath(points=pts)
    s = min(s, path.length)
    lat = float(np.clip(lat, -0.5 * radius, 0.5 * radius))
    xy, h = path.interpolate(s)
    q = xy + lat * np.array([-np.sin(h), np.cos(h)])
    s_p, lat_p = path.project(q)
    assert abs(float(lat_p) - lat) < 0.05
    assert abs(float(s_p) - s) < 0.05 * (1 + abs(lat))


def test_forecast_caps_and_flips_backwards_heading() -> None:
    rows: list[Row] = [(i, int(AgentType.PEDESTRIAN), float(i), 5.0, 0.0, 1.0, 0.5, 0.5) for i in range(30)]
    rows.append((99, int(AgentType.VEHICLE), 10.0, 0.0, 0.0, -3.0, 4.5, 2.0))  # reversing
    rows.append((100, int(AgentType.VEHICLE), 80.0, 0.0, 0.0, 3.0, 4.5, 2.0))  # too far
    f = constant_velocity_forecast(agent_history(rows), (0.0, 0.0), np.array([0.0, 1.0]), radius=50.0)
    assert int(np.sum(f.agent_type == int(AgentType.PEDESTRIAN))) == 25
    assert 100 not in f.track_id
    j = int(np.flatnonzero(f.track_id == 99)[0])
    assert f.x[j, 1] == pytest.approx(7.0)  # moves backwards at 3 m/s
    assert f.speed[j] == pytest.approx(3.0)


# ------------------------------------------------------------------------------------------------ IDM
def test_idm_rollout_stops_before_static_obstacle_and_path_end() -> None:
    p = IDMParameters(target_velocity=10.0, min_gap=1.0, headway=1.5, accel_max=1.0, decel_max=3.0)
    obs = (np.array([60.0]), np.array([62.0]), np.array([0.0]))
    s, v, _ = idm_rollout(0.0, 8.0, 500.0, obs, p, 2.5, 80, 0.5)
    assert s[-1] + 2.5 <= 60.0 and s[-1] + 2.5 >= 60.0 - 3.0 and v[-1] < 0.1
    s, v, _ = idm_rollout(0.0, 8.0, 50.0, (np.zeros(0), np.zeros(0), np.zeros(0)), p, 2.5, 80, 0.5)
    assert s[-1] + 2.5 <= 50.0 and v[-1] < 0.1


def test_resample_rollout_is_continuous() -> None:
    s = np.array([0.0, 4.5, 8.0, 8.0])
    v = np.array([10.0, 8.0, 0.0, 0.0])
    a = np.array([-4.0, -16.0, 0.0, 0.0])
    t, ss, vv, _ = resample_rollout(s, v, a, 0.5, 0.1, 1.5)
    assert len(t) == 16 and np.all(np.diff(ss) >= -1e-9) and np.all(vv >= 0)


def test_idm_follows_lane_and_outputs_8s() -> None:
    g = two_lane_road()
    route = route_from_lane_path(g, ["B", "B2"])
    states = drive(IDMPlanner(), g, route, (10.0, W + 0.3, 0.0, 5.0), 60)
    d = PARAMS.rear_axle_to_center
    cy = states[:, 1] + d * np.sin(states[:, 2])
    assert np.all(np.abs(cy[1:] - W) < 0.35)  # starts 0.3 m off, then stays on the baseline
    assert states[-1, 3] > 5.0  # accelerates towards the 15 m/s limit
    assert np.all(states[:, 3] <= 15.0 + 1e-6)


@pytest.mark.parametrize("reference", ["center", "rear_axle"])
def test_idm_stops_behind_stopped_lead(reference: str) -> None:
    g = two_lane_road()
    route = route_from_lane_path(g, ["B", "B2"])
    lead: list[Row] = [(7, int(AgentType.VEHICLE), 80.0, W, 0.0, 0.0, 4.5, 2.0)]
    planner = IDMPlanner(path_reference=reference)
    states = drive(planner, g, route, (10.0, W, 0.0, 10.0), 250, agents_at=lambda t: lead)
    gap = (80.0 - 2.25) - front_x(states)
    assert np.all(gap > 0.3)  # never touches the lead
    assert states[-1, 3] < 0.2 and gap[-1] < 3.0  # stopped close behind it


def test_idm_ignores_vehicle_in_other_lane() -> None:
    g = two_lane_road()
    route = route_from_lane_path(g, ["B", "B2"])
    other: list[Row] = [(7, int(AgentType.VEHICLE), 40.0, 0.0, 0.0, 0.0, 4.5, 2.0)]
    states = drive(IDMPlanner(), g, route, (10.0, W, 0.0, 10.0), 60, agents_at=lambda t: other)
    assert states[-1, 0] > 60.0 and states[-1, 3] > 9.0


def test_idm_stops_at_red_light_and_goes_on_green(small_lane_graph: LaneGraph) -> None:
    route = route_from_lane_path(small_lane_graph, ["A0", "A1", "A2"])
    red_until = 9.0

    def lights(t: float) -> dict[str, TrafficLightStatus]:
        return {"A1": TrafficLightStatus.RED if t < red_until else TrafficLightStatus.GREEN}

    states = drive(IDMPlanner(), small_lane_graph, route, (15.0, 0.0, 0.0, 8.0), 150, lights_at=lights)
    fx = front_x(states)
    k_red = int(red_until / 0.1)
    assert np.all(fx[:k_red] < 50.0)  # never enters the red connector
    assert states[k_red - 1, 3] < 0.2  # waiting at the light
    assert states[-1, 0] > 55.0  # drives on after green


def test_red_light_box_skipped_when_ego_inside(small_lane_graph: LaneGraph) -> None:
    t = np.zeros(1)
    f = red_light_forecast(small_lane_graph, ["A1"], {"A1"}, (40.0, 0.0), t)
    assert f.num_objects == 1 and f.is_static.all() and f.x[0, 0] == pytest.approx(51.0)
    assert red_light_forecast(small_lane_graph, ["A1"], {"A1"}, (60.0, 0.0), t).num_objects == 0
    assert red_light_forecast(small_lane_graph, ["A1"], set(), (40.0, 0.0), t).num_objects == 0


# ------------------------------------------------------------------------------------------------ MOBIL
def test_mobil_changes_lane_when_route_needs_it() -> None:
    g = two_lane_road()
    route = route_from_lane_path(g, ["A", "B", "B2"])
    states = drive(IDMPlanner(), g, route, (10.0, 0.0, 0.0, 8.0), 120)
    assert abs(states[-1, 1] - W) < 0.2  # ended in lane B
    dy = np.diff(states[:, 1])
    assert np.all(dy >= -0.01) and np.max(dy) < 0.25  # smooth lateral transition (<= 2.5 m/s sideways)
    assert np.max(np.abs(states[:, 2])) < 0.3
    assert np.argmax(states[:, 1] > 1.75) < 40  # started at once (the target lane was free)


def _mobil_decision(follower_gap: float, follower_speed: float) -> bool:
    g = two_lane_road()
    route = route_from_lane_path(g, ["A", "B", "B2"])
    planner = IDMPlanner()
    planner.initialize(PlannerInitialization(map=g, route=route, mission_goal=MissionGoal(0.0, 0.0)))
    ego_x, v = 50.0, 8.0
    d = PARAMS.rear_axle_to_center
    rear_bumper = ego_x - PARAMS.rear_length
    fx = rear_bumper - follower_gap - 2.25
    rows: list[Row] = [(1, int(AgentType.VEHICLE), fx, W, 0.0, follower_speed, 4.5, 2.0)]
    inp = PlannerInput(
        iteration=0,
        time_s=0.0,
        ego_history=ego_history(ego_x, 0.0, 0.0, v),
        agent_history=agent_history(rows),
        traffic_lights={},
    )
    planner.compute_planner_trajectory(inp)
    obstacles = planner._obstacles(inp, (ego_x + d, 0.0))
    dec = planner.mobil(planner._segments[0], planner._segments[1], np.array([ego_x + d, 0.0]), v, obstacles, PARAMS)
    return dec.change


def test_mobil_safety_threshold_on_follower() -> None:
    assert _mobil_decision(follower_gap=40.0, follower_speed=10.0)  # far follower: safe
    assert not _mobil_decision(follower_gap=3.0, follower_speed=14.0)  # close and fast: would brake > b_safe
    assert not _mobil_decision(follower_gap=-1.0, follower_speed=8.0)  # alongside: no gap


def test_mobil_waits_while_unsafe_then_changes() -> None:
    g = two_lane_road()
    route = route_from_lane_path(g, ["A", "B", "B2"])

    # a vehicle alongside in lane B at the ego's speed, slowing to a stop at x = 40, until t = 4 s
    def blocker(t: float) -> Sequence[Row]:
        return [(1, int(AgentType.VEHICLE), 12.0 + 8.0 * t, W, 0.0, 8.0, 4.5, 2.0)] if t < 4.0 else []

    states = drive(IDMPlanner(), g, route, (10.0, 0.0, 0.0, 8.0), 160, agents_at=blocker)
    k4 = 40
    assert np.all(np.abs(states[:k4, 1]) < 0.05)  # waits in lane A while the gap is unsafe
    assert abs(states[-1, 1] - W) < 0.2  # then changes


def test_mobil_never_safe_stops_at_lane_end() -> None:
    g = two_lane_road(length=80.0)
    route = route_from_lane_path(g, ["A", "B", "B2"])
    wall: list[Row] = [(i, int(AgentType.VEHICLE), 5.0 + 6.0 * i, W, 0.0, 0.0, 4.5, 2.0) for i in range(14)]
    states = drive(IDMPlanner(), g, route, (10.0, 0.0, 0.0, 8.0), 200, agents_at=lambda t: wall)
    assert np.all(np.abs(states[:, 1]) < 0.05)  # never cuts in
    assert front_x(states)[-1] <= 80.0 + 1e-6 and states[-1, 3] < 0.2


def test_config_validation() -> None:
    with pytest.raises(ValueError):
        IDMPlannerConfig(num_samples=4)
    with pytest.raises(ValueError):
        IDMPlannerConfig(decel_max=-1.0)
    with pytest.raises(ValueError):
        IDMPlannerConfig(path_reference="front")
    assert IDMPlanner(accel_max=2.0).config.accel_max == 2.0
