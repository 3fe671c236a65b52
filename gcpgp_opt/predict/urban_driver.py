"""Urban Driver (nuplan-devkit's open-loop imitation model): features, network, loss, training, planner.

Reference: ``nuplan_benchmark.md`` §5 (``urban_driver_open_loop_model{,_utils}.py`` and its YAML). Everything
is expressed in the **ego rear-axle frame** at the current time (x forward, y left, headings relative).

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

Network (:class:`UrbanDriverModel`, batched; no per-sample Python loop): Linear(8 -> d) point embedding
+ sinusoidal positional encoding over the point index; ``num_subgraph_layers`` PointNet layers (Linear(d -> d,
no bias) + LayerNorm + ReLU, masked max-pool over points, concatenation, Linear(2d -> d)); masked max-pool
-> one vector per polyline; L2-normalise x sqrt(d); a learnt type embedding (11 types) added to the keys;
one multi-head attention with the ego polyline as the only query over all valid polylines; MLP d -> h -> h
-> 48 (ReLU) -> 16 poses x (x, y, heading) at 0.5 s (8 s), x and y times a fixed ``xy_scale_m``. Only
polylines with a valid point are pushed through the subgraph, and ego/agents and map polylines are run
separately with the point axis trimmed to the last valid point, which changes nothing numerically (the
layers are point-wise except for the masked pools) but saves most of the padding work.

Parameter count P(d, h) = 13 d^2 + 33 d + d h + h^2 + 50 h + 48:

===================  =====  =====  ==========
preset               d      h      parameters
===================  =====  =====  ==========
urban-driver         256    1024   2,222,384   (the devkit's model)
urban-driver-520k    128    468      519,592
urban-driver-150k    64     256      150,128
===================  =====  =====  ==========

Loss (:func:`imitation_loss`): masked mean of the squared (``l2``) or absolute (``l1``) x/y error plus the
absolute wrapped heading error (the devkit's ImitationObjective is MSE on xy + L1 on heading), optimised by
AdamW (weight decay) with a cosine learning-rate decay; agent dropout as augmentation (the devkit's
kinematic-history perturbation is not implemented).

Training entry point::

    python -m gcpgp_opt.predict.urban_driver train --preset urban-driver-150k --suite synthetic-diverse \\
        --num-scenarios 300 --seed 1000 --max-steps 600 --eval-every 100 --time-limit-s 470 \\
        --out checkpoints/urban-driver-150k [--suite-dir <frozen suite folder>]
    python -m gcpgp_opt.predict.urban_driver params      # parameter counts of the presets

Planner (:class:`UrbanDriverPlanner`, registered as ``urban-driver``, ``urban-driver-520k``,
``urban-driver-150k``): the predicted x/y are taken to the map frame and converted like the PGP planners
(:func:`gcpgp_opt.predict.planners.mode_to_trajectory`: current state prepended, spline through the
waypoints, heading/speed from the spline, 0.1 s, >= 8 s; the predicted headings are trained but not used).
A :class:`UrbanDriverFeatureError` or a model failure gives the braking trajectory along the route lane
(``stop_trajectory``), counted as ``fallback.features`` / ``fallback.model`` in
:meth:`UrbanDriverPlanner.step_report`.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import hashlib
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from gcpgp_opt.maps.lane_graph import LaneGraph, polyline_arclength
from gcpgp_opt.maps.route import Route
from gcpgp_opt.planners.base import AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.predict.checkpoint import CheckpointError, CheckpointMeta, read_checkpoint_payload
from gcpgp_opt.predict.features import FeatureError, to_ego_frame
from gcpgp_opt.predict.planners import (
    CHECKPOINT_DIR,
    MODE_TIMES_S,
    _route_polyline,
    _torch_threads,
    ego_to_map,
    mode_to_trajectory,
    stop_trajectory,
)
from gcpgp_opt.provenance import git_commit
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.types import (
    DT_S,
    AgentTracks,
    AgentType,
    BoolArray,
    EgoStates,
    FloatArray,
    IntArray,
    TrafficLightStatus,
    Trajectory,
    wrap_angle,
)

FEATURE_CODE_VERSION = "urban-driver-features-v2"
"""Bump whenever the feature computation changes (invalidates caches and checkpoints)."""

CHECKPOINT_FORMAT = "gcpgp-opt-urban-driver-checkpoint-v1"

NUM_FUTURE_POSES = 16
FUTURE_STEP_S = 0.5
NUM_POLYLINE_TYPES = 11
_TIME_TOL_S = 0.06
"""[s] tolerance when matching requested frame times to the 0.1 s buffer."""


class UrbanDriverFeatureError(FeatureError):
    """The Urban Driver features cannot be built (empty or inconsistent history, ego off the map ...)."""


class PolylineType(enum.IntEnum):
    """Polyline types (index into the type embedding; 11 entries like the devkit's table)."""

    EGO = 0
    VEHICLE = 1
    PEDESTRIAN = 2  # reserved (the devkit config uses VEHICLE agents only)
    BICYCLE = 3  # reserved
    LANE = 4
    LEFT_BOUNDARY = 5
    RIGHT_BOUNDARY = 6
    STOP_LINE = 7
    CROSSWALK = 8
    ROUTE_LANES = 9
    UNUSED = 10  # reserved


MAP_LAYERS: tuple[PolylineType, ...] = (
    PolylineType.LANE,
    PolylineType.LEFT_BOUNDARY,
    PolylineType.RIGHT_BOUNDARY,
    PolylineType.STOP_LINE,
    PolylineType.CROSSWALK,
    PolylineType.ROUTE_LANES,
)
"""Order of the map layers in the map polyline axis."""


# ============================================================================ configs
@dataclass(frozen=True)
class UrbanDriverFeatureConfig:
    """Feature parameters (defaults: ``urban_driver_open_loop_model.yaml``).

    Attributes:
        max_agents: VEHICLE polylines (nearest first).
        past_num_poses: past frames besides the current one.
        past_horizon_s: [s] time span of the past frames.
        map_radius_m: [m] map query radius around the ego rear axle.
        max_lanes / max_left_boundaries / max_right_boundaries / max_stop_lines / max_crosswalks /
            max_route_lanes: polylines per map layer.
        num_points: points per polyline.
        feature_dim: features per point.
        densify_step_m: [m] spacing of the densified map points used for clipping to the radius.
    """

    max_agents: int = 30
    past_num_poses: int = 4
    past_horizon_s: float = 1.5
    map_radius_m: float = 35.0
    max_lanes: int = 30
    max_left_boundaries: int = 30
    max_right_boundaries: int = 30
    max_stop_lines: int = 20
    max_crosswalks: int = 20
    max_route_lanes: int = 30
    num_points: int = 20
    feature_dim: int = 8
    densify_step_m: float = 0.5

    def __post_init__(self) -> None:
        for name in (
            "max_agents",
            "max_lanes",
            "max_left_boundaries",
            "max_right_boundaries",
            "max_stop_lines",
            "max_crosswalks",
            "max_route_lanes",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"UrbanDriverFeatureConfig.{name} must be >= 0")
        if self.past_num_poses < 0 or self.past_num_poses + 1 > self.num_points:
            raise ValueError("UrbanDriverFeatureConfig: need 0 <= past_num_poses < num_points")
        if self.past_num_poses and not self.past_horizon_s > 0:
            raise ValueError("UrbanDriverFeatureConfig.past_horizon_s must be positive")
        if not (self.map_radius_m > 0 and self.densify_step_m > 0):
            raise ValueError("UrbanDriverFeatureConfig: map_radius_m and densify_step_m must be positive")
        if self.num_points < 2:
            raise ValueError("UrbanDriverFeatureConfig.num_points must be >= 2")
        if self.feature_dim < 8:
            raise ValueError("UrbanDriverFeatureConfig.feature_dim must be >= 8 (agent features)")

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """Polylines per map layer, in :data:`MAP_LAYERS` order."""
        return (
            self.max_lanes,
            self.max_left_boundaries,
            self.max_right_boundaries,
            self.max_stop_lines,
            self.max_crosswalks,
            self.max_route_lanes,
        )

    @property
    def num_map_polylines(self) -> int:
        return int(sum(self.layer_sizes))

    @property
    def map_types(self) -> IntArray:
        """(M,) :class:`PolylineType` of every map polyline slot."""
        return np.repeat(np.array([int(t) for t in MAP_LAYERS], np.int64), self.layer_sizes)

    @property
    def frame_offsets_s(self) -> FloatArray:
        """(past_num_poses + 1,) [s] frame times relative to now, newest first, on the 0.1 s buffer grid.

        Evenly spread over ``past_horizon_s`` and rounded to the grid (defaults: 0, -0.4, -0.8, -1.1, -1.5 s),
        so no frame is a tie between two buffer samples.
        """
        if self.past_num_poses == 0:
            return np.zeros(1)
        raw = np.arange(self.past_num_poses + 1, dtype=np.float64) * (self.past_horizon_s / self.past_num_poses)
        return -np.round(raw / DT_S) * DT_S

    @property
    def feature_version(self) -> str:
        """Hash of the feature code version and these parameters."""
        payload = json.dumps({"code": FEATURE_CODE_VERSION, **dataclasses.asdict(self)}, sort_keys=True)
        return f"{FEATURE_CODE_VERSION}-{hashlib.sha1(payload.encode()).hexdigest()[:10]}"


@dataclass(frozen=True)
class UrbanDriverConfig:
    """Network hyper-parameters (defaults: the devkit's 2.2 M-parameter model).

    Attributes:
        embedding_dim: d, point / polyline embedding size (local and global).
        mlp_hidden: h, hidden width of the two hidden layers of the output MLP.
        num_subgraph_layers: PointNet layers of the local subgraph.
        num_heads: attention heads (must divide ``embedding_dim``).
        dropout: attention dropout (0 in the devkit).
        feature_dim: features per input point.
        num_future_poses: predicted poses (0.5 s apart).
        num_types: size of the type-embedding table.
        xy_scale_m: [m] fixed factor on the predicted x and y (the last layer starts at O(1) outputs while the
            targets reach ~80 m; a constant scale, no parameters, lets a short CPU budget converge).
    """

    embedding_dim: int = 256
    mlp_hidden: int = 1024
    num_subgraph_layers: int = 3
    num_heads: int = 8
    dropout: float = 0.0
    feature_dim: int = 8
    num_future_poses: int = NUM_FUTURE_POSES
    num_types: int = NUM_POLYLINE_TYPES
    xy_scale_m: float = 10.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.xy_scale_m) and self.xy_scale_m > 0):
            raise ValueError("UrbanDriverConfig.xy_scale_m must be positive")
        for name in ("embedding_dim", "mlp_hidden", "num_subgraph_layers", "num_heads", "feature_dim"):
            if getattr(self, name) < 1:
                raise ValueError(f"UrbanDriverConfig.{name} must be >= 1")
        if self.embedding_dim % self.num_heads:
            raise ValueError("UrbanDriverConfig.num_heads must divide embedding_dim")
        if self.embedding_dim % 2:
            raise ValueError("UrbanDriverConfig.embedding_dim must be even (sinusoidal encoding)")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError("UrbanDriverConfig.dropout must be in [0, 1)")
        if self.num_future_poses != NUM_FUTURE_POSES:
            raise ValueError(f"UrbanDriverConfig.num_future_poses must be {NUM_FUTURE_POSES} (0.5 s over 8 s)")
        if self.num_types < NUM_POLYLINE_TYPES:
            raise ValueError(f"UrbanDriverConfig.num_types must be >= {NUM_POLYLINE_TYPES}")

    @property
    def expected_parameters(self) -> int:
        """Trainable parameters from the layer shapes (= ``count_parameters(UrbanDriverModel(self))``)."""
        d, h, f, n_l = self.embedding_dim, self.mlp_hidden, self.feature_dim, self.num_subgraph_layers
        embed = f * d + d
        types = self.num_types * d
        subgraph = n_l * (d * d + 2 * d + 2 * d * d + d)
        mha = 4 * d * d + 4 * d
        out = 3 * self.num_future_poses
        mlp = d * h + h + h * h + h + h * out + out
        return embed + types + subgraph + mha + mlp


