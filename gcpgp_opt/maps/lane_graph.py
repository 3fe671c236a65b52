"""Lane-graph map: lanes and lane connectors, roadblocks, stop lines, crosswalks, drivable area.

The map mirrors nuPlan's semantic layers (``nuplan_benchmark.md`` §7.2) in a form both the procedural
generator and the CommonRoad reader can produce:

* a :class:`Lane` is a lane *or* a lane connector (``is_connector``) with a centreline (driving direction =
  point order), left/right boundaries, successor/predecessor lane ids, same-direction left/right neighbours,
  a speed limit [m/s], its roadblock id (nuPlan lane group / lane-group connector);
* a :class:`LaneGraph` holds the lanes plus stop lines, crosswalks, intersections and the drivable area, and
  builds spatial indices lazily (shapely ``STRtree`` over lane polygons, ``scipy.spatial.cKDTree`` over
  densified centreline vertices) so per-step queries are O(log n).

Boolean outputs follow the project convention (True = valid / inside).
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.strtree import STRtree

from gcpgp_opt.types import FloatArray, wrap_angle


def polyline_arclength(points: FloatArray) -> FloatArray:
    """(P,) [m] cumulative arc length of a (P, 2) polyline, starting at 0."""
    d = np.diff(points, axis=0)
    return np.concatenate([[0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1]))])


def polyline_headings(points: FloatArray) -> FloatArray:
    """(P,) [rad] heading of each vertex towards the next (the last repeats the previous)."""
    d = np.diff(points, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.concatenate([h, h[-1:]]) if len(h) else np.zeros(len(points))


def resample_polyline(points: FloatArray, step: float) -> FloatArray:
    """Resample a (P, 2) polyline at (about) uniform spacing ``step`` [m], keeping both end points."""
    s = polyline_arclength(points)
    if s[-1] <= 0:
        return points[:1].copy()
    n = max(int(np.ceil(s[-1] / step)), 1) + 1
    sq = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(sq, s, points[:, 0]), np.interp(sq, s, points[:, 1])], axis=-1)


def project_on_polyline(points: FloatArray, query: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Project (M, 2) query points onto a (P, 2) polyline (exact, vectorised over segments).

    Returns:
        s: (M,) [m] arc length of the foot point (clamped to [0, length]).
        lateral: (M,) [m] signed offset, positive to the left of the driving direction.
        heading: (M,) [rad] polyline heading at the foot point.
    """
    q = np.atleast_2d(np.asarray(query, np.float64))
    a = points[:-1]
    ab = points[1:] - a
    seg_len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    ap = q[:, None, :] - a[None, :, :]  # (M, S, 2)
    u = np.clip(np.einsum("msk,sk->ms", ap, ab) / seg_len2[None], 0.0, 1.0)
    foot = a[None] + u[..., None] * ab[None]
    d2 = np.sum((q[:, None, :] - foot) ** 2, axis=-1)
    j = np.argmin(d2, axis=1)
    cum = polyline_arclength(points)
    seg_len = np.sqrt(seg_len2)
    m = np.arange(len(q))
    s = cum[j] + u[m, j] * seg_len[j]
    abj = ab[j]
    cross = abj[:, 0] * ap[m, j, 1] - abj[:, 1] * ap[m, j, 0]
    # |lat| is always the distance; a point on the extension past an end (cross == 0) counts as left, not 0 m
    lat = np.where(cross >= 0.0, 1.0, -1.0) * np.sqrt(d2[m, j])
    heading = np.arctan2(abj[:, 1], abj[:, 0])
    return s, lat, heading


