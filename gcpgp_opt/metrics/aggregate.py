"""Scenario scores: the closed-loop score (CLS-NR / CLS-R) and the open-loop score (OLS).

Closed loop (``nuplan_benchmark.md`` §1.1, the devkit YAML — driving direction is a multiplier):

    score = (prod of multipliers) * (sum_w lambda_w s_w) / (sum_w lambda_w)

multipliers {no_at_fault_collisions, drivable_area_compliance, ego_is_making_progress,
driving_direction_compliance}; weights {ego_progress_along_expert_route 5, time_to_collision_within_bound 5,
speed_limit_compliance 4, ego_is_comfortable 2}.

Metrics are registered in a :class:`MetricRegistry` (name -> function of the shared
:class:`ClosedLoopInputs`, role, weight); registering a name twice raises. Shared intermediate results
(route objects, collisions, progress) are computed once by :func:`build_closed_loop_inputs` and passed in as
values: no metric reads another metric's state.

A failed history (planner failures or a simulation error) scores 0; its metrics are still computed where
possible (``nan`` where not) and ``MetricResults.failed`` / ``failure`` say why.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.boxes import ego_footprint
from gcpgp_opt.metrics.collisions import CollisionGroup, CollisionResult, compute_collisions
from gcpgp_opt.metrics.comfort import comfort_maxima, comfort_signals, is_comfortable
from gcpgp_opt.metrics.drivable_area import compute_drivable_area
from gcpgp_opt.metrics.driving_direction import compute_driving_direction
from gcpgp_opt.metrics.open_loop import compute_open_loop, plan_expert_errors
from gcpgp_opt.metrics.planning import displacement_metrics_8s, temporal_plan_instability
from gcpgp_opt.metrics.progress import ProgressResult, compute_progress, devkit_expert_states
from gcpgp_opt.metrics.route_objects import RouteEntry, RouteObjects, assign_route, compute_route_objects
from gcpgp_opt.metrics.speed_limit import compute_speed_limit
from gcpgp_opt.metrics.ttc import compute_ttc
from gcpgp_opt.sim.history import SimulationHistory
from gcpgp_opt.types import AgentTracks, BoolArray, EgoStates, FloatArray, VehicleParameters

CLOSED_LOOP_KEYS = (
    "no_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "ego_is_making_progress",
    "ego_progress_along_expert_route",
    "time_to_collision_within_bound",
    "speed_limit_compliance",
    "ego_is_comfortable",
)
OPEN_LOOP_KEYS = ("ols", "ade", "fde", "ahe", "fhe", "miss_rate", "ade_8s", "fde_8s", "mr_8s", "tpi_m")
MULTIPLIER = "multiplier"
WEIGHTED = "weighted"


class DuplicateMetricError(ValueError):
    """Raised when a metric name is registered twice."""


@dataclass(frozen=True)
class MetricResults:
    """Scores of one simulated scenario.

    Attributes:
        score: CLS or OLS scenario score in [0, 1] (0 for a failed history).
        metrics: exactly :data:`CLOSED_LOOP_KEYS` or :data:`OPEN_LOOP_KEYS`. Closed loop: the eight metric
            scores in [0, 1]. Open loop: ``ols``; ``ade``/``fde``/``ahe``/``fhe`` the nuPlan sub-scores in
            [0, 1]; ``miss_rate`` the nuPlan miss-rate multiplier (0 or 1); ``ade_8s``/``fde_8s`` [m],
            ``mr_8s`` (share of frames, 2 m threshold) the paper metrics; ``tpi_m`` [m]. ``nan`` = not computable.
        extras: statistics (raw errors, collision counts per group, min TTC, max overspeed, comfort maxima, ...).
        failed: the history failed (planner failure or simulation error).
        failure: one-line reason when failed.
    """

    score: float
    metrics: dict[str, float]
    extras: dict[str, float] = field(default_factory=dict)
    failed: bool = False
    failure: str | None = None

    def __post_init__(self) -> None:
        keys = tuple(self.metrics)
        if set(keys) not in (set(CLOSED_LOOP_KEYS), set(OPEN_LOOP_KEYS)):
            raise ValueError(f"MetricResults.metrics has unexpected keys {sorted(keys)}")
        if not (0.0 <= self.score <= 1.0):
            raise ValueError(f"MetricResults.score {self.score} outside [0, 1]")
        if self.failed and self.score != 0.0:
            raise ValueError("a failed history must score 0")


@dataclass(frozen=True)
class ClosedLoopInputs:
    """Everything the closed-loop metrics share, computed once per history (I iterations, N tracks).

    Attributes:
        graph: the map.
        ego: (I,) driven rear-axle states; params: ego geometry; agents: (N, I) observed tracks.
        centers: (I, 2) [m] ego centres; corners: (I, 4, 2) [m] footprint corners (FL, RL, RR, FR).
        route: ego route objects; rear_in_intersection: (I,) rear axle inside an intersection polygon.
        expert_centers: (I + 1, 2) [m] expert centres of iterations 0 .. I (the devkit's expert holds one state
            more than the history, :func:`~gcpgp_opt.metrics.progress.devkit_expert_states`);
            expert_route: (I + 1,) expert centre route objects.
        collisions: collision result; progress: progress result.
    """

    graph: LaneGraph
    ego: EgoStates
    params: VehicleParameters
    agents: AgentTracks
    centers: FloatArray
    corners: FloatArray
    route: RouteObjects
    rear_in_intersection: BoolArray
    expert_centers: FloatArray
    expert_route: tuple[RouteEntry, ...]
    collisions: CollisionResult
    progress: ProgressResult


@dataclass(frozen=True)
class MetricOutput:
    """One metric's score in [0, 1] and its statistics."""

    score: float
    extras: dict[str, float] = field(default_factory=dict)


