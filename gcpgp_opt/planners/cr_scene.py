"""Our observation as CommonRoad objects, for the CommonRoad peer planners (``cr-reactive``, ``cr-idm``).

* :func:`lanelet_network`: every lane of the :class:`LaneGraph` -> a lanelet (left / centre / right polylines
  resampled to the same vertex count; successors, predecessors and same-direction neighbours kept); lanelet ids
  ``1..L`` in ``graph.lane_ids`` order (:class:`CRMap` maps both ways). Seams are closed: where a lane's end
  and a successor's start differ by at most ``SEAM_SNAP_M`` (each of left / centre / right), the successor's
  first vertices are set to the lane's last ones, or, when the successor has several predecessors (a merge),
  the lane's last vertices to the successor's first ones. CommonRoad lanelets share their seam vertices; a
  centimetre gap leaves a zero-width hole in the lanelet union, and the peer's road boundary
  (``create_road_boundary_obstacle``, the union's contours) then puts a boundary segment across the lane.
* :func:`obstacles`: every valid agent within ``radius_m`` of the ego centre at the current sample -> a
  CommonRoad obstacle at time step 0 with its box; moving agents get a constant-velocity
  ``TrajectoryPrediction`` over time steps ``1..num_steps`` (``dt`` apart), static ones (``AgentType.STATIC``
  or slower than ``static_speed_mps``, default 0.1 m/s) are static obstacles. Ids start at ``first_id``.
* :func:`planning_problem`: the ego centre state at time step 0 and a goal region (a circle of
  ``GOAL_RADIUS_M`` around the mission goal, any time and orientation, speeds ``[0, 2 v_des]`` so that
  CommonRoad planners reading the goal speed aim at ``v_des``).

Needs commonroad-io (2024.x, the ``[peers]`` extra, or 2026.x): every import is local.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcpgp_opt.maps.lane_graph import LaneGraph, polyline_arclength
from gcpgp_opt.scenarios.commonroad_compat import rect_shape
from gcpgp_opt.types import AgentTracks, AgentType, FloatArray, MissionGoal

GOAL_RADIUS_M = 5.0  # [m] radius of the goal circle around the mission goal
STATIC_SPEED_MPS = 0.1  # [m/s] agents slower than this are static obstacles
SEAM_SNAP_M = 0.1  # [m] lane end / successor start vertices at most this far apart are made equal


@dataclass(frozen=True)
class CRMap:
    """A lanelet network built from a lane graph, with the id maps (lane id <-> lanelet id)."""

    network: Any
    lanelet_of: dict[str, int]
    lane_of: dict[int, str]

    @property
    def next_free_id(self) -> int:
        """The smallest id above every lanelet id (obstacles and planning problems are numbered from it)."""
        return max(self.lane_of, default=0) + 1


def _resample(points: FloatArray, n: int) -> FloatArray:
    """(n, 2) vertices at equal arc-length fractions of a (P, 2) polyline."""
    s = polyline_arclength(points)
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, points[:, 0]), np.interp(u, s, points[:, 1])], axis=-1)


def _lane_vertices(graph: LaneGraph) -> dict[str, FloatArray]:
    """Per lane a (3, n, 2) array: left, centre, right polylines resampled to the centreline's vertex count."""
    out = {}
    for lid, lane in graph.lanes.items():
        n = max(len(lane.centerline), 2)
        out[lid] = np.stack([_resample(b, n) for b in (lane.left_boundary, lane.centerline, lane.right_boundary)])
    return out


def close_seams(graph: LaneGraph, verts: dict[str, FloatArray]) -> int:
    """Make lane ends and successor starts equal where they differ by <= ``SEAM_SNAP_M`` (module docstring).

    ``verts``: :func:`_lane_vertices` output, changed in place. Returns the number of seams changed.
    """
    changed = 0
    for lid, lane in graph.lanes.items():
        for sid in lane.successors:
            if sid not in verts:
                continue
            end, start = verts[lid][:, -1], verts[sid][:, 0]
            gap = float(np.max(np.hypot(*(end - start).T)))
            if gap == 0.0 or gap > SEAM_SNAP_M:
                continue
            merge = sum(p in verts for p in graph.lanes[sid].predecessors) > 1
            if merge:
                verts[lid][:, -1] = start
            else:
                verts[sid][:, 0] = end
            changed += 1
    return changed