def interpolate_polyline(points: FloatArray, s_query: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Points (M, 2) [m] and headings (M,) [rad] at arc lengths ``s_query`` (clamped to the ends)."""
    cum = polyline_arclength(points)
    sq = np.clip(np.asarray(s_query, np.float64), 0.0, cum[-1])
    xy = np.stack([np.interp(sq, cum, points[:, 0]), np.interp(sq, cum, points[:, 1])], axis=-1)
    h = polyline_headings(points)
    idx = np.clip(np.searchsorted(cum, sq, side="right") - 1, 0, len(points) - 2) if len(points) > 1 else 0
    return xy, h[idx]


class StopLineKind(enum.IntEnum):
    """nuPlan stop polygon types."""

    PED_CROSSING = 0
    STOP_SIGN = 1
    TRAFFIC_LIGHT = 2
    TURN_STOP = 3
    YIELD = 4


@dataclass(frozen=True)
class Lane:
    """A lane or lane connector.

    Attributes:
        id: unique id.
        centerline: (P, 2) [m] baseline, driving direction = point order, P >= 2.
        left_boundary: (Pl, 2) [m] left edge, same direction.
        right_boundary: (Pr, 2) [m] right edge, same direction.
        successors / predecessors: connected lane ids (end -> start topology).
        left_neighbor / right_neighbor: adjacent same-direction lane id (lane change target) or None.
        speed_limit_mps: [m/s] or None when unknown.
        roadblock_id: lane group (or lane-group connector) id.
        is_connector: True for lane connectors inside intersections.
        has_traffic_light: True if a signal controls this connector (status in the scenario's TrafficLights).
    """

    id: str
    centerline: FloatArray
    left_boundary: FloatArray
    right_boundary: FloatArray
    successors: tuple[str, ...] = ()
    predecessors: tuple[str, ...] = ()
    left_neighbor: str | None = None
    right_neighbor: str | None = None
    speed_limit_mps: float | None = None
    roadblock_id: str = ""
    is_connector: bool = False
    has_traffic_light: bool = False

    def __post_init__(self) -> None:
        for name in ("centerline", "left_boundary", "right_boundary"):
            arr = getattr(self, name)
            if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 2:
                raise ValueError(f"lane {self.id}: {name} must be (P>=2, 2), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"lane {self.id}: {name} has non-finite points")
        if self.speed_limit_mps is not None and not (np.isfinite(self.speed_limit_mps) and self.speed_limit_mps > 0):
            raise ValueError(f"lane {self.id}: speed limit must be positive, got {self.speed_limit_mps}")

    @cached_property
    def arclength(self) -> FloatArray:
        """(P,) [m] cumulative arc length of the centreline."""
        return polyline_arclength(self.centerline)

    @property
    def length(self) -> float:
        """[m] centreline length."""
        return float(self.arclength[-1])

    @cached_property
    def headings(self) -> FloatArray:
        """(P,) [rad] centreline vertex headings."""
        return polyline_headings(self.centerline)

    @cached_property
    def polygon(self) -> Polygon:
        """Lane surface polygon (left boundary + reversed right boundary)."""
        ring = np.concatenate([self.left_boundary, self.right_boundary[::-1]])
        poly = Polygon(ring)
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
            if poly.geom_type != "Polygon":
                polys = [g for g in getattr(poly, "geoms", []) if g.geom_type == "Polygon"]
                poly = max(polys, key=lambda g: g.area) if polys else Polygon(ring).buffer(0)
        return poly

    @property
    def width(self) -> float:
        """[m] mean width (area / length)."""
        return float(self.polygon.area / max(self.length, 1e-6))

    def project(self, xy: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Arc length, signed lateral offset (left +) and heading of the projection of (M, 2) points."""
        return project_on_polyline(self.centerline, np.atleast_2d(np.asarray(xy, np.float64)))

    def interpolate(self, s: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Centreline points (M, 2) and headings (M,) at arc lengths s [m]."""
        return interpolate_polyline(self.centerline, s)


@dataclass(frozen=True)
class StopLine:
    """A stop polygon; ``lane_ids`` are the lanes/connectors it governs (vehicles stop before it)."""

    id: str
    polygon: Polygon
    kind: StopLineKind
    lane_ids: tuple[str, ...] = ()


@dataclass(frozen=True)
class Crosswalk:
    id: str
    polygon: Polygon


@dataclass(frozen=True)
class LaneGraph:
    """A lane-graph map with spatial indices.

    Attributes:
        lanes: lane id -> :class:`Lane` (insertion order is kept and defines integer lane indices).
        stop_lines, crosswalks: map elements.
        intersections: intersection polygons.
        extra_drivable: additional drivable polygons (car parks, shoulders).
        map_id: name of the map (cache keys, renders).
    """

    lanes: Mapping[str, Lane]
    stop_lines: tuple[StopLine, ...] = ()
    crosswalks: tuple[Crosswalk, ...] = ()
    intersections: tuple[Polygon, ...] = ()
    extra_drivable: tuple[Polygon, ...] = ()
    map_id: str = ""
    _index_step_m: float = field(default=1.0, repr=False)

    def __post_init__(self) -> None:
        if not self.lanes:
            raise ValueError("LaneGraph needs at least one lane")
        for lid, lane in self.lanes.items():
            if lid != lane.id:
                raise ValueError(f"lane key {lid!r} != lane.id {lane.id!r}")
            for ref in (*lane.successors, *lane.predecessors):
                if ref not in self.lanes:
                    raise ValueError(f"lane {lid}: unknown linked lane {ref!r}")
            for nb in (lane.left_neighbor, lane.right_neighbor):
                if nb is not None and nb not in self.lanes:
                    raise ValueError(f"lane {lid}: unknown neighbour {nb!r}")

    # ---------------------------------------------------------------- basic lookups
    @cached_property
    def lane_ids(self) -> tuple[str, ...]:
        return tuple(self.lanes.keys())

    @cached_property
    def lane_index(self) -> dict[str, int]:
        return {lid: i for i, lid in enumerate(self.lane_ids)}

    @cached_property
    def roadblocks(self) -> dict[str, tuple[str, ...]]:
        """roadblock id -> its lane ids."""
        out: dict[str, list[str]] = {}
        for lane in self.lanes.values():
            out.setdefault(lane.roadblock_id, []).append(lane.id)
        return {k: tuple(v) for k, v in out.items()}

    @cached_property
    def roadblock_polygons(self) -> dict[str, BaseGeometry]:
        return {rb: shapely.union_all([self.lanes[l].polygon for l in lids]) for rb, lids in self.roadblocks.items()}

    def roadblock_successors(self, roadblock_id: str) -> tuple[str, ...]:
        out: dict[str, None] = {}
        for lid in self.roadblocks[roadblock_id]:
            for s in self.lanes[lid].successors:
                out[self.lanes[s].roadblock_id] = None
        return tuple(out)

    def roadblock_predecessors(self, roadblock_id: str) -> tuple[str, ...]:
        out: dict[str, None] = {}
        for lid in self.roadblocks[roadblock_id]:
            for p in self.lanes[lid].predecessors:
                out[self.lanes[p].roadblock_id] = None
        return tuple(out)

    @cached_property
    def drivable_area(self) -> BaseGeometry:
        """Union of lane polygons, intersections and extra drivable polygons (prepared for queries)."""
        geom = shapely.union_all(
            [lane.polygon for lane in self.lanes.values()] + list(self.intersections) + list(self.extra_drivable)
        )
        shapely.prepare(geom)
        return geom

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) [m] of the drivable area."""
        b = self.drivable_area.bounds
        return (float(b[0]), float(b[1]), float(b[2]), float(b[3]))

    # ---------------------------------------------------------------- spatial indices
    @cached_property
    def _polygons(self) -> list[Polygon]:
        return [self.lanes[lid].polygon for lid in self.lane_ids]

    @cached_property
    def _tree(self) -> STRtree:
        return STRtree(self._polygons)

    @cached_property
    def _kd(self) -> tuple[cKDTree, npt.NDArray[np.int64], FloatArray, FloatArray]:
        """KD-tree over centreline vertices densified to <= 1 m: (tree, lane index, s, heading) per vertex."""
        pts, lane_idx, svals, heads = [], [], [], []
        for i, lid in enumerate(self.lane_ids):
            lane = self.lanes[lid]
            n = max(int(np.ceil(lane.length / self._index_step_m)), 1) + 1
            s = np.linspace(0.0, lane.length, n)
            xy, h = lane.interpolate(s)
            pts.append(xy)
            lane_idx.append(np.full(n, i))
            svals.append(s)
            heads.append(h)
        all_pts = np.concatenate(pts)
        return cKDTree(all_pts), np.concatenate(lane_idx), np.concatenate(svals), np.concatenate(heads)

    @cached_property
    def _intersection_geom(self) -> BaseGeometry | None:
        if not self.intersections:
            return None
        g = shapely.union_all(list(self.intersections))
        shapely.prepare(g)
        return g

    # ---------------------------------------------------------------- queries
    def lanes_containing(self, xy: npt.ArrayLike) -> list[str]:
        """Ids of lanes whose polygon contains the point (x, y) [m]."""
        p = shapely.points(np.asarray(xy, np.float64))
        idx = self._tree.query(p, predicate="intersects")
        return [self.lane_ids[i] for i in np.sort(idx)]

    def lanes_containing_many(self, xy: npt.ArrayLike) -> list[list[str]]:
        """For each of (M, 2) points, the ids of lanes containing it (one STRtree query for all)."""
        pts = shapely.points(np.atleast_2d(np.asarray(xy, np.float64)))
        res = self._tree.query(pts, predicate="intersects")
        out: list[list[str]] = [[] for _ in range(len(pts))]
        order = np.lexsort((res[1], res[0]))
        for q, g in zip(res[0][order], res[1][order], strict=True):
            out[int(q)].append(self.lane_ids[int(g)])
        return out

    def lanes_near(self, xy: npt.ArrayLike, radius: float) -> list[str]:
        """Ids of lanes whose polygon is within ``radius`` [m] of the point."""
        p = shapely.points(np.asarray(xy, np.float64))
        idx = self._tree.query(p, predicate="dwithin", distance=float(radius))
        return [self.lane_ids[i] for i in np.sort(idx)]

    def nearest_lanes(
        self, xy: npt.ArrayLike, heading: float | None = None, k: int = 32, max_heading_error: float = np.pi / 4
    ) -> list[tuple[str, float, float]]:
        """Lanes nearest to a point by centreline distance, optionally heading-filtered.

        Returns a list of (lane id, distance [m], arc length s [m]) sorted by distance, one entry per lane.
        """
        tree, lane_idx, svals, heads = self._kd
        k = min(k, len(lane_idx))
        dist, ii = tree.query(np.asarray(xy, np.float64), k=k)
        dist, ii = np.atleast_1d(dist), np.atleast_1d(ii)
        seen: dict[str, tuple[str, float, float]] = {}
        for d, i in zip(dist, ii, strict=True):
            if heading is not None and abs(float(wrap_angle(heads[i] - heading))) > max_heading_error:
                continue
            lid = self.lane_ids[int(lane_idx[i])]
            if lid not in seen:
                seen[lid] = (lid, float(d), float(svals[i]))
        return sorted(seen.values(), key=lambda e: e[1])

    def nearest_lane(self, xy: npt.ArrayLike, heading: float | None = None, max_distance: float = np.inf) -> str:
        """The best lane for a pose: containing lanes first (min heading error), else nearest centreline.

        Raises:
            LookupError: no lane within ``max_distance`` [m] (with matching heading when given).
        """
        containing = self.lanes_containing(xy)
        if containing:
            if heading is None:
                return containing[0]
            errs = []
            for lid in containing:
                _, _, h = self.lanes[lid].project(xy)
                errs.append(abs(float(wrap_angle(h[0] - heading))))
            best = int(np.argmin(errs))
            if errs[best] <= np.pi / 2:
                return containing[best]
        cands = self.nearest_lanes(xy, heading)
        if not cands or cands[0][1] > max_distance:
            raise LookupError(f"no lane within {max_distance} m of {tuple(np.round(np.asarray(xy, float), 2))}")
        return cands[0][0]

    def in_drivable_area(self, xy: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(M,) bool: points inside the drivable area (boundary counts as inside)."""
        p = np.atleast_2d(np.asarray(xy, np.float64))
        return np.asarray(shapely.intersects_xy(self.drivable_area, p[:, 0], p[:, 1]), bool)

    def distance_to_drivable_area(self, xy: npt.ArrayLike) -> FloatArray:
        """(M,) [m] distance of points to the drivable area (0 inside)."""
        p = shapely.points(np.atleast_2d(np.asarray(xy, np.float64)))
        return np.asarray(shapely.distance(self.drivable_area, p), np.float64)

    def in_intersection(self, xy: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(M,) bool: points inside an intersection polygon."""
        p = np.atleast_2d(np.asarray(xy, np.float64))
        g = self._intersection_geom
        if g is None:
            return np.zeros(len(p), bool)
        return np.asarray(shapely.intersects_xy(g, p[:, 0], p[:, 1]), bool)

    def speed_limit(self, lane_id: str) -> float | None:
        """[m/s] speed limit of a lane; for connectors without one, the max over adjacent lanes (nuPlan)."""
        lane = self.lanes[lane_id]
        if lane.speed_limit_mps is not None:
            return lane.speed_limit_mps
        vals = [self.lanes[x].speed_limit_mps for x in (*lane.successors, *lane.predecessors)]
        vals_f = [v for v in vals if v is not None]
        return max(vals_f) if vals_f else None

    def successors_of(self, lane_ids: Iterable[str]) -> set[str]:
        out: set[str] = set()
        for lid in lane_ids:
            out.update(self.lanes[lid].successors)
        return out

    def predecessors_of(self, lane_ids: Iterable[str]) -> set[str]:
        out: set[str] = set()
        for lid in lane_ids:
            out.update(self.lanes[lid].predecessors)
        return out

    def concatenate_centerlines(self, lane_ids: Sequence[str]) -> FloatArray:
        """(P, 2) [m] centreline of a lane sequence (duplicate joint points removed)."""
        parts: list[FloatArray] = []
        for i, lid in enumerate(lane_ids):
            c = self.lanes[lid].centerline
            if i and np.hypot(*(c[0] - parts[-1][-1])) < 1e-6:
                c = c[1:]
            parts.append(c)
        return np.concatenate(parts)

    def stop_lines_for(self, lane_id: str) -> list[StopLine]:
        return [sl for sl in self.stop_lines if lane_id in sl.lane_ids]

    def linestring(self, lane_id: str) -> LineString:
        return LineString(self.lanes[lane_id].centerline)
