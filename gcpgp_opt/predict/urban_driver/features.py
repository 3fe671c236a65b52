"""Urban Driver features. Everything is in the **ego rear-axle frame** at the current time (x forward, y left,
headings relative).

Inputs per sample (:class:`UrbanDriverFeatures`, built by :func:`build_features`; boolean masks mean valid):

* **ego** polyline: x, y, heading of the current and ``past_num_poses`` past states (spread evenly over
  ``past_horizon_s`` and rounded to the 0.1 s buffer: 0, 0.4, 0.8, 1.1, 1.5 s ago), newest first,
  zero-padded to 8 features and 20 points;
* **agents**: the ``max_agents`` nearest VEHICLE tracks observed now, each a polyline over the same frames of
  x, y, heading, vx, vy (ego frame), yaw rate, length, width (8 features), newest first, padded to 20 points;
* **map** (``map_radius_m`` around the ego): LANE centrelines (x, y + traffic-light one-hot green / yellow /
  red / unknown; lanes without a signal are "unknown" as in the devkit), LEFT_BOUNDARY, RIGHT_BOUNDARY,
  STOP_LINE and CROSSWALK polygon outlines, ROUTE_LANES (centrelines of lanes in route roadblocks). Each
  element is clipped to the part within the radius (plus one densification step), linearly resampled to 20
  points by arc length and padded to 8 features; the nearest ``max_*`` elements per layer are kept, ordered
  by distance. Default layout 30 + 30 + 30 + 20 + 20 + 30 = 160 map polylines, 191 polylines in total.

Map elements are densified once per map (:class:`MapPolylineCache`); a step is one ``LaneGraph.lanes_near``
STRtree query plus numpy reductions over the densified points (no per-element Python loop).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from gcpgp_opt.maps.lane_graph import LaneGraph, polyline_arclength
from gcpgp_opt.maps.route import Route
from gcpgp_opt.planners.base import PlannerInitialization, PlannerInput
from gcpgp_opt.predict.features import FeatureError, to_ego_frame
from gcpgp_opt.predict.urban_driver.config import (
    FUTURE_STEP_S,
    MAP_LAYERS,
    NUM_FUTURE_POSES,
    PolylineType,
    UrbanDriverFeatureConfig,
)
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.types import (
    AgentTracks,
    AgentType,
    BoolArray,
    EgoStates,
    FloatArray,
    IntArray,
    TrafficLightStatus,
    wrap_angle,
)

_TIME_TOL_S = 0.06
"""[s] tolerance when matching requested frame times to the 0.1 s buffer."""


class UrbanDriverFeatureError(FeatureError):
    """The Urban Driver features cannot be built (empty or inconsistent history, ego off the map ...)."""


@dataclass(frozen=True)
class UrbanDriverFeatures:
    """A batch of B Urban Driver samples (numpy; ``B = 1`` from :func:`build_features`).

    Shapes: A = ``max_agents``, M = ``num_map_polylines``, N = ``num_points``, F = ``feature_dim``.

    Attributes:
        ego: (B, N, F) float32 ego polyline (x [m], y [m], heading [rad], 0 ...), newest first.
        ego_valid: (B, N) bool.
        agents: (B, A, N, F) float32 (x, y [m], heading [rad], vx, vy [m/s], yaw rate [rad/s], length, width [m]).
        agents_valid: (B, A, N) bool.
        map: (B, M, N, F) float32 (x, y [m]; lanes add the green/yellow/red/unknown one-hot in 2..5).
        map_valid: (B, M, N) bool.
        map_types: (M,) int64 :class:`PolylineType` of each map slot.
        target: (B, 16, 3) float32 expert future x, y [m], heading [rad] at 0.5 .. 8 s (zeros at inference).
        target_valid: (B, 16) bool.
    """

    ego: npt.NDArray[np.float32]
    ego_valid: BoolArray
    agents: npt.NDArray[np.float32]
    agents_valid: BoolArray
    map: npt.NDArray[np.float32]
    map_valid: BoolArray
    map_types: IntArray
    target: npt.NDArray[np.float32]
    target_valid: BoolArray

    def __post_init__(self) -> None:
        if self.ego.ndim != 3:
            raise ValueError(f"ego must be (B, N, F), got {self.ego.shape}")
        b, n, f = self.ego.shape
        a = self.agents.shape[1] if self.agents.ndim == 4 else -1
        m = self.map_types.shape[0]
        expect = {
            "ego_valid": (b, n),
            "agents": (b, a, n, f),
            "agents_valid": (b, a, n),
            "map": (b, m, n, f),
            "map_valid": (b, m, n),
            "map_types": (m,),
            "target": (b, NUM_FUTURE_POSES, 3),
            "target_valid": (b, NUM_FUTURE_POSES),
        }
        for name, shape in expect.items():
            arr = getattr(self, name)
            if arr.shape != shape:
                raise ValueError(f"UrbanDriverFeatures.{name}: expected shape {shape}, got {arr.shape}")
        for name in ("ego_valid", "agents_valid", "map_valid", "target_valid"):
            if getattr(self, name).dtype != np.bool_:
                raise ValueError(f"UrbanDriverFeatures.{name} must be bool")
        for name in ("ego", "agents", "map", "target"):
            if getattr(self, name).dtype != np.float32:
                raise ValueError(f"UrbanDriverFeatures.{name} must be float32")
        if b and not np.all(self.ego_valid[:, 0]):
            raise ValueError("UrbanDriverFeatures: the current ego point (index 0) must be valid")

    @property
    def batch_size(self) -> int:
        return int(self.ego.shape[0])

    @property
    def num_polylines(self) -> int:
        return 1 + int(self.agents.shape[1]) + int(self.map_types.shape[0])

    def polyline_types(self) -> IntArray:
        """(1 + A + M,) types: ego, agents, map slots."""
        a = self.agents.shape[1]
        return np.concatenate([[int(PolylineType.EGO)], np.full(a, int(PolylineType.VEHICLE)), self.map_types])

    def select(self, index: npt.ArrayLike) -> UrbanDriverFeatures:
        """Samples ``index`` along B."""
        idx = np.asarray(index)
        kw = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return UrbanDriverFeatures(**{k: (v if k == "map_types" else v[idx]) for k, v in kw.items()})

    @classmethod
    def concatenate(cls, parts: Sequence[UrbanDriverFeatures]) -> UrbanDriverFeatures:
        """Stack batches along B (they must share the polyline layout)."""
        if not parts:
            raise ValueError("nothing to concatenate")
        types = parts[0].map_types
        if any(not np.array_equal(p.map_types, types) for p in parts):
            raise ValueError("cannot concatenate features with different map layouts")
        kw = {
            f.name: np.concatenate([getattr(p, f.name) for p in parts])
            for f in dataclasses.fields(cls)
            if f.name != "map_types"
        }
        return cls(map_types=types, **kw)

    def to_torch(self) -> UrbanDriverBatch:
        return UrbanDriverBatch(
            ego=torch.from_numpy(self.ego),
            ego_valid=torch.from_numpy(self.ego_valid),
            agents=torch.from_numpy(self.agents),
            agents_valid=torch.from_numpy(self.agents_valid),
            map=torch.from_numpy(self.map),
            map_valid=torch.from_numpy(self.map_valid),
            types=torch.from_numpy(self.polyline_types()),
            target=torch.from_numpy(self.target),
            target_valid=torch.from_numpy(self.target_valid),
        )

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write to a compressed ``.npz`` atomically (numpy arrays only)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp.npz")
        np.savez_compressed(tmp, **{f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        os.replace(tmp, p)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> UrbanDriverFeatures:
        with np.load(path, allow_pickle=False) as z:
            return cls(**{f.name: z[f.name] for f in dataclasses.fields(cls)})


@dataclass(frozen=True)
class UrbanDriverBatch:
    """Torch view of :class:`UrbanDriverFeatures` (same shapes; ``types`` is (P,) with P = 1 + A + M)."""

    ego: torch.Tensor
    ego_valid: torch.Tensor
    agents: torch.Tensor
    agents_valid: torch.Tensor
    map: torch.Tensor
    map_valid: torch.Tensor
    types: torch.Tensor
    target: torch.Tensor
    target_valid: torch.Tensor

    @property
    def batch_size(self) -> int:
        return int(self.ego.shape[0])


@dataclass(frozen=True)
class _Layer:
    """Densified polylines of one map layer: element e owns points ``start[e]:start[e+1]``.

    Attributes:
        xy: (Q, 2) [m] densified points (map frame); elem: (Q,) element index; s: (Q,) [m] arc length in the
        element; gs: (Q,) [m] "global" arc length (elements laid end to end with 1 m gaps, so one np.interp
        samples any element); length / offset: (E,) [m].
    """

    xy: FloatArray
    elem: IntArray
    s: FloatArray
    gs: FloatArray
    length: FloatArray
    offset: FloatArray

    @classmethod
    def build(cls, polylines: Sequence[FloatArray], step: float) -> _Layer:
        xs, es, ss = [], [], []
        lengths = np.zeros(len(polylines))
        for e, pl in enumerate(polylines):
            cum = polyline_arclength(pl)
            lengths[e] = cum[-1]
            n = max(int(math.ceil(cum[-1] / step)), 1) + 1
            sq = np.linspace(0.0, cum[-1], n)
            xs.append(np.stack([np.interp(sq, cum, pl[:, 0]), np.interp(sq, cum, pl[:, 1])], -1))
            es.append(np.full(n, e, np.int64))
            ss.append(sq)
        if not polylines:
            z = np.zeros(0)
            return cls(np.zeros((0, 2)), np.zeros(0, np.int64), z, z.copy(), z.copy(), z.copy())
        offset = np.concatenate([[0.0], np.cumsum(lengths + 1.0)[:-1]])
        elem = np.concatenate(es)
        s = np.concatenate(ss)
        return cls(np.concatenate(xs), elem, s, s + offset[elem], lengths, offset)

    def query(
        self, center: FloatArray, radius: float, step: float, allowed: BoolArray | None
    ) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
        """Elements with a point within ``radius`` of ``center`` (and ``allowed``), nearest first.

        Returns (elements (K,), min distance (K,), s_lo (K,), s_hi (K,)): the clipped arc-length interval,
        widened by ``step`` and clamped to the element.
        """
        if len(self.elem) == 0:
            z = np.zeros(0)
            return np.zeros(0, np.int64), z, z, z
        d = np.hypot(self.xy[:, 0] - center[0], self.xy[:, 1] - center[1])
        inside = d <= radius
        if allowed is not None:
            inside &= allowed[self.elem]
        ii = np.flatnonzero(inside)
        if len(ii) == 0:
            z = np.zeros(0)
            return np.zeros(0, np.int64), z, z, z
        e_in = self.elem[ii]
        starts = np.flatnonzero(np.r_[True, e_in[1:] != e_in[:-1]])
        elems = e_in[starts]
        dmin = np.minimum.reduceat(d[ii], starts)
        s_lo = np.maximum(np.minimum.reduceat(self.s[ii], starts) - step, 0.0)
        s_hi = np.minimum(np.maximum.reduceat(self.s[ii], starts) + step, self.length[elems])
        order = np.argsort(dmin, kind="stable")
        return elems[order], dmin[order], s_lo[order], s_hi[order]

    def sample(self, elems: IntArray, s_lo: FloatArray, s_hi: FloatArray, num_points: int) -> FloatArray:
        """(K, num_points, 2) [m] points evenly spaced by arc length on [s_lo, s_hi] of each element."""
        u = np.linspace(0.0, 1.0, num_points)
        q = self.offset[elems][:, None] + s_lo[:, None] + (s_hi - s_lo)[:, None] * u[None, :]
        return np.stack([np.interp(q, self.gs, self.xy[:, 0]), np.interp(q, self.gs, self.xy[:, 1])], -1)


def _ring(poly: Any) -> FloatArray:
    return np.asarray(poly.exterior.coords, np.float64)[:, :2]


@dataclass(frozen=True)
class MapPolylineCache:
    """Per-map densified layers (built once per map; see the module docstring).

    Attributes:
        map_id: the map's id; num_lanes: its lane count (both checked against the map at query time).
        lane_ids: lane ids in ``LaneGraph.lane_ids`` order (the element index of the three lane layers).
        roadblock_ids: (E,) roadblock id of each lane.
        signalised: (E,) bool, lane carries a traffic light.
        center / left / right / stop / crosswalk: the layers.
    """

    map_id: str
    num_lanes: int
    lane_ids: tuple[str, ...]
    roadblock_ids: npt.NDArray[np.str_]
    signalised: BoolArray
    center: _Layer
    left: _Layer
    right: _Layer
    stop: _Layer
    crosswalk: _Layer

    @classmethod
    def build(cls, graph: LaneGraph, step: float) -> MapPolylineCache:
        lanes = [graph.lanes[lid] for lid in graph.lane_ids]
        return cls(
            map_id=graph.map_id,
            num_lanes=len(lanes),
            lane_ids=graph.lane_ids,
            roadblock_ids=np.array([lane.roadblock_id for lane in lanes], dtype=np.str_),
            signalised=np.array([lane.has_traffic_light for lane in lanes], bool),
            center=_Layer.build([lane.centerline for lane in lanes], step),
            left=_Layer.build([lane.left_boundary for lane in lanes], step),
            right=_Layer.build([lane.right_boundary for lane in lanes], step),
            stop=_Layer.build([_ring(sl.polygon) for sl in graph.stop_lines], step),
            crosswalk=_Layer.build([_ring(cw.polygon) for cw in graph.crosswalks], step),
        )


def _frame_indices(times: FloatArray, targets: FloatArray) -> tuple[IntArray, BoolArray]:
    """Index of the buffer sample nearest to each target time and whether it is within tolerance."""
    hi = np.clip(np.searchsorted(times, targets), 0, len(times) - 1)
    lo = np.clip(hi - 1, 0, len(times) - 1)
    idx = np.where(np.abs(times[lo] - targets) <= np.abs(times[hi] - targets), lo, hi)
    return idx.astype(np.int64), np.abs(times[idx] - targets) <= _TIME_TOL_S


def _yaw_rate(heading: FloatArray, valid: BoolArray, times: FloatArray, idx: IntArray) -> FloatArray:
    """(V, K) [rad/s] heading rate at buffer columns ``idx``: mean of the valid one-sided differences."""
    t_len = heading.shape[1]
    if t_len < 2:
        return np.zeros((heading.shape[0], len(idx)))
    dt = np.diff(times)
    ok = valid[:, 1:] & valid[:, :-1] & (dt > 1e-6)[None, :]
    rate = np.where(ok, wrap_angle(np.diff(heading, axis=1)) / np.where(dt > 1e-6, dt, 1.0)[None, :], 0.0)
    back, fwd = np.clip(idx - 1, 0, t_len - 2), np.clip(idx, 0, t_len - 2)
    ok_b = ok[:, back] & (idx >= 1)[None, :]
    ok_f = ok[:, fwd] & (idx <= t_len - 2)[None, :]
    num = ok_b.astype(np.float64) + ok_f
    total = np.where(ok_b, rate[:, back], 0.0) + np.where(ok_f, rate[:, fwd], 0.0)
    return np.where(num > 0, total / np.maximum(num, 1.0), 0.0)


def _lane_status(graph: LaneGraph, traffic_lights: dict[str, TrafficLightStatus]) -> IntArray:
    """(E,) status code per lane: the signal's status, UNKNOWN for lanes without a reported signal."""
    status = np.full(len(graph.lanes), int(TrafficLightStatus.UNKNOWN), np.int64)
    known = [(graph.lane_index[lid], int(st)) for lid, st in traffic_lights.items() if lid in graph.lane_index]
    if known:
        idx, codes = zip(*known, strict=True)
        status[list(idx)] = codes
    return status


