"""Routes: Dijkstra lane search, roadblock routes, the on-route lane set, PDM-style route repair.

Definitions used throughout the project:

* A :class:`Route` is an ordered sequence of roadblocks from the ego's start roadblock to the goal roadblock,
  together with the lane path Dijkstra found through them (lane changes appear as consecutive neighbours in
  the same roadblock).
* The **on-route lane set** (GC-PGP, Hallgarten et al. 2023) is every lane on *some* path between the SDV's
  position and the goal: here, every lane of a route roadblock from which the goal roadblock can still be
  reached while staying inside route roadblocks (so a connector that leaves the route is excluded, parallel
  lanes and lane-change targets are included).
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.types import wrap_angle


class RouteError(ValueError):
    """Raised when no route exists (empty route, unreachable goal, no lane near a pose)."""


@dataclass(frozen=True)
class Route:
    """A mission route.

    Attributes:
        roadblock_ids: ordered roadblock ids from start to goal (no repeats).
        lane_ids: the Dijkstra lane path (ordered; lane changes are consecutive same-roadblock lanes).
        on_route_lane_ids: every lane on some path between start and goal (see module docstring).
    """

    roadblock_ids: tuple[str, ...]
    lane_ids: tuple[str, ...]
    on_route_lane_ids: frozenset[str]

    def __post_init__(self) -> None:
        if not self.roadblock_ids or not self.lane_ids:
            raise RouteError("a route needs at least one roadblock and one lane")
        if not set(self.lane_ids) <= self.on_route_lane_ids:
            raise RouteError("route lane path must be part of the on-route lane set")

    def is_on_route(self, lane_id: str) -> bool:
        return lane_id in self.on_route_lane_ids


def start_lanes(
    graph: LaneGraph,
    xy: Sequence[float],
    heading: float,
    max_distance: float = 3.0,
    max_heading_error: float = np.pi / 4,
) -> list[str]:
    """Lanes a pose can start from: containing lanes with heading error < max, else nearby aligned lanes."""
    out = []
    for lid in graph.lanes_containing(xy):
        _, _, h = graph.lanes[lid].project(xy)
        if abs(float(wrap_angle(h[0] - heading))) < max_heading_error:
            out.append(lid)
    if out:
        return out
    near = graph.nearest_lanes(xy, heading, max_heading_error=max_heading_error)
    return [lid for lid, d, _ in near if d <= max_distance][:3]


def _roadblock_path(graph: LaneGraph, lane_path: Sequence[str]) -> tuple[str, ...]:
    rbs: list[str] = []
    for lid in lane_path:
        rb = graph.lanes[lid].roadblock_id
        if not rbs or rbs[-1] != rb:
            rbs.append(rb)
    return tuple(rbs)


def on_route_lanes(graph: LaneGraph, roadblock_ids: Sequence[str]) -> frozenset[str]:
    """Lanes of route roadblocks from which the last route roadblock is reachable inside the route."""
    rb_set = set(roadblock_ids)
    cand = {lid for rb in roadblock_ids for lid in graph.roadblocks.get(rb, ())}
    goal = set(graph.roadblocks.get(roadblock_ids[-1], ()))
    good = set(goal)
    queue = deque(goal)
    while queue:
        cur = queue.popleft()
        lane = graph.lanes[cur]
        preds = list(lane.predecessors)
        # lane changes: a lane whose neighbour is good is good too (same roadblock)
        for lid in cand:
            lo = graph.lanes[lid]
            if cur in (lo.left_neighbor, lo.right_neighbor):
                preds.append(lid)
        for p in preds:
            if p in cand and p not in good and graph.lanes[p].roadblock_id in rb_set:
                good.add(p)
                queue.append(p)
    return frozenset(good)


def dijkstra_lanes(
    graph: LaneGraph,
    sources: Iterable[str],
    targets: Iterable[str],
    lane_change_penalty: float = 20.0,
    allowed: set[str] | None = None,
) -> list[str] | None:
    """Cheapest lane path from any source to any target.

    Edge costs: successor edge = length of the lane being entered; lane change = ``lane_change_penalty`` [m]
    plus half the target lane's length (so a lane change is not free). ``allowed`` restricts the search.
    Returns None when no target is reachable.
    """
    tgt = set(targets)
    dist: dict[str, float] = {}
    prev: dict[str, str | None] = {}
    heap: list[tuple[float, int, str]] = []
    counter = 0
    for s in sources:
        if allowed is not None and s not in allowed:
            continue
        dist[s] = 0.0
        prev[s] = None
        heap.append((0.0, counter, s))
        counter += 1
    heapq.heapify(heap)
    while heap:
        d, _, cur = heapq.heappop(heap)
        if d > dist.get(cur, np.inf):
            continue
        if cur in tgt:
            path = [cur]
            while prev[path[-1]] is not None:
                path.append(prev[path[-1]])  # type: ignore[arg-type]
            return path[::-1]
        lane = graph.lanes[cur]
        edges = [(s, graph.lanes[s].length) for s in lane.successors]
        for nb in (lane.left_neighbor, lane.right_neighbor):
            if nb is not None:
                edges.append((nb, lane_change_penalty + 0.5 * graph.lanes[nb].length))
        for nxt, c in edges:
            if allowed is not None and nxt not in allowed:
                continue
            nd = d + c
            if nd < dist.get(nxt, np.inf):
                dist[nxt] = nd
                prev[nxt] = cur
                heapq.heappush(heap, (nd, counter, nxt))
                counter += 1
    return None


def find_route(
    graph: LaneGraph,
    start_xy: Sequence[float],
    start_heading: float,
    goal_xy: Sequence[float],
    goal_heading: float | None = None,
    lane_change_penalty: float = 20.0,
) -> Route:
    """Route from an ego pose to a mission goal by Dijkstra over lanes.

    Raises:
        RouteError: no lane near the start or the goal, or the goal is unreachable.
    """
    src = start_lanes(graph, start_xy, start_heading)
    if not src:
        raise RouteError(f"no lane near the start pose {tuple(np.round(start_xy, 2))}")
    goal_cands = graph.lanes_containing(goal_xy)
    if goal_heading is not None:
        aligned = [
            lid
            for lid in goal_cands
            if abs(float(wrap_angle(graph.lanes[lid].project(goal_xy)[2][0] - goal_heading))) < np.pi / 2
        ]
        goal_cands = aligned or goal_cands
    if not goal_cands:
        near = graph.nearest_lanes(goal_xy, goal_heading, max_heading_error=np.pi / 2)
        goal_cands = [lid for lid, d, _ in near if d <= 5.0][:3]
    if not goal_cands:
        raise RouteError(f"no lane near the mission goal {tuple(np.round(goal_xy, 2))}")
    # the goal roadblock: any lane of the goal lanes' roadblocks is a target
    targets = {lid for g in goal_cands for lid in graph.roadblocks[graph.lanes[g].roadblock_id]}
    path = dijkstra_lanes(graph, src, targets, lane_change_penalty)
    if path is None:
        raise RouteError(
            f"mission goal {tuple(np.round(goal_xy, 2))} is unreachable from {tuple(np.round(start_xy, 2))}"
        )
    return route_from_lane_path(graph, path)


def route_from_lane_path(graph: LaneGraph, lane_path: Sequence[str]) -> Route:
    """Route whose roadblocks are those of a (connected) lane path."""
    if not lane_path:
        raise RouteError("empty lane path")
    rbs = _roadblock_path(graph, lane_path)
    return Route(roadblock_ids=rbs, lane_ids=tuple(lane_path), on_route_lane_ids=on_route_lanes(graph, rbs))


def _bfs_roadblocks(graph: LaneGraph, start: str, goals: set[str], max_depth: int, forward: bool) -> list[str] | None:
    """Roadblock BFS (forward over successors or backward over predecessors); path excludes ``start``."""
    queue: deque[tuple[str, list[str]]] = deque([(start, [])])
    seen = {start}
    while queue:
        cur, path = queue.popleft()
        if len(path) >= max_depth:
            continue
        nxts = graph.roadblock_successors(cur) if forward else graph.roadblock_predecessors(cur)
        for n in nxts:
            if n in seen:
                continue
            if n in goals:
                return [*path, n]
            seen.add(n)
            queue.append((n, [*path, n]))
    return None


def _from_start(graph: LaneGraph, rbs: list[str], start_rbs: set[str]) -> list[str]:
    """The route from the ego's start roadblocks ``start_rbs``: cut before the first one on the route; for a start
    off the route, the roadblocks that lead back onto it prepended (unchanged if none is found)."""
    on_route = start_rbs & set(rbs)
    if on_route:
        first = min(rbs.index(r) for r in on_route)
        return rbs[first:]
    for srb in start_rbs:
        back = _bfs_roadblocks(graph, rbs[0], {srb}, 15, forward=False)
        if back is not None:
            return [*back[::-1], *rbs]
        fwd = _bfs_roadblocks(graph, srb, set(rbs[:3]), 30, forward=True)
        if fwd is not None:
            cut = rbs.index(fwd[-1])
            return [srb, *fwd[:-1], *rbs[cut:]]
    return rbs


def _bridge_gaps(graph: LaneGraph, rbs: list[str]) -> list[str]:
    """``rbs`` with the roadblocks between consecutive unlinked ones (forward BFS, depth <= 30) filled in."""
    filled = [rbs[0]]
    for nxt in rbs[1:]:
        if nxt in graph.roadblock_successors(filled[-1]):
            filled.append(nxt)
            continue
        bridge = _bfs_roadblocks(graph, filled[-1], {nxt}, 30, forward=True)
        if bridge is None:
            raise RouteError(f"route gap between roadblocks {filled[-1]!r} and {nxt!r} cannot be bridged")
        filled.extend(bridge)
    return filled


def repair_route(
    graph: LaneGraph,
    roadblock_ids: Sequence[str],
    start_xy: Sequence[float] | None = None,
    start_heading: float | None = None,
    lane_change_penalty: float = 20.0,
) -> Route:
    """Turn a possibly broken roadblock sequence (log routes, CommonRoad driven lanelets) into a Route.

    PDM-Closed's route correction: drop unknown/repeated ids; if the ego starts outside the route, prepend
    roadblocks found by backward BFS (depth <= 15) from the first route roadblock, or forward BFS (depth <= 30)
    to one of the first three; fill gaps between consecutive unlinked roadblocks by forward BFS (depth <= 30);
    then find the Dijkstra lane path through the repaired roadblocks.

    Raises:
        RouteError: empty route, or a gap that cannot be bridged.
    """
    rbs: list[str] = []
    for rb in roadblock_ids:
        if rb in graph.roadblocks and (not rbs or rbs[-1] != rb) and rb not in rbs:
            rbs.append(rb)
    if not rbs:
        raise RouteError("route has no roadblock present in the map")
    if start_xy is not None and start_heading is not None:
        src = start_lanes(graph, start_xy, start_heading)
        rbs = _from_start(graph, rbs, {graph.lanes[lid].roadblock_id for lid in src})
    filled = _bridge_gaps(graph, rbs)
    allowed = {lid for rb in filled for lid in graph.roadblocks[rb]}
    if start_xy is not None and start_heading is not None:
        sources = [lid for lid in start_lanes(graph, start_xy, start_heading) if lid in allowed]
    else:
        sources = []
    if not sources:
        sources = list(graph.roadblocks[filled[0]])
    path = dijkstra_lanes(graph, sources, set(graph.roadblocks[filled[-1]]), lane_change_penalty, allowed)
    if path is None:
        raise RouteError(f"no lane path through route roadblocks {filled[0]!r} .. {filled[-1]!r}")
    return Route(roadblock_ids=tuple(filled), lane_ids=tuple(path), on_route_lane_ids=on_route_lanes(graph, filled))
