"""Urban Driver configurations: polyline types, feature parameters, network hyper-parameters, presets."""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

from gcpgp_opt.types import (
    DT_S,
    FloatArray,
    IntArray,
)

FEATURE_CODE_VERSION = "urban-driver-features-v2"
"""Bump whenever the feature computation changes (invalidates caches and checkpoints)."""

NUM_FUTURE_POSES = 16
FUTURE_STEP_S = 0.5
NUM_POLYLINE_TYPES = 11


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
"""Registry name -> network config (parameter counts in :mod:`gcpgp_opt.predict.urban_driver.model`)."""