@dataclass(frozen=True)
class _SampleFrame:
    """Where and when one sample is taken.

    Attributes:
        origin: (2,) [m] the ego rear axle now (map frame): the origin of the ego frame.
        heading: [rad] the ego heading now (the ego frame's x axis).
        times: (T,) [s] the history's buffer times, oldest first.
        t_now: [s] the current time.
        fidx: (K,) buffer sample nearest to each polyline frame time (newest first).
        fok: (K,) True where that sample is within the time tolerance.
    """

    origin: FloatArray
    heading: float
    times: FloatArray
    t_now: float
    fidx: IntArray
    fok: BoolArray

    def __post_init__(self) -> None:
        if self.origin.shape != (2,):
            raise ValueError("_SampleFrame.origin must have shape (2,)")
        if self.fidx.shape != self.fok.shape or self.fidx.ndim != 1:
            raise ValueError("_SampleFrame: fidx and fok must be (K,)")


def _sample_frame(ego_history: EgoStates, agent_history: AgentTracks, config: UrbanDriverFeatureConfig) -> _SampleFrame:
    """The frame of a sample at the last ``ego_history`` state; raises :class:`UrbanDriverFeatureError` for an
    empty history, histories on different time axes or time stamps that are not finite and increasing."""
    if len(ego_history) == 0:
        raise UrbanDriverFeatureError("empty ego history")
    if agent_history.num_steps != len(ego_history):
        raise UrbanDriverFeatureError("agent and ego histories must share the time axis")
    times = ego_history.time_s
    if not np.all(np.isfinite(times)) or (len(times) > 1 and np.any(np.diff(times) <= 0)):
        raise UrbanDriverFeatureError("ego history time stamps must be finite and increasing")
    ex, ey, eh = float(ego_history.x[-1]), float(ego_history.y[-1]), float(ego_history.heading[-1])
    t_now = float(times[-1])
    fidx, fok = _frame_indices(times, t_now + config.frame_offsets_s)
    return _SampleFrame(np.array([ex, ey]), eh, times, t_now, fidx, fok)