PRESETS: dict[str, UrbanDriverConfig] = {
    "urban-driver": UrbanDriverConfig(),
    "urban-driver-520k": UrbanDriverConfig(embedding_dim=128, mlp_hidden=468),
    "urban-driver-150k": UrbanDriverConfig(embedding_dim=64, mlp_hidden=256),
}
"""Registry name -> network config (parameter counts in the module docstring)."""


# ============================================================================ features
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
    if len(ego_history) == 0:
        raise UrbanDriverFeatureError("empty ego history")
    if agent_history.num_steps != len(ego_history):
        raise UrbanDriverFeatureError("agent and ego histories must share the time axis")
    times = ego_history.time_s
    if not np.all(np.isfinite(times)) or (len(times) > 1 and np.any(np.diff(times) <= 0)):
        raise UrbanDriverFeatureError("ego history time stamps must be finite and increasing")
    if cache is None:
        cache = MapPolylineCache.build(graph, config.densify_step_m)
    elif cache.map_id != graph.map_id or cache.num_lanes != len(graph.lanes):
        raise UrbanDriverFeatureError(f"map cache of {cache.map_id!r} does not belong to map {graph.map_id!r}")
    n_pts, n_f = config.num_points, config.feature_dim
    ex, ey, eh = float(ego_history.x[-1]), float(ego_history.y[-1]), float(ego_history.heading[-1])
    origin = np.array([ex, ey])
    t_now = float(times[-1])
    fidx, fok = _frame_indices(times, t_now + config.frame_offsets_s)
    k = len(fidx)

    # ---- ego polyline (newest first)
    ego = np.zeros((1, n_pts, n_f), np.float32)
    ego_valid = np.zeros((1, n_pts), bool)
    exy = to_ego_frame(np.stack([ego_history.x[fidx], ego_history.y[fidx]], -1), origin, eh)
    ego[0, :k, 0:2] = exy
    ego[0, :k, 2] = wrap_angle(ego_history.heading[fidx] - eh)
    ego_valid[0, :k] = fok
    ego[0, :k][~fok] = 0.0

    # ---- agents: nearest VEHICLE tracks observed now
    n_a = config.max_agents
    agents = np.zeros((1, n_a, n_pts, n_f), np.float32)
    agents_valid = np.zeros((1, n_a, n_pts), bool)
    if agent_history.num_agents and n_a:
        now = agent_history.valid[:, -1] & (agent_history.agent_type == int(AgentType.VEHICLE))
        cand = np.flatnonzero(now)
        if len(cand):
            dist = np.hypot(agent_history.x[cand, -1] - ex, agent_history.y[cand, -1] - ey)
            keep = cand[np.argsort(dist, kind="stable")[:n_a]]
            sub = agent_history.select(keep)
            v = sub.valid[:, fidx] & fok[None, :]
            xy = to_ego_frame(np.stack([sub.x[:, fidx], sub.y[:, fidx]], -1), origin, eh)
            c, s = np.cos(eh), np.sin(eh)
            vx, vy = sub.vx[:, fidx], sub.vy[:, fidx]
            feats = np.stack(
                [
                    xy[..., 0],
                    xy[..., 1],
                    wrap_angle(sub.heading[:, fidx] - eh),
                    c * vx + s * vy,
                    -s * vx + c * vy,
                    _yaw_rate(np.nan_to_num(sub.heading), sub.valid, times, fidx),
                    sub.length[:, fidx],
                    sub.width[:, fidx],
                ],
                -1,
            )
            feats = np.where(v[..., None], np.nan_to_num(feats), 0.0)
            agents[0, : len(keep), :k, :8] = feats
            agents_valid[0, : len(keep), :k] = v

    # ---- map layers
    m_total = config.num_map_polylines
    map_feats = np.zeros((1, m_total, n_pts, n_f), np.float32)
    map_valid = np.zeros((1, m_total, n_pts), bool)
    near = graph.lanes_near(origin, config.map_radius_m)  # STRtree prefilter of the lane layers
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
        elems, _, s_lo, s_hi = layer.query(origin, r, step, allowed)
        elems, s_lo, s_hi = elems[:size], s_lo[:size], s_hi[:size]
        n_e = len(elems)
        if n_e:
            pts = to_ego_frame(layer.sample(elems, s_lo, s_hi, n_pts), origin, eh)
            map_feats[0, start : start + n_e, :, 0:2] = pts
            if MAP_LAYERS[li] == PolylineType.LANE:
                map_feats[0, start : start + n_e, :, 2:6] = np.eye(4, dtype=np.float32)[status[elems]][:, None, :]
            map_valid[0, start : start + n_e] = True
        start += size

    # ---- expert future
    target = np.zeros((1, NUM_FUTURE_POSES, 3), np.float32)
    target_valid = np.zeros((1, NUM_FUTURE_POSES), bool)
    if future is not None and len(future):
        ft = t_now + FUTURE_STEP_S * np.arange(1, NUM_FUTURE_POSES + 1, dtype=np.float64)
        idx, ok = _frame_indices(future.time_s, ft)
        target[0, :, 0:2] = to_ego_frame(np.stack([future.x[idx], future.y[idx]], -1), origin, eh)
        target[0, :, 2] = wrap_angle(future.heading[idx] - eh)
        target[0][~ok] = 0.0
        target_valid[0] = ok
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


