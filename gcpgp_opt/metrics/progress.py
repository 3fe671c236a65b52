"""Ego progress along the expert route (weight 5) and ego is making progress (multiplier).

``nuplan_benchmark.md`` §1.6 / §1.7:

* The expert's centre route (:func:`~gcpgp_opt.metrics.route_objects.assign_route`), with consecutive repeats
  dropped, gives a list of roadblocks (consecutive repeats merged), each paired with the baseline of the first
  lane / connector of the entry that introduced it.
* Per-frame progress of a pose sequence against that list (:func:`progress_along_roadblocks`): while the pose
  stays in the current roadblock polygon, the change of its arc-length projection on the paired baseline; when
  it leaves, the next roadblock of the list containing the pose becomes current and the frame's progress is
  (remaining length of the previous baseline) + (progress through skipped roadblocks: for each, the projection
  of the next baseline's start minus the projection of the previous baseline's end, on the skipped baseline) +
  (projection of the pose on the new baseline minus the projection of the previous baseline's end point on it);
  if no later roadblock contains the pose the frame adds 0 (the current roadblock is kept).
* ratio = 1 if the expert route is empty; 0 if P_ego < -tau; else min(1, max(P_ego, tau) / max(P_exp, tau)),
  tau = 2 m (the devkit config, not the docs' 0.1 m). Making progress = 1 iff ratio >= 0.2.

Which expert states (:func:`devkit_expert_states`): the devkit's ``EgoProgressAlongExpertRouteStatistics``
(``nuplan/planning/metrics/evaluation_metrics/common/ego_progress_along_expert_route.py``) takes the expert from
``scenario.get_expert_ego_trajectory()`` — all N states of the scenario (``abstract_scenario.py``) — while the
simulation history holds N - 1 samples (``StepSimulationTimeController.reached_end`` ends the run at iteration
N - 1, ``simulation.py`` records one sample per planner call). The expert route and the expert's progress are
therefore taken over one state more than the ego's: an exact replay of the expert scores
P_exp(0 .. N-2) / P_exp(0 .. N-1) < 1 unless the expert stands still at the end. A scenario here records its
iterations directly (our I = the devkit's N - 1) and its log holds the state after the last iteration, so the
expert is iterations 0 .. I of the log (I + 1 states) for a history of I samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.route_objects import RouteEntry
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.types import EgoStates, FloatArray

SCORE_PROGRESS_THRESHOLD_M = 2.0
"""[m] tau of the progress ratio."""
MIN_PROGRESS_RATIO = 0.2
"""Making progress needs a progress ratio of at least this."""


def devkit_expert_states(scenario: Scenario, num_simulated: int) -> EgoStates:
    """The expert trajectory the devkit compares with a history of ``num_simulated`` samples (module docstring):
    log states of iterations 0 .. ``num_simulated`` (``num_simulated + 1`` states, the last one is the state
    after the last simulated iteration).

    Raises:
        ValueError: ``num_simulated`` outside [0, ``scenario.num_iterations``].
    """
    if not 0 <= num_simulated <= scenario.num_iterations:
        raise ValueError(f"num_simulated must be in [0, {scenario.num_iterations}], got {num_simulated}")
    k0 = scenario.num_history
    return scenario.ego.slice(slice(k0, k0 + num_simulated + 1))


@dataclass(frozen=True)
class RouteRoadblock:
    """One entry of the expert roadblock list: a roadblock and the baseline (P, 2) [m] it is measured on."""

    roadblock_id: str
    lane_id: str
    baseline: FloatArray


def expert_roadblocks(graph: LaneGraph, expert_center_route: Sequence[RouteEntry]) -> list[RouteRoadblock]:
    """Roadblocks (in order, consecutive repeats merged) of the expert's centre route, each with the baseline of
    the first lane of the entry that entered it (devkit ``get_route_baseline_roadblock_linkedlist``; empty
    entries are skipped, so leaving and re-entering the same roadblock does not repeat it).
    """
    out: list[RouteRoadblock] = []
    prev_rb: str | None = None
    for entry in expert_center_route:
        if not entry:
            continue
        lane = graph.lanes[entry[0]]
        if lane.roadblock_id == prev_rb:
            continue
        prev_rb = lane.roadblock_id
        out.append(RouteRoadblock(lane.roadblock_id, lane.id, lane.centerline))
    return out


def _proj(baseline: FloatArray, pts: FloatArray) -> FloatArray:
    """(M,) [m] arc length of the nearest baseline point to each of (M, 2) points (shapely ``project``)."""
    return arc_length_of_nearest(shapely.linestrings(baseline), pts)


def arc_length_of_nearest(line: shapely.LineString, pts: FloatArray) -> FloatArray:
    """(M,) [m] arc length along ``line`` of the point nearest to each of (M, 2) points."""
    return np.asarray(shapely.line_locate_point(line, shapely.points(np.atleast_2d(pts))), np.float64)


def progress_along_roadblocks(graph: LaneGraph, roadblocks: Sequence[RouteRoadblock], xy: FloatArray) -> FloatArray:
    """(I,) [m] per-frame progress of (I, 2) points along the roadblock list (module docstring)."""
    i_n, r_n = len(xy), len(roadblocks)
    out = np.zeros(i_n)
    if i_n < 2 or r_n == 0:
        return out
    polys = [graph.roadblock_polygons[r.roadblock_id] for r in roadblocks]
    inside = np.stack([shapely.intersects_xy(p, xy[:, 0], xy[:, 1]) for p in polys])  # (R, I)
    lines = [shapely.linestrings(r.baseline) for r in roadblocks]
    pts = shapely.points(xy)
    # projections are only read where the pose is inside the roadblock (and for the very first pose)
    proj = np.zeros((r_n, i_n))
    need = inside.copy()
    need[0, 0] = True
    for r, ln in enumerate(lines):
        idx = np.nonzero(need[r])[0]
        if len(idx):
            proj[r, idx] = shapely.line_locate_point(ln, pts[idx])
    lengths = np.array([float(ln.length) for ln in lines])
    # entry[r]: projection of the previous baseline's end on baseline r; exit[r]: of the next one's start
    entry = np.zeros(r_n)
    exit_ = lengths.copy()
    for r in range(r_n):
        if r > 0:
            entry[r] = _proj(roadblocks[r].baseline, roadblocks[r - 1].baseline[-1:])[0]
        if r + 1 < r_n:
            exit_[r] = _proj(roadblocks[r].baseline, roadblocks[r + 1].baseline[:1])[0]
    cur = 0
    prev_s = float(proj[0, 0])
    for i in range(1, i_n):
        if inside[cur, i]:
            out[i] = proj[cur, i] - prev_s
            prev_s = float(proj[cur, i])
            continue
        later = np.nonzero(inside[cur + 1 :, i])[0]
        if not len(later):
            continue
        nxt = cur + 1 + int(later[0])
        p = lengths[cur] - prev_s
        for j in range(cur + 1, nxt):
            p += exit_[j] - entry[j]
        p += proj[nxt, i] - entry[nxt]
        out[i] = p
        cur = nxt
        prev_s = float(proj[nxt, i])
    return out


@dataclass(frozen=True)
class ProgressResult:
    """Attributes:
    ratio: ego progress along the expert route (the weighted metric's score) in [0, 1].
    making_progress: 1 if ratio >= 0.2 else 0.
    ego_progress_m / expert_progress_m: [m] summed per-frame progress.
    expert_route_empty: True when the expert never was on a lane (ratio 1 by definition).
    """

    ratio: float
    making_progress: float
    ego_progress_m: float
    expert_progress_m: float
    expert_route_empty: bool


def progress_ratio(ego_progress_m: float, expert_progress_m: float, expert_route_empty: bool) -> float:
    """nuPlan's progress ratio with tau = :data:`SCORE_PROGRESS_THRESHOLD_M`."""
    if expert_route_empty:
        return 1.0
    tau = SCORE_PROGRESS_THRESHOLD_M
    if ego_progress_m < -tau:
        return 0.0
    return float(min(1.0, max(ego_progress_m, tau) / max(expert_progress_m, tau)))


def compute_progress(
    graph: LaneGraph, ego_centers: FloatArray, expert_centers: FloatArray, expert_center_route: Sequence[RouteEntry]
) -> ProgressResult:
    """Progress of ego centres (I, 2) vs expert centres (Ie, 2) along the expert's roadblocks.

    The devkit passes Ie = I + 1 expert states (:func:`devkit_expert_states`); any Ie is accepted here.
    """
    rbs = expert_roadblocks(graph, expert_center_route)
    if not rbs:
        return ProgressResult(1.0, 1.0, 0.0, 0.0, True)
    p_ego = float(progress_along_roadblocks(graph, rbs, ego_centers).sum())
    p_exp = float(progress_along_roadblocks(graph, rbs, expert_centers).sum())
    ratio = progress_ratio(p_ego, p_exp, False)
    return ProgressResult(
        ratio=ratio,
        making_progress=1.0 if ratio >= MIN_PROGRESS_RATIO else 0.0,
        ego_progress_m=p_ego,
        expert_progress_m=p_exp,
        expert_route_empty=False,
    )
