"""Drivable area compliance (multiplier; ``nuplan_benchmark.md`` §1.4).

A footprint corner is *outside* when it has no lane / connector assignment and is not inside the map's
drivable area. An outside corner is *far* unless (a) it is closer than 0.3 m to the polygon of a lane /
connector the ego centre is assigned to, or (b) its distance to the drivable area is < 0.3 m. Score 0 if any
corner is far at any iteration, else 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.route_objects import RouteObjects
from gcpgp_opt.types import BoolArray, FloatArray

MAX_VIOLATION_THRESHOLD_M = 0.3
"""[m] an off-road corner closer than this to the drivable area (or to ego's lane) is tolerated."""


@dataclass(frozen=True)
class DrivableAreaResult:
    """Attributes:
    score: 1 or 0.
    far: (I, 4) bool, corners violating the threshold.
    outside_distance_m: (I, 4) [m] distance of each corner to the drivable area (0 inside).
    """

    score: float
    far: BoolArray
    outside_distance_m: FloatArray

    def __post_init__(self) -> None:
        if self.far.shape != self.outside_distance_m.shape or self.far.ndim != 2:
            raise ValueError("far and outside_distance_m must both be (I, 4)")

    @property
    def max_outside_distance_m(self) -> float:
        return float(self.outside_distance_m.max()) if self.outside_distance_m.size else 0.0


def compute_drivable_area(graph: LaneGraph, corners: FloatArray, route: RouteObjects) -> DrivableAreaResult:
    """Drivable-area compliance of footprint corners (I, 4, 2) [m] with their route objects."""
    i_n = corners.shape[0]
    flat = corners.reshape(-1, 2)
    off_lane = route.corner_off_lane.reshape(-1)
    dist = np.zeros(len(flat))
    far = np.zeros(len(flat), bool)
    if len(flat):
        outside = off_lane & ~graph.in_drivable_area(flat)
        idx = np.nonzero(outside)[0]
        if len(idx):
            d = graph.distance_to_drivable_area(flat[idx])
            dist[idx] = d
            cand = idx[d >= MAX_VIOLATION_THRESHOLD_M]
            keep = []
            for j in cand:
                lanes = route.center[j // 4]
                pt = shapely.points(flat[j])
                near = any(
                    float(shapely.distance(graph.lanes[lid].polygon, pt)) < MAX_VIOLATION_THRESHOLD_M for lid in lanes
                )
                keep.append(not near)
            far[cand[np.asarray(keep, bool)]] = True
    return DrivableAreaResult(
        score=0.0 if far.any() else 1.0, far=far.reshape(i_n, 4), outside_distance_m=dist.reshape(i_n, 4)
    )
