"""Route centrelines: the lane sequence a rule-based planner follows and its arc-length parametrised path.

Shared by the IDM/MOBIL planner, PDM-Closed and gcpgp-opt (``nuplan_benchmark.md`` §4, §6.1 step 3-4):

* :func:`starting_lane` — the on-route lane containing the rear axle with the least heading error, else the
  nearest on-route lane (nuPlan's fallback "nearest to the footprint"), else the nearest lane of the map;
* :func:`route_lane_sequence` — Dijkstra over lanes restricted to on-route lanes of a window of route
  roadblocks (30 for PDM), edge cost = length of the lane entered (+ a penalty for lane changes when they
  are allowed); when the window end is unreachable, the cheapest of the deepest expanded lanes is the end;
* :class:`RoutePath` — concatenated baselines with vectorised projection (KD-tree over vertices, exact
  refinement on the two adjacent segments), interpolation and lateral offsets (the PDM ±1 m paths).
"""

from __future__ import annotations

import heapq
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from gcpgp_opt.maps.builders import offset_polyline
from gcpgp_opt.maps.lane_graph import LaneGraph, polyline_arclength, resample_polyline
from gcpgp_opt.maps.route import Route
from gcpgp_opt.types import FloatArray, wrap_angle


class CenterlineError(LookupError):
    """No lane can be found to start a path from (the ego is off the map)."""


# ------------------------------------------------------------------------------------------------ lanes
def starting_lane(
    graph: LaneGraph,
    candidates: Collection[str],
    xy: Sequence[float],
    heading: float,
    max_heading_error: float = np.pi / 2,
) -> str:
    """The lane a path starts from.

    Order: candidate lanes whose polygon contains ``xy`` (least heading error, if below
    ``max_heading_error``), else the candidate with the nearest heading-aligned centreline, else any lane of
    the map (:meth:`LaneGraph.nearest_lane`).

    Raises:
        CenterlineError: no lane of the map within 50 m.
    """
    cand = set(candidates)
    best: tuple[float, str] | None = None
    for lid in graph.lanes_containing(xy):
        if lid not in cand:
            continue
        _, _, h = graph.lanes[lid].project(xy)
        err = abs(float(wrap_angle(h[0] - heading)))
        if err < max_heading_error and (best is None or err < best[0]):
            best = (err, lid)
    if best is not None:
        return best[1]
    near = graph.nearest_lanes(xy, heading, k=64, max_heading_error=np.pi / 4)
    for lid, d, _ in near:
        if lid in cand and d <= 10.0:
            return lid
    try:
        return graph.nearest_lane(xy, heading, max_distance=50.0)
    except LookupError as exc:
        raise CenterlineError(f"no lane to start a path from at {tuple(np.round(xy, 2))}") from exc


def lane_dijkstra(
    graph: LaneGraph,
    start: str,
    targets: Collection[str],
    allowed: Collection[str] | None = None,
    lane_changes: bool = False,
    lane_change_penalty: float = 20.0,
) -> tuple[list[str], bool]:
    """Cheapest lane path from ``start`` to any of ``targets``.

    Edge cost: successor = length of the lane entered [m]; lane change (only if ``lane_changes``) =
    ``lane_change_penalty`` + half the target lane's length. ``allowed`` restricts the lanes entered.

    Returns:
        (path, reached): the path (starting with ``start``) and whether it ends in a target. When no target
        is reachable the path ends at the cheapest of the deepest expanded lanes (PDM's fallback).
    """
    tgt = set(targets)
    allow = None if allowed is None else set(allowed)
    dist: dict[str, float] = {start: 0.0}
    depth: dict[str, int] = {start: 0}
    prev: dict[str, str | None] = {start: None}
    heap: list[tuple[float, int, str]] = [(0.0, 0, start)]
    counter = 1
    best_deep: tuple[int, float, str] = (0, 0.0, start)
    end: str | None = None
    while heap:
        d, _, cur = heapq.heappop(heap)
        if d > dist[cur]:
            continue
        if (depth[cur], -d) > (best_deep[0], -best_deep[1]):
            best_deep = (depth[cur], d, cur)
        if cur in tgt:
            end = cur
            break
        lane = graph.lanes[cur]
        edges = [(s, graph.lanes[s].length) for s in lane.successors]
        if lane_changes:
            for nb in (lane.left_neighbor, lane.right_neighbor):
                if nb is not None:
                    edges.append((nb, lane_change_penalty + 0.5 * graph.lanes[nb].length))
        for nxt, c in edges:
            if allow is not None and nxt not in allow:
                continue
            nd = d + c
            if nd < dist.get(nxt, np.inf):
                dist[nxt] = nd
                prev[nxt] = cur
                depth[nxt] = depth[cur] + 1
                heapq.heappush(heap, (nd, counter, nxt))
                counter += 1
    reached = end is not None
    last = end if end is not None else best_deep[2]
    path = [last]
    while prev[path[-1]] is not None:
        path.append(prev[path[-1]])  # type: ignore[arg-type]
    return path[::-1], reached


