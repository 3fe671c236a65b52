"""CommonRoad 2020a reader: recorded traffic (e.g. NGSIM scenes) as :class:`LaneGraph` maps and :class:`Scenario` s.

A recorded vehicle becomes the ego (its recorded track is the expert, the lanelets it drove through are its
route, its last recorded pose is the mission goal) and every other obstacle is replayed as an agent.

Map conversion (``nuplan_benchmark.md`` §7.2 semantics):

* every drivable lanelet -> :class:`Lane` with id ``str(lanelet_id)``; centreline = mean of the left and right
  boundary vertices, resampled every ``CENTERLINE_STEP_M``; successors/predecessors from both declarations
  (made symmetric); ``adjacent_left/right`` lanelets *with the same direction* -> left/right neighbours.
  Crosswalk lanelets become :class:`Crosswalk` polygons; sidewalk and bicycle lanelets are dropped.
* roadblocks: connected components of same-direction adjacency, id ``rb<smallest lanelet id>``.
* speed limits: ``MAX_SPEED`` traffic signs referenced by a lanelet (values in m/s; the smallest wins); lanelets
  without a sign keep ``None`` (:meth:`LaneGraph.speed_limit` falls back to linked lanes). A scene without any
  limit gets ``DEFAULT_SPEED_LIMIT_MPS`` (35 mph, a common US urban arterial limit) on every lane; the
  ``speed_limit_source`` metadata says which applies.
* connectors and intersections: the lanelets in the successor sets (``successorsLeft/Straight/Right``) of a
  CommonRoad intersection's incomings are connectors; each intersection polygon is the union of its connectors.
  Scenes without ``intersection`` elements (all NGSIM scenes) get *inferred* intersections: two unrelated
  lanelets (not linked, not in the same roadblock) whose surfaces overlap by more than ``CROSSING_MIN_AREA_M2``
  at a heading difference above ``CROSSING_MIN_ANGLE_RAD`` cross; the junction polygons are the convex hulls of
  the merged (buffered) crossing overlaps, clipped to the lane surfaces; crossing lanelets lying mostly
  (``CONNECTOR_MIN_INSIDE``) inside a junction are connectors.
  ``intersections_source`` in the metadata is ``"commonroad"``, ``"inferred"`` or ``"none"``.
* drivable area: the lanes, the junction polygons, each junction's interior (the convex hull of the junction
  polygon and the connectors touching it: turning vehicles cut across it) and a ``SHOULDER_WIDTH_M`` (1 m)
  shoulder ring around all of them (:func:`gcpgp_opt.maps.builders.shoulder_polygons`, as on the synthetic
  maps): recorded vehicles use the paved surface beside the mapped lanelets (freeway shoulders, curb
  corners), which nuPlan's drivable-area layers include.
* stop lines: a lanelet's ``stopLine`` -> a 0.5 m wide :class:`StopLine` governing that lanelet
  (``TRAFFIC_LIGHT`` kind if it refers to a light, else ``STOP_SIGN``).
* traffic lights: a light referenced by a lanelet controls the lanelet's successors (the connectors it leads
  into), or the lanelet itself when it has none; status per time step from the light's cycle. Lights without a
  cycle are ignored (no status can be known).

Route of a recorded ego: per recorded centre pose from iteration 0 on, the heading-aligned lane containing it
(continuity first); their roadblocks in driving order; roadblocks the graph cannot connect (a path clipping a
dead-end or unrelated lanelet) dropped by :func:`consistent_roadblocks` (count in ``route_roadblocks_dropped``);
then :func:`~gcpgp_opt.maps.route.repair_route` from the rear-axle pose at iteration 0. No route -> the candidate
is skipped with reason ``no_route`` (no lane containing any pose: ``off_map``).

Scenario time axis (``Scenario`` docstring): 0.1 s samples; iteration 0 is ``num_history`` = 20 samples (2 s)
after the candidate's first recorded sample. With ``F`` recorded samples after iteration 0 the split is::

    num_iterations = min(150, max(F - 80, ceil(F / 2)))
    num_future     = min(80, F - num_iterations)

i.e. nuPlan's layout (8 s expert future beyond the last iteration, at most 15 s simulated) whenever the recording
is long enough, otherwise the recorded expert future is split evenly between closed-loop iterations and the
open-loop future (so ``num_future`` < 80 for recordings shorter than 18 s; never past the recorded expert).
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry import LineString, Polygon
from shapely.strtree import STRtree

from gcpgp_opt.maps.builders import shoulder_polygons
from gcpgp_opt.maps.lane_graph import (
    Crosswalk,
    Lane,
    LaneGraph,
    StopLine,
    StopLineKind,
    polyline_arclength,
    resample_polyline,
)
from gcpgp_opt.maps.route import Route, RouteError, repair_route
from gcpgp_opt.scenarios.commonroad_compat import incoming_successors
from gcpgp_opt.scenarios.real_traffic import SPLITS, classify_recorded, split_of
from gcpgp_opt.scenarios.scenario import NUM_FUTURE, NUM_HISTORY, NUM_ITERATIONS, Scenario
from gcpgp_opt.scenarios.track_filter import TrackSmoothing, smooth_track
from gcpgp_opt.types import (
    DT_S,
    AgentTracks,
    AgentType,
    BoolArray,
    EgoStates,
    FloatArray,
    MissionGoal,
    TrafficLights,
    TrafficLightStatus,
    VehicleParameters,
    wrap_angle,
)

MPH_TO_MPS = 0.44704  # [m/s] per mph
DEFAULT_SPEED_LIMIT_MPS = 35 * MPH_TO_MPS  # [m/s] 35 mph, the floor of the limit inferred for scenes without signs
DEFAULT_SMOOTHING = TrackSmoothing()  # recorded tracks are smoothed at load (module docstring); None: raw
MIN_SCENE_DT_S = 0.01  # [s] finest recording step that is resampled to 0.1 s
MAX_SCENE_DT_S = 0.5  # [s] coarsest recording step that is resampled to 0.1 s (linear interpolation)
CENTERLINE_STEP_M = 1.0  # [m] centreline resampling step
STOP_LINE_WIDTH_M = 0.5  # [m] thickness of the stop polygon built from a stop line segment
CROSSING_MIN_AREA_M2 = 1.0  # [m^2] overlap of two unrelated lanelets that makes both connectors
CROSSING_MIN_ANGLE_RAD = math.radians(30.0)  # [rad] heading difference of a crossing (not a merge/fork)
JUNCTION_BUFFER_M = 2.0  # [m] growth of crossing overlaps before they are merged into junction polygons
CONNECTOR_MIN_INSIDE = 0.5  # share of a crossing lanelet's centreline inside a junction that makes it a connector
ROUTE_HEADING_TOL_RAD = math.pi / 2  # [rad] max heading error of a lane the ego is assigned to

_VEHICLE_TYPES = {"car", "truck", "bus", "priorityVehicle", "taxi", "motorcycle", "train", "parkedVehicle"}
_VRU_TYPES = {"bicycle": AgentType.BICYCLE, "pedestrian": AgentType.PEDESTRIAN}
_IGNORED_OBSTACLE_TYPES = {"roadBoundary"}  # map elements, not objects
_NON_DRIVABLE_LANELET_TYPES = {"sidewalk", "bicycleLane", "crosswalk"}
_LIGHT_CODES = {
    "red": TrafficLightStatus.RED,
    "redYellow": TrafficLightStatus.RED,
    "yellow": TrafficLightStatus.YELLOW,
    "green": TrafficLightStatus.GREEN,
    "inactive": TrafficLightStatus.UNKNOWN,
}


class CommonRoadError(ValueError):
    """A CommonRoad file is missing, malformed, or holds no usable content (message names the file)."""


# ---------------------------------------------------------------------------------------------------- reports
@dataclass(frozen=True)
class CommonRoadFileReport:
    """What happened to one file.

    Attributes:
        file: file name.
        num_obstacles: dynamic + static obstacles read.
        num_candidates: recorded vehicles long enough to be an ego.
        num_routed: candidates for which a route was found (= scenarios built before ``max_per_file``).
        num_selected: scenarios returned from this file (after ``max_per_file``).
        skipped: (reason, count) pairs for candidates that gave no scenario.
        read_time_s: [s] wall time spent on the file.
    """

    file: str
    num_obstacles: int
    num_candidates: int
    num_routed: int
    num_selected: int
    skipped: tuple[tuple[str, int], ...] = ()
    read_time_s: float = 0.0
    split: str = "dev"


@dataclass(frozen=True)
class CommonRoadReport:
    """Summary of :func:`load_commonroad_scenarios` (one entry per file read, in reading order; ``failed``:
    (path, one-line reason) of the files that could not be read and were skipped)."""

    files: tuple[CommonRoadFileReport, ...]
    failed: tuple[tuple[str, str], ...] = ()

    @property
    def num_candidates(self) -> int:
        return sum(f.num_candidates for f in self.files)

    @property
    def num_routed(self) -> int:
        return sum(f.num_routed for f in self.files)

    @property
    def num_selected(self) -> int:
        return sum(f.num_selected for f in self.files)

    @property
    def route_share(self) -> float:
        """Share of candidates with a route found (nan without candidates)."""
        return self.num_routed / self.num_candidates if self.num_candidates else float("nan")

    @property
    def skipped(self) -> dict[str, int]:
        """Skip reason -> count over all files."""
        out: dict[str, int] = {}
        for f in self.files:
            for reason, n in f.skipped:
                out[reason] = out.get(reason, 0) + n
        return out


# ---------------------------------------------------------------------------------------------------- parsing
def _open(path: Path) -> tuple[Any, Any]:
    """Parse a CommonRoad file (the library's stdout chatter is swallowed)."""
    if not path.is_file():
        raise CommonRoadError(f"{path}: no such CommonRoad file")
    from commonroad.common.file_reader import CommonRoadFileReader

    cr_logger = logging.getLogger("commonroad")
    level = cr_logger.level
    try:
        # commonroad-io prints and logs "deprecated format" notices for older files: silence both while reading
        cr_logger.setLevel(logging.ERROR)
        with contextlib.redirect_stdout(io.StringIO()):
            scene, problems = CommonRoadFileReader(str(path)).open()
    except Exception as exc:  # lxml syntax errors, missing tags, wrong root element ...
        msg = " ".join(str(exc).split())[:200]
        raise CommonRoadError(f"{path}: not a readable CommonRoad file ({type(exc).__name__}: {msg})") from exc
    finally:
        cr_logger.setLevel(level)
    if scene is None or not getattr(scene, "lanelet_network", None) or not scene.lanelet_network.lanelets:
        raise CommonRoadError(f"{path}: CommonRoad file has no lanelets")
    return scene, problems


def _dedupe(points: np.ndarray) -> np.ndarray:
    """Drop consecutive duplicate vertices of a (P, 2) polyline."""
    p = np.asarray(points, np.float64)[:, :2]
    keep = np.concatenate([[True], np.hypot(*np.diff(p, axis=0).T) > 1e-6])
    return p[keep]


def _enum_value(x: Any) -> str:
    return str(getattr(x, "value", x))


class _UnionFind:
    def __init__(self, items: Iterable[str]) -> None:
        self.parent = {i: i for i in items}

    def find(self, a: str) -> str:
        while self.parent[a] != a:
            self.parent[a] = self.parent[self.parent[a]]
            a = self.parent[a]
        return a

    def union(self, a: str, b: str) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[max(ra, rb, key=int)] = min(ra, rb, key=int)


def inferred_speed_limit(scene: Any) -> float:
    """[m/s] speed limit of a scene without speed-limit signs (module docstring): the 85th percentile of the
    recorded speeds of its dynamic obstacles, rounded up to the next 5 mph, at least ``DEFAULT_SPEED_LIMIT_MPS``."""
    speeds = [
        abs(float(v))
        for o in scene.dynamic_obstacles
        for st in (o.initial_state, *getattr(getattr(o.prediction, "trajectory", None), "state_list", ()))
        if (v := getattr(st, "velocity", None)) is not None and np.isfinite(float(v))
    ]
    if not speeds:
        return DEFAULT_SPEED_LIMIT_MPS
    p85_mph = float(np.percentile(speeds, 85)) / MPH_TO_MPS
    return max(DEFAULT_SPEED_LIMIT_MPS, math.ceil(p85_mph / 5.0 - 1e-9) * 5.0 * MPH_TO_MPS)


def _speed_limits(network: Any) -> dict[int, float]:
    """lanelet id -> smallest MAX_SPEED sign value [m/s] among its referenced signs."""
    sign_limit: dict[int, float] = {}
    for sign in network.traffic_signs:
        for el in sign.traffic_sign_elements:
            if getattr(el.traffic_sign_element_id, "name", "") != "MAX_SPEED" or not el.additional_values:
                continue
            try:
                v = float(el.additional_values[0])
            except (TypeError, ValueError):
                continue
            if np.isfinite(v) and v > 0:
                sign_limit[sign.traffic_sign_id] = min(v, sign_limit.get(sign.traffic_sign_id, np.inf))
    out: dict[int, float] = {}
    for ll in network.lanelets:
        vals = [sign_limit[s] for s in ll.traffic_signs if s in sign_limit]
        if vals:
            out[ll.lanelet_id] = min(vals)
    return out


def _infer_intersections(lanes: dict[str, Lane], roadblock_of: dict[str, str]) -> tuple[set[str], list[Polygon]]:
    """Connectors and junction polygons inferred from crossing lanelets (module docstring).

    Junction polygons: the crossing overlaps, buffered by ``JUNCTION_BUFFER_M``, merged, replaced by their convex
    hulls and clipped to the lane surfaces. Connectors: crossing lanes with at least ``CONNECTOR_MIN_INSIDE``
    of their centreline inside a junction polygon (long lanes that merely pass a junction stay lanes).
    """
    ids = list(lanes)
    polys = [lanes[i].polygon for i in ids]
    tree = STRtree(polys)
    a_idx, b_idx = tree.query(polys, predicate="intersects")
    crossing: set[str] = set()
    overlaps: list[Any] = []
    for a, b in zip(a_idx, b_idx, strict=True):
        if a >= b:
            continue
        la, lb = lanes[ids[a]], lanes[ids[b]]
        if roadblock_of[la.id] == roadblock_of[lb.id] or lb.id in la.successors or lb.id in la.predecessors:
            continue
        inter = polys[a].intersection(polys[b])
        if inter.area <= CROSSING_MIN_AREA_M2:
            continue
        c = np.asarray(inter.centroid.coords[0])
        ha = float(la.project(c)[2][0])
        hb = float(lb.project(c)[2][0])
        if abs(float(wrap_angle(ha - hb))) > CROSSING_MIN_ANGLE_RAD:
            crossing.update((la.id, lb.id))
            overlaps.append(inter)
    if not overlaps:
        return set(), []
    surface = shapely.union_all(polys)
    blobs = _polygon_parts(shapely.union_all([g.buffer(JUNCTION_BUFFER_M) for g in overlaps]))
    hulls = shapely.union_all([b.convex_hull for b in blobs]).intersection(surface)
    junctions = _polygon_parts(hulls)
    jgeom = shapely.union_all(junctions)
    connectors = set()
    for lid in crossing:
        line = LineString(lanes[lid].centerline)
        if line.intersection(jgeom).length >= CONNECTOR_MIN_INSIDE * line.length:
            connectors.add(lid)
    return connectors, junctions


def _junction_interiors(lanes: dict[str, Lane], intersections: Sequence[Polygon]) -> tuple[Polygon, ...]:
    """Per junction, the convex hull of its polygon and the connectors touching it: the paved interior that
    turning vehicles cut across, which the connector lanelets alone leave out (module docstring)."""
    connectors = [ln.polygon for ln in lanes.values() if ln.is_connector]
    out: list[Polygon] = []
    for poly in intersections:
        parts = [poly] + [c for c in connectors if c.intersects(poly)]
        hull = shapely.union_all(parts).convex_hull
        if isinstance(hull, Polygon) and hull.area > 1e-6:
            out.append(hull)
    return tuple(out)


def _polygon_parts(geom: Any) -> list[Polygon]:
    if geom.is_empty:
        return []
    if geom.geom_type == "Polygon":
        return [geom]
    return [g for g in getattr(geom, "geoms", []) if g.geom_type == "Polygon" and g.area > 0]


@dataclass(frozen=True)
class _MapBuild:
    graph: LaneGraph
    light_lanes: dict[int, tuple[str, ...]]  # traffic light id -> lanes it controls
    metadata: dict[str, object]


@dataclass(frozen=True)
class _LaneAttributes:
    """What the :class:`Lane` of each drivable lanelet carries besides its geometry (all keyed by lane id).

    Attributes:
        successors, predecessors: linked lanes (both declarations, made symmetric; ascending ids).
        left, right: same-direction neighbour (None: none).
        roadblock_of: roadblock id (``rb<smallest lanelet id>`` of the same-direction adjacency component).
        speed_limit: [m/s] (None: no sign on this lanelet while the scene has signs).
        lit: lanes controlled by a traffic light.
    """

    successors: dict[str, list[str]]
    predecessors: dict[str, list[str]]
    left: dict[str, str | None]
    right: dict[str, str | None]
    roadblock_of: dict[str, str]
    speed_limit: dict[str, float | None]
    lit: frozenset[str]

    def __post_init__(self) -> None:
        keys = set(self.successors)
        for name in ("predecessors", "left", "right", "roadblock_of", "speed_limit"):
            if set(getattr(self, name)) != keys:
                raise ValueError(f"_LaneAttributes.{name} must have an entry per lane")


def _split_lanelets(network: Any, path: Path) -> tuple[dict[str, Any], list[Crosswalk]]:
    """Drivable lanelets (lane id -> lanelet, file order) and the crosswalk polygons; sidewalk and bicycle
    lanelets are dropped."""
    drivable: dict[str, Any] = {}
    crosswalks: list[Crosswalk] = []
    for ll in network.lanelets:
        types = {_enum_value(t) for t in ll.lanelet_type}
        poly_ring = np.concatenate([_dedupe(ll.left_vertices), _dedupe(ll.right_vertices)[::-1]])
        if "crosswalk" in types:
            crosswalks.append(Crosswalk(str(ll.lanelet_id), Polygon(poly_ring).buffer(0)))
            continue
        if types & _NON_DRIVABLE_LANELET_TYPES:
            continue
        drivable[str(ll.lanelet_id)] = ll
    if not drivable:
        raise CommonRoadError(f"{path}: CommonRoad file has no drivable lanelets")
    return drivable, crosswalks


def _topology(drivable: dict[str, Any]) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """Successors and predecessors from both declarations, restricted to drivable lanelets (no self links)."""
    edges: set[tuple[str, str]] = set()
    for lid, ll in drivable.items():
        edges.update((lid, str(s)) for s in ll.successor if str(s) in drivable)
        edges.update((str(p), lid) for p in ll.predecessor if str(p) in drivable)
    succ: dict[str, list[str]] = {lid: [] for lid in drivable}
    pred: dict[str, list[str]] = {lid: [] for lid in drivable}
    for a, b in sorted(edges, key=lambda e: (int(e[0]), int(e[1]))):
        if a != b:
            succ[a].append(b)
            pred[b].append(a)
    return succ, pred


def _neighbours(drivable: dict[str, Any]) -> tuple[dict[str, str | None], dict[str, str | None], dict[str, str]]:
    """Same-direction left / right neighbours (kept only when the neighbour is drivable) and the roadblock of
    every lane."""
    left: dict[str, str | None] = {}
    right: dict[str, str | None] = {}
    uf = _UnionFind(drivable)
    for lid, ll in drivable.items():
        lft = str(ll.adj_left) if ll.adj_left is not None and ll.adj_left_same_direction else None
        rgt = str(ll.adj_right) if ll.adj_right is not None and ll.adj_right_same_direction else None
        left[lid] = lft if lft in drivable and lft != lid else None
        right[lid] = rgt if rgt in drivable and rgt != lid else None
        for nb in (left[lid], right[lid]):
            if nb is not None:
                uf.union(lid, nb)
    return left, right, {lid: f"rb{uf.find(lid)}" for lid in drivable}


def _cr_intersections(network: Any, drivable: dict[str, Any]) -> list[set[str]]:
    """Per CommonRoad intersection with drivable members, the lanelets in its incomings' successor sets."""
    out: list[set[str]] = []
    for inter in network.intersections:
        members: set[str] = set()
        for inc in inter.incomings:
            for group in incoming_successors(inc):
                members.update(str(x) for x in group if str(x) in drivable)
        if members:
            out.append(members)
    return out


def _light_lanes(network: Any, drivable: dict[str, Any], succ: dict[str, list[str]]) -> dict[int, tuple[str, ...]]:
    """Traffic light id -> the lanes it controls (the successors of the lanelets referring to it, or the
    lanelet itself without successors); lights without a cycle are left out."""
    light_lanes_l: dict[int, list[str]] = {}
    for lid, ll in drivable.items():
        for tl_id in ll.traffic_lights:
            targets = succ[lid] or [lid]
            lst = light_lanes_l.setdefault(int(tl_id), [])
            lst.extend(t for t in targets if t not in lst)
    lights_by_id = {tl.traffic_light_id: tl for tl in network.traffic_lights}
    return {
        k: tuple(v)
        for k, v in light_lanes_l.items()
        if k in lights_by_id and getattr(lights_by_id[k], "traffic_light_cycle", None) is not None
    }


def _make_lanes(drivable: dict[str, Any], attrs: _LaneAttributes, connectors: set[str], path: Path) -> dict[str, Lane]:
    """A :class:`Lane` per drivable lanelet (``connectors``: the lane ids that are connectors)."""
    out: dict[str, Lane] = {}
    for lid, ll in drivable.items():
        lb, rb = _dedupe(ll.left_vertices), _dedupe(ll.right_vertices)
        centre = _dedupe(np.asarray(ll.center_vertices, np.float64))
        if len(centre) < 2 or polyline_arclength(centre)[-1] < 1e-3:
            raise CommonRoadError(f"{path}: lanelet {lid} has a degenerate centreline")
        centre = resample_polyline(centre, CENTERLINE_STEP_M)
        if len(lb) < 2 or len(rb) < 2:
            raise CommonRoadError(f"{path}: lanelet {lid} has a degenerate boundary")
        out[lid] = Lane(
            id=lid,
            centerline=centre,
            left_boundary=lb,
            right_boundary=rb,
            successors=tuple(attrs.successors[lid]),
            predecessors=tuple(attrs.predecessors[lid]),
            left_neighbor=attrs.left[lid],
            right_neighbor=attrs.right[lid],
            speed_limit_mps=attrs.speed_limit[lid],
            roadblock_id=attrs.roadblock_of[lid],
            is_connector=lid in connectors,
            has_traffic_light=lid in attrs.lit,
        )
    return out


def _lanes_and_junctions(
    drivable: dict[str, Any], attrs: _LaneAttributes, cr_intersections: list[set[str]], path: Path
) -> tuple[dict[str, Lane], list[Polygon], str]:
    """Lanes, intersection polygons and their source (``"commonroad"``, ``"inferred"`` or ``"none"``):
    CommonRoad intersections where the file has them, else inferred from crossing lanelets."""
    typed_intersection = {
        lid for lid, ll in drivable.items() if "intersection" in {_enum_value(t) for t in ll.lanelet_type}
    }
    intersections: list[Polygon] = []
    if cr_intersections:
        lanes = _make_lanes(drivable, attrs, set().union(*cr_intersections) | typed_intersection, path)
        for group in cr_intersections:
            union = shapely.union_all([lanes[lid].polygon for lid in sorted(group, key=int)])
            intersections.extend(_polygon_parts(union))
        return lanes, intersections, "commonroad"
    lanes = _make_lanes(drivable, attrs, typed_intersection, path)
    inferred, intersections = _infer_intersections(lanes, attrs.roadblock_of)
    if inferred - typed_intersection:
        lanes = _make_lanes(drivable, attrs, inferred | typed_intersection, path)
    return lanes, intersections, "inferred" if intersections else "none"


def _stop_lines(drivable: dict[str, Any]) -> list[StopLine]:
    """A ``STOP_LINE_WIDTH_M`` wide stop polygon per lanelet stop line (traffic-light kind when it refers to a
    light)."""
    stop_lines: list[StopLine] = []
    for lid, ll in drivable.items():
        sl = ll.stop_line
        if sl is None or sl.start is None or sl.end is None:
            continue
        seg = LineString([np.asarray(sl.start, float)[:2], np.asarray(sl.end, float)[:2]])
        if seg.length < 1e-3:
            continue
        kind = StopLineKind.TRAFFIC_LIGHT if (sl.traffic_light_ref or ll.traffic_lights) else StopLineKind.STOP_SIGN
        stop_lines.append(StopLine(f"stop{lid}", seg.buffer(STOP_LINE_WIDTH_M / 2.0, cap_style="flat"), kind, (lid,)))
    return stop_lines


def _build_map(scene: Any, path: Path) -> _MapBuild:
    network = scene.lanelet_network
    drivable, crosswalks = _split_lanelets(network, path)
    succ, pred = _topology(drivable)
    left, right, roadblock_of = _neighbours(drivable)
    limits = _speed_limits(network)
    has_limits = any(int(lid) in limits for lid in drivable)
    fallback_limit = DEFAULT_SPEED_LIMIT_MPS if has_limits else inferred_speed_limit(scene)
    cr_intersections = _cr_intersections(network, drivable)
    light_lanes = _light_lanes(network, drivable, succ)
    attrs = _LaneAttributes(
        successors=succ,
        predecessors=pred,
        left=left,
        right=right,
        roadblock_of=roadblock_of,
        speed_limit={lid: limits.get(int(lid)) if has_limits else fallback_limit for lid in drivable},
        lit=frozenset(lid for v in light_lanes.values() for lid in v),
    )
    lanes, intersections, source = _lanes_and_junctions(drivable, attrs, cr_intersections, path)
    interiors = _junction_interiors(lanes, intersections)
    graph = LaneGraph(
        lanes=lanes,
        stop_lines=tuple(_stop_lines(drivable)),
        crosswalks=tuple(crosswalks),
        intersections=tuple(intersections),
        extra_drivable=interiors
        + shoulder_polygons([ln.polygon for ln in lanes.values()] + list(intersections) + list(interiors)),
        map_id=str(getattr(scene, "scenario_id", path.stem)),
    )
    meta: dict[str, object] = {
        "speed_limit_source": "traffic_signs" if has_limits else f"inferred_p85_{fallback_limit:.2f}mps",
        "intersections_source": source,
        "num_traffic_lights": len(light_lanes),
    }
    return _MapBuild(graph=graph, light_lanes=light_lanes, metadata=meta)


# ---------------------------------------------------------------------------------------------------- obstacles
@dataclass(frozen=True)
class _SceneTracks:
    """All obstacles of a scene on the 0.1 s grid ``time_s = arange(T) * DT_S`` (scene start = 0 s)."""

    tracks: AgentTracks  # (N, T)
    is_dynamic: BoolArray  # (N,)
    acceleration: FloatArray  # (N, T) recorded [m/s^2], nan where not recorded
    speed: FloatArray  # (N, T) [m/s] signed recorded speed
    time_s: FloatArray  # (T,)


def _shape_box(shape: Any) -> tuple[float, float]:
    """(length, width) [m] of a CommonRoad shape (circles -> diameter; polygons -> bounding extent)."""
    name = type(shape).__name__
    if hasattr(shape, "length") and hasattr(shape, "width"):
        return float(shape.length), float(shape.width)
    if hasattr(shape, "radius"):
        return 2.0 * float(shape.radius), 2.0 * float(shape.radius)
    verts = getattr(shape, "vertices", None)
    if verts is not None:
        v = np.asarray(verts, float)
        ext = v.max(axis=0) - v.min(axis=0)
        return float(max(ext[0], 0.1)), float(max(ext[1], 0.1))
    shapes = getattr(shape, "shapes", None)
    if shapes:
        return _shape_box(shapes[0])
    raise ValueError(f"unsupported obstacle shape {name}")


def _agent_type(obstacle: Any) -> AgentType | None:
    t = _enum_value(obstacle.obstacle_type)
    if t in _IGNORED_OBSTACLE_TYPES:
        return None
    if t in _VRU_TYPES:
        return _VRU_TYPES[t]
    is_static = _enum_value(obstacle.obstacle_role) == "static"
    if t in _VEHICLE_TYPES:
        return AgentType.VEHICLE
    return AgentType.STATIC if is_static else AgentType.VEHICLE


def _scene_dt(scene: Any, path: Path) -> float:
    """The scene's time step [s], checked to be resampleable onto the 0.1 s grid (module docstring)."""
    try:
        dt = float(scene.dt)
    except (TypeError, ValueError):
        dt = float("nan")
    if not (np.isfinite(dt) and MIN_SCENE_DT_S <= dt <= MAX_SCENE_DT_S):
        raise CommonRoadError(
            f"{path}: time step {scene.dt!r} s cannot be resampled to {DT_S} s "
            f"(supported: {MIN_SCENE_DT_S} to {MAX_SCENE_DT_S} s)"
        )
    return dt


@dataclass(frozen=True)
class _TrackRow:
    """One obstacle on the 0.1 s grid of T samples (zero where it is not valid).

    Attributes:
        x, y: (T,) [m] box centre.
        heading: (T,) [rad].
        speed: (T,) [m/s] signed recorded speed.
        vx, vy: (T,) [m/s] velocity (speed along the heading).
        acceleration: (T,) [m/s^2] recorded (nan where not recorded).
        valid: (T,) True where the obstacle is recorded (static obstacles: everywhere).
        length, width: [m] box size.
        dynamic: False for a static obstacle.
    """

    x: FloatArray
    y: FloatArray
    heading: FloatArray
    speed: FloatArray
    vx: FloatArray
    vy: FloatArray
    acceleration: FloatArray
    valid: BoolArray
    length: float
    width: float
    dynamic: bool

    def __post_init__(self) -> None:
        t = self.valid.shape
        for name in ("x", "y", "heading", "speed", "vx", "vy", "acceleration"):
            if getattr(self, name).shape != t:
                raise ValueError(f"_TrackRow.{name} must have shape {t}")


def _sorted_states(o: Any, dt_scene: float, path: Path) -> tuple[FloatArray, list[Any]]:
    """(S,) [s] recording times and the S states of obstacle ``o`` (initial state and trajectory), in time order."""
    states = [o.initial_state]
    pred = getattr(o, "prediction", None)
    traj = getattr(pred, "trajectory", None)
    if traj is not None:
        states += list(traj.state_list)
    steps = np.array([int(s.time_step) for s in states], float)
    order = np.argsort(steps, kind="stable")
    if len(steps) > 1 and not np.all(np.diff(steps[order]) > 0):
        raise CommonRoadError(f"{path}: obstacle {o.obstacle_id} has repeated time steps")
    return steps[order] * dt_scene, [states[i] for i in order]


def _track_row(
    o: Any, t: FloatArray, states: list[Any], grid: np.ndarray, smoothing: TrackSmoothing | None
) -> _TrackRow:
    """Obstacle ``o`` (states at times ``t`` [s]) on ``grid`` [s]: a static one holds its first pose, a dynamic
    one is interpolated over its recorded span and smoothed; positions refer to the box centre."""
    num_t = len(grid)
    pos = np.array([np.asarray(s.position, float)[:2] for s in states])
    head = np.array([float(getattr(s, "orientation", 0.0) or 0.0) for s in states])
    vel = np.array([float(getattr(s, "velocity", 0.0) or 0.0) for s in states])
    vel_y = [getattr(s, "velocity_y", None) for s in states]
    acc = np.array([np.nan if getattr(s, "acceleration", None) is None else float(s.acceleration) for s in states])
    length, width = _shape_box(o.obstacle_shape)
    static = _enum_value(o.obstacle_role) == "static"  # a dynamic obstacle seen once is valid once
    x, y, heading, speed, a = (np.zeros(num_t) for _ in range(5))
    if static:
        m = np.ones(num_t, bool)
        x[:], y[:], heading[:] = pos[0, 0], pos[0, 1], head[0]
    else:
        m = (grid >= t[0] - 1e-6) & (grid <= t[-1] + 1e-6)
        tq = grid[m]
        x[m] = np.interp(tq, t, pos[:, 0])
        y[m] = np.interp(tq, t, pos[:, 1])
        if all(v is not None for v in vel_y) and not any(hasattr(s, "orientation") for s in states):
            vx, vy = vel, np.array(vel_y, float)
            head = np.arctan2(vy, vx)
            vel = np.hypot(vx, vy)
        heading[m] = wrap_angle(np.interp(tq, t, np.unwrap(head)))
        speed[m] = np.interp(tq, t, vel)
        a[m] = np.interp(tq, t, acc) if np.all(np.isfinite(acc)) else np.nan
    # rectangles may be referenced to a point shifted along the heading (e.g. the rear axle): use the centre
    shift = -float(getattr(o.obstacle_shape, "origin_x_shift", 0.0) or 0.0)
    if shift:
        x[m] += shift * np.cos(heading[m])
        y[m] += shift * np.sin(heading[m])
    if not static and smoothing is not None:
        sm = smooth_track(grid[m].astype(np.float64), x[m], y[m], heading[m], smoothing)
        if sm is not None:
            x[m], y[m], heading[m] = sm.x, sm.y, sm.heading
            speed[m], a[m] = sm.speed, sm.acceleration
    vx_row, vy_row = speed * np.cos(heading), speed * np.sin(heading)
    return _TrackRow(x, y, heading, speed, vx_row, vy_row, a, m, length, width, not static)


def _stack(rows: list[_TrackRow], name: str, num_t: int, dtype: npt.DTypeLike = np.float64) -> np.ndarray:
    """(N, T) field ``name`` of every row."""
    out: np.ndarray = np.zeros((len(rows), num_t), dtype)
    for i, r in enumerate(rows):
        out[i] = getattr(r, name)
    return out


def _scene_tracks(scene: Any, path: Path, smoothing: TrackSmoothing | None) -> _SceneTracks:
    dt_scene = _scene_dt(scene, path)
    obstacles = [o for o in (*scene.dynamic_obstacles, *scene.static_obstacles) if _agent_type(o) is not None]
    per: list[tuple[Any, AgentType, np.ndarray, list[Any]]] = []
    t_max = 0.0
    for o in obstacles:
        t, states = _sorted_states(o, dt_scene, path)
        per.append((o, _agent_type(o), t, states))  # type: ignore[arg-type]
        t_max = max(t_max, float(t[-1]))
    num_t = int(math.floor(t_max / DT_S + 1e-6)) + 1
    grid = np.arange(num_t) * DT_S
    rows = [_track_row(o, t, states, grid, smoothing) for o, _, t, states in per]
    ids = np.array([int(p[0].obstacle_id) for p in per], np.int64)
    if len(np.unique(ids)) != len(ids):
        raise CommonRoadError(f"{path}: duplicate obstacle ids")
    tracks = AgentTracks(
        track_id=ids,
        agent_type=np.array([int(p[1]) for p in per], np.int64),
        **{f: _stack(rows, f, num_t) for f in ("x", "y", "heading", "vx", "vy", "length", "width")},
        valid=_stack(rows, "valid", num_t, bool),
    )
    return _SceneTracks(
        tracks=tracks,
        is_dynamic=np.array([r.dynamic for r in rows], bool).reshape(len(rows)),
        acceleration=_stack(rows, "acceleration", num_t),
        speed=_stack(rows, "speed", num_t),
        time_s=grid.astype(np.float64),
    )


def _light_status(scene: Any, build: _MapBuild, num_t: int) -> tuple[tuple[str, ...], np.ndarray]:
    """Per-lane light status (L, T) on the 0.1 s grid (most restrictive light when several apply)."""
    if not build.light_lanes:
        return (), np.zeros((0, num_t), np.int8)
    lights = {tl.traffic_light_id: tl for tl in scene.lanelet_network.traffic_lights}
    steps = np.floor(np.arange(num_t) * DT_S / float(scene.dt) + 1e-6).astype(int)
    per_lane: dict[str, np.ndarray] = {}
    # restrictiveness by status code (GREEN=0, YELLOW=1, RED=2, UNKNOWN=3): green < unknown < yellow < red
    rank = np.array([0, 2, 3, 1])
    for tl_id, lane_ids in build.light_lanes.items():
        tl = lights[tl_id]
        states = [_enum_value(tl.get_state_at_time_step(int(k))) for k in steps]
        codes = np.array([int(_LIGHT_CODES.get(st, TrafficLightStatus.UNKNOWN)) for st in states], np.int8)
        if not getattr(tl, "active", True):
            codes[:] = int(TrafficLightStatus.UNKNOWN)
        for lid in lane_ids:
            old = per_lane.get(lid)
            per_lane[lid] = codes if old is None else np.where(rank[codes] > rank[old], codes, old).astype(np.int8)
    ids = tuple(per_lane)
    return ids, np.stack([per_lane[i] for i in ids]).astype(np.int8)


# ---------------------------------------------------------------------------------------------------- scenes
@dataclass(frozen=True)
class _Scene:
    path: Path
    build: _MapBuild
    tracks: _SceneTracks
    light_ids: tuple[str, ...]
    light_status: np.ndarray  # (L, T) int8
    smoothing_label: str = "none"
    metadata: dict[str, object] = field(default_factory=dict)


def _read_scene(path: str | os.PathLike[str], smoothing: TrackSmoothing | None = DEFAULT_SMOOTHING) -> _Scene:
    p = Path(path)
    scene, _ = _open(p)
    try:
        tracks = _scene_tracks(scene, p, smoothing)
        build = _build_map(scene, p)
        light_ids, status = _light_status(scene, build, tracks.tracks.num_steps)
    except CommonRoadError:
        raise
    except Exception as exc:  # inconsistent geometry or states
        raise CommonRoadError(f"{p}: malformed CommonRoad content ({type(exc).__name__}: {exc})") from exc
    label = "none" if smoothing is None else f"smoothing_spline_lam{smoothing.lam:g}"
    return _Scene(path=p, build=build, tracks=tracks, light_ids=light_ids, light_status=status, smoothing_label=label)


def load_commonroad_map(path: str | os.PathLike[str]) -> LaneGraph:
    """The lane graph of a CommonRoad file.

    Raises:
        CommonRoadError: missing or malformed file (the message names it).
    """
    p = Path(path)
    scene, _ = _open(p)
    try:
        return _build_map(scene, p).graph
    except CommonRoadError:
        raise
    except Exception as exc:
        raise CommonRoadError(f"{p}: malformed CommonRoad lanelet network ({type(exc).__name__}: {exc})") from exc


def _steps(seconds: float, name: str) -> int:
    if not (np.isfinite(seconds) and seconds >= 0):
        raise ValueError(f"{name} must be a non-negative number of seconds, got {seconds}")
    return int(round(seconds / DT_S))


def _candidates(scene: _Scene, min_history_s: float, min_future_s: float) -> list[int]:
    h, f = _steps(min_history_s, "min_history_s"), _steps(min_future_s, "min_future_s")
    tr = scene.tracks.tracks
    counts = tr.valid.sum(axis=1)
    ok = scene.tracks.is_dynamic & (tr.agent_type == int(AgentType.VEHICLE)) & (counts >= h + f + 1)
    return [int(i) for i in tr.track_id[ok]]


def ego_candidates(path: str | os.PathLike[str], min_history_s: float = 2.0, min_future_s: float = 4.0) -> list[int]:
    """Obstacle ids of recorded vehicles with at least ``min_history_s`` + ``min_future_s`` [s] of track."""
    return _candidates(_read_scene(path), min_history_s, min_future_s)


def split_time_axis(num_future_samples: int) -> tuple[int, int]:
    """(num_iterations, num_future) for ``F`` recorded samples after iteration 0 (module docstring rule)."""
    f = int(num_future_samples)
    it = min(NUM_ITERATIONS, max(f - NUM_FUTURE, math.ceil(f / 2)))
    return it, min(NUM_FUTURE, f - it)


def _driven_roadblocks(graph: LaneGraph, lanes: Sequence[str | None]) -> list[str]:
    """Roadblocks of the driven lanes (:func:`_driven_lanes`) in order, consecutive repeats dropped."""
    rbs: list[str] = []
    for lid in lanes:
        if lid is None:
            continue
        rb = graph.lanes[lid].roadblock_id
        if not rbs or rbs[-1] != rb:
            rbs.append(rb)
    return rbs


def _driven_lanes(graph: LaneGraph, xy: FloatArray, heading: FloatArray) -> list[str | None]:
    """The lane a recorded (M, 2) centre path drove on at each pose (None: no heading-aligned lane contains it).

    Per pose, the heading-aligned containing lane is chosen, preferring the previous lane, then its successors
    and neighbours (continuity), then the least heading error.
    """
    containing = graph.lanes_containing_many(xy)
    out: list[str | None] = []
    prev: str | None = None
    for pts, cands, h in zip(xy, containing, heading, strict=True):
        aligned: list[tuple[float, str]] = []
        for lid in cands:
            _, _, lh = graph.lanes[lid].project(pts)
            err = abs(float(wrap_angle(lh[0] - h)))
            if err < ROUTE_HEADING_TOL_RAD:
                aligned.append((err, lid))
        if not aligned:
            out.append(None)
            continue
        ids = [lid for _, lid in aligned]
        if prev is not None and prev in ids:
            cur = prev
        else:
            linked = []
            if prev is not None:
                lp = graph.lanes[prev]
                linked = [lid for lid in ids if lid in lp.successors or lid in (lp.left_neighbor, lp.right_neighbor)]
            cur = linked[0] if linked else min(aligned)[1]
        prev = cur
        out.append(cur)
    return out


def _reachable(graph: LaneGraph, src: str, dst: str, max_depth: int = 30) -> bool:
    """True if roadblock ``dst`` is ``src`` or reachable from it over <= max_depth roadblock successor links."""
    if src == dst:
        return True
    frontier, seen = [src], {src}
    for _ in range(max_depth):
        nxt = []
        for rb in frontier:
            for s in graph.roadblock_successors(rb):
                if s == dst:
                    return True
                if s not in seen:
                    seen.add(s)
                    nxt.append(s)
        if not nxt:
            return False
        frontier = nxt
    return False


def consistent_roadblocks(graph: LaneGraph, roadblock_ids: Sequence[str]) -> tuple[list[str], int]:
    """Drop driven roadblocks the lane graph cannot connect (a recorded path clipping a dead-end or unrelated lane).

    Walks the sequence keeping each roadblock reachable from the last kept one. A roadblock that is not:
    dropped when the roadblock after it is reachable from the last kept one (a clip); else it replaces the last
    kept one when reachable from the one before (the last kept one was the clip); else dropped.
    Returns the kept sequence and the number dropped.
    """
    out: list[str] = []
    dropped = 0
    seq = list(roadblock_ids)
    for i, rb in enumerate(seq):
        if not out or _reachable(graph, out[-1], rb):
            if not out or out[-1] != rb:
                out.append(rb)
            continue
        dropped += 1
        nxt = seq[i + 1] if i + 1 < len(seq) else None
        if nxt is not None and _reachable(graph, out[-1], nxt):
            continue
        if len(out) >= 2 and _reachable(graph, out[-2], rb):
            out[-1] = rb
    return out, dropped


class _Skip(Exception):
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _make_scenario(scene: _Scene, obstacle_id: int, min_history_s: float, min_future_s: float) -> Scenario:
    tr = scene.tracks.tracks
    where = np.flatnonzero(tr.track_id == obstacle_id)
    if not len(where):
        raise _Skip("unknown_obstacle")
    e = int(where[0])
    h_req, f_req = _steps(min_history_s, "min_history_s"), _steps(min_future_s, "min_future_s")
    idx = np.flatnonzero(tr.valid[e])
    if not scene.tracks.is_dynamic[e] or tr.agent_type[e] != int(AgentType.VEHICLE):
        raise _Skip("not_a_recorded_vehicle")
    i0, i1 = int(idx[0]), int(idx[-1])
    length = i1 - i0 + 1
    if length < h_req + f_req + 1:
        raise _Skip("track_too_short")
    offset = max(h_req, min(NUM_HISTORY, length - 1 - f_req))
    num_history = min(NUM_HISTORY, offset)
    k_now = i0 + offset  # scene grid index of iteration 0
    num_iterations, num_future = split_time_axis(i1 - k_now)
    if num_iterations < 2:
        raise _Skip("track_too_short")
    lo, hi = k_now - num_history, k_now + num_iterations + num_future  # inclusive window
    sl = slice(lo, hi + 1)

    params = VehicleParameters.from_box(float(tr.length[e, i0]), float(tr.width[e, i0]))
    head = tr.heading[e, sl]
    d = params.rear_axle_to_center
    x_ra = tr.x[e, sl] - d * np.cos(head)
    y_ra = tr.y[e, sl] - d * np.sin(head)
    time_s = (np.arange(hi - lo + 1) - num_history) * DT_S
    acc_rec = scene.tracks.acceleration[e, sl]
    ego = EgoStates.from_kinematics(
        time_s,
        x_ra,
        y_ra,
        head,
        scene.tracks.speed[e, sl],
        acceleration=acc_rec if np.all(np.isfinite(acc_rec)) else None,
        wheel_base=params.wheel_base,
    )

    graph = scene.build.graph
    centre = np.stack([tr.x[e, k_now : hi + 1], tr.y[e, k_now : hi + 1]], axis=-1)
    driven = _driven_lanes(graph, centre, tr.heading[e, k_now : hi + 1])
    rbs = _driven_roadblocks(graph, driven)
    if not rbs:
        raise _Skip("off_map")
    start_xy = (float(x_ra[num_history]), float(y_ra[num_history]))
    rbs, dropped = consistent_roadblocks(graph, rbs)
    try:
        route: Route = repair_route(graph, rbs, start_xy, float(head[num_history]))
    except RouteError:
        raise _Skip("no_route") from None

    others = np.flatnonzero((np.arange(tr.num_agents) != e) & tr.valid[:, sl].any(axis=1))
    agents = AgentTracks(
        track_id=tr.track_id[others],
        agent_type=tr.agent_type[others],
        **{f: getattr(tr, f)[others][:, sl] for f in ("x", "y", "heading", "vx", "vy", "length", "width", "valid")},
    )
    lights = TrafficLights(lane_ids=scene.light_ids, status=scene.light_status[:, sl].astype(np.int8))
    name = scene.path.name
    stype = classify_recorded(
        graph,
        driven,
        tr.heading[e, k_now : hi + 1],
        scene.tracks.speed[e, k_now : hi + 1],
        agents,
        num_history,
        (float(tr.x[e, k_now]), float(tr.y[e, k_now])),
    )
    return Scenario(
        scenario_id=f"{scene.path.stem}_{obstacle_id}",
        scenario_type=stype,
        source=f"commonroad:{name}",
        map=graph,
        agents=agents,
        ego=ego,
        ego_params=params,
        route=route,
        mission_goal=MissionGoal(float(x_ra[-1]), float(y_ra[-1]), float(head[-1])),
        traffic_lights=lights,
        dt=DT_S,
        num_history=num_history,
        num_iterations=num_iterations,
        num_future=num_future,
        metadata={
            "recorded_obstacle_id": int(obstacle_id),
            "file": name,
            "split": split_of(name),
            "track_smoothing": scene.smoothing_label,
            "scene_start_s": float(lo * DT_S),
            "route_roadblocks_dropped": int(dropped),
            "time_axis_rule": "num_iterations=min(150,max(F-80,ceil(F/2))), num_future=min(80,F-num_iterations)",
            **scene.build.metadata,
        },
    )


def load_commonroad_scenario(
    path: str | os.PathLike[str],
    obstacle_id: int | None = None,
    min_history_s: float = 2.0,
    min_future_s: float = 4.0,
    smoothing: TrackSmoothing | None = DEFAULT_SMOOTHING,
) -> Scenario:
    """One scenario of a file: the given recorded obstacle as the ego, or the first candidate with a route.

    ``smoothing`` None keeps the recorded tracks as they are (module docstring).

    Raises:
        CommonRoadError: missing/malformed file, or the obstacle (any candidate) cannot be the ego.
    """
    scene = _read_scene(path, smoothing)
    ids = [int(obstacle_id)] if obstacle_id is not None else _candidates(scene, min_history_s, min_future_s)
    reasons: list[str] = []
    for oid in ids:
        try:
            return _make_scenario(scene, oid, min_history_s, min_future_s)
        except _Skip as skip:
            reasons.append(skip.reason)
    what = f"obstacle {obstacle_id} cannot be the ego ({reasons[0]})" if obstacle_id is not None else "no usable ego"
    raise CommonRoadError(f"{scene.path}: {what}")


def commonroad_files(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> list[Path]:
    """The CommonRoad files of a file, a directory of ``*.xml`` files, or a sequence of either (in order).

    Raises:
        CommonRoadError: a path that does not exist, or a directory without ``.xml`` files.
    """
    items = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
    out: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            files = sorted(p.glob("*.xml"))
            if not files:
                raise CommonRoadError(f"{p}: directory holds no CommonRoad .xml files")
            out.extend(files)
        elif p.is_file():
            out.append(p)
        else:
            raise CommonRoadError(f"{p}: no such CommonRoad file or directory")
    return out


def load_commonroad_scenarios(
    path_or_dir: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    min_history_s: float = 2.0,
    min_future_s: float = 4.0,
    max_per_file: int | None = None,
    seed: int = 0,
    progress: bool = False,
    smoothing: TrackSmoothing | None = DEFAULT_SMOOTHING,
    split: str = "all",
    strict: bool = False,
) -> tuple[list[Scenario], CommonRoadReport]:
    """Scenarios for every usable recorded vehicle of a file, a directory of ``*.xml`` files, or a list of either.

    Each file is parsed once. ``max_per_file`` keeps a random subset (``numpy.random.default_rng(seed)``,
    order of the kept scenarios preserved) of the routable candidates of each file. ``split`` ``"dev"`` or
    ``"eval"`` reads only that part's files (:func:`gcpgp_opt.scenarios.real_traffic.split_of`), ``"all"``
    every file. A file that cannot be read is skipped and named in the report (``failed``) unless ``strict``.

    Raises:
        CommonRoadError: a missing path; with ``strict`` (or a single file given) a malformed file; a single
            file with no usable ego.
    """
    import time

    if max_per_file is not None and max_per_file < 1:
        raise ValueError(f"max_per_file must be >= 1, got {max_per_file}")
    if split not in ("all", *SPLITS):
        raise ValueError(f"split must be one of all, {', '.join(SPLITS)}; got {split!r}")
    files = commonroad_files(path_or_dir)
    single = len(files) == 1 and not (isinstance(path_or_dir, (str, os.PathLike)) and Path(path_or_dir).is_dir())
    if split != "all":
        files = [f for f in files if split_of(f.name) == split]
    rng = np.random.default_rng(seed)
    out: list[Scenario] = []
    reports: list[CommonRoadFileReport] = []
    failed: list[tuple[str, str]] = []
    iterator: Iterable[Path] = files
    if progress:
        from gcpgp_opt.progress import progress_bar

        iterator = progress_bar(files, desc="commonroad", unit="file")
    for f in iterator:
        t0 = time.perf_counter()
        try:
            scene = _read_scene(f, smoothing)
        except CommonRoadError as exc:
            if strict or single:
                raise
            failed.append((str(f), str(exc)))
            continue
        cands = _candidates(scene, min_history_s, min_future_s)
        built: list[Scenario] = []
        skipped: dict[str, int] = {}
        for oid in cands:
            try:
                built.append(_make_scenario(scene, oid, min_history_s, min_future_s))
            except _Skip as skip:
                skipped[skip.reason] = skipped.get(skip.reason, 0) + 1
        routed = len(built)
        if max_per_file is not None and len(built) > max_per_file:
            keep = np.sort(rng.choice(len(built), size=max_per_file, replace=False))
            built = [built[i] for i in keep]
        out.extend(built)
        reports.append(
            CommonRoadFileReport(
                file=f.name,
                num_obstacles=scene.tracks.tracks.num_agents,
                num_candidates=len(cands),
                num_routed=routed,
                num_selected=len(built),
                skipped=tuple(sorted(skipped.items())),
                read_time_s=time.perf_counter() - t0,
                split=split_of(f.name),
            )
        )
        if single and not built:
            why = ", ".join(f"{k}: {v}" for k, v in sorted(skipped.items())) or "no recorded vehicle is long enough"
            raise CommonRoadError(f"{f}: no usable ego ({why})")
    return out, CommonRoadReport(files=tuple(reports), failed=tuple(failed))
