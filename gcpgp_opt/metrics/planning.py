"""The paper's planning metrics: ADE / FDE / miss rate at the 8 s horizon, and temporal plan instability (TPI).

* ``ade_8s`` / ``fde_8s`` [m]: mean over the open-loop evaluated frames (:mod:`gcpgp_opt.metrics.open_loop`,
  every 10th iteration, centre poses at +1 .. +8 s) whose expert recording covers 8 s, of the 8 s average /
  final displacement (nan when no frame does: most recorded CommonRoad egos end sooner).
* ``mr_8s``: share of those frames whose maximum displacement over the 8 s horizon exceeds
  :data:`MISS_THRESHOLD_M` = 2 m (the PGP / nuScenes miss threshold).
* ``tpi_m`` [m] (:func:`temporal_plan_instability`): for every pair of consecutive plans (tau, tau + 1), the
  distance between the end point of plan tau and the point of plan tau + 1 at the same absolute time
  (relative time t_end(tau) - dt in plan tau + 1, or its end point if it ends earlier), averaged over all pairs.
  Rear-axle positions, as the plans are given.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcpgp_opt.metrics.open_loop import PlanExpertErrors
from gcpgp_opt.types import FloatArray, Trajectory

MISS_THRESHOLD_M = 2.0
"""[m] an 8 s plan misses when its maximum displacement from the expert exceeds this (PGP / nuScenes: 2 m)."""
HORIZON_S = 8
"""[s] horizon of the paper metrics (index into the 1 Hz comparison offsets)."""


@dataclass(frozen=True)
class DisplacementMetrics:
    """Attributes: ade_m / fde_m [m], miss_rate in [0, 1] at the 8 s horizon, num_frames evaluated (covering 8 s)."""

    ade_m: float
    fde_m: float
    miss_rate: float
    num_frames: int


def displacement_metrics_8s(errors: PlanExpertErrors) -> DisplacementMetrics:
    """ADE / FDE / miss rate at 8 s from open-loop plan-vs-expert errors (nan without a frame covering 8 s)."""
    rows = errors.frames_covering(HORIZON_S)
    e = errors.displacement_m[rows, :HORIZON_S]
    if e.shape[0] == 0:
        nan = float("nan")
        return DisplacementMetrics(nan, nan, nan, 0)
    return DisplacementMetrics(
        ade_m=float(e.mean(axis=1).mean()),
        fde_m=float(e[:, -1].mean()),
        miss_rate=float(np.mean(e.max(axis=1) > MISS_THRESHOLD_M)),
        num_frames=int(e.shape[0]),
    )


def plan_instability_steps(trajectories: Sequence[Trajectory], dt: float) -> FloatArray:
    """(I - 1,) [m] per-step TPI distances (nan where the compared positions are non-finite)."""
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    out = np.full(max(len(trajectories) - 1, 0), np.nan)
    for k, (a, b) in enumerate(zip(trajectories[:-1], trajectories[1:], strict=True)):
        if not (
            np.isfinite(a.x[-1]) and np.isfinite(a.y[-1]) and np.all(np.isfinite(b.x)) and np.all(np.isfinite(b.y))
        ):
            continue
        tq = min(float(a.time_s[-1]) - dt, float(b.time_s[-1]))
        tq = max(tq, float(b.time_s[0]))
        bx = float(np.interp(tq, b.time_s, b.x))
        by = float(np.interp(tq, b.time_s, b.y))
        out[k] = float(np.hypot(a.x[-1] - bx, a.y[-1] - by))
    return out


def temporal_plan_instability(trajectories: Sequence[Trajectory], dt: float) -> float:
    """[m] mean TPI over all consecutive plan pairs (module docstring); nan with fewer than 2 finite pairs' plans.

    Pairs with non-finite samples are skipped (the simulator never executes such plans).
    """
    steps = plan_instability_steps(trajectories, dt)
    ok = np.isfinite(steps)
    return float(steps[ok].mean()) if ok.any() else float("nan")


OFF_ROUTE_THRESHOLD_M = 5.0
"""[m] a plan is off route when its 8 s point is farther than this from every on-route lane centreline
(the GC-PGP paper's route-compliance notion, the same 5 m as the ``filter-on-route`` baseline)."""


def off_route_plan_share(
    trajectories: Sequence[Trajectory],
    centerlines: Sequence[FloatArray],
    threshold_m: float = OFF_ROUTE_THRESHOLD_M,
    horizon_s: float = float(HORIZON_S),
) -> float:
    """Share of plans whose point at ``horizon_s`` (rear axle; the end point if shorter) lies farther than
    ``threshold_m`` [m] from every on-route centreline ((P, 2) polylines). NaN without plans or centrelines.

    Exactly ``threshold_m`` is on route; plans whose tested point is non-finite are left out. Pass every
    on-route lane of the map (``Route.on_route_lane_ids``), not only those near the ego: the benchmark does, and
    docs/results_schema.md ("Route compliance") records why that set is complete for the synthetic suites.
    """
    import shapely

    if not trajectories or not centerlines:
        return float("nan")
    pts = []
    for tr in trajectories:
        tq = min(horizon_s, float(tr.time_s[-1]))
        x, y = float(np.interp(tq, tr.time_s, tr.x)), float(np.interp(tq, tr.time_s, tr.y))
        if np.isfinite(x) and np.isfinite(y):
            pts.append((x, y))
    if not pts:
        return float("nan")
    lines = shapely.MultiLineString([np.asarray(c, np.float64) for c in centerlines])
    d = shapely.distance(lines, shapely.points(np.asarray(pts)))
    return float(np.mean(np.asarray(d) > threshold_m))