def route_lane_sequence(
    graph: LaneGraph,
    route: Route,
    xy: Sequence[float],
    heading: float,
    *,
    window_roadblocks: int = 30,
    lane_changes: bool = False,
    lane_change_penalty: float = 20.0,
) -> list[str]:
    """Lane ids the ego should follow from its pose along the route (see module docstring).

    The window starts at the route roadblock of the starting lane (or the first route roadblock when the ego
    starts off the route, in which case the starting lane is allowed as well).
    """
    start = starting_lane(graph, route.on_route_lane_ids, xy, heading)
    rbs = list(route.roadblock_ids)
    rb = graph.lanes[start].roadblock_id
    i0 = rbs.index(rb) if rb in rbs else 0
    window = rbs[i0 : i0 + max(window_roadblocks, 1)]
    win_set = set(window)
    allowed = {lid for lid in route.on_route_lane_ids if graph.lanes[lid].roadblock_id in win_set}
    allowed.add(start)
    targets = {lid for lid in graph.roadblocks[window[-1]] if lid in allowed}
    path, reached = lane_dijkstra(graph, start, targets, allowed, lane_changes, lane_change_penalty)
    if not reached and start not in route.on_route_lane_ids:
        # off-route start: search the whole map towards the route's window end
        path, _ = lane_dijkstra(graph, start, targets, None, lane_changes, lane_change_penalty)
    return path


def split_at_lane_changes(graph: LaneGraph, lane_ids: Sequence[str]) -> list[list[str]]:
    """Cut a lane sequence into successor-connected segments (a cut = a lane change to a neighbour)."""
    if not lane_ids:
        return []
    segs: list[list[str]] = [[lane_ids[0]]]
    for prev, cur in zip(lane_ids[:-1], lane_ids[1:], strict=True):
        if cur in graph.lanes[prev].successors:
            segs[-1].append(cur)
        else:
            segs.append([cur])
    return segs