MetricFn = Callable[[ClosedLoopInputs], MetricOutput]


@dataclass(frozen=True)
class MetricSpec:
    """A registered metric: name, function, role (multiplier or weighted) and weight (weighted only)."""

    name: str
    fn: MetricFn
    role: str
    weight: float = 0.0

    def __post_init__(self) -> None:
        if self.role not in (MULTIPLIER, WEIGHTED):
            raise ValueError(f"metric {self.name}: role must be {MULTIPLIER!r} or {WEIGHTED!r}")
        if self.role == WEIGHTED and not self.weight > 0:
            raise ValueError(f"metric {self.name}: a weighted metric needs a positive weight")


class MetricRegistry:
    """Ordered name -> :class:`MetricSpec` map; registering a name twice raises :class:`DuplicateMetricError`."""

    def __init__(self) -> None:
        self._specs: dict[str, MetricSpec] = {}

    def register(self, spec: MetricSpec) -> None:
        if spec.name in self._specs:
            raise DuplicateMetricError(f"metric {spec.name!r} is already registered")
        self._specs[spec.name] = spec

    def __getitem__(self, name: str) -> MetricSpec:
        return self._specs[name]

    def __iter__(self) -> Iterator[MetricSpec]:
        return iter(self._specs.values())

    def __len__(self) -> int:
        return len(self._specs)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._specs)

    def aggregate(self, scores: Mapping[str, float]) -> float:
        """prod(multipliers) * weighted mean(weighted), over the registered metrics."""
        return aggregate_scores(scores, self)


def aggregate_scores(scores: Mapping[str, float], registry: MetricRegistry) -> float:
    """The nuPlan scenario score of metric scores (module docstring)."""
    mult = 1.0
    num = den = 0.0
    for spec in registry:
        s = float(scores[spec.name])
        if spec.role == MULTIPLIER:
            mult *= s
        else:
            num += spec.weight * s
            den += spec.weight
    return mult * (num / den if den > 0 else 1.0)


# ------------------------------------------------------------------ closed-loop metric functions
def _m_collisions(x: ClosedLoopInputs) -> MetricOutput:
    c = x.collisions
    ex = {f"at_fault_collisions_{g.name.lower()}": float(c.group_counts[g]) for g in CollisionGroup}
    ex["collisions_total"] = float(np.sum(c.first_index >= 0))
    ex["max_at_fault_collision_energy_mps"] = float(c.energy[c.at_fault].max()) if c.at_fault.any() else 0.0
    return MetricOutput(c.score, ex)


def _m_drivable(x: ClosedLoopInputs) -> MetricOutput:
    r = compute_drivable_area(x.graph, x.corners, x.route)
    return MetricOutput(r.score, {"max_corner_outside_m": r.max_outside_distance_m, "far_corners": float(r.far.sum())})


