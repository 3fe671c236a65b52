"""Hand-built maps, scenarios and simulation histories for the tests and the benchmark scripts.

Not part of the package: the tests import it as ``handbuilt`` (``tests/`` is on ``sys.path`` under pytest), the
scripts in ``benchmarks/`` put ``tests/`` on ``sys.path`` first. Independent of the simulator: histories are
assembled directly from ego states, tracks and plans.

:func:`two_lane_map` — two parallel eastbound lanes per roadblock (lane width 3.5 m, centrelines y = 0 and
y = 3.5), three roadblocks in a row: lanes ``A0``/``A1`` (x 0..100, roadblock ``RA``), connectors ``C0``/``C1``
(x 100..120, roadblock ``RC``, inside an intersection polygon), lanes ``B0``/``B1`` (x 120..300, ``RB``).

:func:`toy_scenario` — two same-direction lanes along +x with an optional lead vehicle, for planner tests that do
not want a generated suite.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from shapely.geometry import box

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.maps.route import route_from_lane_path
from gcpgp_opt.scenarios.scenario import NUM_FUTURE, NUM_HISTORY, Scenario, ScenarioType
from gcpgp_opt.sim.history import SimulationHistory, SimulationMode
from gcpgp_opt.types import (
    AgentTracks,
    AgentType,
    EgoStates,
    MissionGoal,
    TrafficLights,
    Trajectory,
    VehicleParameters,
)

LANE_WIDTH_M = 3.5
SPEED_LIMIT_MPS = 15.0


def two_lane_map(speed_limit_mps: float | None = SPEED_LIMIT_MPS, b_length_m: float = 180.0) -> LaneGraph:
    """The two-lane, three-roadblock test map (module docstring)."""
    w = LANE_WIDTH_M
    lanes = {}
    for k in (0, 1):
        y = k * w
        left = "A1" if k == 0 else None
        right = "A0" if k == 1 else None
        lanes[f"A{k}"] = lane_from_centerline(
            f"A{k}",
            straight((0, y), (100, y)),
            w,
            successors=(f"C{k}",),
            roadblock_id="RA",
            speed_limit_mps=speed_limit_mps,
            left_neighbor=left,
            right_neighbor=right,
        )
        lanes[f"C{k}"] = lane_from_centerline(
            f"C{k}",
            straight((100, y), (120, y)),
            w,
            successors=(f"B{k}",),
            roadblock_id="RC",
            is_connector=True,
        )
        lanes[f"B{k}"] = lane_from_centerline(
            f"B{k}",
            straight((120, y), (120 + b_length_m, y)),
            w,
            roadblock_id="RB",
            speed_limit_mps=speed_limit_mps,
            left_neighbor="B1" if k == 0 else None,
            right_neighbor="B0" if k == 1 else None,
        )
    inter = box(100.0, -w / 2, 120.0, w + w / 2)
    return LaneGraph(lanes=link_lanes(lanes), intersections=(inter,), map_id="two_lane_test")


def ego_states(
    time_s: npt.ArrayLike,
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    heading: npt.ArrayLike,
    velocity: npt.ArrayLike,
    acceleration: npt.ArrayLike | None = None,
    lateral_acceleration: npt.ArrayLike | None = None,
    yaw_rate: npt.ArrayLike | None = None,
) -> EgoStates:
    """Ego states from arrays (broadcast to the time axis); yaw rate 0 and no lateral acceleration by default."""
    t = np.asarray(time_s, np.float64)
    n = len(t)

    def arr(v: npt.ArrayLike | None) -> np.ndarray:
        return np.broadcast_to(np.asarray(0.0 if v is None else v, np.float64), (n,)).copy()

    return EgoStates(
        time_s=t,
        x=arr(x),
        y=arr(y),
        heading=arr(heading),
        velocity=arr(velocity),
        lateral_velocity=np.zeros(n),
        acceleration=arr(acceleration),
        lateral_acceleration=arr(lateral_acceleration),
        steering_angle=np.zeros(n),
        yaw_rate=arr(yaw_rate),
    )


def straight_ego(
    time_s: npt.ArrayLike, x0: float, y0: float, speed: float, heading: float = 0.0, accel: float = 0.0
) -> EgoStates:
    """Ego driving a straight line at constant acceleration from (x0, y0) (rear axle)."""
    t = np.asarray(time_s, np.float64)
    tt = t - t[0]
    s = speed * tt + 0.5 * accel * tt**2
    v = speed + accel * tt
    return ego_states(t, x0 + s * np.cos(heading), y0 + s * np.sin(heading), heading, v, accel)


def tracks(
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    heading: npt.ArrayLike = 0.0,
    vx: npt.ArrayLike = 0.0,
    vy: npt.ArrayLike = 0.0,
    length: npt.ArrayLike = 4.5,
    width: npt.ArrayLike = 2.0,
    agent_type: Sequence[int] | None = None,
    valid: npt.ArrayLike | None = None,
) -> AgentTracks:
    """Tracks from (N, T) arrays (scalars / (N, 1) broadcast); ids 0..N-1; vehicles by default."""
    xa = np.atleast_2d(np.asarray(x, np.float64))
    shape = xa.shape

    def arr(v: npt.ArrayLike) -> np.ndarray:
        a = np.asarray(v, np.float64)
        if a.ndim == 1:
            a = a[:, None]
        return np.broadcast_to(a, shape).copy()

    n = shape[0]
    types = np.asarray([int(AgentType.VEHICLE)] * n if agent_type is None else list(agent_type), np.int64)
    va = np.ones(shape, bool) if valid is None else np.broadcast_to(np.asarray(valid, bool), shape).copy()
    return AgentTracks(
        track_id=np.arange(n, dtype=np.int64),
        agent_type=types,
        x=xa.copy(),
        y=arr(y),
        heading=arr(heading),
        vx=arr(vx),
        vy=arr(vy),
        length=arr(length),
        width=arr(width),
        valid=va,
    )


def make_scenario(
    graph: LaneGraph,
    expert: EgoStates,
    agents: AgentTracks | None = None,
    num_history: int = 0,
    num_future: int = 0,
    route_lanes: Sequence[str] = ("A0", "C0", "B0"),
    params: VehicleParameters | None = None,
) -> Scenario:
    """Scenario on ``graph`` whose time axis is the expert's (T = history + iterations + future + 1)."""
    t = len(expert)
    num_iterations = t - num_history - num_future - 1
    ag = AgentTracks.empty(t) if agents is None else agents
    return Scenario(
        scenario_id="metrics_test",
        scenario_type=ScenarioType.FOLLOWING_LANE,
        source="synthetic",
        map=graph,
        agents=ag,
        ego=expert,
        ego_params=VehicleParameters() if params is None else params,
        route=route_from_lane_path(graph, list(route_lanes)),
        mission_goal=MissionGoal(float(expert.x[-1]), float(expert.y[-1])),
        traffic_lights=TrafficLights.none(t),
        num_history=num_history,
        num_iterations=num_iterations,
        num_future=num_future,
    )