# ============================================================================ network
def sinusoidal_encoding(num_positions: int, dim: int) -> torch.Tensor:
    """(num_positions, dim) transformer sinusoidal encoding (sin on even, cos on odd channels)."""
    pos = torch.arange(num_positions, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    pe = torch.zeros(num_positions, dim)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


class SubGraphLayer(nn.Module):
    """PointNet layer: Linear(d, d, no bias) + LayerNorm + ReLU, masked max-pool, concat, Linear(2d, d)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(dim, dim, bias=False), nn.LayerNorm(dim), nn.ReLU())
        self.linear_remove = nn.Linear(2 * dim, dim)

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """x: (M, N, d), valid: (M, N) bool with >= 1 valid point per row -> (M, N, d)."""
        x = self.mlp(x)
        pooled = x.masked_fill(~valid[..., None], float("-inf")).amax(dim=1, keepdim=True)
        return self.linear_remove(torch.cat([x, pooled.expand_as(x)], dim=-1))


class LocalSubGraph(nn.Module):
    """Point embedding + positional encoding + PointNet layers + masked max-pool: (M, N, F) -> (M, d)."""

    pos_enc: torch.Tensor

    def __init__(self, cfg: UrbanDriverConfig, max_points: int = 64) -> None:
        super().__init__()
        self.embed = nn.Linear(cfg.feature_dim, cfg.embedding_dim)
        self.layers = nn.ModuleList(SubGraphLayer(cfg.embedding_dim) for _ in range(cfg.num_subgraph_layers))
        self.register_buffer("pos_enc", sinusoidal_encoding(max_points, cfg.embedding_dim), persistent=False)

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        n = x.shape[1]
        if n > self.pos_enc.shape[0]:
            raise ValueError(f"polylines have {n} points, the encoding supports {self.pos_enc.shape[0]}")
        h = self.embed(x) + self.pos_enc[:n]
        for layer in self.layers:
            h = layer(h, valid)
        return h.masked_fill(~valid[..., None], float("-inf")).amax(dim=1)


class UrbanDriverModel(nn.Module):
    """The Urban Driver open-loop network (module docstring); ``forward`` returns (B, 16, 3) x, y, heading."""

    out_scale: torch.Tensor

    def __init__(self, config: UrbanDriverConfig) -> None:
        super().__init__()
        self.config = config
        d, h = config.embedding_dim, config.mlp_hidden
        self.subgraph = LocalSubGraph(config)
        self.type_embedding = nn.Embedding(config.num_types, d)
        self.attention = nn.MultiheadAttention(d, config.num_heads, dropout=config.dropout, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(d, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, 3 * config.num_future_poses)
        )
        scale = torch.tensor([config.xy_scale_m, config.xy_scale_m, 1.0])
        self.register_buffer("out_scale", scale, persistent=False)

    def _encode(self, x: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, P, N, F), (B, P, N) -> (B, P, d) polyline embeddings (0 for empty ones), (B, P) validity."""
        b, p, n, f = x.shape
        d = self.config.embedding_dim
        poly_valid = valid.any(dim=-1)
        out = x.new_zeros(b * p, d)
        idx = torch.nonzero(poly_valid.reshape(-1), as_tuple=True)[0]
        if idx.numel():
            pv = valid.reshape(b * p, n)[idx]
            last = int(torch.nonzero(pv.any(dim=0), as_tuple=True)[0].max()) + 1  # trim trailing padding
            emb = self.subgraph(x.reshape(b * p, n, f)[idx, :last], pv[:, :last])
            out = out.index_copy(0, idx, emb)
        return out.reshape(b, p, d), poly_valid

    def forward(self, batch: UrbanDriverBatch) -> torch.Tensor:
        b = batch.batch_size
        cfg = self.config
        # ego + agents (few points) and map polylines (20 points) are encoded separately: same weights
        ego_ag = torch.cat([batch.ego[:, None], batch.agents], dim=1)
        ego_ag_valid = torch.cat([batch.ego_valid[:, None], batch.agents_valid], dim=1)
        e1, v1 = self._encode(ego_ag, ego_ag_valid)
        e2, v2 = self._encode(batch.map, batch.map_valid)
        emb = torch.cat([e1, e2], dim=1)
        poly_valid = torch.cat([v1, v2], dim=1)
        emb = nn.functional.normalize(emb, dim=-1) * math.sqrt(cfg.embedding_dim)
        keys = emb + self.type_embedding(batch.types)[None]
        att, _ = self.attention(emb[:, :1], keys, emb, key_padding_mask=~poly_valid, need_weights=False)
        out = self.head(att[:, 0]).reshape(b, cfg.num_future_poses, 3)
        return out * self.out_scale


def build_model(config: UrbanDriverConfig) -> UrbanDriverModel:
    """A model with PyTorch's default initialisation, built without advancing the global RNG (forked)."""
    with torch.random.fork_rng(devices=[]):
        return UrbanDriverModel(config)


def count_parameters(model: nn.Module) -> int:
    """Trainable parameters."""
    return int(sum(p.numel() for p in model.parameters() if p.requires_grad))


# ============================================================================ loss and metrics
def imitation_loss(
    pred: torch.Tensor, batch: UrbanDriverBatch, xy_loss: str = "l2", heading_weight: float = 1.0
) -> dict[str, torch.Tensor]:
    """Masked trajectory imitation loss.

    ``loss = mean_valid(xy error) + heading_weight * mean_valid(|wrap(heading error)|)`` where the xy error
    is the squared (``l2``, the devkit's MSE) or absolute (``l1``) error, averaged over x and y.

    Returns ``loss``, ``xy`` and ``heading`` (scalars) and ``ade`` / ``fde`` [m] (batch means).
    """
    if xy_loss not in ("l1", "l2"):
        raise ValueError(f"xy_loss must be 'l1' or 'l2', got {xy_loss!r}")
    valid = batch.target_valid.to(pred.dtype)
    n = valid.sum().clamp_min(1.0)
    diff = pred[..., :2] - batch.target[..., :2]
    per = diff.pow(2) if xy_loss == "l2" else diff.abs()
    xy = (per.mean(-1) * valid).sum() / n
    dh = pred[..., 2] - batch.target[..., 2]
    dh = torch.atan2(torch.sin(dh), torch.cos(dh))
    heading = (dh.abs() * valid).sum() / n
    m = trajectory_metrics(pred.detach(), batch)
    return {"loss": xy + heading_weight * heading, "xy": xy, "heading": heading, "ade": m["ade"], "fde": m["fde"]}


def trajectory_metrics(pred: torch.Tensor, batch: UrbanDriverBatch) -> dict[str, torch.Tensor]:
    """Mean ADE / FDE [m] over samples with a valid target (FDE at the last valid pose)."""
    valid = batch.target_valid
    err = torch.linalg.norm(pred[..., :2] - batch.target[..., :2], dim=-1)
    cnt = valid.sum(-1)
    has = cnt > 0
    ade = (err * valid).sum(-1) / cnt.clamp_min(1)
    last = (valid.long() * torch.arange(valid.shape[1])).argmax(-1)
    fde = err.gather(1, last[:, None])[:, 0]
    k = has.sum().clamp_min(1)
    return {"ade": (ade * has).sum() / k, "fde": (fde * has).sum() / k, "count": has.sum().float()}


# ============================================================================ checkpoints
def save_checkpoint(
    path: str | os.PathLike[str],
    model: UrbanDriverModel,
    feature_config: UrbanDriverFeatureConfig,
    meta: CheckpointMeta,
    storage_dtype: str = "float32",
) -> Path:
    """Write weights + configs + feature version + provenance atomically (``weights_only`` loadable).

    ``storage_dtype`` ``float16`` halves the file; :func:`load_checkpoint` always gives a float32 model.
    """
    if storage_dtype not in ("float32", "float16"):
        raise ValueError("storage_dtype must be float32 or float16")
    if model.config.feature_dim != feature_config.feature_dim:
        raise CheckpointError("model and feature config disagree on feature_dim")
    dtype = torch.float16 if storage_dtype == "float16" else torch.float32
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    meta = dataclasses.replace(meta, num_parameters=count_parameters(model))
    payload = {
        "format": CHECKPOINT_FORMAT,
        "model_config": dataclasses.asdict(model.config),
        "feature_config": dataclasses.asdict(feature_config),
        "feature_version": feature_config.feature_version,
        "storage_dtype": storage_dtype,
        "state_dict": {k: v.detach().cpu().to(dtype).clone() for k, v in model.state_dict().items()},
        "meta": dataclasses.asdict(meta),
    }
    tmp = p.with_name(p.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, p)
    return p


@dataclass(frozen=True)
class LoadedUrbanDriver:
    """A loaded checkpoint: float32 model in eval mode, configs, provenance."""

    model: UrbanDriverModel
    model_config: UrbanDriverConfig
    feature_config: UrbanDriverFeatureConfig
    meta: CheckpointMeta


def _from_dict(cls: Any, d: Any, what: str, p: Path) -> Any:
    if not isinstance(d, dict):
        raise CheckpointError(f"{p}: checkpoint {what} config is missing")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise CheckpointError(f"{p}: checkpoint {what} config has unknown field(s) {', '.join(unknown)}")
    try:
        return cls(**d)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{p}: checkpoint {what} config is invalid: {exc}") from exc


def _diff(a: Any, b: Any) -> str:
    return ", ".join(f.name for f in dataclasses.fields(a) if getattr(a, f.name) != getattr(b, f.name))


def load_checkpoint(
    path: str | os.PathLike[str],
    expected_model_config: UrbanDriverConfig | None = None,
    expected_feature_config: UrbanDriverFeatureConfig | None = None,
) -> LoadedUrbanDriver:
    """Load an Urban Driver checkpoint.

    Raises:
        FileNotFoundError: no such file.
        CheckpointError: unreadable, another format, config mismatch with the expected configs, a feature
            version that differs from the current feature code, or weights that do not fit (one line).
    """
    p = Path(path)
    payload = read_checkpoint_payload(p, CHECKPOINT_FORMAT, "python -m gcpgp_opt.predict.urban_driver train")
    mcfg = _from_dict(UrbanDriverConfig, payload.get("model_config"), "model", p)
    fcfg = _from_dict(UrbanDriverFeatureConfig, payload.get("feature_config"), "feature", p)
    if expected_model_config is not None and mcfg != expected_model_config:
        raise CheckpointError(f"{p}: model config mismatch in {_diff(mcfg, expected_model_config)}")
    if expected_feature_config is not None and fcfg != expected_feature_config:
        raise CheckpointError(f"{p}: feature config mismatch in {_diff(fcfg, expected_feature_config)}")
    if payload.get("feature_version") != fcfg.feature_version:
        raise CheckpointError(
            f"{p}: trained with feature version {payload.get('feature_version')}, the feature code now gives "
            f"{fcfg.feature_version} (retrain)"
        )
    model = build_model(mcfg)
    try:
        state = {k: v.float() for k, v in payload["state_dict"].items()}
        model.load_state_dict(state)
    except (RuntimeError, KeyError, AttributeError) as exc:
        raise CheckpointError(f"{p}: weights do not fit the stored model config ({str(exc).splitlines()[0]})") from exc
    model.eval()
    known = {f.name for f in dataclasses.fields(CheckpointMeta)}
    meta = CheckpointMeta(**{k: v for k, v in (payload.get("meta") or {}).items() if k in known})
    return LoadedUrbanDriver(model=model, model_config=mcfg, feature_config=fcfg, meta=meta)


# ============================================================================ planner
class UrbanDriverPlanner(AbstractPlanner):
    """Runs the Urban Driver network every step (open-loop imitation policy; see the module docstring).

    Args:
        model: trained model (put in eval mode).
        feature_config: the feature config it was trained with.
        name: registry name.
        seed: kept for the registry interface (inference is deterministic: no sampling, no dropout).
        num_threads: torch threads during the forward (restored afterwards; None = leave as is).
        fallback_decel: [m/s^2] deceleration of the fallback stop along the route lane.
    """

    def __init__(
        self,
        model: UrbanDriverModel,
        feature_config: UrbanDriverFeatureConfig,
        name: str = "urban-driver",
        seed: int = 0,
        num_threads: int | None = 1,
        fallback_decel: float = 3.0,
    ) -> None:
        if model.config.feature_dim != feature_config.feature_dim:
            raise ValueError("model and feature config disagree on feature_dim")
        if not fallback_decel > 0:
            raise ValueError("fallback_decel must be positive")
        self.model = model.eval()
        self.feature_config = feature_config
        self.name = name
        self.seed = int(seed)
        self.num_threads = num_threads
        self.fallback_decel = float(fallback_decel)
        self._init: PlannerInitialization | None = None
        self._cache: MapPolylineCache | None = None
        self._report: dict[str, float] = {}

    def initialize(self, initialization: PlannerInitialization) -> None:
        self._init = initialization
        self._cache = MapPolylineCache.build(initialization.map, self.feature_config.densify_step_m)
        self._report = {}

    def _require_init(self) -> tuple[PlannerInitialization, MapPolylineCache]:
        if self._init is None or self._cache is None:
            raise RuntimeError(f"planner {self.name!r}: initialize() must be called before planning")
        return self._init, self._cache

    def features(self, current_input: PlannerInput) -> UrbanDriverFeatures:
        """The model input for this step (raises :class:`UrbanDriverFeatureError`)."""
        init, cache = self._require_init()
        return features_from_planner_input(init, current_input, self.feature_config, cache)

    def predict(self, features: UrbanDriverFeatures) -> FloatArray:
        """(16, 3) ego-frame x, y, heading at 0.5 .. 8 s; raises RuntimeError on a failing / non-finite model."""
        with _torch_threads(self.num_threads), torch.no_grad():
            out = self.model(features.to_torch())[0].double().numpy()
        if not np.all(np.isfinite(out)):
            raise RuntimeError("non-finite Urban Driver output")
        return out

    def _fallback(self, current_input: PlannerInput) -> Trajectory:
        init, _ = self._require_init()
        ego = current_input.ego_state
        path = _route_polyline(init.map, init.route, (float(ego.x[0]), float(ego.y[0])), float(ego.heading[0]))
        return stop_trajectory(ego, path, decel=self.fallback_decel, dt=init.dt)

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        init, _ = self._require_init()
        rep = {"fallback.features": 0.0, "fallback.model": 0.0, "time_ms.features": 0.0, "time_ms.model": 0.0}
        self._report = rep
        t0 = time.perf_counter()
        try:
            feats = self.features(current_input)
        except FeatureError:
            rep["time_ms.features"] = 1e3 * (time.perf_counter() - t0)
            rep["fallback.features"] = 1.0
            return self._fallback(current_input)
        t1 = time.perf_counter()
        rep["time_ms.features"] = 1e3 * (t1 - t0)
        try:
            pred = self.predict(feats)
        except (RuntimeError, ValueError, IndexError):
            rep["time_ms.model"] = 1e3 * (time.perf_counter() - t1)
            rep["fallback.model"] = 1.0
            return self._fallback(current_input)
        rep["time_ms.model"] = 1e3 * (time.perf_counter() - t1)
        ego = current_input.ego_state
        xy = ego_to_map(pred[:, :2], float(ego.x[0]), float(ego.y[0]), float(ego.heading[0]))
        traj = mode_to_trajectory(xy, MODE_TIMES_S, ego, dt=init.dt)
        if not traj.is_finite():
            rep["fallback.model"] = 1.0
            return self._fallback(current_input)
        return traj

    def step_report(self) -> dict[str, float]:
        return dict(self._report)


def _make(name: str, checkpoint: str | None, seed: int, **options: Any) -> UrbanDriverPlanner:
    path = Path(checkpoint) if checkpoint is not None else CHECKPOINT_DIR / name / "model.pt"
    ck = load_checkpoint(path, expected_model_config=PRESETS[name])
    return UrbanDriverPlanner(ck.model, ck.feature_config, name=name, seed=seed, **options)


def make_urban_driver(checkpoint: str | None = None, seed: int = 0, **options: Any) -> UrbanDriverPlanner:
    """Urban Driver, devkit size (2.2 M parameters; ``checkpoints/urban-driver/model.pt``)."""
    return _make("urban-driver", checkpoint, seed, **options)


def make_urban_driver_520k(checkpoint: str | None = None, seed: int = 0, **options: Any) -> UrbanDriverPlanner:
    """Urban Driver with d = 128, h = 468 (519,592 parameters; ``checkpoints/urban-driver-520k``)."""
    return _make("urban-driver-520k", checkpoint, seed, **options)


def make_urban_driver_150k(checkpoint: str | None = None, seed: int = 0, **options: Any) -> UrbanDriverPlanner:
    """Urban Driver with d = 64, h = 256 (150,128 parameters; ``checkpoints/urban-driver-150k``)."""
    return _make("urban-driver-150k", checkpoint, seed, **options)


# ============================================================================ training
@dataclass(frozen=True)
class UrbanDriverTrainConfig:
    """Training hyper-parameters.

    Attributes:
        max_steps: optimiser steps (the fixed budget; epochs follow from the data size).
        batch_size: samples per step.
        lr: peak learning rate (cosine decay to ``lr * final_lr_fraction``).
        final_lr_fraction: end of the cosine decay.
        weight_decay: AdamW weight decay.
        grad_clip_norm: global gradient-norm clip.
        xy_loss: ``l2`` (devkit) or ``l1``.
        heading_weight: weight of the heading term.
        agent_dropout: probability of dropping each agent polyline (augmentation).
        eval_every: validate (and maybe checkpoint) every this many steps (and at the end).
        time_limit_s: [s] safety stop of the training loop (None: none); the reached step is recorded.
        seed: seed of the training generator (batch order, dropout).
    """

    max_steps: int = 1000
    batch_size: int = 32
    lr: float = 1e-3
    final_lr_fraction: float = 0.1
    weight_decay: float = 0.01
    grad_clip_norm: float = 5.0
    xy_loss: str = "l2"
    heading_weight: float = 1.0
    agent_dropout: float = 0.1
    eval_every: int = 250
    time_limit_s: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.max_steps < 1 or self.batch_size < 1 or self.eval_every < 1:
            raise ValueError("UrbanDriverTrainConfig: max_steps, batch_size and eval_every must be >= 1")
        if not (self.lr > 0 and 0 < self.final_lr_fraction <= 1 and self.weight_decay >= 0):
            raise ValueError("UrbanDriverTrainConfig: lr > 0, 0 < final_lr_fraction <= 1, weight_decay >= 0")
        if self.grad_clip_norm <= 0 or self.heading_weight < 0 or not 0 <= self.agent_dropout < 1:
            raise ValueError("UrbanDriverTrainConfig: grad_clip_norm > 0, heading_weight >= 0, 0 <= agent_dropout < 1")
        if self.xy_loss not in ("l1", "l2"):
            raise ValueError("UrbanDriverTrainConfig.xy_loss must be l1 or l2")
        if self.time_limit_s is not None and self.time_limit_s <= 0:
            raise ValueError("UrbanDriverTrainConfig.time_limit_s must be positive")


@dataclass(frozen=True)
class TrainLogRow:
    """One validation point of the training log."""

    step: int
    epoch: float
    lr: float
    train_loss: float
    train_ade: float
    val_ade: float
    val_fde: float
    wall_s: float
    samples_per_s: float


@dataclass(frozen=True)
class UrbanDriverTrainResult:
    """Result of :func:`fit`."""

    history: tuple[TrainLogRow, ...]
    steps: int
    best_val_ade: float
    best_val_fde: float
    best_path: Path
    wall_s: float


def _batch_tensors(data: UrbanDriverFeatures, idx: npt.NDArray[np.int64]) -> UrbanDriverBatch:
    return data.select(idx).to_torch()


def evaluate(model: UrbanDriverModel, data: UrbanDriverFeatures, batch_size: int = 64) -> dict[str, float]:
    """Mean ADE / FDE [m] over ``data`` (eval mode, no grad)."""
    was = model.training
    model.eval()
    sums = {"ade": 0.0, "fde": 0.0}
    count = 0.0
    try:
        with torch.no_grad():
            for i in range(0, data.batch_size, batch_size):
                b = _batch_tensors(data, np.arange(i, min(i + batch_size, data.batch_size)))
                m = trajectory_metrics(model(b), b)
                c = float(m["count"])
                sums["ade"] += float(m["ade"]) * c
                sums["fde"] += float(m["fde"]) * c
                count += c
    finally:
        model.train(was)
    return {k: v / count if count else float("nan") for k, v in sums.items()} | {"count": count}


def _drop_agents(batch: UrbanDriverBatch, p: float, gen: torch.Generator) -> UrbanDriverBatch:
    if p <= 0:
        return batch
    keep = torch.rand(batch.agents_valid.shape[:2], generator=gen) >= p
    valid = batch.agents_valid & keep[..., None]
    return dataclasses.replace(batch, agents=batch.agents * valid[..., None], agents_valid=valid)


def fit(
    model: UrbanDriverModel,
    feature_config: UrbanDriverFeatureConfig,
    train: UrbanDriverFeatures,
    val: UrbanDriverFeatures | None,
    cfg: UrbanDriverTrainConfig,
    out_dir: str | os.PathLike[str],
    meta: CheckpointMeta,
    storage_dtype: str = "float32",
    log: Callable[[str], None] = print,
) -> UrbanDriverTrainResult:
    """Train for ``cfg.max_steps`` steps; write ``model.pt`` (best val ADE, else last) and ``metrics.csv``.

    Batches are drawn epoch-wise from seeded permutations of ``train`` (one :class:`torch.Generator`, seeded
    from ``cfg.seed``, also drives agent dropout); global RNGs are never touched.
    """
    if train.batch_size == 0:
        raise ValueError("no training samples")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    best_path = out / "model.pt"
    gen = torch.Generator().manual_seed(cfg.seed)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.max_steps, eta_min=cfg.lr * cfg.final_lr_fraction)
    n = train.batch_size
    bs = min(cfg.batch_size, n)
    perm = torch.randperm(n, generator=gen).numpy()
    pos = 0
    history: list[TrainLogRow] = []
    best_ade, best_fde = math.inf, math.inf
    t_start = time.perf_counter()
    t_window, s_window = t_start, 0
    loss_sum, ade_sum, cnt = 0.0, 0.0, 0
    step = 0
    model.train()
    while step < cfg.max_steps:
        if pos + bs > n:
            perm = torch.randperm(n, generator=gen).numpy()
            pos = 0
        batch = _drop_agents(_batch_tensors(train, perm[pos : pos + bs]), cfg.agent_dropout, gen)
        pos += bs
        res = imitation_loss(model(batch), batch, cfg.xy_loss, cfg.heading_weight)
        if not torch.isfinite(res["loss"]):
            raise FloatingPointError(f"non-finite training loss at step {step + 1}")
        opt.zero_grad(set_to_none=True)
        res["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip_norm)
        opt.step()
        lr = float(opt.param_groups[0]["lr"])
        sched.step()
        step += 1
        loss_sum += float(res["loss"].detach())
        ade_sum += float(res["ade"])
        cnt += 1
        s_window += bs
        timed_out = cfg.time_limit_s is not None and time.perf_counter() - t_start > cfg.time_limit_s
        if step % cfg.eval_every == 0 or step == cfg.max_steps or timed_out:
            sps = s_window / max(time.perf_counter() - t_window, 1e-9)
            vm = evaluate(model, val) if val is not None and val.batch_size else {"ade": math.nan, "fde": math.nan}
            row = TrainLogRow(
                step=step,
                epoch=step * bs / n,
                lr=lr,
                train_loss=loss_sum / cnt,
                train_ade=ade_sum / cnt,
                val_ade=vm["ade"],
                val_fde=vm["fde"],
                wall_s=time.perf_counter() - t_start,
                samples_per_s=sps,
            )
            history.append(row)
            score = row.val_ade if math.isfinite(row.val_ade) else row.train_ade
            improved = score < best_ade
            if improved:
                best_ade, best_fde = score, row.val_fde
                metrics = {k: float(v) for k, v in dataclasses.asdict(row).items()}
                save_checkpoint(
                    best_path,
                    model,
                    feature_config,
                    dataclasses.replace(meta, epochs=int(math.ceil(row.epoch)), metrics=metrics),
                    storage_dtype=storage_dtype,
                )
            _write_log(out / "metrics.csv", history)
            log(
                f"step {step}/{cfg.max_steps} (epoch {row.epoch:.2f}) lr={lr:.2e} loss={row.train_loss:.3f} "
                f"train_ade={row.train_ade:.3f} val_ade={row.val_ade:.3f} val_fde={row.val_fde:.3f} "
                f"({row.wall_s:.0f} s, {sps:.1f} samples/s){' *' if improved else ''}"
            )
            loss_sum, ade_sum, cnt = 0.0, 0.0, 0
            t_window, s_window = time.perf_counter(), 0
        if timed_out:
            log(f"time limit {cfg.time_limit_s} s reached at step {step}")
            break
    return UrbanDriverTrainResult(
        history=tuple(history),
        steps=step,
        best_val_ade=best_ade,
        best_val_fde=best_fde,
        best_path=best_path,
        wall_s=time.perf_counter() - t_start,
    )


def _write_log(path: Path, rows: list[TrainLogRow]) -> None:
    keys = [f.name for f in dataclasses.fields(TrainLogRow)]
    tmp = path.with_name(path.name + ".tmp")
    lines = [",".join(keys)] + [",".join(f"{getattr(r, k):.6g}" for k in keys) for r in rows]
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


# ============================================================================ datasets
@dataclass(frozen=True)
class DatasetInfo:
    """Sizes of a built dataset: samples kept and (scenario id, iteration, reason) of the skipped ones."""

    num_samples: int
    skipped: tuple[tuple[str, int, str], ...] = field(default_factory=tuple)


def build_dataset(
    scenarios: Sequence[Scenario],
    config: UrbanDriverFeatureConfig,
    every: int = 10,
    cache_dir: str | os.PathLike[str] | None = None,
) -> tuple[UrbanDriverFeatures, DatasetInfo]:
    """Samples at iterations 0, every, 2*every ... of every scenario (one map cache per map).

    With ``cache_dir`` the result is stored as ``<cache_dir>/ud-<key>.npz`` (key: feature version, stride,
    scenario ids + content fingerprints) and reloaded when present. Samples raising
    :class:`UrbanDriverFeatureError` are skipped and reported.
    """
    from gcpgp_opt.predict.dataset import scenario_fingerprint

    if every < 1:
        raise ValueError("every must be >= 1")
    if not scenarios:
        raise ValueError("no scenarios")
    path: Path | None = None
    if cache_dir is not None:
        ids = sorted(f"{s.scenario_id}:{scenario_fingerprint(s)}" for s in scenarios)
        key = hashlib.sha1(json.dumps([config.feature_version, every, ids]).encode()).hexdigest()[:16]
        path = Path(cache_dir) / f"ud-{key}.npz"
        if path.is_file():
            try:
                data = UrbanDriverFeatures.load(path)
                info_path = path.with_suffix(".json")
                cached = json.loads(info_path.read_text()) if info_path.is_file() else []
                return data, DatasetInfo(data.batch_size, tuple((str(a), int(b), str(c)) for a, b, c in cached))
            except (OSError, ValueError, KeyError):
                pass  # stale or corrupt: rebuild
    parts: list[UrbanDriverFeatures] = []
    skipped: list[tuple[str, int, str]] = []
    caches: dict[int, MapPolylineCache] = {}
    for scen in scenarios:
        cache = caches.get(id(scen.map))
        if cache is None:
            caches.clear()
            cache = caches[id(scen.map)] = MapPolylineCache.build(scen.map, config.densify_step_m)
        for it in range(0, scen.num_iterations, every):
            try:
                parts.append(features_from_scenario(scen, it, config, cache))
            except FeatureError as exc:
                skipped.append((scen.scenario_id, it, str(exc)))
    if not parts:
        raise ValueError("every sample raised a feature error")
    data = UrbanDriverFeatures.concatenate(parts)
    if path is not None:
        data.save(path)
        path.with_suffix(".json").write_text(json.dumps(skipped))
    return data, DatasetInfo(data.batch_size, tuple(skipped))


# ============================================================================ command line
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m gcpgp_opt.predict.urban_driver", description="Urban Driver: parameter counts and training"
    )
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("params", help="print the parameter counts of the presets")
    tr = sub.add_parser("train", help="train a preset on a scenario suite")
    tr.add_argument("--preset", required=True, choices=sorted(PRESETS))
    tr.add_argument("--suite", default="synthetic-diverse")
    tr.add_argument(
        "--suite-dir",
        type=Path,
        default=None,
        help="load a frozen suite directory (manifest.json + scenario files) instead of --suite/--seed generation",
    )
    tr.add_argument("--num-scenarios", type=int, required=True, help="scenarios (train + val)")
    tr.add_argument("--seed", type=int, default=1000, help="data / split / training seed (not 0 = evaluation)")
    tr.add_argument("--every", type=int, default=10, help="sample every N-th iteration")
    tr.add_argument("--val-fraction", type=float, default=0.1)
    tr.add_argument("--max-steps", type=int, default=1000)
    tr.add_argument("--batch-size", type=int, default=32)
    tr.add_argument("--lr", type=float, default=1e-3)
    tr.add_argument("--weight-decay", type=float, default=0.01)
    tr.add_argument("--xy-loss", choices=("l1", "l2"), default="l2")
    tr.add_argument("--agent-dropout", type=float, default=0.1)
    tr.add_argument("--eval-every", type=int, default=250)
    tr.add_argument("--time-limit-s", type=float, default=None, help="safety stop of the training loop [s]")
    tr.add_argument("--threads", type=int, default=1)
    tr.add_argument("--storage-dtype", choices=("float32", "float16"), default="float32")
    tr.add_argument("--cache-dir", type=Path, default=Path("cache") / "urban-driver-features")
    tr.add_argument("--out", type=Path, required=True)
    return ap