def _m_direction(x: ClosedLoopInputs) -> MetricOutput:
    r = compute_driving_direction(x.graph, x.centers, x.route.center, x.ego.time_s)
    return MetricOutput(r.score, {"max_backwards_progress_m": r.max_backwards_m})


def _m_making_progress(x: ClosedLoopInputs) -> MetricOutput:
    return MetricOutput(x.progress.making_progress)


def _m_progress(x: ClosedLoopInputs) -> MetricOutput:
    p = x.progress
    return MetricOutput(p.ratio, {"ego_progress_m": p.ego_progress_m, "expert_progress_m": p.expert_progress_m})


def _m_ttc(x: ClosedLoopInputs) -> MetricOutput:
    r = compute_ttc(x.ego, x.params, x.agents, x.route.single_lane, x.rear_in_intersection, x.collisions)
    return MetricOutput(r.score, {"min_ttc_s": r.min_ttc_s})


def _m_speed(x: ClosedLoopInputs) -> MetricOutput:
    r = compute_speed_limit(x.graph, x.route.center, x.ego.speed, x.ego.time_s)
    return MetricOutput(r.score, {"max_overspeed_mps": r.max_overspeed_mps})


def _m_comfort(x: ClosedLoopInputs) -> MetricOutput:
    sig = comfort_signals(x.ego, x.params)
    ex = {f"max_abs_{k}": v for k, v in comfort_maxima(sig).items()}
    ex["min_lon_acceleration"] = float(sig["lon_acceleration"].min())
    return MetricOutput(float(bool(is_comfortable(sig))), ex)


def closed_loop_registry() -> MetricRegistry:
    """A fresh registry of the eight nuPlan closed-loop metrics with the devkit roles and weights."""
    reg = MetricRegistry()
    reg.register(MetricSpec("no_at_fault_collisions", _m_collisions, MULTIPLIER))
    reg.register(MetricSpec("drivable_area_compliance", _m_drivable, MULTIPLIER))
    reg.register(MetricSpec("driving_direction_compliance", _m_direction, MULTIPLIER))
    reg.register(MetricSpec("ego_is_making_progress", _m_making_progress, MULTIPLIER))
    reg.register(MetricSpec("ego_progress_along_expert_route", _m_progress, WEIGHTED, 5.0))
    reg.register(MetricSpec("time_to_collision_within_bound", _m_ttc, WEIGHTED, 5.0))
    reg.register(MetricSpec("speed_limit_compliance", _m_speed, WEIGHTED, 4.0))
    reg.register(MetricSpec("ego_is_comfortable", _m_comfort, WEIGHTED, 2.0))
    return reg


def closed_loop_score(scores: Mapping[str, float]) -> float:
    """CLS scenario score of the eight closed-loop metric scores."""
    return aggregate_scores(scores, closed_loop_registry())


def build_closed_loop_inputs(history: SimulationHistory) -> ClosedLoopInputs:
    """Shared geometry, route objects, collisions and progress of a history (computed once)."""
    sc = history.scenario
    graph, params, ego, agents = sc.map, sc.ego_params, history.ego, history.agents
    centers = ego.center_xy(params)
    corners = ego_footprint(ego, params)
    route = compute_route_objects(graph, centers, corners)
    rear_inter = graph.in_intersection(np.stack([ego.x, ego.y], axis=-1)) if len(ego) else np.zeros(0, bool)
    expert = devkit_expert_states(sc, len(ego))
    expert_centers = expert.center_xy(params)
    expert_route = tuple(assign_route(graph, expert_centers))
    collisions = compute_collisions(ego, params, agents, route.single_lane, corners)
    progress = compute_progress(graph, centers, expert_centers, expert_route)
    return ClosedLoopInputs(
        graph=graph,
        ego=ego,
        params=params,
        agents=agents,
        centers=centers,
        corners=corners,
        route=route,
        rear_in_intersection=rear_inter,
        expert_centers=expert_centers,
        expert_route=expert_route,
        collisions=collisions,
        progress=progress,
    )


def _failure_reason(history: SimulationHistory) -> str | None:
    if history.error is not None:
        return history.error
    if history.failures:
        it, why = history.failures[0]
        more = f" (+{len(history.failures) - 1} more)" if len(history.failures) > 1 else ""
        return f"planner failed at iteration {it}: {why}{more}"
    return None


