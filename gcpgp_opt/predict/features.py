"""PGP / GC-PGP lane-graph features: map-frame node cache, per-step samples, per-batch collate.

Representation (GC-PGP on nuPlan, ``pgp_gcpgp.md`` §1, §10; tensor contract in :mod:`gcpgp_opt.predict.batch`):

* **Nodes.** Every lane / lane connector centreline is discretised at ``polyline_resolution_m`` (1 m) by arc
  length (samples at 0, 1, 2, ... m, plus the end point when the remainder exceeds half a step) and split into
  ``ceil(L / 20)`` consecutive segments of ``ceil(L / n_seg)`` poses (at most 20 poses each). This happens
  **once per map** (:class:`MapNodes`, map frame), together with the per-pose stop-line / crosswalk / carpark
  flags (vectorised shapely point-in-polygon) and the successor / proximal adjacency.
* **Edges.** Successor (type 1): the next node of the same lane, or the first node of every successor lane.
  Proximal (type 2): node pairs that are not successor-related either way, whose centroids are within
  20 m, whose minimum pose-to-pose distance is <= 4 m and whose mean headings differ by <= pi/4; both
  directions. Terminal (type 3): always the last column, destination ``n + N`` (the goal state of node n).
  Columns: successors first, then proximal, then empty slots (type 0, destination = the source itself so a
  gather stays in range, quirk Q2), then the terminal column.
* **Per step** (:func:`build_sample`): select the nodes with a pose inside the extent (and within
  ``lane_query_radius_m`` of the ego), transform them to the ego rear-axle frame (x forward, y left),
  set the boundary flag (no successor among the selected nodes), the red-light flag (node's lane is a RED
  connector) and the optional on-route flag; agents, agent-node validity (10 m), the PGP and GC-PGP init
  distributions and, for training, the route-restricted GT traversal.

Everything is vectorised with numpy/scipy/shapely; the only Python loops are over lanes when a map is first
cached and over the 16 future poses of the GT traversal.
"""

from __future__ import annotations

import hashlib
import json
import weakref
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields

import numpy as np
import numpy.typing as npt
import shapely
import torch
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.maps.route import Route
from gcpgp_opt.planners.base import PlannerInitialization, PlannerInput
from gcpgp_opt.predict.batch import (
    EDGE_NONE,
    EDGE_PROXIMAL,
    EDGE_SUCCESSOR,
    EDGE_TERMINAL,
    FUTURE_STEPS,
    HISTORY_STEPS,
    NUM_POSES_PER_NODE,
    PGPBatch,
    PGPSample,
)
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.types import AgentTracks, AgentType, EgoStates, FloatArray, IntArray, wrap_angle

FEATURE_CODE_VERSION = "pgp-features-v1"
"""Bump whenever the feature computation changes in a way that invalidates cached samples."""

NUM_BASE_NODE_FEATURES = 7
"""x, y, heading, stop-line, crosswalk, carpark, boundary."""

_TIME_TOL_S = 0.04
"""[s] tolerance when matching requested sample times to the 0.1 s buffer."""


class FeatureError(ValueError):
    """The PGP sample cannot be built (no lane near the ego, non-finite history ...)."""


# ============================================================================ configuration
@dataclass(frozen=True)
class FeatureConfig:
    """PGP / GC-PGP feature parameters (defaults: GC-PGP on nuPlan).

    Attributes:
        extent: (x_min, x_max, y_min, y_max) [m] map extent in the ego frame.
        lane_query_radius_m: [m] nodes need a pose within this distance of the ego (GC-PGP queries lanes
            within max(extent) = 80 m); ``inf`` disables the test.
        polyline_length: poses per node (must equal ``NUM_POSES_PER_NODE`` = 20).
        polyline_resolution_m: [m] pose spacing along the centreline.
        proximal_distance_m: [m] max min-pose distance of a proximal edge (inclusive).
        proximal_yaw_rad: [rad] max mean-heading difference of a proximal edge (inclusive).
        proximal_centroid_prefilter_m: [m] node centroids must be this close to be tested (GC-PGP).
        agent_node_radius_m: [m] an agent is valid for a node when its current position is within this
            distance of a valid pose of the node (inclusive).
        init_distance_m, init_yaw_rad: init-node candidate thresholds (nearest pose, inclusive).
        max_lane_distance_m: [m] raise :class:`FeatureError` if no node pose is this close to the ego.
        gt_distance_m, gt_yaw_rad: GT-traversal assignment thresholds (GC-PGP: 2 m, pi/8).
        gt_reassign_distance_m: [m] a future pose this far from every pose of the current node is reassigned.
        history_horizon_s, history_step_s: [s] past horizon and spacing (6 rows incl. the present).
        future_horizon_s, future_step_s: [s] future horizon and spacing (16 points).
        max_vehicles, max_vrus: nearest vehicles / VRUs (pedestrian + bicycle) kept.
        use_red_light: append the red-light node feature.
        use_route_feature: append the on-route node feature (the "node feature" baseline).
    """

    extent: tuple[float, float, float, float] = (-20.0, 80.0, -50.0, 50.0)
    lane_query_radius_m: float = 80.0
    polyline_length: int = NUM_POSES_PER_NODE
    polyline_resolution_m: float = 1.0
    proximal_distance_m: float = 4.0
    proximal_yaw_rad: float = np.pi / 4
    proximal_centroid_prefilter_m: float = 20.0
    agent_node_radius_m: float = 10.0
    init_distance_m: float = 3.0
    init_yaw_rad: float = np.pi / 4
    max_lane_distance_m: float = 10.0
    gt_distance_m: float = 2.0
    gt_yaw_rad: float = np.pi / 8
    gt_reassign_distance_m: float = 1.5
    history_horizon_s: float = 1.0
    history_step_s: float = 0.2
    future_horizon_s: float = 8.0
    future_step_s: float = 0.5
    max_vehicles: int = 30
    max_vrus: int = 10
    use_red_light: bool = True
    use_route_feature: bool = False

    def __post_init__(self) -> None:
        if len(self.extent) != 4:
            raise ValueError("FeatureConfig.extent must be (x_min, x_max, y_min, y_max)")
        object.__setattr__(self, "extent", tuple(float(v) for v in self.extent))
        x0, x1, y0, y1 = self.extent
        if not (np.all(np.isfinite(self.extent)) and x0 < 0 < x1 and y0 < 0 < y1):
            raise ValueError(f"FeatureConfig.extent must be finite and contain the ego, got {self.extent}")
        if self.polyline_length != NUM_POSES_PER_NODE:
            raise ValueError(f"FeatureConfig.polyline_length must be {NUM_POSES_PER_NODE} (tensor contract)")
        positive = (
            "lane_query_radius_m",
            "polyline_resolution_m",
            "proximal_distance_m",
            "proximal_centroid_prefilter_m",
            "agent_node_radius_m",
            "init_distance_m",
            "max_lane_distance_m",
            "gt_distance_m",
            "gt_reassign_distance_m",
            "history_horizon_s",
            "history_step_s",
            "future_horizon_s",
            "future_step_s",
        )
        for name in positive:
            v = float(getattr(self, name))
            if not v > 0 or np.isnan(v):
                raise ValueError(f"FeatureConfig.{name} must be positive, got {v}")
        for name in ("proximal_yaw_rad", "init_yaw_rad", "gt_yaw_rad"):
            v = float(getattr(self, name))
            if not 0 < v <= np.pi:
                raise ValueError(f"FeatureConfig.{name} must be in (0, pi], got {v}")
        if self.num_history_steps != HISTORY_STEPS:
            raise ValueError(f"history must give {HISTORY_STEPS} steps incl. the present (tensor contract)")
        if self.num_future_steps != FUTURE_STEPS:
            raise ValueError(f"future must give {FUTURE_STEPS} points (tensor contract)")
        if self.max_vehicles < 0 or self.max_vrus < 0:
            raise ValueError("max_vehicles / max_vrus must be >= 0")

    @property
    def num_history_steps(self) -> int:
        """Rows of the history arrays (past steps + the present)."""
        return int(round(self.history_horizon_s / self.history_step_s)) + 1

    @property
    def num_future_steps(self) -> int:
        return int(round(self.future_horizon_s / self.future_step_s))

    @property
    def num_node_features(self) -> int:
        """F: 7 base features (+1 red light) (+1 on-route)."""
        return NUM_BASE_NODE_FEATURES + int(self.use_red_light) + int(self.use_route_feature)

    @property
    def feature_version(self) -> str:
        """Stable id of every field plus :data:`FEATURE_CODE_VERSION` (cache key)."""
        payload = json.dumps({"code": FEATURE_CODE_VERSION, **asdict(self)}, sort_keys=True, default=float)
        return f"{FEATURE_CODE_VERSION}-{hashlib.sha1(payload.encode()).hexdigest()[:12]}"


