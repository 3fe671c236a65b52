"""Real-traffic scenarios: the dev / eval split of recorded files and the scenario type of a recorded ego.

Split (by file, so that one recorded vehicle never sits in both parts): a file belongs to **eval** when the
first 32 bits of the SHA-256 of its name (``NGSIM_US101_12.xml``) are odd, else to **dev**. The rule needs no
list and no other file: adding files to a directory never moves an existing file to the other part. On the
shared NGSIM data it puts 184 urban + 362 highway egos in eval and 324 + 245 in dev.

Scenario type of a recorded ego, from what the ego does between iteration 0 and the end of its recorded
expert (first rule that applies, nuPlan's type names where nuPlan has one):

1. ``starting_left_turn`` / ``starting_right_turn`` / ``traversing_intersection``: the ego drives on a
   connector (inside a junction); the net heading change over the window is > 45 deg left, > 45 deg right, or
   neither;
2. ``merging``: the ego drives on a single-lane roadblock (no same-direction neighbour, e.g. an on-ramp) that feeds a
   multi-lane road;
3. ``changing_lane``: the ego's lane changes to a left or right neighbour of the lane it was on;
4. ``starting_from_standstill``: slower than :data:`STOPPED_MPS` at iteration 0, faster than
   :data:`MOVING_MPS` later;
5. ``stop_and_go``: moving at iteration 0, below :data:`STOPPED_MPS` and above :data:`MOVING_MPS` within the
   window;
6. ``stationary_in_traffic``: never faster than :data:`MOVING_MPS`;
7. ``following_lane_with_lead``: a vehicle ahead within :data:`LEAD_RANGE_M` in the ego's lane at
   iteration 0; otherwise ``following_lane``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.scenarios.scenario import ScenarioType
from gcpgp_opt.types import AgentTracks, AgentType, FloatArray, wrap_angle

SPLITS = ("dev", "eval")
TURN_RAD = np.radians(45.0)  # [rad] net heading change that makes a junction traversal a turn
STOPPED_MPS = 0.5  # [m/s] below: stopped
MOVING_MPS = 3.0  # [m/s] above: moving
LEAD_RANGE_M = 40.0  # [m] longitudinal range of a lead vehicle
LEAD_LATERAL_M = 1.8  # [m] lateral offset of a lead vehicle's centre from the ego's heading line
LEAD_HEADING_RAD = np.radians(45.0)  # [rad] heading difference of a lead vehicle


def split_of(file_name: str) -> str:
    """``"eval"`` or ``"dev"`` for a recorded file (module docstring rule; only the base name counts)."""
    name = file_name.replace("\\", "/").rsplit("/", 1)[-1]
    return "eval" if int(hashlib.sha256(name.encode()).hexdigest()[:8], 16) % 2 else "dev"


def _lane_change(graph: LaneGraph, lanes: Sequence[str | None]) -> bool:
    prev: str | None = None
    for lid in lanes:
        if lid is None:
            continue
        if prev is not None and lid != prev:
            lp = graph.lanes[prev]
            if lid in (lp.left_neighbor, lp.right_neighbor):
                return True
        prev = lid
    return False


def _merge(graph: LaneGraph, lanes: Sequence[str | None]) -> bool:
    for lid in {x for x in lanes if x is not None}:
        lane = graph.lanes[lid]
        if lane.is_connector or lane.left_neighbor is not None or lane.right_neighbor is not None:
            continue
        for s in lane.successors:
            nxt = graph.lanes[s]
            if nxt.left_neighbor is not None or nxt.right_neighbor is not None:
                return True
    return False


def _has_lead(agents: AgentTracks, k: int, x: float, y: float, heading: float) -> bool:
    ok = agents.valid[:, k] & (agents.agent_type == int(AgentType.VEHICLE))
    if not ok.any():
        return False
    dx, dy = agents.x[ok, k] - x, agents.y[ok, k] - y
    lon = dx * np.cos(heading) + dy * np.sin(heading)
    lat = -dx * np.sin(heading) + dy * np.cos(heading)
    dh = np.abs(wrap_angle(agents.heading[ok, k] - heading))
    return bool(np.any((lon > 0) & (lon < LEAD_RANGE_M) & (np.abs(lat) < LEAD_LATERAL_M) & (dh < LEAD_HEADING_RAD)))


def classify_recorded(
    graph: LaneGraph,
    lanes: Sequence[str | None],
    heading: FloatArray,
    speed: FloatArray,
    agents: AgentTracks,
    k_now: int,
    xy_now: tuple[float, float],
) -> ScenarioType:
    """Scenario type of a recorded ego (module docstring).

    Args:
        graph: the map.
        lanes: (M,) lane assigned to each recorded centre pose from iteration 0 on (None: no lane).
        heading: (M,) [rad] recorded headings from iteration 0 on.
        speed: (M,) [m/s] recorded speeds from iteration 0 on.
        agents: the other objects; ``k_now`` is iteration 0's column in them.
        xy_now: [m] ego centre at iteration 0.
    """
    if any(lid is not None and graph.lanes[lid].is_connector for lid in lanes):
        turn = float(np.unwrap(np.asarray(heading, np.float64))[-1] - heading[0])
        if turn > TURN_RAD:
            return ScenarioType.STARTING_LEFT_TURN
        if turn < -TURN_RAD:
            return ScenarioType.STARTING_RIGHT_TURN
        return ScenarioType.TRAVERSING_INTERSECTION
    if _merge(graph, lanes):
        return ScenarioType.MERGING
    if _lane_change(graph, lanes):
        return ScenarioType.CHANGING_LANE
    v = np.abs(np.asarray(speed, np.float64))
    moves_later = bool(np.any(v > MOVING_MPS))
    if v[0] < STOPPED_MPS and moves_later:
        return ScenarioType.STARTING_FROM_STANDSTILL
    if moves_later and v[0] >= STOPPED_MPS and bool(np.any(v < STOPPED_MPS)):
        return ScenarioType.STOP_AND_GO
    if not moves_later:
        return ScenarioType.STATIONARY_IN_TRAFFIC
    if _has_lead(agents, k_now, xy_now[0], xy_now[1], float(heading[0])):
        return ScenarioType.FOLLOWING_LANE_WITH_LEAD
    return ScenarioType.FOLLOWING_LANE