def hold_trajectory(ego: EgoStates, i: int, horizon_s: float = 8.0, dt: float = 0.1) -> Trajectory:
    """Constant-velocity straight plan from ego state i."""
    t = np.arange(0.0, horizon_s + 1e-9, dt)
    v = float(ego.velocity[i])
    h = float(ego.heading[i])
    return Trajectory(
        time_s=t,
        x=ego.x[i] + v * t * np.cos(h),
        y=ego.y[i] + v * t * np.sin(h),
        heading=np.full(len(t), h),
        velocity=np.full(len(t), v),
        acceleration=np.zeros(len(t)),
    )


def make_history(
    scenario: Scenario,
    ego: EgoStates,
    agents: AgentTracks | None = None,
    trajectories: Sequence[Trajectory] | None = None,
    mode: SimulationMode = SimulationMode.CLOSED_LOOP_NONREACTIVE,
    failures: Sequence[tuple[int, str]] = (),
    error: str | None = None,
) -> SimulationHistory:
    """History of driven ego states (I,); agents default to the scenario's log over the iterations."""
    i_n = len(ego)
    k0 = scenario.num_history
    if agents is None:
        a = scenario.agents
        agents = AgentTracks(
            track_id=a.track_id,
            agent_type=a.agent_type,
            **{
                f: getattr(a, f)[:, k0 : k0 + i_n]
                for f in ("x", "y", "heading", "vx", "vy", "length", "width", "valid")
            },
        )
    trajs = [hold_trajectory(ego, i) for i in range(i_n)] if trajectories is None else list(trajectories)
    return SimulationHistory(
        scenario=scenario,
        mode=mode,
        ego=ego,
        agents=agents,
        traffic_lights=TrafficLights.none(i_n),
        trajectories=trajs,
        runtimes_s=np.zeros(i_n),
        failures=list(failures),
        error=error,
    )