def _ego_polyline(
    ego_history: EgoStates, frame: _SampleFrame, config: UrbanDriverFeatureConfig
) -> tuple[npt.NDArray[np.float32], BoolArray]:
    """(1, N, F) ego polyline (x, y [m], heading [rad], newest first) and (1, N) validity."""
    fidx, fok, eh = frame.fidx, frame.fok, frame.heading
    k = len(fidx)
    ego = np.zeros((1, config.num_points, config.feature_dim), np.float32)
    ego_valid = np.zeros((1, config.num_points), bool)
    ego[0, :k, 0:2] = to_ego_frame(np.stack([ego_history.x[fidx], ego_history.y[fidx]], -1), frame.origin, eh)
    ego[0, :k, 2] = wrap_angle(ego_history.heading[fidx] - eh)
    ego_valid[0, :k] = fok
    ego[0, :k][~fok] = 0.0
    return ego, ego_valid


def _agent_polylines(
    agent_history: AgentTracks, frame: _SampleFrame, config: UrbanDriverFeatureConfig
) -> tuple[npt.NDArray[np.float32], BoolArray]:
    """(1, A, N, F) polylines of the ``max_agents`` nearest VEHICLE tracks observed now (x, y [m], heading
    [rad], vx, vy [m/s], yaw rate [rad/s], length, width [m]; ego frame, newest first) and (1, A, N) validity."""
    n_a = config.max_agents
    agents = np.zeros((1, n_a, config.num_points, config.feature_dim), np.float32)
    agents_valid = np.zeros((1, n_a, config.num_points), bool)
    now = agent_history.valid[:, -1] & (agent_history.agent_type == int(AgentType.VEHICLE))
    cand = np.flatnonzero(now) if agent_history.num_agents and n_a else np.zeros(0, np.int64)
    if not len(cand):
        return agents, agents_valid
    fidx, fok, eh = frame.fidx, frame.fok, frame.heading
    ex, ey = frame.origin
    dist = np.hypot(agent_history.x[cand, -1] - ex, agent_history.y[cand, -1] - ey)
    keep = cand[np.argsort(dist, kind="stable")[:n_a]]
    sub = agent_history.select(keep)
    v = sub.valid[:, fidx] & fok[None, :]
    xy = to_ego_frame(np.stack([sub.x[:, fidx], sub.y[:, fidx]], -1), frame.origin, eh)
    c, s = np.cos(eh), np.sin(eh)
    vx, vy = sub.vx[:, fidx], sub.vy[:, fidx]
    feats = np.stack(
        [
            xy[..., 0],
            xy[..., 1],
            wrap_angle(sub.heading[:, fidx] - eh),
            c * vx + s * vy,
            -s * vx + c * vy,
            _yaw_rate(np.nan_to_num(sub.heading), sub.valid, frame.times, fidx),
            sub.length[:, fidx],
            sub.width[:, fidx],
        ],
        -1,
    )
    feats = np.where(v[..., None], np.nan_to_num(feats), 0.0)
    agents[0, : len(keep), : len(fidx), :8] = feats
    agents_valid[0, : len(keep), : len(fidx)] = v
    return agents, agents_valid


