"""Hand-made scenarios for the simulator tests (no dependency on the synthetic suite generator).

Maps are built with ``gcpgp_opt.maps.builders``; the expert is kinematically consistent (EgoStates.from_kinematics
along a smooth path). The module also checks its own fixtures so that a broken fixture fails loudly.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import LaneGraph, StopLine, StopLineKind
from gcpgp_opt.maps.route import route_from_lane_path
from gcpgp_opt.scenarios.scenario import Scenario, ScenarioType
from gcpgp_opt.types import AgentTracks, AgentType, EgoStates, MissionGoal, TrafficLights, VehicleParameters

DT = 0.1
NUM_HISTORY = 20
NUM_FUTURE = 80


def time_axis(num_iterations: int) -> np.ndarray:
    t_len = NUM_HISTORY + num_iterations + NUM_FUTURE + 1
    return (np.arange(t_len) - NUM_HISTORY) * DT


def straight_graph(length: float = 600.0, speed_limit: float = 15.0, x0: float = -100.0) -> LaneGraph:
    lanes = {
        "a": lane_from_centerline(
            "a", straight((x0, 0.0), (x0 + length, 0.0)), 3.5, roadblock_id="ra", speed_limit_mps=speed_limit
        )
    }
    return LaneGraph(link_lanes(lanes), map_id="straight")


def left_arc(radius: float, n: int) -> np.ndarray:
    """(n, 2) quarter circle from (0, 0) heading east, turning left to (radius, radius) heading north."""
    phi = np.linspace(0.0, np.pi / 2, n)
    return np.stack([radius * np.sin(phi), radius - radius * np.cos(phi)], axis=-1)


def curved_graph(radius: float = 40.0) -> LaneGraph:
    """Straight (x from -100 to 0) -> quarter circle of ``radius`` to the left -> straight north."""
    l1 = straight((-100.0, 0.0), (0.0, 0.0))
    arc = left_arc(radius, int(radius * np.pi / 2) + 1)
    l3 = straight((radius, radius), (radius, radius + 300.0))
    lanes = {
        "a": lane_from_centerline("a", l1, 3.5, successors=("b",), roadblock_id="ra", speed_limit_mps=15.0),
        "b": lane_from_centerline("b", arc, 3.5, successors=("c",), roadblock_id="rb", speed_limit_mps=15.0),
        "c": lane_from_centerline("c", l3, 3.5, roadblock_id="rc", speed_limit_mps=15.0),
    }
    return LaneGraph(link_lanes(lanes), map_id="curve")


def intersection_graph(signalised: bool = True, stop_line: bool = True) -> LaneGraph:
    """West-east road through an intersection at x in [0, 20]: lane 'in' -> connectors 'straight' / 'left' -> out.

    'straight' (to 'out_e') carries a traffic light when ``signalised``; 'left' turns north into 'out_n'.
    """
    lin = straight((-150.0, 0.0), (0.0, 0.0))
    lstraight = straight((0.0, 0.0), (20.0, 0.0))
    r = 10.0
    lleft = left_arc(r, 16)
    lout_e = straight((20.0, 0.0), (220.0, 0.0))
    lout_n = straight((r, r), (r, 200.0))
    lanes = {
        "in": lane_from_centerline(
            "in", lin, 3.5, successors=("straight", "left"), roadblock_id="r_in", speed_limit_mps=12.0
        ),
        "straight": lane_from_centerline(
            "straight",
            lstraight,
            3.5,
            successors=("out_e",),
            roadblock_id="r_x",
            speed_limit_mps=12.0,
            is_connector=True,
            has_traffic_light=signalised,
        ),
        "left": lane_from_centerline(
            "left",
            lleft,
            3.5,
            successors=("out_n",),
            roadblock_id="r_xl",
            speed_limit_mps=8.0,
            is_connector=True,
            has_traffic_light=signalised,
        ),
        "out_e": lane_from_centerline("out_e", lout_e, 3.5, roadblock_id="r_e", speed_limit_mps=12.0),
        "out_n": lane_from_centerline("out_n", lout_n, 3.5, roadblock_id="r_n", speed_limit_mps=12.0),
    }
    from shapely.geometry import box

    stop = StopLine("stop_in", box(-0.5, -1.75, 0.0, 1.75), StopLineKind.TRAFFIC_LIGHT, ("straight", "left"))
    return LaneGraph(link_lanes(lanes), stop_lines=(stop,) if signalised and stop_line else (), map_id="intersection")


def expert_along(graph: LaneGraph, lane_path: Sequence[str], s0: float, speeds: np.ndarray, t: np.ndarray) -> EgoStates:
    """Rear-axle expert driving the lane path from arc length s0 with speeds (T,) (s at index NUM_HISTORY = s0)."""
    center = graph.concatenate_centerlines(list(lane_path))
    seg = np.diff(center, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    ds = np.concatenate([[0.0], 0.5 * (speeds[1:] + speeds[:-1]) * DT])
    s = np.cumsum(ds)
    s = s - s[NUM_HISTORY] + s0
    x = np.interp(s, cum, center[:, 0])
    y = np.interp(s, cum, center[:, 1])
    # smooth heading from the path tangent (finite differences of a densely sampled path)
    eps = 0.05
    xa, ya = np.interp(s + eps, cum, center[:, 0]), np.interp(s + eps, cum, center[:, 1])
    xb, yb = np.interp(s - eps, cum, center[:, 0]), np.interp(s - eps, cum, center[:, 1])
    h = np.arctan2(ya - yb, xa - xb)
    return EgoStates.from_kinematics(t, x, y, h, speeds)


def make_agents(t_len: int, rows: list[dict[str, object]]) -> AgentTracks:
    """Tracks from rows of {id, type, x, y, heading, vx, vy, length, width, valid} (scalars or (T,) arrays)."""
    if not rows:
        return AgentTracks.empty(t_len)
    fields = ("x", "y", "heading", "vx", "vy", "length", "width")
    data = {f: np.stack([np.broadcast_to(np.asarray(r.get(f, 0.0), float), (t_len,)) for r in rows]) for f in fields}
    valid = np.stack([np.broadcast_to(np.asarray(r.get("valid", True), bool), (t_len,)) for r in rows])
    return AgentTracks(
        track_id=np.array([int(r["id"]) for r in rows], np.int64),  # type: ignore[call-overload]
        agent_type=np.array([int(r.get("type", AgentType.VEHICLE)) for r in rows], np.int64),  # type: ignore[call-overload]
        valid=valid.copy(),
        **{f: data[f].copy() for f in fields},
    )


def make_scenario(
    graph: LaneGraph,
    ego: EgoStates,
    lane_path: Sequence[str],
    agents: AgentTracks | None = None,
    lights: TrafficLights | None = None,
    num_iterations: int = 150,
    scenario_id: str = "test",
) -> Scenario:
    t_len = NUM_HISTORY + num_iterations + NUM_FUTURE + 1
    route = route_from_lane_path(graph, list(lane_path))
    last = graph.lanes[lane_path[-1]].centerline[-1]
    return Scenario(
        scenario_id=scenario_id,
        scenario_type=ScenarioType.FOLLOWING_LANE,
        source="synthetic",
        map=graph,
        agents=agents if agents is not None else AgentTracks.empty(t_len),
        ego=ego,
        ego_params=VehicleParameters(),
        route=route,
        mission_goal=MissionGoal(float(last[0]), float(last[1])),
        traffic_lights=lights if lights is not None else TrafficLights.none(t_len),
        dt=DT,
        num_history=NUM_HISTORY,
        num_iterations=num_iterations,
        num_future=NUM_FUTURE,
    )


def straight_scenario(
    num_iterations: int = 150, speed: float = 8.0, agents_rows: list[dict[str, object]] | None = None
) -> Scenario:
    t = time_axis(num_iterations)
    g = straight_graph(length=1000.0)
    speeds = speed + 0.5 * np.sin(0.3 * t)
    ego = expert_along(g, ["a"], 100.0, speeds, t)
    agents = make_agents(len(t), agents_rows or [])
    return make_scenario(g, ego, ["a"], agents=agents, num_iterations=num_iterations)


def curved_scenario(num_iterations: int = 150, speed: float = 8.0) -> Scenario:
    t = time_axis(num_iterations)
    g = curved_graph()
    speeds = np.full(len(t), speed)
    ego = expert_along(g, ["a", "b", "c"], 40.0, speeds, t)
    return make_scenario(g, ego, ["a", "b", "c"], num_iterations=num_iterations)


# ---------------------------------------------------------------------------------------------- fixture checks
def test_expert_is_on_the_lane_and_consistent() -> None:
    sc = curved_scenario()
    ex = sc.ego
    d = np.hypot(np.diff(ex.x), np.diff(ex.y))
    assert np.allclose(d / DT, 8.0, atol=0.05)
    for k in range(0, len(ex), 25):
        assert sc.map.lanes_containing((ex.x[k], ex.y[k])), k


def test_intersection_graph_topology() -> None:
    g = intersection_graph()
    assert set(g.lanes["in"].successors) == {"straight", "left"}
    assert g.lanes["straight"].is_connector and g.lanes["straight"].has_traffic_light
    assert np.allclose(g.lanes["left"].centerline[0], [0.0, 0.0], atol=1e-6)
    assert np.allclose(g.lanes["left"].centerline[-1], [10.0, 10.0], atol=1e-6)
