"""Candidate cost: hard gates x weighted soft terms, vectorised over candidates x time x objects.

Evaluated on what the controller will execute (the candidates rolled through the simulator's LQR tracker +
kinematic bicycle, (K, S) samples) against the object forecast at the same times.

Gates (multiplied; values in {0, 0.5, 1}):

* ``at_fault`` / ``drivable`` / ``direction`` — the benchmark's own logic, computed by PDM-Closed's scorer
  (:func:`gcpgp_opt.planners.pdm_scorer.score_proposals`: nuPlan's at-fault classification, corners in the
  drivable area, wrong-way distance);
* ``margin`` — :func:`margin_collision_gate`: the ego box inflated by ``collision_margin_m`` on every side must
  not touch an object while the ego moves, within ``margin_horizon_s``, where the ego would be at fault by
  nuPlan's rules (not from behind; lateral touches by moving objects only while the ego straddles lanes);
  lexicographic: when no candidate passes it together with the other gates it is dropped for that step.

Soft terms (each a cost in [0, 1], 0 = best):

* ``progress`` — 1 − progress / reference, clipped (centre progress along the route centreline); the reference
  is the best gated progress, or (``progress_reference: predictor``) the probability-weighted progress of the
  gated-in predictor modes — the learned stand-in for the expert that nuPlan's progress metric divides by —
  floored at a fraction of the best;
* ``ttc`` — 1 if a constant-velocity shifted footprint overlaps an object ahead (nuPlan TTC < 0.95 s rule; the
  object at its forecast pose or carried on at its heading and speed, as the metric does);
* ``comfort`` — 1 if nuPlan's six comfort signals leave their bounds;
* ``speed_limit`` — nuPlan's overspeed integral / (tolerance × duration), clipped;
* ``route_deviation`` — mean |lateral offset| from the route centreline / scale, clipped;
* ``mode_probability`` — log(p) / log(floor), clipped (p = 1 -> 0, p <= floor -> 1);
* ``consistency`` — time-weighted mean distance to the previous plan at the same absolute times / scale,
  clipped (the candidates' own 8 s, so the plan ends — what TPI measures — weigh most).

``score = gates x (1 − Σ w_i c_i / Σ w_i)``; ``cost = 1 − score`` is what the selector minimises.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.boxes import FL, FR, box_corners, boxes_overlap, segment_box_overlap
from gcpgp_opt.metrics.collisions import REAR_ANGLE_THRESHOLD_RAD, STOPPED_SPEED_THRESHOLD_MPS
from gcpgp_opt.opt.config import CostConfig, GateConfig, PredictorConfig
from gcpgp_opt.planners.forecast import ObjectForecast
from gcpgp_opt.planners.pdm_scorer import (
    PDMScorerConfig,
    ProposalGates,
    ScoringContext,
    in_multiple_lanes,
    proposal_gates,
    score_proposals,
)
from gcpgp_opt.sim.controller import BicycleRollout
from gcpgp_opt.types import BoolArray, FloatArray, IntArray, VehicleParameters, wrap_angle

TERMS = ("progress", "ttc", "comfort", "speed_limit", "route_deviation", "mode_probability", "consistency")
GATES = ("at_fault", "margin", "drivable", "direction")


@dataclass(frozen=True)
class CandidateScores:
    """Scores of K candidates (every array (K,)).

    Attributes:
        score: gates x (1 − weighted cost) in [0, 1] (higher is better).
        cost: 1 − score.
        gate: product of the gates.
        gates: gate name -> (K,) values in {0, 0.5, 1} (see :data:`GATES`).
        terms: term name -> (K,) costs in [0, 1] (see :data:`TERMS`).
        progress_m: [m] centre progress along the centreline over the rollout.
        time_to_collision_s: [s] first at-fault collision (inf: none).
    """

    score: FloatArray
    cost: FloatArray
    gate: FloatArray
    gates: Mapping[str, FloatArray]
    terms: Mapping[str, FloatArray]
    progress_m: FloatArray
    time_to_collision_s: FloatArray

    def __post_init__(self) -> None:
        k = self.score.shape
        for name in ("cost", "gate", "progress_m", "time_to_collision_s"):
            if getattr(self, name).shape != k:
                raise ValueError(f"CandidateScores.{name} must have shape {k}")
        for d in (self.gates, self.terms):
            for name, arr in d.items():
                if arr.shape != k:
                    raise ValueError(f"CandidateScores {name} must have shape {k}")


def _rear_pairs(hit: BoolArray, pair: IntArray, bearing: FloatArray) -> BoolArray:
    """(P,) the (candidate, object) pairs of ``pair`` (P,) whose first touch in ``hit`` (P,) comes from behind
    (``bearing`` (P,) [rad] from the rear axle above ``REAR_ANGLE_THRESHOLD_RAD``)."""
    hp = np.flatnonzero(hit)
    _, first_of_pair = np.unique(pair[hp], return_index=True)
    rear_pairs = pair[hp[first_of_pair]][bearing[hp[first_of_pair]] > REAR_ANGLE_THRESHOLD_RAD]
    return np.isin(pair, rear_pairs)


def _drop_in_lane_lateral_touches(
    graph: LaneGraph,
    params: VehicleParameters,
    hit: BoolArray,
    lateral: BoolArray,
    bi: IntArray,
    ti: IntArray,
    centre: tuple[FloatArray, FloatArray, FloatArray],
) -> BoolArray:
    """``hit`` (P,) without the lateral touches (P,) of candidates inside one lane at their first lateral touch
    (nuPlan's lateral at-fault rule); ``bi`` / ``ti`` (P,) candidate / sample of each pair, ``centre`` the
    (K, n) ego centre x [m], y [m], heading [rad]."""
    cx, cy, hh = centre
    for b in np.unique(bi[lateral]):  # one lane look-up per candidate: its first lateral touch
        mine = lateral & (bi == b)
        t_first = int(ti[mine].min())
        own = box_corners(cx[b, t_first], cy[b, t_first], hh[b, t_first], params.length, params.width)
        if not in_multiple_lanes(graph, own):
            hit = hit & ~mine
    return hit


def margin_collision_gate(
    x: FloatArray,
    y: FloatArray,
    heading: FloatArray,
    velocity: FloatArray,
    params: VehicleParameters,
    forecast: ObjectForecast,
    margin_m: float,
    num_samples: int,
    ignore: BoolArray | None = None,
    graph: LaneGraph | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Ego boxes inflated by ``margin_m`` vs object boxes at matching samples.

    Args:
        x, y, heading, velocity: (K, S) rear-axle states at ``forecast.time_s[:S]``.
        params: ego geometry (centre box).
        forecast: O objects over >= S samples.
        margin_m: [m] inflation on every side.
        num_samples: only the first n samples are checked.
        ignore: (O,) objects to skip (e.g. already collided).
        graph: lane graph for nuPlan's lateral at-fault rule (None: every lateral touch counts).

    A touch counts when the ego would be at fault by nuPlan's rules applied to the inflated box: never while
    the ego stands still (<= 0.05 m/s) or when the object's first touch of the candidate comes from behind it
    (bearing from the rear axle > 150 deg, "active rear": the whole contact is a rear collision, as nuPlan
    classifies a collision at its onset); always for a stopped / static object or a touch by the ego's
    (inflated) front edge; a lateral touch by a moving object only while the ego is not inside one lane
    (checked at each candidate's first lateral touch; with ``graph`` None every lateral touch counts) — a
    vehicle drifting towards the ego from the next lane does not veto every candidate. Returns (gate (K,) in
    {0, 1}, index of the first touch
    (K,), -1 when none) — a candidate passing 0.29 m ahead of an object fails a 0.3 m margin, 0.31 m passes.
    """
    k, s = x.shape
    n = min(num_samples, s, forecast.time_s.shape[0])
    o = forecast.num_objects
    gate = np.ones(k)
    first = np.full(k, -1.0)
    if o == 0 or n == 0:
        return gate, first
    d = params.rear_axle_to_center
    hx, hy, hh, hv = x[:, :n], y[:, :n], heading[:, :n], velocity[:, :n]
    cx, cy = hx + d * np.cos(hh), hy + d * np.sin(hh)
    ln, wd = params.length + 2.0 * margin_m, params.width + 2.0 * margin_m
    ox, oy = forecast.x[:, :n], forecast.y[:, :n]  # (O, n)
    # circle pre-check on the full (K, n, O) grid, then SAT on the survivors
    diag_e = float(np.hypot(ln, wd))
    diag_o = np.hypot(forecast.length, forecast.width)
    dist = np.hypot(cx[:, :, None] - ox.T[None], cy[:, :, None] - oy.T[None])
    cand = dist <= 0.5 * (diag_e + diag_o)[None, None, :] + 1e-9
    cand &= (hv > STOPPED_SPEED_THRESHOLD_MPS)[:, :, None]
    if ignore is not None:
        cand &= ~ignore[None, None, :]
    bi, ti, oi = np.nonzero(cand)  # sorted by candidate, then sample: the first hit of a pair comes first
    if bi.size == 0:
        return gate, first
    ego_c = box_corners(cx[bi, ti], cy[bi, ti], hh[bi, ti], ln, wd)
    obj_c = box_corners(ox[oi, ti], oy[oi, ti], forecast.heading[oi, ti], forecast.length[oi], forecast.width[oi])
    hit = boxes_overlap(ego_c, obj_c)
    if not hit.any():
        return gate, first
    # nuPlan classifies a collision at its onset: an object whose first touch of this candidate comes from
    # behind (bearing from the rear axle > 150 deg) is a rear collision for the rest of the contact too (a
    # faster follower whose forecast drives through the ego), so none of that pair's touches count
    bearing = np.abs(wrap_angle(np.arctan2(oy[oi, ti] - hy[bi, ti], ox[oi, ti] - hx[bi, ti]) - hh[bi, ti]))
    hit &= ~_rear_pairs(hit, bi * o + oi, bearing)
    if not hit.any():
        return gate, first
    if graph is not None:
        static_obj = forecast.is_static | (forecast.speed <= STOPPED_SPEED_THRESHOLD_MPS)
        front = segment_box_overlap(ego_c[:, FL], ego_c[:, FR], obj_c)
        hit = _drop_in_lane_lateral_touches(graph, params, hit, hit & ~front & ~static_obj[oi], bi, ti, (cx, cy, hh))
        if not hit.any():
            return gate, first
    bh, th = bi[hit], ti[hit]
    gate[bh] = 0.0
    first_idx = np.full(k, np.iinfo(np.int64).max)
    np.minimum.at(first_idx, bh, th)
    first = np.where(first_idx < np.iinfo(np.int64).max, first_idx, -1).astype(np.float64)
    return gate, first


def progress_reference(
    progress_m: FloatArray,
    gate: FloatArray,
    probability: FloatArray,
    reference_mask: BoolArray | None,
    min_fraction: float,
) -> float | None:
    """[m] expected progress of the gated-in reference candidates (predictor modes), or None when there is none.

    The probability-weighted mean progress of the candidates in ``reference_mask`` that pass every gate, at
    least ``min_fraction`` x the best gated progress: the learned model stands in for the expert, whose
    progress is what nuPlan's progress metric divides by (capped at 1 — driving faster than the expert earns
    nothing there).
    """
    if reference_mask is None:
        return None
    ok = reference_mask & (gate > 0)
    if not np.any(ok):
        return None
    prog = np.maximum(progress_m, 0.0)
    w = np.maximum(probability[ok], 0.0)
    mean = float(np.average(prog[ok], weights=w)) if w.sum() > 0 else float(prog[ok].mean())
    best = float((prog * gate).max())
    return max(mean, min_fraction * best)


def progress_cost(
    progress_m: FloatArray, gate: FloatArray, progress_min_m: float, reference_m: float | None = None
) -> FloatArray:
    """1 − gated progress / reference, clipped to [0, 1] (0 for every gated-in candidate when it is tiny).

    The reference is the best gated progress, or ``reference_m`` (:func:`progress_reference`) when given and
    below it.
    """
    gated = np.maximum(progress_m, 0.0) * gate
    best = float(gated.max()) if gated.size else 0.0
    if reference_m is not None:
        best = min(best, reference_m)
    if best > progress_min_m:
        return np.asarray(1.0 - np.clip(gated / best, 0.0, 1.0))
    return np.where(gate > 0, 0.0, 1.0)


def speed_limit_cost(velocity: FloatArray, speed_limit: FloatArray, dt: float, tolerance_mps: float) -> FloatArray:
    """nuPlan's overspeed ratio as a cost: min(1, Σ max(0, v − limit) dt / (tolerance × duration)).

    ``speed_limit`` (K, S) [m/s] may hold inf where there is none.
    """
    over = np.maximum(velocity - speed_limit, 0.0)
    over = np.where(np.isfinite(over), over, 0.0)
    duration = max((velocity.shape[1] - 1) * dt, dt)
    return np.asarray(np.clip(over.sum(axis=1) * dt / (tolerance_mps * duration), 0.0, 1.0))


def route_deviation_cost(lateral_m: FloatArray, scale_m: float) -> FloatArray:
    """min(1, mean |lateral offset| / scale) over the samples (K, S)."""
    return np.asarray(np.clip(np.mean(np.abs(lateral_m), axis=1) / scale_m, 0.0, 1.0))


def mode_probability_cost(probability: FloatArray, floor: float) -> FloatArray:
    """log(p) / log(floor) clipped to [0, 1]: p = 1 costs 0, p <= floor costs 1."""
    p = np.clip(probability, floor, 1.0)
    return np.asarray(np.clip(np.log(p) / np.log(floor), 0.0, 1.0))


def consistency_cost(
    x: FloatArray, y: FloatArray, previous_xy: FloatArray | None, scale_m: float, weights: FloatArray | None = None
) -> FloatArray:
    """min(1, weighted mean distance to the previous plan / scale) where the previous plan is defined.

    Args:
        x, y: (K, S) [m] candidate positions.
        previous_xy: (S, 2) [m] the previous plan at the same absolute times (nan where undefined), or None
            (-> 0 for every candidate).
        scale_m: [m] distance at which the cost saturates.
        weights: (S,) sample weights (default uniform); weights growing with time emphasise where the plans end,
            which is what the temporal plan instability (TPI) measures.
    """
    k = x.shape[0]
    if previous_xy is None:
        return np.zeros(k)
    ok = np.all(np.isfinite(previous_xy), axis=1)
    w = np.ones(ok.shape[0]) if weights is None else np.asarray(weights, np.float64)
    ok &= w > 0
    if not ok.any():
        return np.zeros(k)
    d = np.hypot(x[:, ok] - previous_xy[ok, 0][None], y[:, ok] - previous_xy[ok, 1][None])
    mean = (d * w[ok][None]).sum(axis=1) / w[ok].sum()
    return np.asarray(np.clip(mean / scale_m, 0.0, 1.0))


def combine(
    gates: Mapping[str, FloatArray], terms: Mapping[str, FloatArray], weights: Mapping[str, float]
) -> tuple[FloatArray, FloatArray]:
    """(gate product, score) = (Π gates, Π gates × (1 − Σ w c / Σ w))."""
    names = [n for n in terms if weights.get(n, 0.0) > 0]
    wsum = sum(weights[n] for n in names)
    k = next(iter(terms.values())).shape[0]
    weighted = np.zeros(k)
    for n in names:
        weighted += weights[n] * terms[n]
    weighted = weighted / wsum if wsum > 0 else weighted
    gate = np.ones(k)
    for g in gates.values():
        gate = gate * g
    return gate, gate * np.clip(1.0 - weighted, 0.0, 1.0)


def _margin_gate(
    rollout: BicycleRollout,
    forecast: ObjectForecast,
    context: ScoringContext,
    gates_cfg: GateConfig,
    ignore_track_ids: frozenset[int],
) -> FloatArray:
    """(K,) the margin gate of :func:`margin_collision_gate` over ``gates_cfg.margin_horizon_s``."""
    dt = float(rollout.time_s[1] - rollout.time_s[0])
    n_margin = int(round(gates_cfg.margin_horizon_s / dt)) + 1
    ignore = np.isin(forecast.track_id, np.fromiter(ignore_track_ids, np.int64, len(ignore_track_ids)))
    margin_gate, _ = margin_collision_gate(
        rollout.x,
        rollout.y,
        rollout.heading,
        rollout.velocity,
        context.ego_params,
        forecast,
        gates_cfg.collision_margin_m,
        n_margin,
        ignore,
        context.map,
    )
    return margin_gate


@dataclass(frozen=True)
class CandidateInputs:
    """What :func:`score_candidates` needs of K candidates besides their roll-out (S samples each).

    Attributes:
        probability: (K,) [-] mode probabilities (converted to float64).
        speed_limit: (K, S) [m/s] speed limit at the roll-out samples (inf = none).
        lateral_m: (K, S) [m] lateral offsets of the roll-out from the route centreline.
        previous_xy: (S, 2) [m] the previous plan at the roll-out times (nan where undefined) — or, with
            ``candidate_x`` / ``candidate_y``, (T, 2) at the candidates' own times; None: no previous plan.
        candidate_x, candidate_y: optional (K, T) [m] candidate positions for the consistency term (then weighted
            by time over ``consistency_horizon_s``: the plan ends matter most); None (both): the roll-out, uniform
            weights.
        reference_mask: optional (K,) bool, the candidates whose expected progress normalises the progress term
            when ``cost_cfg.progress_reference`` is "predictor" (the predictor modes); None or no gated-in one ->
            the best gated progress.
    """

    probability: FloatArray
    speed_limit: FloatArray
    lateral_m: FloatArray
    previous_xy: FloatArray | None = None
    candidate_x: FloatArray | None = None
    candidate_y: FloatArray | None = None
    reference_mask: BoolArray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "probability", np.asarray(self.probability, np.float64))
        k = self.probability.shape
        if len(k) != 1:
            raise ValueError("CandidateInputs.probability must have shape (K,)")
        if self.speed_limit.ndim != 2 or self.speed_limit.shape[0] != k[0]:
            raise ValueError("CandidateInputs.speed_limit must have shape (K, S)")
        if self.lateral_m.shape != self.speed_limit.shape:
            raise ValueError("CandidateInputs.lateral_m must match speed_limit (K, S)")
        if (self.candidate_x is None) != (self.candidate_y is None):
            raise ValueError("CandidateInputs.candidate_x and candidate_y are given together or not at all")
        if self.candidate_x is not None and self.candidate_y is not None:
            if self.candidate_x.shape != self.candidate_y.shape or self.candidate_x.shape[0] != k[0]:
                raise ValueError("CandidateInputs.candidate_x / candidate_y must have one shape (K, T)")
        if self.previous_xy is not None and (self.previous_xy.ndim != 2 or self.previous_xy.shape[1] != 2):
            raise ValueError("CandidateInputs.previous_xy must have shape (S, 2) or (T, 2)")
        if self.reference_mask is not None and self.reference_mask.shape != k:
            raise ValueError("CandidateInputs.reference_mask must have shape (K,)")

    @property
    def candidate_xy(self) -> tuple[FloatArray, FloatArray] | None:
        """(candidate_x, candidate_y), or None when they are not given."""
        if self.candidate_x is None or self.candidate_y is None:
            return None
        return self.candidate_x, self.candidate_y


