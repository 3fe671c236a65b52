"""No ego at-fault collisions (multiplier; ``nuplan_benchmark.md`` §1.3).

For every iteration the ego footprint (centre box) is tested against every observed object box: nuPlan's
circle pre-check (centres closer than half the sum of the diagonals), then an exact separating-axis test, over
the whole (I, N) grid at once. A track collides at most once (its first overlapping iteration); it is then
excluded from later collision and TTC checks. The first collision is classified (thresholds 0.05 m/s):

1. ego speed <= 0.05 -> STOPPED_EGO (not at fault);
2. static object, or track speed <= 0.05 -> STOPPED_TRACK (at fault);
3. angle between the ego heading and the vector rear axle -> track centre > 150 deg -> ACTIVE_REAR (not at fault);
4. ego front edge (FL -> FR corner) intersects the track box -> ACTIVE_FRONT (at fault);
5. otherwise ACTIVE_LATERAL, at fault only when ego is "in multiple lanes or non-drivable" at that iteration.

Score: 1 without at-fault collisions, else prod over groups g of max(0, 1 - n_g / (k_g + 1)) with k = 0 for VRUs
(pedestrian, bicycle) and vehicles and k = 1 for static objects (one object -> 0.5, two -> 0).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from gcpgp_opt.metrics.boxes import FL, FR, box_corners, ego_center_pose, oriented_boxes_overlap, segment_box_overlap
from gcpgp_opt.types import (
    AgentTracks,
    AgentType,
    BoolArray,
    EgoStates,
    FloatArray,
    IntArray,
    VehicleParameters,
    wrap_angle,
)

STOPPED_SPEED_THRESHOLD_MPS = 0.05
"""[m/s] ego / track speed at or below which it counts as stopped."""
REAR_ANGLE_THRESHOLD_RAD = float(np.deg2rad(150.0))
"""[rad] a track whose centre is more than this off the ego heading (seen from the rear axle) hit ego's rear."""
MASS_KG = 2000.0
"""[kg] ego and agent mass of the reported collision energy (Δv)."""


class CollisionType(enum.IntEnum):
    """nuPlan's CollisionType."""

    STOPPED_EGO = 0
    STOPPED_TRACK = 1
    ACTIVE_FRONT = 2
    ACTIVE_REAR = 3
    ACTIVE_LATERAL = 4


class CollisionGroup(enum.IntEnum):
    """At-fault collision groups with their tolerated counts ``k`` (:data:`GROUP_TOLERANCE`)."""

    VRU = 0
    VEHICLE = 1
    OBJECT = 2


GROUP_TOLERANCE = {CollisionGroup.VRU: 0, CollisionGroup.VEHICLE: 0, CollisionGroup.OBJECT: 1}
"""Number of at-fault collisions of a group that still leave a positive factor (score 1 - n / (k + 1))."""


def collision_group(agent_type: IntArray) -> IntArray:
    """(N,) :class:`CollisionGroup` codes of (N,) :class:`AgentType` codes."""
    t = np.asarray(agent_type)
    out = np.full(t.shape, int(CollisionGroup.OBJECT), np.int64)
    out[t == AgentType.VEHICLE] = CollisionGroup.VEHICLE
    out[(t == AgentType.PEDESTRIAN) | (t == AgentType.BICYCLE)] = CollisionGroup.VRU
    return out


@dataclass(frozen=True)
class CollisionResult:
    """Collisions of one driven ego sequence (I iterations) with N tracks.

    Attributes:
        score: the no-at-fault-collisions score in [0, 1].
        first_index: (N,) int64 iteration of the (only counted) collision of each track, -1 if none.
        collision_type: (N,) int64 :class:`CollisionType` of that collision, -1 if none.
        at_fault: (N,) bool, the track's collision is at fault.
        energy: (N,) [m/s] reported Δv of each collision (0 if none).
        collided: (I, N) bool, True where the track has collided at or before the iteration (those tracks are
            excluded from TTC at that iteration).
        at_fault_frame: (I,) bool, iterations with an at-fault collision (TTC = 0 there).
        group_counts: at-fault collisions per :class:`CollisionGroup`.
    """

    score: float
    first_index: IntArray
    collision_type: IntArray
    at_fault: BoolArray
    energy: FloatArray
    collided: BoolArray
    at_fault_frame: BoolArray
    group_counts: dict[CollisionGroup, int]

    def __post_init__(self) -> None:
        n = self.first_index.shape[0]
        for name in ("collision_type", "at_fault", "energy"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"CollisionResult.{name} must be ({n},)")
        if self.collided.ndim != 2 or self.collided.shape[1] != n:
            raise ValueError("CollisionResult.collided must be (I, N)")
        if self.at_fault_frame.shape != (self.collided.shape[0],):
            raise ValueError("CollisionResult.at_fault_frame must be (I,)")
        if not 0.0 <= self.score <= 1.0:
            raise ValueError(f"collision score {self.score} outside [0, 1]")