def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"


def score_closed_loop(history: SimulationHistory, registry: MetricRegistry | None = None) -> MetricResults:
    """CLS-NR / CLS-R scenario score of a closed-loop history (module docstring).

    ``extras`` holds each metric's statistics (prefixed by nothing; names are unique), ``tpi_m`` over all
    consecutive plans, ``multi_lane_frames`` and, when something could not be computed, ``errors`` (count).
    """
    reg = closed_loop_registry() if registry is None else registry
    failure = _failure_reason(history)
    metrics = {name: float("nan") for name in CLOSED_LOOP_KEYS}
    extras: dict[str, float] = {
        "failed": float(failure is not None),
        "num_planner_failures": float(len(history.failures)),
    }
    errors: list[str] = []
    try:
        inputs: ClosedLoopInputs | None = build_closed_loop_inputs(history)
    except Exception as exc:  # a broken (failed) history: report, score 0
        if failure is None:
            raise
        inputs = None
        errors.append(f"inputs: {_one_line(exc)}")
    if inputs is not None:
        extras["multi_lane_frames"] = float(np.sum(~inputs.route.single_lane))
        for spec in reg:
            try:
                out = spec.fn(inputs)
            except Exception as exc:
                if failure is None and not isinstance(exc, ValueError):
                    raise
                errors.append(f"{spec.name}: {_one_line(exc)}")
                continue
            metrics[spec.name] = float(out.score)
            for k, v in out.extras.items():
                extras[k] = float(v)
    try:
        extras["tpi_m"] = temporal_plan_instability(history.trajectories, history.dt)
    except Exception as exc:
        errors.append(f"tpi: {_one_line(exc)}")
        extras["tpi_m"] = float("nan")
    if errors:
        extras["errors"] = float(len(errors))
        if failure is None:
            failure = "; ".join(errors)
    if failure is not None:
        return MetricResults(score=0.0, metrics=metrics, extras=extras, failed=True, failure=failure)
    score = reg.aggregate(metrics)
    return MetricResults(score=float(min(1.0, max(0.0, score))), metrics=metrics, extras=extras)


def score_open_loop(history: SimulationHistory) -> MetricResults:
    """OLS scenario score of a history, with the paper's 8 s ADE / FDE / MR and the TPI."""
    failure = _failure_reason(history)
    nan = float("nan")
    metrics = {name: nan for name in OPEN_LOOP_KEYS}
    extras: dict[str, float] = {
        "failed": float(failure is not None),
        "num_planner_failures": float(len(history.failures)),
    }
    errors: list[str] = []
    try:
        err = plan_expert_errors(history)
        ol = compute_open_loop(err)
        dm = displacement_metrics_8s(err)
        metrics.update(
            ols=ol.score,
            ade=ol.ade,
            fde=ol.fde,
            ahe=ol.ahe,
            fhe=ol.fhe,
            miss_rate=ol.miss_rate_score,
            ade_8s=dm.ade_m,
            fde_8s=dm.fde_m,
            mr_8s=dm.miss_rate,
        )
        extras.update(ade_m=ol.ade_m, fde_m=ol.fde_m, ahe_rad=ol.ahe_rad, fhe_rad=ol.fhe_rad)
        extras.update({f"miss_rate_{h}s": v for h, v in ol.miss_rates.items()})
        extras["evaluated_frames"] = float(err.num_frames)
        extras["covered_horizons"] = float(len(ol.horizons_s))
        extras["frames_8s"] = float(dm.num_frames)
    except Exception as exc:
        if failure is None and not isinstance(exc, ValueError):
            raise
        errors.append(f"ols: {_one_line(exc)}")
    try:
        metrics["tpi_m"] = temporal_plan_instability(history.trajectories, history.dt)
    except Exception as exc:
        errors.append(f"tpi: {_one_line(exc)}")
    if errors:
        extras["errors"] = float(len(errors))
        if failure is None:
            failure = "; ".join(errors)
    if failure is not None:
        return MetricResults(score=0.0, metrics=metrics, extras=extras, failed=True, failure=failure)
    score = metrics["ols"]
    if not math.isfinite(score):
        return MetricResults(score=0.0, metrics=metrics, extras=extras, failed=True, failure="ols not computable")
    return MetricResults(score=float(score), metrics=metrics, extras=extras)