def _pdm_config(gates_cfg: GateConfig, cost_cfg: CostConfig) -> PDMScorerConfig:
    """The benchmark-metric scorer's settings of :func:`score_candidates` (its own weights are not used)."""
    return PDMScorerConfig(
        weight_progress=1.0,
        weight_ttc=1.0,
        weight_comfort=1.0,
        static_collision_score=gates_cfg.static_collision_score,
        direction_compliant_m=gates_cfg.direction_compliant_m,
        direction_partial_m=gates_cfg.direction_partial_m,
        progress_min_m=cost_cfg.progress_min_m,
        ttc_shifts_s=cost_cfg.ttc_shifts_s,
        # an object at a shifted sample is checked at its forecast pose and at nuPlan's TTC projection (its pose
        # now carried on at its heading and speed): a car cutting in that the lane-following forecast returns to
        # its lane still counts, as it does in the metric
        ttc_projection="both",
    )


def candidate_gates(
    rollout: BicycleRollout,
    forecast: ObjectForecast,
    context: ScoringContext,
    gates_cfg: GateConfig,
    cost_cfg: CostConfig,
    ignore_track_ids: frozenset[int] = frozenset(),
) -> ProposalGates:
    """The benchmark's own gates of :func:`score_candidates` (at-fault collision with its time, drivable area,
    driving direction) alone, from the same code: what a check that reads no soft term needs."""
    return proposal_gates(rollout, forecast, context, _pdm_config(gates_cfg, cost_cfg), ignore_track_ids)