# ============================================================================ map-frame node cache
@dataclass(frozen=True, eq=False)
class MapNodes:
    """All lane nodes of one map in the map frame (built once per map by :func:`build_map_nodes`).

    Shapes: M nodes, P = 20 poses, Es successor edges, Ep proximal edges (both directions listed).

    Attributes:
        map_id: the map's id.
        xy: (M, P, 2) [m] pose positions; padded poses repeat the last valid pose (so min-distances are
            unaffected); use ``pose_valid``.
        heading: (M, P) [rad] centreline heading at each pose (padded like ``xy``).
        pose_valid: (M, P) bool.
        flags: (M, P, 3) float32 stop-line, crosswalk, carpark flags (0 at padded poses).
        centroid: (M, 2) [m] mean of the valid poses.
        reach: (M,) [m] max distance of a valid pose from the centroid.
        lane_index: (M,) int64 index into ``lane_ids`` of each node's lane.
        lane_ids: the map's lane ids (lane order of the LaneGraph).
        succ: (Es, 2) int64 (source, destination) successor edges.
        prox: (Ep, 2) int64 (source, destination) proximal edges.
    """

    map_id: str
    xy: FloatArray
    heading: FloatArray
    pose_valid: npt.NDArray[np.bool_]
    flags: npt.NDArray[np.float32]
    centroid: FloatArray
    reach: FloatArray
    lane_index: IntArray
    lane_ids: tuple[str, ...]
    succ: IntArray
    prox: IntArray
    _tree: cKDTree = field(repr=False, compare=False, default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        m = self.xy.shape[0]
        if self.xy.shape != (m, NUM_POSES_PER_NODE, 2):
            raise ValueError(f"MapNodes.xy must be (M, {NUM_POSES_PER_NODE}, 2), got {self.xy.shape}")
        for name, shape in {
            "heading": (m, NUM_POSES_PER_NODE),
            "pose_valid": (m, NUM_POSES_PER_NODE),
            "flags": (m, NUM_POSES_PER_NODE, 3),
            "centroid": (m, 2),
            "reach": (m,),
            "lane_index": (m,),
        }.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"MapNodes.{name}: expected {shape}, got {getattr(self, name).shape}")
        for name in ("succ", "prox"):
            arr = getattr(self, name)
            if arr.ndim != 2 or arr.shape[1] != 2 or (arr.size and (arr.min() < 0 or arr.max() >= m)):
                raise ValueError(f"MapNodes.{name} must be (E, 2) node indices in [0, {m})")
        if self._tree is None:
            object.__setattr__(self, "_tree", cKDTree(self.centroid))

    @property
    def num_nodes(self) -> int:
        return int(self.xy.shape[0])

    @property
    def max_reach(self) -> float:
        return float(self.reach.max()) if self.reach.size else 0.0

    def query_centroids(self, xy: Sequence[float], radius: float) -> IntArray:
        """Sorted indices of nodes whose centroid is within ``radius`` [m] of a point."""
        idx = self._tree.query_ball_point(np.asarray(xy, np.float64), r=float(radius))
        return np.sort(np.asarray(idx, np.int64))