def _map_polylines(
    graph: LaneGraph,
    route: Route,
    traffic_lights: dict[str, TrafficLightStatus],
    cache: MapPolylineCache,
    frame: _SampleFrame,
    config: UrbanDriverFeatureConfig,
) -> tuple[npt.NDArray[np.float32], BoolArray]:
    """(1, M, N, F) map polylines within ``map_radius_m`` (layer by layer, nearest first; lanes with the
    traffic-light one-hot) and (1, M, N) validity; raises :class:`UrbanDriverFeatureError` off the map."""
    n_pts = config.num_points
    map_feats = np.zeros((1, config.num_map_polylines, n_pts, config.feature_dim), np.float32)
    map_valid = np.zeros((1, config.num_map_polylines, n_pts), bool)
    near = graph.lanes_near(frame.origin, config.map_radius_m)  # STRtree prefilter of the lane layers
    lane_ok = np.zeros(cache.num_lanes, bool)
    lane_ok[[graph.lane_index[lid] for lid in near]] = True
    if not lane_ok.any():
        raise UrbanDriverFeatureError(f"no lane within {config.map_radius_m:g} m of the ego (off the map)")
    on_route = lane_ok & np.isin(cache.roadblock_ids, np.array(route.roadblock_ids, dtype=np.str_))
    status = _lane_status(graph, traffic_lights)
    layers: tuple[tuple[_Layer, BoolArray | None], ...] = (
        (cache.center, lane_ok),
        (cache.left, lane_ok),
        (cache.right, lane_ok),
        (cache.stop, None),
        (cache.crosswalk, None),
        (cache.center, on_route),
    )
    start = 0
    r, step = config.map_radius_m, config.densify_step_m
    for li, ((layer, allowed), size) in enumerate(zip(layers, config.layer_sizes, strict=True)):
        elems, _, s_lo, s_hi = layer.query(frame.origin, r, step, allowed)
        elems, s_lo, s_hi = elems[:size], s_lo[:size], s_hi[:size]
        n_e = len(elems)
        if n_e:
            pts = to_ego_frame(layer.sample(elems, s_lo, s_hi, n_pts), frame.origin, frame.heading)
            map_feats[0, start : start + n_e, :, 0:2] = pts
            if MAP_LAYERS[li] == PolylineType.LANE:
                map_feats[0, start : start + n_e, :, 2:6] = np.eye(4, dtype=np.float32)[status[elems]][:, None, :]
            map_valid[0, start : start + n_e] = True
        start += size
    return map_feats, map_valid


