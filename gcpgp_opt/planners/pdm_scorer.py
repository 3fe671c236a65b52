"""PDM-Closed's proposal scorer (``nuplan_benchmark.md`` §6.1 step 8): gates x weighted mean, as return values.

For B simulated proposals of K samples (the tracker + bicycle rollout) against an :class:`ObjectForecast`
sampled at the same times (plus the TTC shifts):

* gates (multiplied):
  - no at-fault collision: nuPlan's classification (stopped ego / stopped track / rear / front / lateral, the
    lateral case at fault when the ego is in multiple lanes or off the drivable area), 0 for agents
    (vehicle, pedestrian, bicycle), 0.5 for static objects (red lights are static objects);
  - drivable area: 0 if any footprint corner leaves the drivable area at any sample;
  - driving direction: distance driven by the centre outside every on-route lane, summed over contiguous
    stretches; max < 2 m -> 1, < 6 m -> 0.5, else 0;
* weighted (5 / 5 / 2, divided by 12):
  - progress: centreline progress of the centre (end - start, >= 0) times the gates, divided by the best
    proposal's value when that exceeds 0.1 m (else 1 for every proposal whose gates are non-zero);
  - TTC: 0 if the footprint shifted at constant velocity by 0 / 0.3 / 0.6 / 0.9 s overlaps an object (at the
    shifted time) that is ahead (< 30 deg) — or not behind (<= 150 deg) when the ego is in an intersection,
    off the route or off the drivable area; stopped ego (<= 0.005 m/s) never infringes. ``ttc_projection``
    places the object: its forecast at the shifted time (PDM's), or its forecast pose now carried on at its
    heading and speed with the cone taken now (nuPlan's TTC metric; the same for constant-velocity forecasts);
  - comfort: nuPlan's six comfort bounds on the simulated states, computed by :mod:`gcpgp_opt.metrics.comfort`
    so planner and evaluator judge comfort identically.

Hot paths are vectorised over proposals x time x objects: a circle pre-check on the full grid, then one
separating-axis call on the surviving pairs; shapely only in batch point queries.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.boxes import FL, FR, box_corners, boxes_overlap, segment_box_overlap
from gcpgp_opt.metrics.collisions import REAR_ANGLE_THRESHOLD_RAD, STOPPED_SPEED_THRESHOLD_MPS
from gcpgp_opt.metrics.comfort import comfort_signals_from_arrays, is_comfortable
from gcpgp_opt.metrics.ttc import AHEAD_ANGLE_RAD, NOT_BEHIND_ANGLE_RAD, STOPPED_EGO_SPEED_MPS
from gcpgp_opt.planners.centerline import RoutePath
from gcpgp_opt.planners.forecast import ObjectForecast
from gcpgp_opt.sim.controller import BicycleRollout
from gcpgp_opt.types import AgentType, BoolArray, FloatArray, VehicleParameters, wrap_angle

TTC_PROJECTIONS = ("forecast", "constant_velocity", "both")
"""Where the TTC check puts an object at a shifted sample (:attr:`PDMScorerConfig.ttc_projection`)."""


@dataclass(frozen=True)
class PDMScorerConfig:
    """Scorer weights and thresholds (tuplan_garage ``pdm_scorer.py`` values)."""

    weight_progress: float = 5.0  # [-]
    weight_ttc: float = 5.0  # [-]
    weight_comfort: float = 2.0  # [-]
    static_collision_score: float = 0.5  # [-] gate value of an at-fault collision with a static object
    direction_compliant_m: float = 2.0  # [m] max wrong-way distance for gate 1
    direction_partial_m: float = 6.0  # [m] max wrong-way distance for gate 0.5
    progress_min_m: float = 0.1  # [m] normaliser floor of the best proposal's progress
    ttc_shifts_s: tuple[float, ...] = (0.0, 0.3, 0.6, 0.9)  # [s] constant-velocity look-ahead shifts
    ttc_projection: str = "forecast"  # objects at a shifted sample: "forecast" (the forecast at t + shift, PDM's)
    # | "constant_velocity" (the forecast pose at t carried on at its heading and speed, and the ahead / not-behind
    # cone taken at t: what nuPlan's TTC metric does at every iteration; the same as "forecast" for CV forecasts)
    # | "both" (an infraction under either)

    def __post_init__(self) -> None:
        for name in ("weight_progress", "weight_ttc", "weight_comfort"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"PDMScorerConfig.{name} must be >= 0")
        if self.weight_progress + self.weight_ttc + self.weight_comfort <= 0:
            raise ValueError("PDMScorerConfig weights must not all be 0")
        if not 0 <= self.static_collision_score <= 1:
            raise ValueError("static_collision_score must be in [0, 1]")
        if not 0 < self.direction_compliant_m <= self.direction_partial_m:
            raise ValueError("need 0 < direction_compliant_m <= direction_partial_m")
        if any(s < 0 for s in self.ttc_shifts_s):
            raise ValueError("ttc_shifts_s must be >= 0")
        if self.ttc_projection not in TTC_PROJECTIONS:
            raise ValueError(f"ttc_projection must be one of {TTC_PROJECTIONS}, got {self.ttc_projection!r}")


@dataclass(frozen=True)
class ScoringContext:
    """What the scorer needs besides the proposals and the forecast (built once per scenario).

    Attributes:
        map: lane graph (lane look-ups of lateral collisions).
        centerline: the route centreline (progress).
        on_route_area: union of the on-route lane polygons (prepared).
        drivable_area: the map's drivable area (prepared).
        ego_params: ego geometry.
    """

    map: LaneGraph
    centerline: RoutePath
    on_route_area: BaseGeometry
    drivable_area: BaseGeometry
    ego_params: VehicleParameters = field(default_factory=VehicleParameters)

    @classmethod
    def build(
        cls, graph: LaneGraph, centerline: RoutePath, on_route_lane_ids: frozenset[str], ego_params: VehicleParameters
    ) -> ScoringContext:
        area = shapely.union_all([graph.lanes[lid].polygon for lid in sorted(on_route_lane_ids)])
        shapely.prepare(area)
        return cls(
            map=graph,
            centerline=centerline,
            on_route_area=area,
            drivable_area=graph.drivable_area,
            ego_params=ego_params,
        )


@dataclass(frozen=True)
class ProposalScores:
    """Scores of B proposals (all (B,) arrays).

    Attributes:
        total: final score = gates x weighted mean.
        no_collision, drivable_area, driving_direction: gate values in {0, 0.5, 1}.
        progress_m: raw centreline progress [m] (>= 0, before gating and normalisation).
        progress: normalised progress in [0, 1].
        ttc: TTC term in {0, 1}.
        comfort: comfort term in {0, 1}.
        time_to_collision_s: [s] time of the first at-fault collision (inf: none).
        time_to_ttc_infraction_s: [s] first sample with a TTC infraction (inf: none).
    """

    total: FloatArray
    no_collision: FloatArray
    drivable_area: FloatArray
    driving_direction: FloatArray
    progress_m: FloatArray
    progress: FloatArray
    ttc: FloatArray
    comfort: FloatArray
    time_to_collision_s: FloatArray
    time_to_ttc_infraction_s: FloatArray

    def __post_init__(self) -> None:
        b = self.total.shape
        for name in self.__dataclass_fields__:
            if getattr(self, name).shape != b:
                raise ValueError(f"ProposalScores.{name} must have shape {b}")

    @property
    def best(self) -> int:
        """Index of the best proposal (first on ties)."""
        return int(np.argmax(self.total))


# ------------------------------------------------------------------------------------------------ helpers
def _overlap_pairs(
    ego_xy: FloatArray,
    ego_corners: FloatArray,
    ego_diag: float,
    obj_xy: FloatArray,
    obj_corners: FloatArray,
    obj_diag: FloatArray,
    obj_valid: BoolArray,
) -> BoolArray:
    """(B, K, O) overlap of ego boxes (B, K) with object boxes (O, K) at matching samples.

    Circle pre-check on the full grid, then one separating-axis call on the surviving pairs.
    """
    b, k = ego_xy.shape[:2]
    o = obj_xy.shape[0]
    out = np.zeros((b, k, o), bool)
    if o == 0:
        return out
    ox = np.moveaxis(obj_xy, 0, 1)  # (K, O, 2)
    dist = np.hypot(ego_xy[:, :, None, 0] - ox[None, :, :, 0], ego_xy[:, :, None, 1] - ox[None, :, :, 1])
    cand = (dist <= 0.5 * (ego_diag + obj_diag[None, None, :])) & obj_valid[None, None, :]
    bi, ki, oi = np.nonzero(cand)
    if len(bi):
        out[bi, ki, oi] = boxes_overlap(ego_corners[bi, ki], obj_corners[oi, ki])
    return out


def _first_true(mask: BoolArray, axis: int) -> tuple[BoolArray, np.ndarray]:
    """(any, index of the first True) along ``axis``."""
    return np.asarray(mask.any(axis=axis), bool), np.argmax(mask, axis=axis)


def in_multiple_lanes(graph: LaneGraph, corners: FloatArray) -> bool:
    """Ego footprint (4, 2) not inside one common lane (some corner off the lanes, or no shared lane)."""
    sets = [set(s) for s in graph.lanes_containing_many(corners)]
    if any(not s for s in sets):
        return True
    return not set.intersection(*sets)


def _comfortable(rollout: BicycleRollout, params: VehicleParameters) -> FloatArray:
    """(B,) 1.0 where the simulated states satisfy nuPlan's comfort bounds (the evaluator's own extraction).

    The bicycle model has no lateral acceleration (devkit quirk), so 0 is passed, as the evaluator sees it.
    """
    signals = comfort_signals_from_arrays(
        rollout.time_s,
        rollout.heading,
        rollout.acceleration,
        np.zeros_like(rollout.acceleration),
        rollout.yaw_rate,
        params.rear_axle_to_center,
    )
    return is_comfortable(signals).astype(np.float64)


@dataclass(frozen=True)
class _EgoBoxes:
    """Ego footprints of B proposals at K samples.

    Attributes:
        x, y: (B, K) [m] rear-axle positions (the origin of the bearing to an object).
        cx, cy: (B, K) [m] box centres.
        heading: (B, K) [rad].
        speed: (B, K) [m/s].
        corners: (B, K, 4, 2) [m] box corners.
        length, width: [m] box size.
    """

    x: FloatArray
    y: FloatArray
    cx: FloatArray
    cy: FloatArray
    heading: FloatArray
    speed: FloatArray
    corners: FloatArray
    length: float
    width: float

    def __post_init__(self) -> None:
        bk = self.x.shape
        if len(bk) != 2 or any(getattr(self, n).shape != bk for n in ("y", "cx", "cy", "heading", "speed")):
            raise ValueError("_EgoBoxes: x, y, cx, cy, heading and speed must share one (B, K) shape")
        if self.corners.shape != (*bk, 4, 2):
            raise ValueError(f"_EgoBoxes.corners must have shape {(*bk, 4, 2)}")

    @classmethod
    def of(cls, rollout: BicycleRollout, p: VehicleParameters) -> _EgoBoxes:
        d = p.rear_axle_to_center
        h = rollout.heading
        cx, cy = rollout.x + d * np.cos(h), rollout.y + d * np.sin(h)
        corners = box_corners(cx, cy, h, p.length, p.width)
        return cls(rollout.x, rollout.y, cx, cy, h, rollout.velocity, corners, p.length, p.width)

    @cached_property
    def xy(self) -> FloatArray:
        """(B, K, 2) [m] box centres."""
        return np.stack([self.cx, self.cy], axis=-1)

    @property
    def diag(self) -> float:
        """[m] box diagonal."""
        return float(np.hypot(self.length, self.width))

    def bearing(self, obj_xy: FloatArray, bi: np.ndarray, ki: np.ndarray) -> FloatArray:
        """(N,) [rad] absolute bearing of the points ``obj_xy`` (N, 2) [m] from proposal ``bi`` at sample ``ki``."""
        rel = obj_xy - np.stack([self.x[bi, ki], self.y[bi, ki]], axis=-1)
        return np.abs(wrap_angle(np.arctan2(rel[:, 1], rel[:, 0]) - self.heading[bi, ki]))


@dataclass(frozen=True)
class _ObjectBoxes:
    """Object footprints of the forecast at its Kf samples.

    Attributes:
        xy: (O, Kf, 2) [m] box centres.
        corners: (O, Kf, 4, 2) [m] box corners.
        diag: (O,) [m] box diagonals.
        valid: (O,) True for the objects the collision and TTC checks consider.
        static: (O,) True for static or stopped objects (collisions with them are the ego's fault).
    """

    xy: FloatArray
    corners: FloatArray
    diag: FloatArray
    valid: BoolArray
    static: BoolArray

    def __post_init__(self) -> None:
        o = self.xy.shape[0]
        if self.corners.shape[:2] != self.xy.shape[:2] or any(
            a.shape != (o,) for a in (self.diag, self.valid, self.static)
        ):
            raise ValueError("_ObjectBoxes: xy (O, Kf, 2), corners (O, Kf, 4, 2), diag / valid / static (O,)")

    @classmethod
    def of(cls, forecast: ObjectForecast, ignore_track_ids: frozenset[int]) -> _ObjectBoxes:
        return cls(
            xy=np.stack([forecast.x, forecast.y], axis=-1),
            corners=forecast.corners(),
            diag=np.hypot(forecast.length, forecast.width),
            valid=~np.isin(forecast.track_id, np.fromiter(ignore_track_ids, np.int64, len(ignore_track_ids))),
            static=forecast.is_static | (forecast.speed <= STOPPED_SPEED_THRESHOLD_MPS),
        )


@dataclass(frozen=True)
class _Collisions:
    """First collisions of B proposals with O objects.

    Attributes:
        gate: (B,) no-at-fault-collision gate in {0, ``static_collision_score``, 1}.
        time_s: (B,) [s] time of the first at-fault collision (inf: none).
        hit: (B, O) True where the proposal collides with the object (at fault or not).
        first_k: (B, O) sample of that first collision (0 where ``hit`` is False).
    """

    gate: FloatArray
    time_s: FloatArray
    hit: BoolArray
    first_k: np.ndarray


def _area_masks(ego: _EgoBoxes, context: ScoringContext) -> tuple[FloatArray, BoolArray, BoolArray]:
    """Drivable-area gate (B,), centre on the route (B, K) and the TTC's "not behind" samples (B, K): in an
    intersection, off the route or a corner off the drivable area (batched shapely point queries)."""
    b, k = ego.cx.shape
    flat = ego.corners.reshape(-1, 2)
    on_drivable = np.asarray(shapely.intersects_xy(context.drivable_area, flat[:, 0], flat[:, 1]), bool)
    corners_ok = on_drivable.reshape(b, k, 4)
    drivable_gate = np.asarray(corners_ok.all(axis=(1, 2)), np.float64)
    on_route = np.asarray(shapely.intersects_xy(context.on_route_area, ego.cx.ravel(), ego.cy.ravel()), bool).reshape(
        b, k
    )
    in_inter = context.map.in_intersection(ego.xy.reshape(-1, 2)).reshape(b, k)
    loose = in_inter | ~on_route | ~corners_ok.all(axis=-1)
    return drivable_gate, on_route, loose


def _direction_gate(ego: _EgoBoxes, on_route: BoolArray, cfg: PDMScorerConfig) -> FloatArray:
    """(B,) driving-direction gate: the longest distance driven off the route in one contiguous stretch."""
    b, k = ego.cx.shape
    step = np.zeros((b, k))
    step[:, 1:] = np.hypot(np.diff(ego.cx, axis=1), np.diff(ego.cy, axis=1))
    off = ~on_route
    step_off = np.where(off, step, 0.0)
    cum = np.cumsum(step_off, axis=1)
    # reset the running sum where a stretch starts: subtract the cumulative value before the stretch
    start = off & ~np.concatenate([np.zeros((b, 1), bool), off[:, :-1]], axis=1)
    base = np.where(start, cum - step_off, np.nan)
    base = _ffill(base)
    stretch = np.where(off, cum - np.nan_to_num(base), 0.0)
    worst = stretch.max(axis=1)
    return np.where(worst < cfg.direction_compliant_m, 1.0, np.where(worst < cfg.direction_partial_m, 0.5, 0.0))


def _collisions(
    ego: _EgoBoxes,
    forecast: ObjectForecast,
    objs: _ObjectBoxes,
    context: ScoringContext,
    t: FloatArray,
    cfg: PDMScorerConfig,
) -> _Collisions:
    """First collision of every (proposal, object) pair, classified as nuPlan does (all pairs at once);
    ``t``: (K,) [s] sample times from now."""
    b, k = ego.cx.shape
    overlap = _overlap_pairs(ego.xy, ego.corners, ego.diag, objs.xy[:, :k], objs.corners[:, :k], objs.diag, objs.valid)
    hit_any, hit_k = _first_true(overlap, axis=1)  # (B, O)
    gate = np.ones(b)
    t_coll = np.full(b, np.inf)
    bi, oi = np.nonzero(hit_any)
    ki = hit_k[bi, oi]
    moving_ego = ego.speed[bi, ki] > STOPPED_SPEED_THRESHOLD_MPS
    rear = ego.bearing(objs.xy[oi, ki], bi, ki) > REAR_ANGLE_THRESHOLD_RAD
    front = segment_box_overlap(ego.corners[bi, ki, FL], ego.corners[bi, ki, FR], objs.corners[oi, ki])
    at_fault = moving_ego & (objs.static[oi] | (~rear & front))
    lateral = np.flatnonzero(moving_ego & ~objs.static[oi] & ~rear & ~front)
    for j in lateral:  # rare: lane look-ups only for lateral hits
        at_fault[j] = in_multiple_lanes(context.map, ego.corners[bi[j], ki[j]])
    for j in np.flatnonzero(at_fault):
        t_coll[bi[j]] = min(t_coll[bi[j]], float(t[ki[j]]))
        is_agent = int(forecast.agent_type[oi[j]]) != int(AgentType.STATIC)
        gate[bi[j]] = min(gate[bi[j]], 0.0 if is_agent else cfg.static_collision_score)
    return _Collisions(gate, t_coll, hit_any.copy(), hit_k)


@dataclass(frozen=True)
class _ShiftedEgo:
    """Ego box centres carried on at constant velocity for S positive TTC shifts.

    Attributes:
        shifts: (S,) [s] look-ahead shifts.
        kidx: (S, K) forecast sample at each shifted time (held at the last one).
        sx, sy: (S, B, K) [m] shifted box centres.
        eligible: (B, K, O) pairs the TTC checks: a moving ego, a valid object not yet collided with.
    """

    shifts: FloatArray
    kidx: np.ndarray
    sx: FloatArray
    sy: FloatArray
    eligible: BoolArray

    def __post_init__(self) -> None:
        s = self.shifts.shape[0]
        if self.kidx.shape[0] != s or self.sx.shape != self.sy.shape or self.sx.shape[0] != s:
            raise ValueError("_ShiftedEgo: kidx (S, K), sx / sy (S, B, K)")
        if self.eligible.shape[:2] != self.sx.shape[1:]:
            raise ValueError("_ShiftedEgo.eligible must be (B, K, O)")


def _projected_hits(
    cv: bool, shifted: _ShiftedEgo, ego: _EgoBoxes, forecast: ObjectForecast, objs: _ObjectBoxes, loose: BoolArray
) -> tuple[np.ndarray, np.ndarray]:
    """(proposal, sample) indices of the TTC infractions with the objects placed by their forecast at the
    shifted time (``cv`` False), or by their pose now carried on at its heading and speed (``cv`` True)."""
    k = ego.cx.shape[1]
    shifts = shifted.shifts
    if cv:  # the pose at t carried on at its heading and speed; the cone taken at t
        ov = np.where(objs.static, 0.0, forecast.speed)[:, None, None] * shifts[None, :, None]  # (O, S, 1)
        oh = forecast.heading[:, None, :k]  # (O, 1, K)
        ox = forecast.x[:, None, :k] + ov * np.cos(oh)  # (O, S, K)
        oy = forecast.y[:, None, :k] + ov * np.sin(oh)
    else:  # the forecast at t + shift
        ox = forecast.x[:, shifted.kidx]  # (O, S, K)
        oy = forecast.y[:, shifted.kidx]
    dist = np.hypot(
        shifted.sx[..., None] - np.moveaxis(ox, 0, -1)[:, None],
        shifted.sy[..., None] - np.moveaxis(oy, 0, -1)[:, None],
    )
    cand = dist <= 0.5 * (ego.diag + objs.diag)  # (S, B, K, O) circle pre-check
    cand &= shifted.eligible[None]
    si, bi, ki, oi = np.nonzero(cand)
    if not len(si):
        return bi, ki
    ec = box_corners(shifted.sx[si, bi, ki], shifted.sy[si, bi, ki], ego.heading[bi, ki], ego.length, ego.width)
    if cv:
        oc = box_corners(
            ox[oi, si, ki], oy[oi, si, ki], forecast.heading[oi, ki], forecast.length[oi], forecast.width[oi]
        )
        at = ki  # the cone at the unshifted sample (the metric's iteration)
    else:
        at = shifted.kidx[si, ki]
        oc = objs.corners[oi, at]
    hit = boxes_overlap(ec, oc)
    bi, ki, oi, at = bi[hit], ki[hit], oi[hit], at[hit]
    bearing = ego.bearing(objs.xy[oi, at], bi, ki)
    counts = np.where(loose[bi, ki], bearing <= NOT_BEHIND_ANGLE_RAD, bearing < AHEAD_ANGLE_RAD)
    return bi[counts], ki[counts]


def _ttc_infractions(
    ego: _EgoBoxes,
    forecast: ObjectForecast,
    objs: _ObjectBoxes,
    coll: _Collisions,
    loose: BoolArray,
    dt: float,
    cfg: PDMScorerConfig,
) -> BoolArray:
    """(B, K) TTC infractions: constant-velocity shifted footprints against the objects at the shifted time
    (``dt`` [s]: the sample step)."""
    b, k = ego.cx.shape
    ttc_hit = np.zeros((b, k), bool)
    # an overlap at shift 0 is a collision, and collided objects are excluded from TTC: only positive shifts
    shifts = np.array([s for s in cfg.ttc_shifts_s if s > 0.0])
    if not (len(shifts) and forecast.num_objects):
        return ttc_hit
    kf = forecast.time_s.shape[0]
    h = ego.heading
    # an object leaves the TTC check from its first collision with that proposal on, not before it
    # (nuPlan: "collided tracks are excluded from later ... TTC checks")
    not_yet = ~(coll.hit[:, None, :] & (np.arange(k)[None, :, None] >= coll.first_k[:, None, :]))  # (B, K, O)
    shifted = _ShiftedEgo(
        shifts=shifts,
        kidx=np.minimum(np.arange(k)[None, :] + np.round(shifts / dt).astype(np.int64)[:, None], kf - 1),
        sx=ego.cx[None] + (ego.speed * np.cos(h))[None] * shifts[:, None, None],
        sy=ego.cy[None] + (ego.speed * np.sin(h))[None] * shifts[:, None, None],
        eligible=(objs.valid[None, None, :] & not_yet) & (ego.speed > STOPPED_EGO_SPEED_MPS)[:, :, None],
    )
    for cv in {"forecast": (False,), "constant_velocity": (True,), "both": (False, True)}[cfg.ttc_projection]:
        bi, ki = _projected_hits(cv, shifted, ego, forecast, objs, loose)
        ttc_hit[bi, ki] = True
    return ttc_hit


def _progress(
    ego: _EgoBoxes, context: ScoringContext, gates: FloatArray, cfg: PDMScorerConfig
) -> tuple[FloatArray, FloatArray]:
    """(B,) [m] raw centreline progress of the centre and (B,) progress gated and normalised by the best
    proposal's."""
    s0, _ = context.centerline.project(ego.xy[:, 0])
    s1, _ = context.centerline.project(ego.xy[:, -1])
    progress_m = np.maximum(s1 - s0, 0.0)
    gated = progress_m * gates
    best = float(gated.max()) if len(gated) else 0.0
    if best > cfg.progress_min_m:
        return progress_m, gated / best
    return progress_m, np.where(gates > 0, 1.0, 0.0)


# ------------------------------------------------------------------------------------------------ scorer
@dataclass(frozen=True)
class ProposalGates:
    """The multiplier gates of B proposals (all (B,) arrays; the fields of :class:`ProposalScores` of the same
    names, computed by the same code).

    Attributes:
        no_collision, drivable_area, driving_direction: gate values in {0, 0.5, 1}.
        time_to_collision_s: [s] time of the first at-fault collision (inf: none).
    """

    no_collision: FloatArray
    drivable_area: FloatArray
    driving_direction: FloatArray
    time_to_collision_s: FloatArray


@dataclass(frozen=True)
class _Scene:
    """What the gates and the weighted terms share: the proposals' and objects' boxes, the area masks and the
    collisions."""

    t: FloatArray
    dt: float
    ego: _EgoBoxes
    objs: _ObjectBoxes
    loose: BoolArray
    gates: ProposalGates
    coll: _Collisions


def _scene(
    rollout: BicycleRollout,
    forecast: ObjectForecast,
    context: ScoringContext,
    cfg: PDMScorerConfig,
    ignore_track_ids: frozenset[int],
) -> _Scene:
    k = rollout.x.shape[1]
    t = rollout.time_s - rollout.time_s[0]
    dt = float(t[1] - t[0]) if k > 1 else 0.1
    kf = forecast.time_s.shape[0]
    if kf < k:
        raise ValueError(f"forecast has {kf} samples, the rollout needs {k}")
    ego = _EgoBoxes.of(rollout, context.ego_params)
    objs = _ObjectBoxes.of(forecast, ignore_track_ids)
    drivable_gate, on_route, loose = _area_masks(ego, context)
    direction_gate = _direction_gate(ego, on_route, cfg)
    coll = _collisions(ego, forecast, objs, context, t, cfg)
    gates = ProposalGates(coll.gate, drivable_gate, direction_gate, coll.time_s)
    return _Scene(t, dt, ego, objs, loose, gates, coll)


def proposal_gates(
    rollout: BicycleRollout,
    forecast: ObjectForecast,
    context: ScoringContext,
    config: PDMScorerConfig | None = None,
    ignore_track_ids: frozenset[int] = frozenset(),
) -> ProposalGates:
    """The gates of :func:`score_proposals` alone (same arguments), without the TTC, progress and comfort
    terms: for a check that reads only the gates."""
    return _scene(rollout, forecast, context, config or PDMScorerConfig(), ignore_track_ids).gates


def score_proposals(
    rollout: BicycleRollout,
    forecast: ObjectForecast,
    context: ScoringContext,
    config: PDMScorerConfig | None = None,
    ignore_track_ids: frozenset[int] = frozenset(),
) -> ProposalScores:
    """Score B simulated proposals (see the module docstring).

    Args:
        rollout: (B, K) simulated rear-axle states at ``forecast.time_s[:K]`` (same step, starting now).
        forecast: objects over at least K + max shift samples (the last sample is held beyond).
        context: map, centreline, on-route and drivable areas, ego geometry.
        config: weights and thresholds.
        ignore_track_ids: objects excluded from collision and TTC checks (already collided).
    """
    cfg = config or PDMScorerConfig()
    sc = _scene(rollout, forecast, context, cfg, ignore_track_ids)
    g = sc.gates
    ttc_any, ttc_k = _first_true(_ttc_infractions(sc.ego, forecast, sc.objs, sc.coll, sc.loose, sc.dt, cfg), axis=1)
    ttc_term = np.where(ttc_any, 0.0, 1.0)
    gates = g.no_collision * g.drivable_area * g.driving_direction
    progress_m, progress = _progress(sc.ego, context, gates, cfg)
    comfort = _comfortable(rollout, context.ego_params)
    weighted = (cfg.weight_progress * progress + cfg.weight_ttc * ttc_term + cfg.weight_comfort * comfort) / (
        cfg.weight_progress + cfg.weight_ttc + cfg.weight_comfort
    )
    return ProposalScores(
        total=gates * weighted,
        no_collision=g.no_collision,
        drivable_area=g.drivable_area,
        driving_direction=g.driving_direction,
        progress_m=progress_m,
        progress=progress,
        ttc=ttc_term,
        comfort=comfort,
        time_to_collision_s=g.time_to_collision_s,
        time_to_ttc_infraction_s=np.where(ttc_any, sc.t[ttc_k], np.inf),
    )


def _ffill(a: FloatArray) -> FloatArray:
    """Forward-fill NaNs along axis 1."""
    mask = np.isnan(a)
    idx = np.where(~mask, np.arange(a.shape[1])[None, :], 0)
    np.maximum.accumulate(idx, axis=1, out=idx)
    return a[np.arange(a.shape[0])[:, None], idx]