def _discretise(lane_centerline: FloatArray, resolution: float) -> tuple[FloatArray, FloatArray]:
    """Poses (K, 2) and headings (K,) at arc lengths 0, r, 2r, ... (+ the end point if the rest > r/2)."""
    d = np.diff(lane_centerline, axis=0)
    seg = np.hypot(d[:, 0], d[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(cum[-1])
    s = np.arange(int(np.floor(length / resolution + 1e-9)) + 1, dtype=np.float64) * resolution
    if length - s[-1] > 0.5 * resolution:
        s = np.append(s, length)
    xy = np.stack([np.interp(s, cum, lane_centerline[:, 0]), np.interp(s, cum, lane_centerline[:, 1])], axis=-1)
    seg_h = np.arctan2(d[:, 1], d[:, 0])
    keep = seg > 1e-9
    if not np.any(keep):
        return xy[:1], np.zeros(1)
    # heading = direction of the (non-degenerate) segment holding each sample
    cum_k = cum[:-1][keep]
    h_k = seg_h[keep]
    j = np.clip(np.searchsorted(cum_k, s, side="right") - 1, 0, len(h_k) - 1)
    return xy, h_k[j]


def _split_sizes(num_poses: int, max_len: int) -> list[int]:
    """PGP split rule: ceil(K / max_len) segments of ceil(K / n_seg) poses (the last takes the rest)."""
    n_seg = int(np.ceil(num_poses / max_len))
    n_p = int(np.ceil(num_poses / n_seg))
    sizes = [n_p] * (n_seg - 1)
    sizes.append(num_poses - n_p * (n_seg - 1))
    return [s for s in sizes if s > 0]


def _polygon_flags(geoms: Sequence[shapely.Geometry], xy: FloatArray) -> npt.NDArray[np.bool_]:
    """(K,) bool: points inside any of the polygons (one vectorised shapely call on their union)."""
    if not geoms:
        return np.zeros(len(xy), bool)
    union = shapely.union_all(list(geoms))
    shapely.prepare(union)
    return np.asarray(shapely.contains_xy(union, xy[:, 0], xy[:, 1]), bool)


def _min_pose_distance(xy: FloatArray, i: IntArray, j: IntArray, chunk: int = 4096) -> FloatArray:
    """(K,) [m] minimum pose-to-pose distance of node pairs (i[k], j[k]) (padded poses repeat valid ones)."""
    out = np.empty(len(i))
    for a in range(0, len(i), chunk):
        b = min(a + chunk, len(i))
        diff = xy[i[a:b], :, None, :] - xy[j[a:b], None, :, :]  # (k, P, P, 2)
        out[a:b] = np.sqrt(np.min(np.einsum("kpqc,kpqc->kpq", diff, diff), axis=(1, 2)))
    return out


def build_map_nodes(graph: LaneGraph, config: FeatureConfig) -> MapNodes:
    """Split every lane of ``graph`` into nodes and precompute flags and adjacency (map frame)."""
    P = NUM_POSES_PER_NODE
    lane_ids = graph.lane_ids
    node_xy: list[FloatArray] = []
    node_h: list[FloatArray] = []
    node_lane: list[int] = []
    first_node = np.zeros(len(lane_ids), np.int64)
    last_node = np.zeros(len(lane_ids), np.int64)
    for li, lid in enumerate(lane_ids):
        xy, h = _discretise(graph.lanes[lid].centerline, config.polyline_resolution_m)
        first_node[li] = len(node_xy)
        start = 0
        for size in _split_sizes(len(xy), P):
            node_xy.append(xy[start : start + size])
            node_h.append(h[start : start + size])
            node_lane.append(li)
            start += size
        last_node[li] = len(node_xy) - 1
    m = len(node_xy)
    lengths = np.array([len(a) for a in node_xy], np.int64)
    pose_valid = np.arange(P)[None, :] < lengths[:, None]
    xy_pad = np.zeros((m, P, 2))
    h_pad = np.zeros((m, P))
    for n in range(m):  # one-time padding copy per node
        k = lengths[n]
        xy_pad[n, :k] = node_xy[n]
        xy_pad[n, k:] = node_xy[n][-1]
        h_pad[n, :k] = node_h[n]
        h_pad[n, k:] = node_h[n][-1]
    lane_index = np.asarray(node_lane, np.int64)

    # per-pose polygon flags (vectorised point-in-polygon over all valid poses at once)
    flat = xy_pad[pose_valid]
    flags = np.zeros((m, P, 3), np.float32)
    for c, geoms in enumerate(
        (
            [s.polygon for s in graph.stop_lines],
            [c.polygon for c in graph.crosswalks],
            list(graph.extra_drivable),
        )
    ):
        f = np.zeros((m, P), np.float32)
        f[pose_valid] = _polygon_flags(geoms, flat)
        flags[..., c] = f

    centroid = np.sum(xy_pad * pose_valid[..., None], axis=1) / lengths[:, None]
    reach = np.max(np.where(pose_valid, np.hypot(*(xy_pad - centroid[:, None, :]).transpose(2, 0, 1)), 0.0), axis=1)

    # successor edges: next node of the same lane, else first node of every successor lane
    succ_list: list[tuple[int, int]] = []
    for li, lid in enumerate(lane_ids):
        for n in range(int(first_node[li]), int(last_node[li])):
            succ_list.append((n, n + 1))
        for s_lid in graph.lanes[lid].successors:
            succ_list.append((int(last_node[li]), int(first_node[graph.lane_index[s_lid]])))
    succ = np.asarray(succ_list, np.int64).reshape(-1, 2)
    succ = succ[succ[:, 0] != succ[:, 1]]
    succ = np.unique(succ, axis=0) if len(succ) else succ

    # proximal edges: centroid prefilter -> not successor-related -> mean yaw -> min pose distance
    tree = cKDTree(centroid)
    pairs = tree.query_pairs(r=config.proximal_centroid_prefilter_m, output_type="ndarray").astype(np.int64)
    if len(pairs):
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
        code = pairs[:, 0] * m + pairs[:, 1]
        succ_codes = np.concatenate([succ[:, 0] * m + succ[:, 1], succ[:, 1] * m + succ[:, 0]])
        pairs = pairs[~np.isin(code, succ_codes)]
    if len(pairs):
        mean_yaw = np.arctan2(np.sum(np.sin(h_pad) * pose_valid, axis=1), np.sum(np.cos(h_pad) * pose_valid, axis=1))
        dyaw = np.abs(wrap_angle(mean_yaw[pairs[:, 0]] - mean_yaw[pairs[:, 1]]))
        pairs = pairs[dyaw <= config.proximal_yaw_rad + 1e-12]
    if len(pairs):
        dmin = _min_pose_distance(xy_pad, pairs[:, 0], pairs[:, 1])
        pairs = pairs[dmin <= config.proximal_distance_m + 1e-9]
    prox = np.concatenate([pairs, pairs[:, ::-1]]) if len(pairs) else np.zeros((0, 2), np.int64)
    if len(prox):
        prox = prox[np.lexsort((prox[:, 1], prox[:, 0]))]

    return MapNodes(
        map_id=graph.map_id,
        xy=xy_pad,
        heading=h_pad,
        pose_valid=pose_valid,
        flags=flags,
        centroid=centroid,
        reach=reach,
        lane_index=lane_index,
        lane_ids=lane_ids,
        succ=succ,
        prox=np.ascontiguousarray(prox),
        _tree=tree,
    )


class MapNodeCache:
    """An explicit, planner-owned cache of :class:`MapNodes` per map object (LRU, ``max_maps`` entries).

    Keyed by the LaneGraph object identity (checked through a weak reference, so a recycled ``id`` never
    returns a stale entry) and the config's node-relevant fields. The cached values are immutable.
    """

    def __init__(self, max_maps: int = 8) -> None:
        if max_maps < 1:
            raise ValueError("max_maps must be >= 1")
        self.max_maps = max_maps
        self._entries: OrderedDict[tuple[int, tuple[float, ...]], tuple[weakref.ref[LaneGraph], MapNodes]] = (
            OrderedDict()
        )
        self.builds = 0
        """Number of maps built so far (a counter for tests and reports)."""

    @staticmethod
    def _config_key(config: FeatureConfig) -> tuple[float, ...]:
        return (
            config.polyline_resolution_m,
            config.proximal_distance_m,
            config.proximal_yaw_rad,
            config.proximal_centroid_prefilter_m,
        )

    def get(self, graph: LaneGraph, config: FeatureConfig) -> MapNodes:
        key = (id(graph), self._config_key(config))
        hit = self._entries.get(key)
        if hit is not None and hit[0]() is graph:
            self._entries.move_to_end(key)
            return hit[1]
        nodes = build_map_nodes(graph, config)
        self.builds += 1
        self._entries[key] = (weakref.ref(graph), nodes)
        self._entries.move_to_end(key)
        while len(self._entries) > self.max_maps:
            self._entries.popitem(last=False)
        return nodes

    def __len__(self) -> int:
        return len(self._entries)


# ============================================================================ helpers
def to_ego_frame(xy: npt.ArrayLike, origin_xy: npt.ArrayLike, origin_heading: float) -> FloatArray:
    """(..., 2) [m] map-frame points expressed in the frame at ``origin`` (x along ``origin_heading``)."""
    p = np.asarray(xy, np.float64)
    o = np.asarray(origin_xy, np.float64)
    c, s = np.cos(origin_heading), np.sin(origin_heading)
    dx = p[..., 0] - o[0]
    dy = p[..., 1] - o[1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def _match_times(times: FloatArray, targets: FloatArray) -> tuple[IntArray, npt.NDArray[np.bool_]]:
    """Index of the sample nearest to each target time and whether it is within tolerance."""
    if len(times) == 0:
        return np.zeros(len(targets), np.int64), np.zeros(len(targets), bool)
    hi = np.clip(np.searchsorted(times, targets), 0, len(times) - 1)
    lo = np.clip(hi - 1, 0, len(times) - 1)
    idx = np.where(np.abs(times[lo] - targets) <= np.abs(times[hi] - targets), lo, hi)
    return idx.astype(np.int64), np.abs(times[idx] - targets) <= _TIME_TOL_S


def _finite_diff(
    values: FloatArray, valid: npt.NDArray[np.bool_], times: FloatArray, idx: IntArray, angular: bool = False
) -> FloatArray:
    """(V, H) time derivative of (V, T) ``values`` at columns ``idx`` from the neighbouring buffer samples.

    Central difference where both neighbours are valid, one-sided where one is, 0 where none is.
    """
    t_len = values.shape[1]
    if t_len < 2:
        return np.zeros((values.shape[0], len(idx)))
    dt = np.diff(times)
    dt_ok = dt > 1e-6
    dv = np.diff(values, axis=1)
    if angular:
        dv = wrap_angle(dv)
    ok = valid[:, 1:] & valid[:, :-1] & dt_ok[None, :]
    rate = np.where(ok, dv / np.where(dt_ok, dt, 1.0)[None, :], 0.0)  # (V, T-1) between k and k+1
    back = np.clip(idx - 1, 0, t_len - 2)
    fwd = np.clip(idx, 0, t_len - 2)
    ok_b = ok[:, back] & (idx >= 1)[None, :]
    ok_f = ok[:, fwd] & (idx <= t_len - 2)[None, :]
    num = ok_b.astype(np.float64) + ok_f
    total = np.where(ok_b, rate[:, back], 0.0) + np.where(ok_f, rate[:, fwd], 0.0)
    return np.where(num > 0, total / np.maximum(num, 1.0), 0.0)


def _nearest_pose(
    xy: FloatArray,
    heading: FloatArray,
    valid: npt.NDArray[np.bool_],
    query_xy: FloatArray | Sequence[float],
    query_heading: float,
) -> tuple[FloatArray, FloatArray]:
    """(N,) [m] distance of a query point to each node's nearest valid pose and (N,) [rad] |yaw error| there."""
    d = np.hypot(xy[..., 0] - query_xy[0], xy[..., 1] - query_xy[1])
    d = np.where(valid, d, np.inf)
    j = np.argmin(d, axis=1)
    rows = np.arange(len(d))
    return d[rows, j], np.abs(wrap_angle(heading[rows, j] - query_heading))


def _assign(
    dist: FloatArray,
    yaw_err: FloatArray,
    dist_thresh: float,
    yaw_thresh: float,
    allowed: npt.NDArray[np.bool_] | None,
    multiple: bool,
) -> IntArray:
    """GC-PGP ``assign_pose_to_node`` on precomputed nearest-pose distances / yaw errors.

    Candidates pass the distance and the yaw test (both inclusive) and ``allowed``; with ``multiple`` all
    candidates are returned, else the closest. Fallbacks: the closest node passing the yaw (and
    ``allowed``) test, then the closest node overall.
    """
    yaw_ok = yaw_err <= yaw_thresh + 1e-12
    if allowed is not None:
        yaw_ok = yaw_ok & allowed
    cand = np.flatnonzero(yaw_ok & (dist <= dist_thresh + 1e-9))
    if len(cand):
        return cand if multiple else cand[[int(np.argmin(dist[cand]))]]
    yaw_c = np.flatnonzero(yaw_ok)
    if len(yaw_c):
        return yaw_c[[int(np.argmin(dist[yaw_c]))]]
    return np.array([int(np.argmin(dist))], np.int64)


@dataclass(frozen=True)
class _Graph:
    """Per-step selected nodes (ego frame) and edge tables (internal)."""

    sel: IntArray  # (N,) global node indices
    xy: FloatArray  # (N, P, 2) ego frame
    heading: FloatArray  # (N, P) relative to the ego heading
    valid: npt.NDArray[np.bool_]  # (N, P)
    s_next: IntArray
    edge_type: IntArray
    has_succ: npt.NDArray[np.bool_]  # (N,)


def _select_graph(nodes: MapNodes, ego_xy: Sequence[float], ego_heading: float, config: FeatureConfig) -> _Graph:
    x0, x1, y0, y1 = config.extent
    corner = float(np.hypot(max(abs(x0), abs(x1)), max(abs(y0), abs(y1))))
    radius = min(corner, config.lane_query_radius_m) + nodes.max_reach + 1e-6
    cand = nodes.query_centroids(ego_xy, radius)
    if len(cand) == 0:
        raise FeatureError(f"no lane node within {radius:.0f} m of the ego at {tuple(np.round(ego_xy, 1))}")
    xy = to_ego_frame(nodes.xy[cand], ego_xy, ego_heading)
    valid = nodes.pose_valid[cand]
    inside = (xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)
    if np.isfinite(config.lane_query_radius_m):
        inside &= np.hypot(xy[..., 0], xy[..., 1]) <= config.lane_query_radius_m
    keep = np.any(inside & valid, axis=1)
    if not np.any(keep):
        raise FeatureError(f"no lane node inside the map extent around the ego at {tuple(np.round(ego_xy, 1))}")
    sel = cand[keep]
    xy, valid = xy[keep], valid[keep]
    heading = wrap_angle(nodes.heading[sel] - ego_heading)
    n = len(sel)

    g2l = np.full(nodes.num_nodes, -1, np.int64)
    g2l[sel] = np.arange(n)
    parts_src, parts_dst, parts_typ = [], [], []
    for edges, etype in ((nodes.succ, EDGE_SUCCESSOR), (nodes.prox, EDGE_PROXIMAL)):
        if len(edges):
            es, ed = g2l[edges[:, 0]], g2l[edges[:, 1]]
            ok = (es >= 0) & (ed >= 0)
            parts_src.append(es[ok])
            parts_dst.append(ed[ok])
            parts_typ.append(np.full(int(ok.sum()), etype, np.int64))
    src = np.concatenate(parts_src) if parts_src else np.zeros(0, np.int64)
    dst = np.concatenate(parts_dst) if parts_dst else np.zeros(0, np.int64)
    typ = np.concatenate(parts_typ) if parts_typ else np.zeros(0, np.int64)
    order = np.lexsort((dst, typ, src))
    src, dst, typ = src[order], dst[order], typ[order]
    counts = np.bincount(src, minlength=n)
    e = int(counts.max()) if len(src) else 0
    col = np.arange(len(src)) - (np.cumsum(counts) - counts)[src]
    s_next = np.repeat(np.arange(n, dtype=np.int64)[:, None], e + 1, axis=1)  # empty slots -> self (Q2)
    edge_type = np.full((n, e + 1), EDGE_NONE, np.int64)
    s_next[src, col] = dst
    edge_type[src, col] = typ
    s_next[:, e] = np.arange(n) + n
    edge_type[:, e] = EDGE_TERMINAL
    has_succ = np.bincount(src[typ == EDGE_SUCCESSOR], minlength=n) > 0
    return _Graph(sel=sel, xy=xy, heading=heading, valid=valid, s_next=s_next, edge_type=edge_type, has_succ=has_succ)


def _lane_mask(lane_ids: Sequence[str], lane_index: dict[str, int], members: frozenset[str]) -> npt.NDArray[np.bool_]:
    out = np.zeros(len(lane_ids), bool)
    idx = [lane_index[lid] for lid in members if lid in lane_index]
    out[idx] = True
    return out


def _history_times(config: FeatureConfig, t_now: float) -> FloatArray:
    steps = np.arange(config.num_history_steps - 1, -1, -1, dtype=np.float64)
    return t_now - steps * config.history_step_s


def _uniform(indices: IntArray, n: int) -> npt.NDArray[np.float32]:
    out = np.zeros(n, np.float32)
    out[indices] = 1.0 / len(indices)
    return out


# ============================================================================ per-step sample
@dataclass(frozen=True)
class _HistoryFrames:
    """The target-history rows of one sample on the ego history's 0.1 s buffer.

    Attributes:
        times: (T,) [s] buffer sample times, oldest first.
        t_now: [s] the current time (the last sample).
        idx: (H,) buffer sample nearest to each history row's time.
        ok: (H,) True where that sample is within the time tolerance.
    """

    times: FloatArray
    t_now: float
    idx: IntArray
    ok: npt.NDArray[np.bool_]

    def __post_init__(self) -> None:
        if self.idx.shape != self.ok.shape or self.idx.ndim != 1:
            raise ValueError("_HistoryFrames: idx and ok must be (H,)")


@dataclass(frozen=True)
class _FutureTargets:
    """Training targets of one sample (zeros, all invalid, at inference).

    Attributes:
        xy: (16, 2) float32 [m] expert rear-axle positions at 0.5 .. 8 s, ego frame.
        valid: (16,) True where the expert future has a sample at that time.
        evf: (N, E + 1) edges visited by the expert (GT traversal).
        node_seq: (16,) visited node sequence (``n + N``: the goal state of node n).
    """

    xy: npt.NDArray[np.float32]
    valid: npt.NDArray[np.bool_]
    evf: npt.NDArray[np.bool_]
    node_seq: IntArray

    def __post_init__(self) -> None:
        if self.xy.shape != (FUTURE_STEPS, 2) or self.valid.shape != (FUTURE_STEPS,):
            raise ValueError(f"_FutureTargets: xy must be ({FUTURE_STEPS}, 2), valid ({FUTURE_STEPS},)")
        if self.node_seq.shape != (FUTURE_STEPS,) or self.evf.ndim != 2:
            raise ValueError(f"_FutureTargets: node_seq must be ({FUTURE_STEPS},), evf (N, E + 1)")


def _history_frames(ego_history: EgoStates, agent_history: AgentTracks, config: FeatureConfig) -> _HistoryFrames:
    """The history rows of a sample at the last ``ego_history`` time; raises :class:`FeatureError` for an empty
    or non-finite ego history and for agents on another time axis."""
    if len(ego_history) == 0:
        raise FeatureError("empty ego history")
    if agent_history.num_steps != len(ego_history):
        raise FeatureError("agent and ego histories must share the time axis")
    times = ego_history.time_s
    t_now = float(times[-1])
    hist_idx, hist_ok = _match_times(times, _history_times(config, t_now))
    ego_fields = (
        ego_history.x,
        ego_history.y,
        ego_history.heading,
        ego_history.velocity,
        ego_history.lateral_velocity,
        ego_history.acceleration,
        ego_history.yaw_rate,
    )
    if not all(np.all(np.isfinite(f[hist_idx[hist_ok]])) for f in ego_fields) or not np.isfinite(t_now):
        raise FeatureError("non-finite value in the ego history")
    return _HistoryFrames(times, t_now, hist_idx, hist_ok)


def _map_nodes(graph: LaneGraph, config: FeatureConfig, node_cache: MapNodeCache | MapNodes | None) -> MapNodes:
    """The nodes of ``graph``: ``node_cache`` itself, its entry for the map, or built now (``None``)."""
    if isinstance(node_cache, MapNodes):
        nodes = node_cache
    elif isinstance(node_cache, MapNodeCache):
        nodes = node_cache.get(graph, config)
    else:
        nodes = build_map_nodes(graph, config)
    if nodes.map_id != graph.map_id or len(nodes.lane_ids) != len(graph.lanes):
        raise ValueError(f"node cache of map {nodes.map_id!r} does not belong to map {graph.map_id!r}")
    return nodes


def _node_features(
    g: _Graph,
    nodes: MapNodes,
    red_lane: npt.NDArray[np.bool_],
    node_on_route: npt.NDArray[np.bool_],
    config: FeatureConfig,
) -> npt.NDArray[np.float32]:
    """(N, P, F) node features: pose (x, y, heading), stop-line / crosswalk / carpark flags, the boundary flag,
    then the optional red-light (``red_lane``: (L,) per lane) and on-route flags; zero at padded poses."""
    lane_of_node = nodes.lane_index[g.sel]
    feats = np.zeros((len(g.sel), NUM_POSES_PER_NODE, config.num_node_features), np.float32)
    feats[..., 0:2] = g.xy
    feats[..., 2] = g.heading
    feats[..., 3:6] = nodes.flags[g.sel]
    feats[..., 6] = (~g.has_succ)[:, None]
    c = NUM_BASE_NODE_FEATURES
    if config.use_red_light:
        feats[..., c] = red_lane[lane_of_node][:, None]
        c += 1
    if config.use_route_feature:
        feats[..., c] = node_on_route[:, None]
    feats *= g.valid[..., None]
    return feats


def _init_nodes(g: _Graph, node_on_route: npt.NDArray[np.bool_], config: FeatureConfig) -> tuple[IntArray, IntArray]:
    """Init-node candidates of PGP (3 m / pi/4, else the closest node) and of GC-PGP (restricted to route
    nodes); raises :class:`FeatureError` when no node pose is within ``max_lane_distance_m``."""
    dist0, yaw0 = _nearest_pose(g.xy, g.heading, g.valid, (0.0, 0.0), 0.0)
    if float(dist0.min()) > config.max_lane_distance_m:
        raise FeatureError(
            f"no lane within {config.max_lane_distance_m:g} m of the ego (closest node {float(dist0.min()):.1f} m)"
        )
    init_ok = (dist0 <= config.init_distance_m + 1e-9) & (yaw0 <= config.init_yaw_rad + 1e-12)
    init_pgp = np.flatnonzero(init_ok) if np.any(init_ok) else np.array([int(np.argmin(dist0))])
    init_route = _assign(dist0, yaw0, config.init_distance_m, config.init_yaw_rad, node_on_route, True)
    return init_pgp, init_route


def _target_history(
    ego_history: EgoStates, frames: _HistoryFrames, ego_xy: tuple[float, float], ego_heading: float
) -> npt.NDArray[np.float32]:
    """(H, 5) ego history rows (x, y [m] ego frame, v [m/s], a [m/s^2], yaw rate [rad/s]), each row with its
    own dynamics (not quirk Q9); zero where the buffer has no sample."""
    target = np.zeros((HISTORY_STEPS, 5), np.float32)
    hi = frames.idx[frames.ok]
    target[frames.ok, 0:2] = to_ego_frame(np.stack([ego_history.x[hi], ego_history.y[hi]], -1), ego_xy, ego_heading)
    target[frames.ok, 2] = ego_history.speed[hi]
    target[frames.ok, 3] = ego_history.acceleration[hi]
    target[frames.ok, 4] = ego_history.yaw_rate[hi]
    return target


def _agent_node_valid(g: _Graph, agent_now: FloatArray, config: FeatureConfig) -> npt.NDArray[np.bool_]:
    """(N, V) agent ``v`` (current ego-frame position ``agent_now[v]`` [m]) is within ``agent_node_radius_m``
    of a pose of node n."""
    n, v = len(g.sel), agent_now.shape[0]
    if not v:
        return np.zeros((n, 0), bool)
    # one cdist over all poses; padded poses repeat the node's last valid pose, so no masking is needed
    d2 = cdist(g.xy.reshape(-1, 2), agent_now, "sqeuclidean").reshape(n, NUM_POSES_PER_NODE, v)
    return np.min(d2, axis=1) <= config.agent_node_radius_m**2 + 1e-9


def _future_targets(
    future: EgoStates | None,
    t_now: float,
    ego_xy: tuple[float, float],
    ego_heading: float,
    g: _Graph,
    node_on_route: npt.NDArray[np.bool_],
    init_route: npt.NDArray[np.float32],
    config: FeatureConfig,
) -> _FutureTargets:
    """Expert future and GT traversal (``future`` None or empty: none; the node sequence then stays at the
    goal state of the most likely route init node, ``init_route``: (N,) its distribution)."""
    n = len(g.sel)
    future_xy = np.zeros((FUTURE_STEPS, 2), np.float32)
    future_valid = np.zeros(FUTURE_STEPS, bool)
    evf = np.zeros(g.s_next.shape, bool)
    node_seq = np.full(FUTURE_STEPS, int(np.argmax(init_route)) + n, np.int64)
    if future is not None and len(future):
        ft = t_now + config.future_step_s * np.arange(1, FUTURE_STEPS + 1, dtype=np.float64)
        f_idx, f_ok = _match_times(future.time_s, ft)
        fi = f_idx[f_ok]
        fxy = to_ego_frame(np.stack([future.x[fi], future.y[fi]], -1), ego_xy, ego_heading)
        if not np.all(np.isfinite(fxy)):
            raise FeatureError("non-finite value in the expert future")
        future_xy[f_ok] = fxy
        future_valid = f_ok
        if len(fi):
            fh = wrap_angle(future.heading[fi] - ego_heading)
            node_seq, evf = _gt_traversal(g, fxy, fh, node_on_route, config)
    return _FutureTargets(future_xy, future_valid, evf, node_seq)


def build_sample(
    map: LaneGraph,  # noqa: A002 - name fixed by the API
    route: Route,
    ego_history: EgoStates,
    agent_history: AgentTracks,
    red_lights: frozenset[str],
    config: FeatureConfig,
    node_cache: MapNodeCache | MapNodes | None = None,
    future: EgoStates | None = None,
) -> PGPSample:
    """Build one PGP sample at the time of the last ``ego_history`` sample.

    Args:
        map: lane graph.
        route: mission route (``on_route_lane_ids`` defines on-route nodes).
        ego_history: (T,) ego states at the 0.1 s buffer, oldest first, last = current (rear axle).
        agent_history: (N, T) agents on the same time axis.
        red_lights: ids of lane connectors whose signal is RED now.
        config: feature parameters.
        node_cache: a :class:`MapNodeCache` (recommended: one per planner / dataset build), a prebuilt
            :class:`MapNodes` of ``map``, or None (the nodes are rebuilt, slow).
        future: expert ego states after the current time (training); fills ``future_xy`` (16 rear-axle
            points at 0.5 s .. 8 s, ego frame), ``future_valid``, ``evf_gt`` and ``node_seq_gt``.

    Raises:
        FeatureError: non-finite history, or no lane node near the ego.
    """
    frames = _history_frames(ego_history, agent_history, config)
    ex, ey, eh = float(ego_history.x[-1]), float(ego_history.y[-1]), float(ego_history.heading[-1])
    ego_xy = (ex, ey)
    nodes = _map_nodes(map, config, node_cache)
    g = _select_graph(nodes, ego_xy, eh, config)
    n = len(g.sel)
    lane_of_node = nodes.lane_index[g.sel]
    red_lane = _lane_mask(nodes.lane_ids, map.lane_index, red_lights)
    node_on_route = _lane_mask(nodes.lane_ids, map.lane_index, route.on_route_lane_ids)[lane_of_node]
    feats = _node_features(g, nodes, red_lane, node_on_route, config)
    init_pgp, init_route = _init_nodes(g, node_on_route, config)
    non_term = (g.edge_type == EDGE_SUCCESSOR) | (g.edge_type == EDGE_PROXIMAL)
    edge_on_route = non_term & node_on_route[np.minimum(g.s_next, n - 1)]
    edge_on_route[:, -1] = True
    target = _target_history(ego_history, frames, ego_xy, eh)
    agent_feats, agent_valid, agent_now = _agent_features(
        agent_history, frames.times, frames.idx, frames.ok, ego_xy, eh, config
    )
    init_route_dist = _uniform(init_route, n)
    fut = _future_targets(future, frames.t_now, ego_xy, eh, g, node_on_route, init_route_dist, config)
    return PGPSample(
        target_history=target,
        target_history_valid=frames.ok.copy(),
        node_feats=feats,
        node_pose_valid=g.valid.copy(),
        agent_feats=agent_feats,
        agent_valid=agent_valid,
        agent_node_valid=_agent_node_valid(g, agent_now, config),
        s_next=g.s_next,
        edge_type=g.edge_type,
        edge_on_route=edge_on_route,
        node_on_route=node_on_route,
        init_node=_uniform(init_pgp, n),
        init_node_on_route=init_route_dist,
        node_lane_ids=tuple(nodes.lane_ids[i] for i in lane_of_node),
        future_xy=fut.xy,
        future_valid=fut.valid,
        evf_gt=fut.evf,
        node_seq_gt=fut.node_seq,
    )


def _agent_features(
    agents: AgentTracks,
    times: FloatArray,
    hist_idx: IntArray,
    hist_ok: npt.NDArray[np.bool_],
    ego_xy: tuple[float, float],
    ego_heading: float,
    config: FeatureConfig,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_], FloatArray]:
    """(V, H, 6) features, (V, H) validity and (V, 2) current ego-frame positions of the kept agents.

    Kept: agents observed now, of type vehicle / pedestrian / bicycle, inside the extent; the nearest
    ``max_vehicles`` vehicles and ``max_vrus`` VRUs, ordered by distance. Rows are time-aligned with the
    target history (row H-1 = now); missing samples are zero and invalid.
    """
    x0, x1, y0, y1 = config.extent
    empty = (np.zeros((0, HISTORY_STEPS, 6), np.float32), np.zeros((0, HISTORY_STEPS), bool), np.zeros((0, 2)))
    if agents.num_agents == 0:
        return empty
    now = agents.valid[:, -1]
    atype = agents.agent_type
    is_veh = atype == int(AgentType.VEHICLE)
    is_vru = (atype == int(AgentType.PEDESTRIAN)) | (atype == int(AgentType.BICYCLE))
    cur = to_ego_frame(np.stack([agents.x[:, -1], agents.y[:, -1]], -1), ego_xy, ego_heading)
    finite = np.all(np.isfinite(cur), axis=1)
    if np.any(now & ~finite):
        raise FeatureError("non-finite agent position in the history")
    cur = np.where(finite[:, None], cur, 0.0)
    inside = (cur[:, 0] >= x0) & (cur[:, 0] <= x1) & (cur[:, 1] >= y0) & (cur[:, 1] <= y1)
    dist = np.hypot(cur[:, 0], cur[:, 1])
    keep_idx = []
    for mask, k in ((is_veh, config.max_vehicles), (is_vru, config.max_vrus)):
        cand = np.flatnonzero(now & inside & mask)
        keep_idx.append(cand[np.argsort(dist[cand], kind="stable")[:k]])
    keep = np.concatenate(keep_idx)
    keep = keep[np.argsort(dist[keep], kind="stable")]
    if len(keep) == 0:
        return empty
    sub = agents.select(keep)
    hi = np.where(hist_ok, hist_idx, 0)
    valid = sub.valid[:, hi] & hist_ok[None, :]
    for name in ("x", "y", "heading", "vx", "vy"):
        arr = getattr(sub, name)[:, hi]
        if not np.all(np.isfinite(arr[valid])):
            raise FeatureError(f"non-finite agent {name} in the history")
    xy = to_ego_frame(np.stack([sub.x[:, hi], sub.y[:, hi]], -1), ego_xy, ego_heading)
    speed_all = np.hypot(np.nan_to_num(sub.vx), np.nan_to_num(sub.vy))
    acc = _finite_diff(speed_all, sub.valid, times, hi)
    yaw_rate = _finite_diff(np.nan_to_num(sub.heading), sub.valid, times, hi, angular=True)
    feats = np.zeros((len(keep), HISTORY_STEPS, 6), np.float32)
    feats[..., 0:2] = xy
    feats[..., 2] = speed_all[:, hi]
    feats[..., 3] = acc
    feats[..., 4] = yaw_rate
    feats[..., 5] = is_vru[keep][:, None]
    feats[~valid] = 0.0
    return feats, valid, cur[keep]


def _gt_traversal(
    g: _Graph, fxy: FloatArray, fh: FloatArray, node_on_route: npt.NDArray[np.bool_], config: FeatureConfig
) -> tuple[IntArray, npt.NDArray[np.bool_]]:
    """GC-PGP ``get_visited_edges``: route-restricted assignment (2 m / pi/8), 1.5 m reassignment.

    The first future pose is always assigned; later poses outside the extent padded by half a node length
    (10 m) are skipped (not a break). Transitions without a connecting edge still advance the sequence.
    """
    n = len(g.sel)
    x0, x1, y0, y1 = config.extent
    pad = NUM_POSES_PER_NODE * config.polyline_resolution_m / 2.0
    evf = np.zeros(g.s_next.shape, bool)
    node_seq = np.zeros(FUTURE_STEPS, np.int64)

    def assign(q: FloatArray, qh: float) -> int:
        dist, yaw_err = _nearest_pose(g.xy, g.heading, g.valid, q, qh)
        return int(_assign(dist, yaw_err, config.gt_distance_m, config.gt_yaw_rad, node_on_route, False)[0])

    cur = assign(fxy[0], float(fh[0]))
    step = 0
    node_seq[0] = cur
    real_edge = (g.edge_type == EDGE_SUCCESSOR) | (g.edge_type == EDGE_PROXIMAL)
    for k in range(1, len(fxy)):
        q = fxy[k]
        if not (x0 - pad <= q[0] <= x1 + pad and y0 - pad <= q[1] <= y1 + pad):
            continue
        d_cur = np.min(np.hypot(*(g.xy[cur][g.valid[cur]] - q).T))
        if d_cur < config.gt_reassign_distance_m:
            continue
        new = assign(q, float(fh[k]))
        if new == cur:
            continue
        evf[cur] |= (g.s_next[cur] == new) & real_edge[cur]
        cur = new
        if step < FUTURE_STEPS - 1:
            step += 1
            node_seq[step] = cur
    node_seq[step + 1 :] = cur + n
    evf[cur, -1] = True
    return node_seq, evf


def sample_from_planner_input(
    initialization: PlannerInitialization,
    current_input: PlannerInput,
    config: FeatureConfig,
    node_cache: MapNodeCache | MapNodes | None = None,
) -> PGPSample:
    """Inference sample for a planner step (no future): :func:`build_sample` on the planner's inputs."""
    return build_sample(
        initialization.map,
        initialization.route,
        current_input.ego_history,
        current_input.agent_history,
        current_input.red_lights,
        config,
        node_cache=node_cache,
    )


def sample_from_scenario(
    scenario: Scenario, iteration: int, config: FeatureConfig, node_cache: MapNodeCache | MapNodes | None = None
) -> PGPSample:
    """Training sample at a scenario iteration: 2 s log history (as the planner sees it) + the expert future.

    Raises:
        FeatureError: see :func:`build_sample`; ValueError for an iteration outside the scenario.
    """
    if not 0 <= iteration < scenario.num_iterations:
        raise ValueError(f"iteration {iteration} outside [0, {scenario.num_iterations})")
    k = scenario.index_of_iteration(iteration)
    k0 = max(0, k - scenario.num_history)
    hist = scenario.ego.slice(slice(k0, k + 1))
    agents = AgentTracks(
        track_id=scenario.agents.track_id,
        agent_type=scenario.agents.agent_type,
        **{
            f: getattr(scenario.agents, f)[:, k0 : k + 1]
            for f in ("x", "y", "heading", "vx", "vy", "length", "width", "valid")
        },
    )
    future = scenario.ego.slice(slice(k + 1, None))
    return build_sample(
        scenario.map,
        scenario.route,
        hist,
        agents,
        scenario.traffic_lights.red_at(k),
        config,
        node_cache=node_cache,
        future=future,
    )


# ============================================================================ augmentation
def flip_sample(sample: PGPSample) -> PGPSample:
    """Mirror a sample about the ego x axis (y -> -y; headings and yaw rates negated; topology unchanged)."""
    th = sample.target_history.copy()
    th[:, 1] *= -1
    th[:, 4] *= -1
    nf = sample.node_feats.copy()
    nf[..., 1] *= -1
    nf[..., 2] *= -1
    af = sample.agent_feats.copy()
    af[..., 1] *= -1
    af[..., 4] *= -1
    fx = sample.future_xy.copy()
    fx[:, 1] *= -1
    kw = {f.name: getattr(sample, f.name) for f in fields(sample)}
    kw.update(target_history=th, node_feats=nf, agent_feats=af, future_xy=fx)
    return PGPSample(**kw)


# ============================================================================ collate
def collate(samples: list[PGPSample]) -> PGPBatch:
    """Pad samples per batch into a :class:`PGPBatch`.

    N = max nodes, E+1 = max edge slots, V = max(1, max agents) in the batch. A sample's non-terminal
    columns keep their positions, its terminal column moves to the last column; terminal / goal indices
    ``n + N_sample`` become ``n + N`` (``s_next``, ``node_seq_gt``). Empty slots point at their source
    (type 0). Padded nodes get a valid self-terminal slot (type 3, ``s_next = n + N``, on route) so no
    softmax row is empty (Q3); ``edge_on_route``'s terminal column is True for every element (not Q10).
    """
    if not samples:
        raise ValueError("collate needs at least one sample")
    f = samples[0].node_feats.shape[2]
    if any(s.node_feats.shape[2] != f for s in samples):
        raise ValueError("all samples of a batch need the same node feature count")
    b = len(samples)
    n_max = max(s.node_feats.shape[0] for s in samples)
    e1 = max(s.s_next.shape[1] for s in samples)
    v_max = max(1, max(s.agent_feats.shape[0] for s in samples))
    P, H = NUM_POSES_PER_NODE, HISTORY_STEPS

    node_feats = np.zeros((b, n_max, P, f), np.float32)
    pose_valid = np.zeros((b, n_max, P), bool)
    agent_feats = np.zeros((b, v_max, H, 6), np.float32)
    agent_valid = np.zeros((b, v_max, H), bool)
    agent_node_valid = np.zeros((b, n_max, v_max), bool)
    ar = np.arange(n_max, dtype=np.int64)
    s_next = np.repeat(np.repeat(ar[None, :, None], e1, axis=2), b, axis=0)
    s_next[:, :, -1] = ar + n_max
    edge_type = np.zeros((b, n_max, e1), np.int64)
    edge_type[:, :, -1] = EDGE_TERMINAL
    edge_on_route = np.zeros((b, n_max, e1), bool)
    edge_on_route[:, :, -1] = True
    evf = np.zeros((b, n_max, e1), bool)
    node_on_route = np.zeros((b, n_max), bool)
    init_node = np.zeros((b, n_max), np.float32)
    init_route = np.zeros((b, n_max), np.float32)
    node_seq = np.zeros((b, FUTURE_STEPS), np.int64)
    for i, s in enumerate(samples):
        n, ee = s.s_next.shape
        v = s.agent_feats.shape[0]
        node_feats[i, :n] = s.node_feats
        pose_valid[i, :n] = s.node_pose_valid
        agent_feats[i, :v] = s.agent_feats
        agent_valid[i, :v] = s.agent_valid
        agent_node_valid[i, :n, :v] = s.agent_node_valid
        k = ee - 1
        s_next[i, :n, :k] = s.s_next[:, :k]
        edge_type[i, :n, :k] = s.edge_type[:, :k]
        edge_on_route[i, :n, :k] = s.edge_on_route[:, :k]
        evf[i, :n, :k] = s.evf_gt[:, :k]
        evf[i, :n, -1] = s.evf_gt[:, -1]
        node_on_route[i, :n] = s.node_on_route
        init_node[i, :n] = s.init_node
        init_route[i, :n] = s.init_node_on_route
        seq = s.node_seq_gt.astype(np.int64)
        node_seq[i] = np.where(seq >= n, seq - n + n_max, seq)

    def t(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a))

    return PGPBatch(
        target_history=t(np.stack([s.target_history for s in samples]).astype(np.float32)),
        target_history_valid=t(np.stack([s.target_history_valid for s in samples]).astype(bool)),
        node_feats=t(node_feats),
        node_pose_valid=t(pose_valid),
        node_valid=t(np.asarray(pose_valid.any(axis=2), bool)),
        agent_feats=t(agent_feats),
        agent_valid=t(agent_valid),
        agent_node_valid=t(agent_node_valid),
        s_next=t(s_next),
        edge_type=t(edge_type),
        edge_on_route=t(edge_on_route),
        node_on_route=t(node_on_route),
        init_node=t(init_node),
        init_node_on_route=t(init_route),
        future_xy=t(np.stack([s.future_xy for s in samples]).astype(np.float32)),
        future_valid=t(np.stack([s.future_valid for s in samples]).astype(bool)),
        evf_gt=t(evf),
        node_seq_gt=t(node_seq),
    )


__all__ = [
    "FEATURE_CODE_VERSION",
    "FeatureConfig",
    "FeatureError",
    "MapNodeCache",
    "MapNodes",
    "build_map_nodes",
    "build_sample",
    "collate",
    "flip_sample",
    "sample_from_planner_input",
    "sample_from_scenario",
    "to_ego_frame",
]