def _expert_target(future: EgoStates | None, frame: _SampleFrame) -> tuple[npt.NDArray[np.float32], BoolArray]:
    """(1, 16, 3) expert future x, y [m], heading [rad] at 0.5 .. 8 s (ego frame) and (1, 16) validity; zeros
    without a future."""
    target = np.zeros((1, NUM_FUTURE_POSES, 3), np.float32)
    target_valid = np.zeros((1, NUM_FUTURE_POSES), bool)
    if future is not None and len(future):
        ft = frame.t_now + FUTURE_STEP_S * np.arange(1, NUM_FUTURE_POSES + 1, dtype=np.float64)
        idx, ok = _frame_indices(future.time_s, ft)
        target[0, :, 0:2] = to_ego_frame(np.stack([future.x[idx], future.y[idx]], -1), frame.origin, frame.heading)
        target[0, :, 2] = wrap_angle(future.heading[idx] - frame.heading)
        target[0][~ok] = 0.0
        target_valid[0] = ok
    return target, target_valid


def build_features(
    graph: LaneGraph,
    route: Route,
    ego_history: EgoStates,
    agent_history: AgentTracks,
    traffic_lights: dict[str, TrafficLightStatus],
    config: UrbanDriverFeatureConfig,
    cache: MapPolylineCache | None = None,
    future: EgoStates | None = None,
) -> UrbanDriverFeatures:
    """One sample (B = 1) at the time of the last ``ego_history`` state.

    Args:
        graph: lane graph; route: mission route (its roadblocks define ROUTE_LANES).
        ego_history: (T,) ego states (rear axle) on the 0.1 s buffer, oldest first, last = now.
        agent_history: (N, T) agents on the same time axis.
        traffic_lights: connector id -> current status.
        config: feature parameters.
        cache: :class:`MapPolylineCache` of ``graph`` (recommended: one per planner / scenario); None rebuilds.
        future: expert ego states after now (training): fills ``target`` / ``target_valid``.

    Raises:
        UrbanDriverFeatureError: empty or non-finite history, histories on different time axes, a cache of
            another map, or no lane within ``map_radius_m`` of the ego.
    """
    frame = _sample_frame(ego_history, agent_history, config)
    if cache is None:
        cache = MapPolylineCache.build(graph, config.densify_step_m)
    elif cache.map_id != graph.map_id or cache.num_lanes != len(graph.lanes):
        raise UrbanDriverFeatureError(f"map cache of {cache.map_id!r} does not belong to map {graph.map_id!r}")
    ego, ego_valid = _ego_polyline(ego_history, frame, config)
    agents, agents_valid = _agent_polylines(agent_history, frame, config)
    map_feats, map_valid = _map_polylines(graph, route, traffic_lights, cache, frame, config)
    target, target_valid = _expert_target(future, frame)
    return UrbanDriverFeatures(
        ego=ego,
        ego_valid=ego_valid,
        agents=agents,
        agents_valid=agents_valid,
        map=map_feats,
        map_valid=map_valid,
        map_types=config.map_types,
        target=target,
        target_valid=target_valid,
    )