def lanelet_network(graph: LaneGraph) -> CRMap:
    """The lane graph as a CommonRoad ``LaneletNetwork`` (module docstring)."""
    from commonroad.scenario.lanelet import Lanelet, LaneletNetwork

    ids = {lid: i + 1 for i, lid in enumerate(graph.lane_ids)}
    verts = _lane_vertices(graph)
    close_seams(graph, verts)
    net = LaneletNetwork()
    for lid, lane in graph.lanes.items():
        left, right = lane.left_neighbor, lane.right_neighbor
        net.add_lanelet(
            Lanelet(
                verts[lid][0],
                verts[lid][1],
                verts[lid][2],
                ids[lid],
                predecessor=[ids[p] for p in lane.predecessors if p in ids],
                successor=[ids[s] for s in lane.successors if s in ids],
                adjacent_left=ids[left] if left in ids else None,
                adjacent_left_same_direction=True if left in ids else None,
                adjacent_right=ids[right] if right in ids else None,
                adjacent_right_same_direction=True if right in ids else None,
            )
        )
    return CRMap(network=net, lanelet_of=ids, lane_of={v: k for k, v in ids.items()})


def _obstacle_type(agent_type: int) -> Any:
    from commonroad.scenario.obstacle import ObstacleType

    return {
        AgentType.VEHICLE: ObstacleType.CAR,
        AgentType.PEDESTRIAN: ObstacleType.PEDESTRIAN,
        AgentType.BICYCLE: ObstacleType.BICYCLE,
    }.get(AgentType(int(agent_type)), ObstacleType.UNKNOWN)


def _agent_obstacle(agents: AgentTracks, i: int, oid: int, num_steps: int, dt: float, static_speed: float) -> Any:
    """Agent ``i`` at its last sample as a CommonRoad obstacle (constant velocity when it moves)."""
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.obstacle import DynamicObstacle, StaticObstacle
    from commonroad.scenario.state import CustomState, InitialState
    from commonroad.scenario.trajectory import Trajectory

    x, y, h = float(agents.x[i, -1]), float(agents.y[i, -1]), float(agents.heading[i, -1])
    vx, vy = float(agents.vx[i, -1]), float(agents.vy[i, -1])
    shape = rect_shape(float(agents.length[i, -1]), float(agents.width[i, -1]))
    speed = float(np.hypot(vx, vy))
    init = InitialState(
        time_step=0,
        position=np.array([x, y]),
        orientation=h,
        velocity=speed,
        acceleration=0.0,
        yaw_rate=0.0,
        slip_angle=0.0,
    )
    kind = _obstacle_type(int(agents.agent_type[i]))
    if int(agents.agent_type[i]) == AgentType.STATIC or speed < static_speed:
        return StaticObstacle(oid, kind, shape, init)
    states = [
        CustomState(time_step=k, position=np.array([x + vx * k * dt, y + vy * k * dt]), orientation=h, velocity=speed)
        for k in range(1, num_steps + 1)
    ]
    pred = TrajectoryPrediction(Trajectory(1, states), shape)
    return DynamicObstacle(oid, kind, shape, init, pred)


def obstacles(
    agents: AgentTracks,
    center: Sequence[float],
    radius_m: float,
    num_steps: int,
    dt: float,
    first_id: int,
    static_speed_mps: float = STATIC_SPEED_MPS,
) -> list[Any]:
    """CommonRoad obstacles of the agents valid at the last sample within ``radius_m`` [m] of ``center``; those
    slower than ``static_speed_mps`` [m/s] (0: none) and ``AgentType.STATIC`` ones are static obstacles."""
    valid = agents.valid[:, -1]
    d = np.hypot(agents.x[:, -1] - center[0], agents.y[:, -1] - center[1])
    near = np.flatnonzero(valid & (d <= radius_m))
    return [_agent_obstacle(agents, int(i), first_id + j, num_steps, dt, static_speed_mps) for j, i in enumerate(near)]


def planning_problem(
    pp_id: int,
    center: Sequence[float],
    heading: float,
    speed: float,
    accel: float,
    goal: MissionGoal,
    desired_speed: float,
) -> Any:
    """The ego's planning problem (module docstring); ``center`` [m] is the box centre, speeds [m/s]."""
    from commonroad.common.util import Interval
    from commonroad.geometry.shape import Circle  # goal positions are geometry shapes (commonroad-io 2024.x)
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem
    from commonroad.scenario.state import CustomState, InitialState

    init = InitialState(
        time_step=0,
        position=np.array([float(center[0]), float(center[1])]),
        orientation=heading,
        velocity=max(speed, 0.0),
        acceleration=accel,
        yaw_rate=0.0,
        slip_angle=0.0,
    )
    goal_state = CustomState(
        time_step=Interval(0, 100_000),
        position=Circle(GOAL_RADIUS_M, np.array([goal.x, goal.y])),
        velocity=Interval(0.0, 2.0 * max(desired_speed, 0.1)),
    )  # no orientation: an AngleInterval cannot span the circle (commonroad-io asserts in its goal check)
    return PlanningProblem(pp_id, init, GoalRegion([goal_state]))
