"""Driving direction compliance (multiplier; ``nuplan_benchmark.md`` §1.5).

Per iteration, the first lane / connector assigned to the ego centre: while it stays the same object, the step
progress is the change of the centre's arc-length projection on that object's baseline; when the object
changes (or at the first iteration) the reference resets and the step progress is 0 — and, as in the devkit,
the first step on the new object only records the reference (progress 0 again). Iterations without an object
add 0 and keep the reference. Windowed progress at iteration i = sum of step progress over
``max(0, i - n) .. i`` with n = int(1 s / mean dt). With d = |min windowed progress|: score 1 if d < 2 m,
0.5 if d < 6 m, else 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.route_objects import RouteEntry
from gcpgp_opt.types import FloatArray

WINDOW_S = 1.0
"""[s] window of the backwards-progress sum."""
COMPLIANCE_THRESHOLD_M = 2.0
"""[m] backwards windowed progress below this is compliant (score 1)."""
VIOLATION_THRESHOLD_M = 6.0
"""[m] backwards windowed progress at or above this scores 0 (in between: 0.5)."""


@dataclass(frozen=True)
class DrivingDirectionResult:
    """Attributes:
    score: 1, 0.5 or 0.
    windowed_progress_m: (I,) [m] progress over the last 1 s window at each iteration.
    """

    score: float
    windowed_progress_m: FloatArray

    @property
    def max_backwards_m(self) -> float:
        w = self.windowed_progress_m
        return float(abs(min(0.0, w.min()))) if len(w) else 0.0


def step_progress_along_baselines(
    graph: LaneGraph, centers: FloatArray, center_route: list[RouteEntry] | tuple[RouteEntry, ...]
) -> FloatArray:
    """(I,) [m] per-step progress along the baseline of the first assigned object (devkit recursion)."""
    i_n = len(center_route)
    first = [e[0] if e else None for e in center_route]
    # project every centre onto its own first object's baseline, one call per distinct object
    s = np.full(i_n, np.nan)
    for lid in {f for f in first if f is not None}:
        idx = np.array([i for i, f in enumerate(first) if f == lid])
        s[idx] = shapely.line_locate_point(
            shapely.linestrings(graph.lanes[lid].centerline), shapely.points(centers[idx])
        )
    prog = np.zeros(i_n)
    prev_id = first[0] if i_n else None
    prev_s: float | None = None
    for i in range(i_n):
        f = first[i]
        if f is None:
            continue
        if prev_id is not None and f == prev_id:
            if prev_s is not None:
                prog[i] = s[i] - prev_s
            prev_s = float(s[i])
        else:
            prev_s = None
            prev_id = f
    return prog


def mean_dt_s(time_s: FloatArray, default: float = 0.1) -> float:
    """[s] mean step of a time axis, rounded to whole microseconds (the devkit's integer time stamps)."""
    if len(time_s) < 2:
        return default
    return round(float(np.mean(np.diff(time_s))) * 1e6) / 1e6


def window_steps(time_s: FloatArray, window_s: float) -> int:
    """Number of steps n = int(window / mean dt) (10 for 1 s at 10 Hz)."""
    dt = mean_dt_s(time_s)
    return int(window_s / dt) if dt > 0 else 0


def windowed_sum(values: FloatArray, n: int) -> FloatArray:
    """(I,) sums of ``values[max(0, i - n) : i + 1]``."""
    c = np.concatenate([[0.0], np.cumsum(values)])
    i = np.arange(len(values))
    return c[i + 1] - c[np.maximum(0, i - n)]


def compute_driving_direction(
    graph: LaneGraph, centers: FloatArray, center_route: list[RouteEntry] | tuple[RouteEntry, ...], time_s: FloatArray
) -> DrivingDirectionResult:
    """Driving-direction compliance of centre positions (I, 2) [m] with their route objects and times (I,)."""
    prog = step_progress_along_baselines(graph, centers, center_route)
    n = window_steps(time_s, WINDOW_S)
    win = windowed_sum(prog, n)
    d = abs(float(win.min())) if len(win) else 0.0
    d = d if len(win) and win.min() < 0 else 0.0
    score = 1.0 if d < COMPLIANCE_THRESHOLD_M else 0.5 if d < VIOLATION_THRESHOLD_M else 0.0
    return DrivingDirectionResult(score=score, windowed_progress_m=win)