def score_candidates(
    rollout: BicycleRollout,
    inputs: CandidateInputs,
    forecast: ObjectForecast,
    context: ScoringContext,
    gates_cfg: GateConfig,
    cost_cfg: CostConfig,
    predictor_cfg: PredictorConfig,
    ignore_track_ids: frozenset[int] = frozenset(),
) -> CandidateScores:
    """Score K simulated candidates (module docstring).

    Args:
        rollout: (K, S) simulated rear-axle states starting now, at the forecast's step.
        inputs: the candidates' probabilities, speed limits, lateral offsets, previous plan and positions.
        forecast: objects over >= S + max TTC shift samples.
        context: PDM scoring context (map, centreline, on-route and drivable areas, ego geometry).
        gates_cfg, cost_cfg, predictor_cfg: configuration.
        ignore_track_ids: objects excluded (already collided).
    """
    base = score_proposals(rollout, forecast, context, _pdm_config(gates_cfg, cost_cfg), ignore_track_ids)
    dt = float(rollout.time_s[1] - rollout.time_s[0])
    margin_gate = _margin_gate(rollout, forecast, context, gates_cfg, ignore_track_ids)
    if not np.any(margin_gate * base.no_collision * base.drivable_area * base.driving_direction > 0):
        # lexicographic margin: when no candidate keeps the margin, the benchmark's own gates decide alone
        margin_gate = np.ones_like(margin_gate)
    gates = {
        "at_fault": base.no_collision,
        "margin": margin_gate,
        "drivable": base.drivable_area,
        "direction": base.driving_direction,
    }
    gate_all = base.no_collision * margin_gate * base.drivable_area * base.driving_direction
    prob = inputs.probability
    ref = None
    if cost_cfg.progress_reference == "predictor":
        ref = progress_reference(
            base.progress_m, gate_all, prob, inputs.reference_mask, cost_cfg.progress_reference_min_fraction
        )
    terms = {
        "progress": progress_cost(base.progress_m, gate_all, cost_cfg.progress_min_m, ref),
        "ttc": 1.0 - base.ttc,
        "comfort": 1.0 - base.comfort,
        "speed_limit": speed_limit_cost(rollout.velocity, inputs.speed_limit, dt, cost_cfg.speed_tolerance_mps),
        "route_deviation": route_deviation_cost(inputs.lateral_m, cost_cfg.route_deviation_scale_m),
        "mode_probability": mode_probability_cost(prob, predictor_cfg.probability_floor),
        "consistency": _consistency(rollout, inputs.previous_xy, inputs.candidate_xy, cost_cfg),
    }
    return _assemble(gates, terms, cost_cfg, base.progress_m, base.time_to_collision_s)


