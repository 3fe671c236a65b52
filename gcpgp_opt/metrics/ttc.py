"""Time to collision within bound (weight 5; ``nuplan_benchmark.md`` §1.8).

Per iteration:

1. an at-fault collision at the iteration (:mod:`gcpgp_opt.metrics.collisions`) -> TTC = 0;
2. candidate tracks: valid, not collided yet (collided at or before the iteration), and either *ahead* (angle
   between the ego heading and the vector rear axle -> track centre < 30 deg) or — when ego is in multiple
   lanes / non-drivable area, or its rear axle lies in an intersection polygon — *not behind* (angle <= 150 deg);
3. no candidate, or ego rear-axle speed <= 0.005 m/s -> TTC = inf;
4. constant-velocity projection along the current headings (ego: centre box, rear-axle speed; tracks: centre
   box, speed magnitude, static objects 0), pre-filtered by "elongated" boxes (length + distance covered in
   3 s, centred halfway along the displacement);
5. TTC = the first t in ``np.arange(0.1, 3.0, 0.1)`` (0.1 .. 2.9 s, as the devkit) where the boxes overlap,
   else inf.

Score 1 iff TTC > 0.95 s (strict) at every iteration. All (iteration, track) pairs that survive the pre-filter
are projected in one vectorised separating-axis call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcpgp_opt.metrics.boxes import ego_center_pose, oriented_boxes_overlap
from gcpgp_opt.metrics.collisions import CollisionResult
from gcpgp_opt.types import AgentTracks, AgentType, BoolArray, EgoStates, FloatArray, VehicleParameters, wrap_angle

TIME_STEP_S = 0.1
"""[s] projection step."""
TIME_HORIZON_S = 3.0
"""[s] projection horizon (exclusive)."""
LEAST_MIN_TTC_S = 0.95
"""[s] TTC must stay strictly above this at every iteration."""
STOPPED_EGO_SPEED_MPS = 5e-3
"""[m/s] at or below this ego speed TTC is infinite."""
AHEAD_ANGLE_RAD = float(np.deg2rad(30.0))
"""[rad] a track is ahead when its bearing from the rear axle is within this of the ego heading (strict)."""
NOT_BEHIND_ANGLE_RAD = float(np.deg2rad(150.0))
"""[rad] a track is not behind when its bearing is within this (inclusive)."""


def ttc_times() -> FloatArray:
    """(S,) [s] projection times, exactly the devkit's ``np.arange(0.1, 3.0, 0.1)``."""
    return np.arange(TIME_STEP_S, TIME_HORIZON_S, TIME_STEP_S)


@dataclass(frozen=True)
class TTCResult:
    """TTC of one driven ego sequence.

    Attributes:
        score: 1 if TTC > 0.95 s at every iteration, else 0.
        ttc_s: (I,) [s] time to collision per iteration (inf = none within the horizon).
    """

    score: float
    ttc_s: FloatArray

    def __post_init__(self) -> None:
        if self.ttc_s.ndim != 1:
            raise ValueError("ttc_s must be (I,)")

    @property
    def min_ttc_s(self) -> float:
        return float(self.ttc_s.min()) if len(self.ttc_s) else float("inf")


def compute_ttc(
    ego: EgoStates,
    params: VehicleParameters,
    agents: AgentTracks,
    single_lane: BoolArray,
    rear_axle_in_intersection: BoolArray,
    collisions: CollisionResult,
) -> TTCResult:
    """Time to collision per iteration (module docstring).

    Args:
        ego: (I,) driven rear-axle states.
        params: ego geometry.
        agents: (N, I) observed tracks.
        single_lane: (I,) ego-in-a-single-lane flags.
        rear_axle_in_intersection: (I,) rear axle inside an intersection polygon.
        collisions: the collision result of the same history (exclusions and at-fault frames).
    """
    i_n, n = len(ego), agents.num_agents
    if collisions.collided.shape != (i_n, n):
        raise ValueError("ttc: collision result does not match the history")
    ttc = np.full(i_n, np.inf)
    times = ttc_times()
    horizon = TIME_HORIZON_S
    if n and i_n:
        cx, cy, ch = ego_center_pose(ego, params)
        v = ego.speed  # (I,)
        tx, ty = agents.x.T, agents.y.T  # (I, N)
        th = agents.heading.T
        ts = np.where(agents.agent_type[None, :] == AgentType.STATIC, 0.0, agents.speed.T)
        tl, tw = agents.length.T, agents.width.T
        bearing = np.abs(wrap_angle(np.arctan2(ty - ego.y[:, None], tx - ego.x[:, None]) - ego.heading[:, None]))
        wide = (~single_lane | rear_axle_in_intersection)[:, None]
        cone = (bearing < AHEAD_ANGLE_RAD) | (wide & (bearing <= NOT_BEHIND_ANGLE_RAD))
        cand = agents.valid.T & ~collisions.collided & cone & (v > STOPPED_EGO_SPEED_MPS)[:, None]
        ii, nn = np.nonzero(cand)
        if len(ii):
            ec, es = np.cos(ch[ii]), np.sin(ch[ii])
            pth = th[ii, nn]
            tc, tsn = np.cos(pth), np.sin(pth)
            ev, tv = v[ii], ts[ii, nn]
            ptx, pty, ptl, ptw = tx[ii, nn], ty[ii, nn], tl[ii, nn], tw[ii, nn]
            # elongated boxes covering the whole 3 s sweep
            keep = oriented_boxes_overlap(
                cx[ii] + 0.5 * ev * horizon * ec,
                cy[ii] + 0.5 * ev * horizon * es,
                ch[ii],
                params.length + ev * horizon,
                params.width,
                ptx + 0.5 * tv * horizon * tc,
                pty + 0.5 * tv * horizon * tsn,
                pth,
                ptl + tv * horizon,
                ptw,
            )
            if keep.any():
                ii = ii[keep]
                ec, es, tc, tsn, ev, tv = (a[keep, None] for a in (ec, es, tc, tsn, ev, tv))
                ptx, pty, pth, ptl, ptw = (a[keep, None] for a in (ptx, pty, pth, ptl, ptw))
                t = times[None, :]  # (1, S)
                hit = oriented_boxes_overlap(  # (P, S)
                    cx[ii, None] + ev * t * ec,
                    cy[ii, None] + ev * t * es,
                    ch[ii, None],
                    params.length,
                    params.width,
                    ptx + tv * t * tc,
                    pty + tv * t * tsn,
                    pth,
                    ptl,
                    ptw,
                )
                any_hit = hit.any(axis=1)
                pair_ttc = np.where(any_hit, times[np.argmax(hit, axis=1)], np.inf)
                np.minimum.at(ttc, ii, pair_ttc)
    ttc[collisions.at_fault_frame] = 0.0
    score = float(np.all(ttc > LEAST_MIN_TTC_S))
    return TTCResult(score=score, ttc_s=ttc)