def overlap_grid(ego: EgoStates, params: VehicleParameters, agents: AgentTracks) -> BoolArray:
    """(I, N) bool: ego footprint overlaps the valid track box (nuPlan circle pre-check, then exact SAT)."""
    i_n, n = len(ego), agents.num_agents
    out = np.zeros((i_n, n), bool)
    if n == 0 or i_n == 0:
        return out
    cx, cy, ch = ego_center_pose(ego, params)
    ego_diag = float(np.hypot(params.length, params.width))
    dist = np.hypot(agents.x.T - cx[:, None], agents.y.T - cy[:, None])  # (I, N)
    cand = agents.valid.T & (dist <= 0.5 * (ego_diag + np.hypot(agents.length, agents.width).T))
    ii, nn = np.nonzero(cand)
    if len(ii):
        out[ii, nn] = oriented_boxes_overlap(
            cx[ii], cy[ii], ch[ii], params.length, params.width,
            agents.x[nn, ii], agents.y[nn, ii], agents.heading[nn, ii], agents.length[nn, ii], agents.width[nn, ii],
        )  # fmt: skip
    return out


def compute_collisions(
    ego: EgoStates,
    params: VehicleParameters,
    agents: AgentTracks,
    single_lane: BoolArray,
    ego_corners: FloatArray,
) -> CollisionResult:
    """Collisions of driven ego states (I,) with observed tracks (N, I) (module docstring).

    Args:
        ego: (I,) driven rear-axle states.
        params: ego geometry.
        agents: (N, I) observed tracks.
        single_lane: (I,) ego-in-a-single-lane flags (:class:`~gcpgp_opt.metrics.route_objects.RouteObjects`).
        ego_corners: (I, 4, 2) [m] ego footprint corners (:func:`~gcpgp_opt.metrics.boxes.ego_footprint`).
    """
    i_n, n = len(ego), agents.num_agents
    if agents.num_steps != i_n or single_lane.shape != (i_n,) or ego_corners.shape != (i_n, 4, 2):
        raise ValueError("collisions: ego, agents, single_lane and corners must share the iteration axis")
    hit = overlap_grid(ego, params, agents)
    has = hit.any(axis=0)
    first = np.where(has, np.argmax(hit, axis=0), -1).astype(np.int64)
    ctype = np.full(n, -1, np.int64)
    at_fault = np.zeros(n, bool)
    energy = np.zeros(n)
    idx = np.nonzero(has)[0]
    if len(idx):
        k = first[idx]
        ego_speed = ego.speed[k]
        tr_speed = agents.speed[idx, k]
        static = agents.agent_type[idx] == AgentType.STATIC
        dx = agents.x[idx, k] - ego.x[k]
        dy = agents.y[idx, k] - ego.y[k]
        angle = np.abs(wrap_angle(np.arctan2(dy, dx) - ego.heading[k]))
        tc = box_corners(
            agents.x[idx, k], agents.y[idx, k], agents.heading[idx, k], agents.length[idx, k], agents.width[idx, k]
        )
        front = segment_box_overlap(ego_corners[k, FL], ego_corners[k, FR], tc)
        c = np.full(len(idx), int(CollisionType.ACTIVE_LATERAL), np.int64)
        c = np.where(front, int(CollisionType.ACTIVE_FRONT), c)
        c = np.where(angle > REAR_ANGLE_THRESHOLD_RAD, int(CollisionType.ACTIVE_REAR), c)
        c = np.where(static | (tr_speed <= STOPPED_SPEED_THRESHOLD_MPS), int(CollisionType.STOPPED_TRACK), c)
        c = np.where(ego_speed <= STOPPED_SPEED_THRESHOLD_MPS, int(CollisionType.STOPPED_EGO), c)
        ctype[idx] = c
        fault = (c == CollisionType.STOPPED_TRACK) | (c == CollisionType.ACTIVE_FRONT)
        fault |= (c == CollisionType.ACTIVE_LATERAL) & ~single_lane[k]
        at_fault[idx] = fault
        tr_heading = agents.heading[idx, k]
        rel2 = ego_speed**2 + tr_speed**2 - 2 * ego_speed * tr_speed * np.cos(ego.heading[k] - tr_heading)
        energy[idx] = MASS_KG / (MASS_KG + MASS_KG) * np.sqrt(np.maximum(rel2, 0.0))
    groups = collision_group(agents.agent_type)
    counts = {g: int(np.sum(at_fault & (groups == g))) for g in CollisionGroup}
    score = 1.0
    for g, cnt in counts.items():
        score *= max(0.0, 1.0 - cnt / (GROUP_TOLERANCE[g] + 1))
    collided = np.zeros((i_n, n), bool)
    if len(idx):
        collided[:, idx] = np.arange(i_n)[:, None] >= first[idx][None, :]
    fault_frame = np.zeros(i_n, bool)
    fault_frame[first[at_fault]] = True
    return CollisionResult(
        score=float(score),
        first_index=first,
        collision_type=ctype,
        at_fault=at_fault,
        energy=energy,
        collided=collided,
        at_fault_frame=fault_frame,
        group_counts=counts,
    )