def _assemble(
    gates: Mapping[str, FloatArray],
    terms: Mapping[str, FloatArray],
    cost_cfg: CostConfig,
    progress_m: FloatArray,
    time_to_collision_s: FloatArray,
) -> CandidateScores:
    """Gates and terms combined with the configured weights (:func:`combine`) into :class:`CandidateScores`."""
    weights = {n: float(getattr(cost_cfg.weights, n)) for n in TERMS}
    gate, score = combine(gates, terms, weights)
    return CandidateScores(
        score=score,
        cost=1.0 - score,
        gate=gate,
        gates=gates,
        terms=terms,
        progress_m=progress_m,
        time_to_collision_s=time_to_collision_s,
    )


def with_progress_reference(
    scores: CandidateScores,
    probability: npt.ArrayLike,
    reference_mask: BoolArray,
    cost_cfg: CostConfig,
    min_fraction: float,
) -> CandidateScores:
    """The same scores with the progress term normalised by the reference candidates' expected progress.

    Gates and every other term are kept (no new rollout or scoring); see :func:`progress_reference`.
    """
    ref = progress_reference(
        scores.progress_m, scores.gate, np.asarray(probability, np.float64), reference_mask, min_fraction
    )
    terms = dict(scores.terms)
    terms["progress"] = progress_cost(scores.progress_m, scores.gate, cost_cfg.progress_min_m, ref)
    return _assemble(scores.gates, terms, cost_cfg, scores.progress_m, scores.time_to_collision_s)


def _consistency(
    rollout: BicycleRollout,
    previous_xy: FloatArray | None,
    candidate_xy: tuple[FloatArray, FloatArray] | None,
    cfg: CostConfig,
) -> FloatArray:
    if candidate_xy is None:
        return consistency_cost(rollout.x, rollout.y, previous_xy, cfg.consistency_scale_m)
    cx, cy = candidate_xy
    dt = float(rollout.time_s[1] - rollout.time_s[0])
    t = np.arange(cx.shape[1]) * dt
    w = np.where(t <= cfg.consistency_horizon_s + 1e-9, t, 0.0)
    return consistency_cost(cx, cy, previous_xy, cfg.consistency_scale_m, w)
