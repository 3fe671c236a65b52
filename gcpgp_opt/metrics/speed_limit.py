"""Speed limit compliance (weight 4; ``nuplan_benchmark.md`` §1.9).

Speed limit per iteration from the ego centre's route objects: a lane -> its ``speed_limit_mps``; lane
connector(s) -> the maximum over the limits of all predecessor and successor lanes of all assigned connectors;
no assignment, or any missing limit among those -> no limit (no violation). Overspeed o_t = max(0, v_t - limit)
with v the rear-axle speed magnitude. Score 1 without overspeed, else
max(0, 1 - sum_t(o_t) * mean_dt / (2.23 m/s * (t_last - t_first))).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.driving_direction import mean_dt_s
from gcpgp_opt.metrics.route_objects import RouteEntry
from gcpgp_opt.types import FloatArray

MAX_OVERSPEED_VALUE_THRESHOLD_MPS = 2.23
"""[m/s] (about 5 mph) normaliser of the overspeed integral."""


def entry_speed_limit(graph: LaneGraph, entry: RouteEntry) -> float:
    """[m/s] speed limit of one centre assignment, ``nan`` where there is none (module docstring)."""
    if not entry:
        return float("nan")
    first = graph.lanes[entry[0]]
    if not first.is_connector:
        return float("nan") if first.speed_limit_mps is None else float(first.speed_limit_mps)
    vals: list[float | None] = []
    for lid in entry:
        lane = graph.lanes[lid]
        vals.extend(graph.lanes[x].speed_limit_mps for x in (*lane.predecessors, *lane.successors))
    if not vals or any(v is None for v in vals):
        return float("nan")
    return float(max(v for v in vals if v is not None))


@dataclass(frozen=True)
class SpeedLimitResult:
    """Attributes:
    score: in [0, 1].
    speed_limit_mps: (I,) [m/s] limit per iteration (nan = none).
    overspeed_mps: (I,) [m/s] overspeed per iteration (0 where no limit).
    """

    score: float
    speed_limit_mps: FloatArray
    overspeed_mps: FloatArray

    @property
    def max_overspeed_mps(self) -> float:
        return float(self.overspeed_mps.max()) if len(self.overspeed_mps) else 0.0


def compute_speed_limit(
    graph: LaneGraph, center_route: Sequence[RouteEntry], speed_mps: FloatArray, time_s: FloatArray
) -> SpeedLimitResult:
    """Speed-limit compliance of rear-axle speeds (I,) [m/s] at times (I,) [s] with centre route objects."""
    cache: dict[RouteEntry, float] = {}
    limits = np.array([cache.setdefault(e, entry_speed_limit(graph, e)) for e in center_route], np.float64)
    limits = limits.reshape(len(center_route))
    over = np.where(np.isfinite(limits), np.maximum(0.0, speed_mps - np.nan_to_num(limits, nan=0.0)), 0.0)
    if not np.any(over > 0):
        score = 1.0
    else:
        duration = float(time_s[-1] - time_s[0])
        integral = float(over.sum()) * mean_dt_s(time_s)
        score = max(0.0, 1.0 - integral / (MAX_OVERSPEED_VALUE_THRESHOLD_MPS * duration)) if duration > 0 else 0.0
    return SpeedLimitResult(score=float(score), speed_limit_mps=limits, overspeed_mps=over)