# ------------------------------------------------------------------------------------------------ paths
@dataclass(frozen=True)
class RoutePath:
    """A path parametrised by arc length (vertices <= ``step`` apart).

    Attributes:
        points: (P, 2) [m] vertices, P >= 2.
        lane_ids: the lanes it was built from (empty for offset copies that do not care).
        base_s: (P,) [m] arc length of the corresponding vertex on the path this one was offset from (equal
            to :attr:`s` for a centreline) — converts centreline progress to this path's progress.
        offset_m: [m] lateral offset from the base path (left +).
    """

    points: FloatArray
    lane_ids: tuple[str, ...] = ()
    base_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    offset_m: float = 0.0

    def __post_init__(self) -> None:
        if self.points.ndim != 2 or self.points.shape[1] != 2 or self.points.shape[0] < 2:
            raise ValueError(f"RoutePath.points must be (P>=2, 2), got {self.points.shape}")
        if not np.all(np.isfinite(self.points)):
            raise ValueError("RoutePath.points must be finite")
        if self.base_s.shape[0] == 0:
            object.__setattr__(self, "base_s", self.s)
        elif self.base_s.shape != (self.points.shape[0],):
            raise ValueError("RoutePath.base_s must be (P,)")

    @classmethod
    def from_lanes(cls, graph: LaneGraph, lane_ids: Sequence[str], step: float = 0.5) -> RoutePath:
        """Concatenated baselines of a lane sequence, resampled every ``step`` [m]."""
        if not lane_ids:
            raise ValueError("RoutePath.from_lanes needs at least one lane")
        pts = graph.concatenate_centerlines(list(lane_ids))
        pts = _dedupe(pts)
        if len(pts) < 2:
            raise ValueError(f"lane sequence {list(lane_ids)[:3]} has a degenerate centreline")
        return cls(points=resample_polyline(pts, step), lane_ids=tuple(lane_ids))

    @cached_property
    def s(self) -> FloatArray:
        """(P,) [m] cumulative arc length."""
        return polyline_arclength(self.points)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @cached_property
    def _tangents(self) -> FloatArray:
        d = np.diff(self.points, axis=0)
        n = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        return d / n[:, None]  # (P-1, 2)

    @cached_property
    def headings(self) -> FloatArray:
        """(P,) [rad] smooth vertex headings (mean of the adjacent segment headings)."""
        t = self._tangents
        seg_h = np.arctan2(t[:, 1], t[:, 0])
        if len(seg_h) == 1:
            return np.repeat(seg_h, 2)
        mid = np.arctan2(np.sin(seg_h[:-1]) + np.sin(seg_h[1:]), np.cos(seg_h[:-1]) + np.cos(seg_h[1:]))
        return np.concatenate([seg_h[:1], mid, seg_h[-1:]])

    @cached_property
    def _kd(self) -> cKDTree:
        return cKDTree(self.points)

    def project(self, xy: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Arc length s [m] and signed lateral offset [m] (left +) of (..., 2) points.

        The nearest vertex is found by KD-tree and the foot point refined on its two adjacent segments;
        points beyond the ends extrapolate along the end segments (s < 0 or s > length).
        """
        q = np.asarray(xy, np.float64)
        shape = q.shape[:-1]
        q = q.reshape(-1, 2)
        if q.shape[0] == 0:
            return np.zeros(shape), np.zeros(shape)
        _, i = self._kd.query(q)
        nseg = len(self.points) - 1
        best_s = np.zeros(len(q))
        best_lat = np.zeros(len(q))
        best_d = np.full(len(q), np.inf)
        for j in (np.clip(i - 1, 0, nseg - 1), np.clip(i, 0, nseg - 1)):
            a = self.points[j]
            t = self._tangents[j]
            ap = q - a
            u = np.einsum("ij,ij->i", ap, t)
            seg_len = self.s[j + 1] - self.s[j]
            lo = np.where(j == 0, -np.inf, 0.0)
            hi = np.where(j == nseg - 1, np.inf, seg_len)
            uc = np.clip(u, lo, hi)
            foot = a + uc[:, None] * t
            dd = np.hypot(q[:, 0] - foot[:, 0], q[:, 1] - foot[:, 1])
            lat = t[:, 0] * ap[:, 1] - t[:, 1] * ap[:, 0]
            better = dd < best_d
            best_d = np.where(better, dd, best_d)
            best_s = np.where(better, self.s[j] + uc, best_s)
            best_lat = np.where(better, lat, best_lat)
        return best_s.reshape(shape), best_lat.reshape(shape)

    def interpolate(self, s: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Points (..., 2) [m] and headings (...,) [rad] at arc lengths ``s`` (clamped to the path)."""
        sq = np.clip(np.asarray(s, np.float64), 0.0, self.length)
        x = np.interp(sq, self.s, self.points[:, 0])
        y = np.interp(sq, self.s, self.points[:, 1])
        h = wrap_angle(np.interp(sq, self.s, np.unwrap(self.headings)))
        return np.stack([x, y], axis=-1), h

    def to_base_s(self, s: npt.ArrayLike) -> FloatArray:
        """Convert this path's arc length to the base path's arc length."""
        return np.interp(np.asarray(s, np.float64), self.s, self.base_s)

    def from_base_s(self, base_s: npt.ArrayLike) -> FloatArray:
        """Convert base-path arc length to this path's arc length (extrapolated linearly at the ends)."""
        b = np.asarray(base_s, np.float64)
        out = np.interp(b, self.base_s, self.s)
        return (
            out
            + np.where(b < self.base_s[0], b - self.base_s[0], 0.0)
            + np.where(b > self.base_s[-1], b - self.base_s[-1], 0.0)
        )

    def offset(self, offset_m: float) -> RoutePath:
        """The path shifted sideways by ``offset_m`` [m] (left +), vertex by vertex; ``base_s`` = this s."""
        if offset_m == 0.0:
            return RoutePath(points=self.points, lane_ids=self.lane_ids, base_s=self.s, offset_m=0.0)
        pts = offset_polyline(self.points, offset_m)
        return RoutePath(points=pts, lane_ids=self.lane_ids, base_s=self.s, offset_m=offset_m + self.offset_m)

    def lane_end_s(self, graph: LaneGraph) -> FloatArray:
        """(L,) [m] arc length (approximately) where each of :attr:`lane_ids` ends."""
        lengths = np.array([graph.lanes[lid].length for lid in self.lane_ids])
        cum = np.cumsum(lengths)
        return cum * (self.length / max(float(cum[-1]), 1e-9)) if len(cum) else cum


def _dedupe(points: FloatArray, tol: float = 1e-6) -> FloatArray:
    d = np.hypot(*np.diff(points, axis=0).T)
    keep = np.concatenate([[True], d > tol])
    return points[keep]


def route_centerline(
    graph: LaneGraph,
    route: Route,
    xy: Sequence[float],
    heading: float,
    *,
    window_roadblocks: int = 30,
    step: float = 0.5,
) -> RoutePath:
    """PDM's centreline: Dijkstra (successors only) over on-route lanes of a 30-roadblock window."""
    lanes = route_lane_sequence(graph, route, xy, heading, window_roadblocks=window_roadblocks)
    return RoutePath.from_lanes(graph, lanes, step=step)


def frenet_boxes(
    path: RoutePath,
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    heading: npt.ArrayLike,
    length: npt.ArrayLike,
    width: npt.ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Boxes in the path frame (all inputs broadcast to a common shape S).

    Returns:
        s: (S) [m] arc length of the box centre; lat: (S) [m] lateral offset (left +);
        half_lon, half_lat: (S) [m] half extents of the box along / across the path at its projection;
        dheading: (S) [rad] box heading minus path heading.
    """
    x, y, h, ln, w = np.broadcast_arrays(*(np.asarray(v, np.float64) for v in (x, y, heading, length, width)))
    s, lat = path.project(np.stack([x, y], axis=-1))
    _, ph = path.interpolate(s)
    dh = wrap_angle(h - ph)
    c, sn = np.abs(np.cos(dh)), np.abs(np.sin(dh))
    half_lon = 0.5 * ln * c + 0.5 * w * sn
    half_lat = 0.5 * ln * sn + 0.5 * w * c
    return s, lat, half_lon, half_lat, dh