def features_from_planner_input(
    initialization: PlannerInitialization,
    current_input: PlannerInput,
    config: UrbanDriverFeatureConfig,
    cache: MapPolylineCache | None = None,
) -> UrbanDriverFeatures:
    """Inference sample for a planner step (see :func:`build_features`)."""
    return build_features(
        initialization.map,
        initialization.route,
        current_input.ego_history,
        current_input.agent_history,
        current_input.traffic_lights,
        config,
        cache=cache,
    )


def features_from_scenario(
    scenario: Scenario, iteration: int, config: UrbanDriverFeatureConfig, cache: MapPolylineCache | None = None
) -> UrbanDriverFeatures:
    """Training sample at a scenario iteration: the 2 s log history the planner would see + the expert future."""
    if not 0 <= iteration < scenario.num_iterations:
        raise ValueError(f"iteration {iteration} outside [0, {scenario.num_iterations})")
    k = scenario.index_of_iteration(iteration)
    k0 = max(0, k - scenario.num_history)
    sl = slice(k0, k + 1)
    agents = AgentTracks(
        track_id=scenario.agents.track_id,
        agent_type=scenario.agents.agent_type,
        **{
            f: getattr(scenario.agents, f)[:, sl] for f in ("x", "y", "heading", "vx", "vy", "length", "width", "valid")
        },
    )
    return build_features(
        scenario.map,
        scenario.route,
        scenario.ego.slice(sl),
        agents,
        scenario.traffic_lights.at(k),
        config,
        cache=cache,
        future=scenario.ego.slice(slice(k + 1, None)),
    )