def benchmark_history(num_iterations: int = 150, num_agents: int = 30, seed: int = 0) -> SimulationHistory:
    """A 150-iteration closed-loop-like history on :func:`two_lane_map` with moving agents (for the bench)."""
    rng = np.random.default_rng(seed)
    graph = two_lane_map(b_length_m=400.0)
    t_total = num_iterations + 80 + 1
    t = np.arange(t_total) * 0.1
    expert = straight_ego(t, 5.0, 0.0, 10.0, accel=0.3)
    types = rng.choice([int(AgentType.VEHICLE)] * 6 + [int(AgentType.PEDESTRIAN), int(AgentType.STATIC)], num_agents)
    # ego lane (y = 0): faster vehicles ahead of the ego (TTC candidates, no collision); the rest in the left lane
    in_ego_lane = (types == AgentType.VEHICLE) & (rng.random(num_agents) < 0.4)
    lane_y = np.where(in_ego_lane, 0.0, LANE_WIDTH_M)
    x0 = np.where(in_ego_lane, rng.uniform(30.0, 250.0, num_agents), rng.uniform(-30.0, 250.0, num_agents))
    v = np.where(in_ego_lane, rng.uniform(15.0, 18.0, num_agents), rng.uniform(0.0, 14.0, num_agents))
    v = np.where(types == AgentType.STATIC, 0.0, v)
    x = x0[:, None] + v[:, None] * t[None, :]
    y = lane_y[:, None] + 0.3 * np.sin(0.2 * t[None, :] + rng.uniform(0, 6, num_agents)[:, None])
    agents = tracks(x, y, 0.0, v, 0.0, agent_type=types.tolist())
    sc = make_scenario(graph, expert, agents, num_history=0, num_future=80)
    drive_t = t[:num_iterations]
    ego = straight_ego(drive_t, 5.0, 0.0, 9.0, accel=0.35)
    ego = ego_states(
        drive_t,
        ego.x,
        ego.y + 0.8 * np.sin(0.3 * drive_t),
        np.arctan2(0.8 * 0.3 * np.cos(0.3 * drive_t), ego.velocity),
        ego.velocity,
        ego.acceleration,
        yaw_rate=np.gradient(np.arctan2(0.8 * 0.3 * np.cos(0.3 * drive_t), ego.velocity), drive_t),
    )
    return make_history(sc, ego)


def toy_scenario(
    *,
    ego_speed: float = 10.0,
    lead_gap_m: float | None = 30.0,
    lead_speed: float = 5.0,
    num_iterations: int = 60,
    lane_width: float = 3.5,
    speed_limit: float = 15.0,
    scenario_id: str = "toy-straight",
) -> Scenario:
    """Two same-direction lanes along +x (right lane y = 0, left lane y = lane width), 2 x 200 m long.

    The ego starts at x = 20 m in the right lane at ``ego_speed``; an optional lead vehicle drives
    ``lead_gap_m`` ahead (centre to ego rear axle) at constant ``lead_speed``. The expert keeps its speed.
    """
    w = lane_width
    lanes = {
        "r1": lane_from_centerline(
            "r1",
            straight((0, 0), (200, 0)),
            w,
            successors=("r2",),
            left_neighbor="l1",
            roadblock_id="rb1",
            speed_limit_mps=speed_limit,
        ),
        "r2": lane_from_centerline(
            "r2", straight((200, 0), (400, 0)), w, left_neighbor="l2", roadblock_id="rb2", speed_limit_mps=speed_limit
        ),
        "l1": lane_from_centerline(
            "l1",
            straight((0, w), (200, w)),
            w,
            successors=("l2",),
            right_neighbor="r1",
            roadblock_id="rb1",
            speed_limit_mps=speed_limit,
        ),
        "l2": lane_from_centerline(
            "l2", straight((200, w), (400, w)), w, right_neighbor="r2", roadblock_id="rb2", speed_limit_mps=speed_limit
        ),
    }
    graph = LaneGraph(lanes=link_lanes(lanes), map_id="toy-straight")
    route = route_from_lane_path(graph, ["r1", "r2"])
    n_t = NUM_HISTORY + num_iterations + NUM_FUTURE + 1
    t = (np.arange(n_t, dtype=np.float64) - NUM_HISTORY) * 0.1
    x = 20.0 + ego_speed * t
    ego = EgoStates.from_kinematics(t, x, np.zeros(n_t), np.zeros(n_t), np.full(n_t, ego_speed), np.zeros(n_t))
    params = VehicleParameters()
    if lead_gap_m is None:
        agents = AgentTracks.empty(n_t)
    else:
        ax = 20.0 + lead_gap_m + lead_speed * t

        def row(v: float) -> np.ndarray:
            return np.full((1, n_t), v)

        agents = AgentTracks(
            track_id=np.array([1], np.int64),
            agent_type=np.array([int(AgentType.VEHICLE)], np.int64),
            x=ax[None],
            y=row(0.0),
            heading=row(0.0),
            vx=row(lead_speed),
            vy=row(0.0),
            length=row(4.5),
            width=row(1.9),
            valid=np.ones((1, n_t), bool),
        )
    return Scenario(
        scenario_id=scenario_id,
        scenario_type=ScenarioType.FOLLOWING_LANE,
        source="synthetic",
        map=graph,
        agents=agents,
        ego=ego,
        ego_params=params,
        route=route,
        mission_goal=MissionGoal(390.0, 0.0, 0.0),
        traffic_lights=TrafficLights.none(n_t),
        num_iterations=num_iterations,
    )