def load_suite_dir(path: str | os.PathLike[str], num: int) -> tuple[list[Scenario], str]:
    """The first ``num`` scenarios of a suite directory (``manifest.json`` order) and its generator version.

    Unlike :func:`gcpgp_opt.scenarios.suite.load_suite` this never regenerates: it reads a frozen scenario
    set (e.g. the training data of committed checkpoints after the generator version moved on).

    Raises:
        ValueError: no manifest, fewer than ``num`` scenarios, or an unreadable scenario file.
    """
    from gcpgp_opt.scenarios.io import load_scenario

    d = Path(path)
    try:
        man = json.loads((d / "manifest.json").read_text())
        ids = list(man["scenario_ids"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{d}: not a suite directory (manifest.json missing or invalid)") from exc
    if len(ids) < num:
        raise ValueError(f"{d}: holds {len(ids)} scenarios, {num} requested")
    return [load_scenario(d / f"{sid}.npz") for sid in ids[:num]], str(man.get("generator_version", "unknown"))


def _train(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from gcpgp_opt.errors import UserError
    from gcpgp_opt.predict.dataset import split_scenarios
    from gcpgp_opt.scenarios.suite import load_suite

    if args.seed == 0:
        print("warning: seed 0 is the evaluation seed; training on it leaks the benchmark", file=sys.stderr)
    torch.set_num_threads(args.threads)
    try:
        tcfg = UrbanDriverTrainConfig(
            max_steps=args.max_steps,
            batch_size=args.batch_size,
            lr=args.lr,
            weight_decay=args.weight_decay,
            xy_loss=args.xy_loss,
            agent_dropout=args.agent_dropout,
            eval_every=args.eval_every,
            time_limit_s=args.time_limit_s,
            seed=args.seed,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    fcfg = UrbanDriverFeatureConfig()
    mcfg = PRESETS[args.preset]
    t0 = time.perf_counter()
    if args.suite_dir is not None:
        scenarios, data_version = load_suite_dir(args.suite_dir, args.num_scenarios)
        suite_name = f"{args.suite_dir.name} ({data_version})"
    else:
        scenarios = load_suite(args.suite, args.num_scenarios, args.seed)
        suite_name = args.suite
    tr_idx, va_idx = split_scenarios(len(scenarios), args.val_fraction, args.seed)
    train, tinfo = build_dataset([scenarios[i] for i in tr_idx], fcfg, args.every, args.cache_dir)
    val = build_dataset([scenarios[i] for i in va_idx], fcfg, args.every, args.cache_dir)[0] if va_idx else None
    print(
        f"{args.preset}: {len(scenarios)} scenarios ({len(tr_idx)} train / {len(va_idx)} val), "
        f"{train.batch_size} train / {val.batch_size if val is not None else 0} val samples "
        f"({len(tinfo.skipped)} skipped), data ready in {time.perf_counter() - t0:.1f} s"
    )
    model_gen = torch.Generator().manual_seed(args.seed)
    model = init_model(mcfg, model_gen)
    print(f"model: {count_parameters(model):,} trainable parameters ({mcfg})")
    meta = CheckpointMeta(
        variant=args.preset,
        data_seed=args.seed,
        suite=suite_name,
        num_scenarios=len(scenarios),
        command=shlex.join(["python", "-m", "gcpgp_opt.predict.urban_driver", *argv]),
        git_commit=git_commit(),
    )
    res = fit(model, fcfg, train, val, tcfg, args.out, meta, storage_dtype=args.storage_dtype)
    print(
        f"done: {res.steps} steps in {res.wall_s:.1f} s (total {time.perf_counter() - t0:.1f} s); best val ADE "
        f"{res.best_val_ade:.3f} m, FDE {res.best_val_fde:.3f} m -> {res.best_path}"
    )
    return 0


def init_model(config: UrbanDriverConfig, generator: torch.Generator) -> UrbanDriverModel:
    """A freshly initialised model whose weights depend only on ``generator`` (global RNG untouched).

    Linear / attention weights: PyTorch's default-style uniform(+-1/sqrt(fan_in)) (attention in-projection
    xavier-uniform), biases 0, LayerNorm 1/0, type embedding N(0, 1).
    """
    model = build_model(config)
    with torch.no_grad():
        for mod in model.modules():
            if isinstance(mod, nn.Linear):
                bound = 1.0 / math.sqrt(mod.in_features)
                mod.weight.uniform_(-bound, bound, generator=generator)
                if mod.bias is not None:
                    mod.bias.zero_()
            elif isinstance(mod, nn.LayerNorm):
                mod.weight.fill_(1.0)
                mod.bias.zero_()
            elif isinstance(mod, nn.Embedding):
                mod.weight.normal_(0.0, 1.0, generator=generator)
            elif isinstance(mod, nn.MultiheadAttention):
                w = mod.in_proj_weight
                bound = math.sqrt(6.0 / (w.shape[1] + w.shape[0] // 3))
                w.uniform_(-bound, bound, generator=generator)
                if mod.in_proj_bias is not None:
                    mod.in_proj_bias.zero_()
    return model


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    if args.command == "params":
        for name, cfg in PRESETS.items():
            n = count_parameters(build_model(cfg))
            print(f"{name}: {n:,} parameters (d={cfg.embedding_dim}, h={cfg.mlp_hidden}, heads={cfg.num_heads})")
        return 0
    try:
        return _train(args, argv)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
