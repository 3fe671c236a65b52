"""gcpgp-opt: GC-PGP candidates + rule-based fallbacks -> cost-based selector -> path QP -> speed QP -> ruckig.

Recipe, every 0.1 s step (numbers are ``configs/gcpgp_opt.yaml`` defaults):

1. **Features** — (first step, or when the ego leaves it) the route centreline (PDM's Dijkstra over on-route
   lanes), its spline reference path, lane corridor and speed limits (:class:`~gcpgp_opt.opt.smoothing.RouteFrame`);
   every step the object forecast (constant velocity, 8 s at 0.1 s) plus RED on-route connectors as static
   boxes, and the ego's Frenet state.
2. **GC-PGP** — the predictor's ego modes (hard route mask), sampled with common random numbers (the same
   generator seed every step, ``predictor.common_random_numbers``). A predictor that cannot be built (unknown
   variant, missing / corrupt / refused checkpoint) raises :class:`PredictorUnavailableError` (from
   :meth:`GCPGPOptPlanner.preflight` and ``initialize``) unless the planner was made with
   ``allow_predictor_fallback=True``: then it runs on rule-based candidates only, counted every step as
   ``fallback.predictor = 1`` and ``fallback.predictor_unavailable = 1``. A predictor failing at run time
   (exception, bad output) -> rule-based candidates for that step, ``fallback.predictor = 1``.
3. **Candidates** — modes (and each mode's speed profile along the route centreline,
   ``candidates.mode_centerline``) + the previous executed plan shifted to now + PDM proposals (centreline ±1 m
   × IDM speed targets; ``candidates.rule_based``) + an emergency stop (:mod:`gcpgp_opt.opt.candidates`). The
   ablations ``gcpgp-opt-rules-only`` (``predictor.enabled`` off: no modes, so the progress term is normalised
   by the best gated progress and there is no tail) and ``gcpgp-opt-learned-only`` (``candidates.rule_based``
   off) are the same pipeline without one source.
4. **Selection** — every candidate is rolled through the simulator's own LQR tracker + kinematic bicycle
   for 4 s and scored on that rollout: hard gates (at-fault collision, collision margin, drivable area,
   driving direction) × weighted terms (progress, TTC, comfort, speed limit, route deviation, mode
   probability, consistency with the previous plan) (:mod:`gcpgp_opt.opt.cost`); arg-max with hysteresis
   towards the previous plan, PDM's emergency brake (:mod:`gcpgp_opt.opt.selector`).
   **Tail** (``tail``) — the plan's long-horizon forecast from ``tail.start_s``: the stations of the most
   probable gated-in mode, filtered over the steps (or a second selection over the same scores).
5. **Initial state** — (v, a) from the previous plan at the current time unless it deviates from the
   measurement by more than the thresholds (Autoware's rule), else the measured speed.
6. **Path QP** — l(s) along the reference path (refitted by a smoothing spline where it curves more than the
   car can steer or its curvature jumps at a kinked join) towards the selected candidate's offset inside the
   lane corridor, curvature and steering-rate limits; failure -> a QP path along the centreline, then the raw
   candidate path (``fallback.path_qp``).
7. **Speed QP** — s(t) under speed and curvature limits, lead / crossing / red-light / path-end station
   bounds, towards the candidate's s(t), v(t); re-solved (up to 3 passes) with the curvature limit at the
   stations the solution reaches; a solve at the iteration cap is retried cold with relaxed tolerances;
   failure -> ruckig cruise / stop, capped by the curve limits it may reach (``fallback.speed_qp``). The
   **command window** (``speed_qp.command_*``) bounds the speed 1 s ahead so that the LQR's first command stays
   within 0.9 m/s^2 of the measured acceleration (a plan that leaves it at jerk j asks the 1 s look-ahead for a
   step of ~j/2 at once: a recorded start's comfort failure); a hard station bound outranks it.
   **CasADi** (optional, ``casadi.enabled``, between the speed QP and ruckig) refines the QP plan with a
   kinematic-bicycle NLP; ruckig then tracks the refined stations along the refined path; failure keeps the
   QP result (``fallback.casadi``).
8. **Ruckig** — the executed jerk-limited profile through the QP's 1 s knots (or cruise / stop / emergency);
   ruckig errors end in a safe stop (``fallback.ruckig``).
9. **Compose** — s(t) with l(s) to Cartesian rear-axle poses: an 8 s trajectory at 0.1 s from the current
   state. **Final check**: the composed plan differs from the scored candidate (tighter speed / acceleration
   bounds, yields), so it is rolled through the controller and re-gated; a failure smooths the next-best
   candidates (``selector.max_retries``), then the emergency stop (``fallback.final_check``); executed-plan
   limit checks (``violations.*``). With the tail, steps 6-9 run a second time on the selected candidate with
   the tail as the speed reference (its speed QP tracks stations with ``tail.station_weight`` from
   ``tail.start_s`` on): that plan is returned (re-gated in the same batched roll-out), the untailed one stays the
   planner's own (previous plan, consistency, initial state) — unless only the tail plan passes the check: then
   it is driven as well (``tail.driven``).
10. **Safety gates** (``safety``) — a returned plan heading against the route (or from a moving ego that does),
   or whose speed, lateral acceleration or curvature exceeds ``safety.limit_factor`` x ``limits`` after
   smoothing, is replaced by a straight braking trajectory (``fallback.safety_heading`` /
   ``fallback.safety_limits``, with ``fallback.emergency_stop``).

The stages are the objects of :mod:`gcpgp_opt.opt.stages`; :meth:`GCPGPOptPlanner._plan` is the recipe.
:meth:`GCPGPOptPlanner.last_report` is the typed :class:`~gcpgp_opt.opt.report.StepReport` of the last step;
:meth:`GCPGPOptPlanner.step_report` its flat form: ``time_ms.<stage>``, ``fallback.<stage>`` (1 when that
stage fell back this step), ``violations.<limit>`` (1 when the returned plan breaks a configured limit),
``origin.<origin>`` (1 for the returned plan's origin: ``learned`` / ``rule_based`` / ``emergency``; a kept previous
plan counts as the candidate it started as) and a few diagnostics (selected kind, score, number of candidates).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from gcpgp_opt.opt.candidates import (
    CandidateKind,
    CandidateSet,
    OutputGrid,
    centerline_mode_candidates,
    emergency_candidate,
    predictor_candidates,
    previous_plan_candidate,
    rule_based_candidates,
    sample_trajectory,
)
from gcpgp_opt.opt.config import GCPGPOptConfig, load_opt_config
from gcpgp_opt.opt.cost import CandidateScores
from gcpgp_opt.opt.report import FALLBACK_STAGES, ORIGINS, VIOLATIONS, SelectionSummary, StepReport
from gcpgp_opt.opt.route_frame import ReferenceFit
from gcpgp_opt.opt.selector import Selection
from gcpgp_opt.opt.smoothing import CasadiStage, ComposedPlan, ObjectsInFrame, Refiner, RouteFrame, Smoother
from gcpgp_opt.opt.stages import (
    Executed,
    ExecutionStage,
    Features,
    FinalCheck,
    SafetyGate,
    SelectionStage,
    SmoothingStage,
    TailFilter,
)
from gcpgp_opt.planners.base import AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.planners.centerline import CenterlineError, RoutePath, route_centerline
from gcpgp_opt.planners.forecast import (
    EgoBox,
    ForecastMemory,
    ObjectForecast,
    measured_accelerations,
    step_forecast_tracked,
)
from gcpgp_opt.planners.pdm_closed import PDMClosedConfig, braking_trajectory
from gcpgp_opt.planners.pdm_scorer import ScoringContext
from gcpgp_opt.resources import resolve_checkpoint
from gcpgp_opt.sim.bicycle import KinematicBicycle
from gcpgp_opt.sim.controller import BicycleRollout, TwoStageController
from gcpgp_opt.sim.tracker import LQRTracker
from gcpgp_opt.types import FloatArray, Trajectory, wrap_angle
from solvers.speed_qp import SpeedQPResult

__all__ = [
    "FALLBACK_STAGES",
    "VIOLATIONS",
    "GCPGPOptPlanner",
    "PredictorUnavailableError",
    "make_gcpgp_opt",
    "make_gcpgp_opt_learned_only",
    "make_gcpgp_opt_rules_only",
]


class PredictorUnavailableError(ValueError):
    """The configured predictor cannot be built (e.g. its checkpoint is missing, corrupt or refused) and the
    planner was not made with ``allow_predictor_fallback=True``."""


_ORIGIN_OF_KIND = {
    int(CandidateKind.PREDICTOR): "learned",
    int(CandidateKind.RULE_BASED): "rule_based",
    int(CandidateKind.EMERGENCY): "emergency",
}
"""The step-report origin (:data:`~gcpgp_opt.opt.report.ORIGINS`) of a fresh candidate's kind."""
_REBUILD_LATERAL_M = 5.0  # [m] rebuild the centreline when the ego is this far off it
_REBUILD_REMAINING_M = 40.0  # [m] ... or when less than this is left ahead of it (and more route exists)


def _trajectory(plan: ComposedPlan) -> Trajectory:
    """The composed plan as a planner trajectory (times relative to now, headings wrapped)."""
    return Trajectory(
        time_s=plan.t.copy(),
        x=plan.x,
        y=plan.y,
        heading=wrap_angle(plan.heading),
        velocity=plan.velocity,
        acceleration=plan.acceleration,
    )


def _read_only(a: FloatArray) -> FloatArray:
    a.flags.writeable = False
    return a


def executed_violations(plan: ComposedPlan, cfg: GCPGPOptConfig, emergency: bool = False) -> dict[str, float]:
    """1.0 per limit that the executed plan breaks anywhere (configured ``limits`` with relative tolerance).

    An emergency stop is checked against ``limits.emergency_a_min_mps2`` / ``emergency_j_max_mps3`` instead of
    the comfort deceleration and jerk.
    """
    lim = cfg.limits
    tol = 1.0 + lim.tolerance
    a = plan.acceleration
    jerk = np.diff(a) / np.diff(plan.t)
    moving = plan.velocity > 0.1
    lat = plan.velocity**2 * np.abs(plan.curvature)
    a_min = lim.emergency_a_min_mps2 if emergency else lim.a_min_mps2
    j_max = lim.emergency_j_max_mps3 if emergency else lim.j_max_mps3
    return {
        "lon_accel": float(np.any(a > lim.a_max_mps2 * tol) or np.any(a < a_min * tol)),
        "jerk": float(np.any(np.abs(jerk) > j_max * tol)),
        "lat_accel": float(np.any(lat > lim.lat_accel_max_mps2 * tol)),
        "curvature": float(np.any(np.abs(plan.curvature[moving]) > lim.curvature_max_1pm * tol)),
    }


class GCPGPOptPlanner(AbstractPlanner):
    """The headline planner (see the module docstring).

    Args:
        config: validated configuration (default: ``configs/gcpgp_opt.yaml``).
        predictor: an object with ``initialize(PlannerInitialization)`` (optional) and
            ``predict_modes(PlannerInput) -> (modes_xy (M, P, 2), probs (M,), times (P,))``; None builds the
            configured variant from the registry when ``predictor.enabled``.
        refiner: optional refinement stage (:class:`~gcpgp_opt.opt.smoothing.Refiner`); None builds the CasADi
            stage when ``casadi.enabled`` (its absence is a counted fallback).
        allow_predictor_fallback: a configured predictor that cannot be built is a counted fallback to
            rule-based candidates (``fallback.predictor_unavailable``) instead of a
            :class:`PredictorUnavailableError`.

    What the last step saw and chose (read-only, for diagnostics and drawing): :attr:`last_report` (the typed
    step report), :attr:`last_candidate_paths` and :attr:`last_forecast_paths` (xy arrays), and the full
    objects ``last_candidates`` (:class:`~gcpgp_opt.opt.candidates.CandidateSet`), ``last_scores``
    (:class:`~gcpgp_opt.opt.cost.CandidateScores`), ``last_selection``, ``last_forecast``
    (:class:`~gcpgp_opt.planners.forecast.ObjectForecast`) and ``last_rollout``.
    """

    name = "gcpgp-opt"

    def __init__(
        self,
        config: GCPGPOptConfig | None = None,
        predictor: Any = None,
        refiner: Refiner | None = None,
        allow_predictor_fallback: bool = False,
    ) -> None:
        if predictor is not None and not callable(getattr(predictor, "predict_modes", None)):
            raise TypeError(f"GCPGPOptPlanner: predictor must have predict_modes(), got {type(predictor).__name__}")
        self.config = config if config is not None else load_opt_config()
        self.allow_predictor_fallback = bool(allow_predictor_fallback)
        self._injected_predictor = predictor
        self._injected_refiner = refiner
        self._init: PlannerInitialization | None = None
        self._report = StepReport(dict.fromkeys(FALLBACK_STAGES, False))
        self.last_error: str | None = None
        self.last_scores: CandidateScores | None = None
        self.last_candidates: CandidateSet | None = None
        self.last_selection: Selection | None = None
        self.last_forecast: ObjectForecast | None = None
        self.last_rollout: BicycleRollout | None = None
        self._reset()

    @classmethod
    def from_yaml(
        cls,
        path: str | Path | None = None,
        overrides: Mapping[str, Any] | None = None,
        **kwargs: Any,
    ) -> GCPGPOptPlanner:
        """The planner of a YAML file (default: the shipped ``configs/gcpgp_opt.yaml``) with overrides.

        Args:
            path: the YAML file.
            overrides: nested mappings (``{"cost": {"weights": {"progress": 2.0}}}``) or dotted keys
                (``{"casadi.enabled": True}``) applied over the file.
            **kwargs: ``predictor``, ``refiner``, ``allow_predictor_fallback`` (see the class).

        Raises:
            ConfigError: missing file, unknown key, wrong type or failed range check (one line).
        """
        return cls(load_opt_config(path, overrides=dict(overrides) if overrides else None), **kwargs)

    @property
    def last_report(self) -> StepReport:
        """The typed report of the last planning step."""
        return self._report

    @property
    def last_candidate_paths(self) -> FloatArray | None:
        """(K, T, 2) [m] map-frame rear-axle xy of the K candidates that the last step scored (T = ``num_steps``
        + 1 samples at ``dt_s`` from the planning time; their scores are ``last_scores.score``); a read-only copy.
        None before the first step and after a step that raised (it braked without scoring candidates)."""
        c = self.last_candidates
        if c is None or self._report.selected is None:
            return None
        return _read_only(np.stack([c.x, c.y], axis=-1))

    @property
    def last_forecast_paths(self) -> FloatArray | None:
        """(N, T, 2) [m] map-frame box-centre xy of the N objects that the last step forecast (on the candidates'
        time grid), red-light pseudo-objects left out; a read-only copy. None as for :attr:`last_candidate_paths`."""
        f = self.last_forecast
        if f is None or self._report.selected is None:
            return None
        keep = ~f.is_red_light
        return _read_only(np.stack([f.x[keep], f.y[keep]], axis=-1))

    def _reset(self) -> None:
        self._centerline: RoutePath | None = None
        self._paths: list[RoutePath] = []
        self._frame: RouteFrame | None = None
        self._context: ScoringContext | None = None
        self._collided: set[int] = set()
        self._forecast_memory = ForecastMemory()  # lane associations of the previous step's forecast
        self._prev_traj: Trajectory | None = None
        self._prev_time: float = 0.0
        self._prev_qp: SpeedQPResult | None = None
        self._prev_probability: float = self.config.predictor.rule_based_probability
        self._prev_emergency = False  # the previous executed plan was an emergency stop
        self._prev_origin: str | None = None  # the origin (ORIGINS) of the previous executed plan
        self._tail_filter = TailFilter(self.config.tail.previous_weight, self.config.dt_s)
        self._predictor: Any = None
        self._predictor_error: str | None = None
        self._predictor_unavailable = False  # the configured predictor could not be built (allowed fallback)
        self._refiner: Refiner | None = None
        self._refiner_error: str | None = None

    # -------------------------------------------------------------------------------------------- API
    def initialize(self, initialization: PlannerInitialization) -> None:
        self._init = initialization
        self._reset()
        cfg = self.config
        params = initialization.ego_params
        self._controller = TwoStageController(LQRTracker(vehicle=params), KinematicBicycle(params))
        self._smoother = Smoother(cfg, params)
        self._forecast_settings = cfg.forecast.step_settings()
        if self._injected_predictor is not None:
            self._predictor = self._injected_predictor
        elif cfg.predictor.enabled:
            self._predictor = self._build_predictor()
            self._predictor_unavailable = self._predictor is None
        if self._predictor is not None and hasattr(self._predictor, "initialize"):
            try:
                self._predictor.initialize(initialization)
            except Exception as exc:  # a broken predictor must not stop the planner: counted fallback
                self._predictor_error = f"predictor initialize failed: {exc}"
                self._predictor = None
        if self._injected_refiner is not None:
            self._refiner = self._injected_refiner
        elif cfg.casadi.enabled:
            try:
                self._refiner = CasadiStage(cfg.casadi.horizon_steps, cfg.dt_s, params, cfg)
            except Exception as exc:  # module missing or build failure: counted fallback every step
                self._refiner_error = f"CasADi stage unavailable: {exc}"
        refine = cfg.casadi.enabled or self._injected_refiner is not None
        self._smoothing = SmoothingStage(cfg, self._smoother, self._refiner, refine)
        self._selection = SelectionStage(cfg, self._controller, self._tail_filter)
        self._execution = ExecutionStage(cfg, self._smoothing, FinalCheck(cfg, self._controller))
        self._safety = SafetyGate(cfg)

    def preflight(self) -> list[str]:
        """Build the configured predictor once (loads its checkpoint) before any scenario runs.

        Returns:
            notes: one line when the predictor is unavailable and ``allow_predictor_fallback`` is set (the planner
            then runs on rule-based proposals only); ``[]`` otherwise.

        Raises:
            PredictorUnavailableError: the predictor cannot be built and no fallback is allowed.
        """
        if self._injected_predictor is not None or not self.config.predictor.enabled:
            return []
        if self._build_predictor() is not None:
            return []
        return [f"{self._predictor_error}; gcpgp-opt runs on rule-based proposals only (predictor fallback allowed)"]

    def _build_predictor(self) -> Any:
        from gcpgp_opt.planners.registry import build_planner

        pc = self.config.predictor
        try:
            opts: dict[str, Any] = {"checkpoint": str(resolve_checkpoint(pc.checkpoint))} if pc.checkpoint else {}
            if pc.common_random_numbers:
                opts["resample_per_step"] = False
            pred = build_planner(pc.variant, **opts)
        except Exception as exc:
            return self._unavailable(f"predictor {pc.variant!r} unavailable: {' '.join(str(exc).split())}", exc)
        if not hasattr(pred, "predict_modes"):
            return self._unavailable(f"predictor {pc.variant!r} has no predict_modes", None)
        return pred

    def _unavailable(self, reason: str, cause: BaseException | None) -> None:
        """Record why the predictor is unavailable; raise unless the fallback is allowed."""
        self._predictor_error = reason
        if not self.allow_predictor_fallback:
            raise PredictorUnavailableError(
                f"gcpgp-opt: {reason} (allow_predictor_fallback / --allow-predictor-fallback runs on rule-based "
                "proposals instead)"
            ) from cause

    def step_report(self) -> dict[str, float]:
        """The last step's report, flat (:meth:`StepReport.as_flat_dict`): what the benchmark consumes."""
        return self._report.as_flat_dict()

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        if self._init is None:
            raise RuntimeError("GCPGPOptPlanner.initialize must be called before planning")
        try:
            return self._plan(current_input)
        except CenterlineError as exc:
            return self._brake(current_input, f"no centreline: {exc}")
        except Exception as exc:  # never crash mid-simulation: brake and count it
            return self._brake(current_input, f"{type(exc).__name__}: {exc}")

    # -------------------------------------------------------------------------------------------- pipeline
    def _plan(self, current_input: PlannerInput) -> Trajectory:
        """One planning step: the recipe of the module docstring over the stages of :mod:`gcpgp_opt.opt.stages`."""
        times: dict[str, float] = {}
        t0 = time.perf_counter()
        # 1. features: route frame (rebuilt when the ego leaves it), object forecast, ego Frenet state
        f = self._features(current_input)
        t1 = time.perf_counter()
        # 2. proposals: the predictor's modes (None: rule-based candidates only this step, counted)
        modes = self._predict(current_input, f)
        t2 = time.perf_counter()
        # 3. candidates: modes (+ their centreline twins) + previous plan + PDM proposals + emergency stop
        cands = self._candidates(f, modes)
        t3 = time.perf_counter()
        times.update(features=t1 - t0, predictor=t2 - t1, candidates=t3 - t2)
        # 4. scoring / selection on the controller roll-out, and the learned tail
        sel = self._selection.run(f, cands, self._previous_xy(f.now, f.t_grid))
        times.update(sel.timings)
        # 5. initial (v, a): Autoware's rule
        x, y, _ = f.pose
        v_init, a_init, replanned = self._initial_state(f.now, x, y, f.speed, float(f.ego.acceleration[0]))
        # 6.-9. smoothing (path QP, speed QP, ruckig, compose), execution and the final check with retries
        ex = self._execution.run(f, cands, sel, (v_init, a_init))
        times.update(ex.timings)
        # 10. safety gates: a returned plan against the route or far beyond the dynamic limits brakes instead
        verdict = self._safety(f, ex.returned)
        # 11. the planner's own state and the step report
        fallbacks = {
            **{k: bool(ex.flags[k] > 0) for k in ("path_qp", "speed_qp", "casadi", "ruckig", "ruckig_st")},
            "predictor": modes is None,
            "final_check": ex.final_check_failed,
            "emergency_stop": sel.emergency or ex.stopped or not verdict.ok,
            "exception": False,
        }
        extra = {
            "predictor_unavailable": modes is None and self._predictor_unavailable,
            "safety_heading": not verdict.heading_ok,
            "safety_limits": not verdict.limits_ok,
        }
        fallbacks.update({k: True for k, v in extra.items() if v})  # (present only when they fire)
        if verdict.ok:
            traj = self._commit(f, cands, ex, fallbacks["emergency_stop"])
            stopped_hard = fallbacks["emergency_stop"] and int(cands.kind[ex.index]) == int(CandidateKind.EMERGENCY)
            violations = executed_violations(ex.returned, self.config, emergency=stopped_hard)
        else:
            traj, violations = self._braking(current_input), None
        origin = self._origin(int(cands.kind[ex.index]), fallbacks["emergency_stop"])
        self._prev_origin = origin
        summary = SelectionSummary(
            kind=int(cands.kind[ex.index]),
            score=float(sel.scores.score[ex.index]),
            kept_previous=sel.selection.kept_previous,
            tail_used=ex.tail_used,
            tail_driven=ex.tail_driven,
            tail_kind=int(cands.kind[sel.tail_index]) if sel.tail_index >= 0 else -1,
            init_replanned=replanned,
            num_candidates=cands.num,
            num_objects=f.forecast.num_objects,
        )
        time_ms = {k: v * 1e3 for k, v in times.items()} | {"total": (time.perf_counter() - t0) * 1e3}
        checked = None if violations is None else {k: v > 0 for k, v in violations.items()}
        self._report = StepReport(fallbacks, checked, time_ms, summary, origin)
        self.last_scores, self.last_candidates, self.last_selection = sel.scores, cands, sel.selection
        self.last_forecast, self.last_rollout = f.forecast, sel.rollout
        self.last_error = None
        return traj

    def _origin(self, kind: int, emergency_stop: bool) -> str:
        """The returned plan's origin: ``emergency`` for an emergency stop or braking, the previous plan's own
        origin when it was kept (so a kept plan counts as the fresh candidate it started as), else its kind's."""
        if emergency_stop:
            return "emergency"
        if kind == int(CandidateKind.PREVIOUS):
            assert self._prev_origin in ORIGINS  # a previous-plan candidate exists only after a committed step
            return self._prev_origin
        return _ORIGIN_OF_KIND[kind]

    def _features(self, current_input: PlannerInput) -> Features:
        """Step 1: the route frame (rebuilt when the ego leaves it), the object forecast and the ego's Frenet state."""
        assert self._init is not None
        cfg = self.config
        ego = current_input.ego_state
        x, y, h = float(ego.x[0]), float(ego.y[0]), float(ego.heading[0])
        d = self._init.ego_params.rear_axle_to_center
        t_grid = np.arange(cfg.num_steps + 1, dtype=np.float64) * cfg.dt_s
        frame = self._ensure_frame(x, y, h)
        assert self._context is not None
        forecast = self._forecast(current_input, (x + d * np.cos(h), y + d * np.sin(h)), h, t_grid)
        s0, l0 = (float(q[0]) for q in frame.ref.project(np.array([[x, y]])))
        accel = None  # (only the speed QP's braking leads read the measured accelerations)
        if cfg.speed_qp.lead_braking:
            lf = cfg.forecast.lane_following()
            accel = np.clip(
                measured_accelerations(current_input.agent_history, forecast.track_id, lf.accel_window_s, cfg.dt_s),
                lf.accel_min_mps2,
                lf.accel_max_mps2,
            )
        objects = ObjectsInFrame.build(frame.ref, forecast, cfg.num_steps + 1, accel)
        return Features(
            now=float(current_input.time_s),
            ego=ego,
            t_grid=t_grid,
            frame=frame,
            context=self._context,
            forecast=forecast,
            objects=objects,
            collided=frozenset(self._collided),
            red_lights=current_input.red_lights,
            s0=s0,
            l0=l0,
        )

    def _candidates(self, f: Features, modes: CandidateSet | None) -> CandidateSet:
        """Step 3: the modes and their centreline twins (``candidates.mode_centerline``), the previous plan
        shifted to now, PDM's proposals (unless ``candidates.rule_based`` is off) and the emergency stop."""
        assert self._init is not None and self._centerline is not None
        cfg = self.config
        x, y, h = f.pose
        v = f.speed
        prob = cfg.predictor.rule_based_probability
        parts = [] if modes is None else [modes]
        if modes is not None and cfg.candidates.mode_centerline:
            parts.append(centerline_mode_candidates(modes, self._centerline, (x, y)))
        if cfg.candidates.previous_plan and self._prev_traj is not None:
            dt = f.now - self._prev_time
            blend = cfg.candidates.previous_blend_s
            parts.append(
                previous_plan_candidate(self._prev_traj, dt, (x, y, h), f.t_grid, blend, self._prev_probability)
            )
        if cfg.candidates.rule_based:
            s_c = float(self._centerline.project(np.array([x, y]))[0])
            limit = float(f.frame.speed_limit_at(np.array([s_c]))[0])
            parts.append(
                rule_based_candidates(
                    self._centerline,
                    self._paths,
                    f.forecast,
                    (x, y),
                    v,
                    limit,
                    cfg.candidates,
                    self._init.ego_params,
                    OutputGrid(cfg.num_steps, cfg.dt_s),
                    prob,
                )
            )
        decel = cfg.candidates.emergency_decel_mps2
        parts.append(emergency_candidate(self._centerline, (x, y, h), v, decel, f.t_grid, prob))
        return CandidateSet.concatenate(parts)

    def _commit(self, f: Features, cands: CandidateSet, ex: Executed, emergency_stop: bool) -> Trajectory:
        """The returned trajectory; the driven plan becomes the planner's own (previous plan, initial state)."""
        traj = _trajectory(ex.returned)
        self._prev_traj = traj if ex.returned is ex.driven else _trajectory(ex.driven)
        self._prev_time = f.now
        self._prev_qp = ex.qp_result
        self._prev_probability = float(cands.probability[ex.index])
        self._prev_emergency = emergency_stop
        return traj

    # -------------------------------------------------------------------------------------------- stages
    def _ensure_frame(self, x: float, y: float, h: float) -> RouteFrame:
        assert self._init is not None
        cfg = self.config
        if self._frame is not None and self._centerline is not None:
            s, lat = (float(q) for q in self._centerline.project(np.array([x, y])))
            remaining = self._centerline.length - s
            last_rb = self._init.map.lanes[self._centerline.lane_ids[-1]].roadblock_id
            more_route = last_rb != self._init.route.roadblock_ids[-1]
            if abs(lat) < _REBUILD_LATERAL_M and not (remaining < _REBUILD_REMAINING_M and more_route):
                return self._frame
        init = self._init
        self._centerline = route_centerline(
            init.map,
            init.route,
            (x, y),
            h,
            window_roadblocks=cfg.candidates.window_roadblocks,
            step=cfg.candidates.path_step_m,
        )
        self._paths = [self._centerline.offset(o) for o in cfg.candidates.lateral_offsets_m]
        self._context = ScoringContext.build(init.map, self._centerline, init.route.on_route_lane_ids, init.ego_params)
        self._frame = RouteFrame.build(
            init.map,
            self._centerline,
            init.route.on_route_lane_ids,
            cfg.reference_ds_m,
            cfg.candidates.default_speed_limit_mps,
            init.route.roadblock_ids[-1],
            ReferenceFit(
                max_curvature=self._reference_max_curvature(),
                max_deviation=cfg.path_qp.reference_max_deviation_m,
                max_curvature_rate=cfg.path_qp.reference_max_curvature_rate_1pm2 or None,
                rate_max_deviation=cfg.path_qp.reference_rate_max_deviation_m,
            ),
            extension_m=cfg.limits.v_max_mps * cfg.horizon_s,
        )
        return self._frame

    def _reference_max_curvature(self) -> float | None:
        """[1/m] curvature above which the route reference is refitted (None: never)."""
        assert self._init is not None
        pq = self.config.path_qp
        if pq.reference_curvature_fraction <= 0:
            return None
        return pq.reference_curvature_fraction * math.tan(pq.max_steer_rad) / self._init.ego_params.wheel_base

    def _forecast(
        self, current_input: PlannerInput, centre: tuple[float, float], heading: float, times: FloatArray
    ) -> ObjectForecast:
        assert self._init is not None
        params = self._init.ego_params
        objects, self._forecast_memory = step_forecast_tracked(
            self._init.map,
            self._init.route.on_route_lane_ids,
            current_input.agent_history,
            current_input.red_lights,
            EgoBox(centre[0], centre[1], heading, params.length, params.width),
            times,
            self._collided,
            self._forecast_settings,
            memory=self._forecast_memory,
        )
        return objects

    def _predict(self, current_input: PlannerInput, f: Features) -> CandidateSet | None:
        """Step 2: the predictor's most probable modes as candidates; None without a predictor or when it fails."""
        if self._predictor is None:
            return None
        try:
            modes_xy, probs, times = self._predictor.predict_modes(current_input)
            probs = np.asarray(probs, np.float64)
            keep = np.sort(np.argsort(-probs, kind="stable")[: self.config.predictor.max_modes])
            xy = np.asarray(modes_xy)[keep]
            return predictor_candidates(xy, probs[keep], np.asarray(times), f.pose, f.speed, f.t_grid)
        except Exception as exc:  # counted fallback: rule-based candidates only
            self._predictor_error = f"predict_modes failed: {type(exc).__name__}: {exc}"
            return None

    def _previous_xy(self, now: float, t_rel: FloatArray) -> FloatArray | None:
        prev = self._prev_traj
        if prev is None:
            return None
        tq = now - self._prev_time + t_rel
        ok = (tq <= prev.time_s[-1]) & (t_rel <= self.config.cost.consistency_horizon_s)
        out = np.full((t_rel.shape[0], 2), np.nan)
        if ok.any():
            p = sample_trajectory(prev, tq[ok])
            out[ok, 0], out[ok, 1] = p["x"], p["y"]
        return out

    def _initial_state(self, now: float, x: float, y: float, v: float, a: float) -> tuple[float, float, bool]:
        """(v0, a0, replanned): the previous plan at now unless it deviates (Autoware) or was an emergency stop
        (which the controller follows with a lag), else the measured state."""
        ic = self.config.initial_state
        prev, prev_qp = self._prev_traj, self._prev_qp
        if prev is None or not (0.0 <= now - self._prev_time <= float(prev.time_s[-1])):
            return max(v, 0.0), a, False
        p = sample_trajectory(prev, [now - self._prev_time])
        dev_v = abs(float(p["velocity"][0]) - v)
        dev_p = float(np.hypot(float(p["x"][0]) - x, float(p["y"][0]) - y))
        a_prev = float(p["acceleration"][0])
        if prev_qp is not None:
            # the speed QP's own (smooth) acceleration: ruckig's fixed-duration segments may start with a short
            # jerk reversal, and feeding that back every cycle would ratchet the acceleration down
            _, _, a_qp = prev_qp.sample(np.array([now - self._prev_time]))
            a_prev = float(a_qp[0])
        if self._prev_emergency or dev_v > ic.replan_velocity_deviation_mps or dev_p > ic.replan_position_deviation_m:
            # the vehicle did not follow the plan: start from its measured state (speed and acceleration; the
            # plan's acceleration with the measured speed can be a state that must stop with a jump, e.g. after
            # an emergency stop that the controller could not follow)
            return max(v, 0.0), a, True
        return max(float(p["velocity"][0]), 0.0), a_prev, False

    def _brake(self, current_input: PlannerInput, reason: str) -> Trajectory:
        """Straight braking trajectory after an unexpected error (counted as ``fallback.exception``)."""
        self.last_error = reason
        self._report = StepReport.exception()
        return self._braking(current_input)

    def _braking(self, current_input: PlannerInput) -> Trajectory:
        """PDM's straight braking trajectory at ``limits.a_min_mps2`` from the measured state; it becomes the
        planner's own plan: a braking reflex like an emergency stop, so the next step starts from the measured
        state (never from a speed-QP plan of an earlier step)."""
        ego = current_input.ego_state
        pdm = PDMClosedConfig(brake_accel_min=self.config.limits.a_min_mps2)
        traj = braking_trajectory(
            float(ego.x[0]),
            float(ego.y[0]),
            float(ego.heading[0]),
            float(ego.velocity[0]),
            float(ego.acceleration[0]),
            pdm,
        )
        self._prev_traj, self._prev_time = traj, float(current_input.time_s)
        self._prev_qp = None
        self._prev_emergency = True
        self._prev_origin = "emergency"
        return traj


def make_gcpgp_opt(**options: Any) -> GCPGPOptPlanner:
    """Registry factory (``"gcpgp-opt"``).

    Options:
        config: a :class:`GCPGPOptConfig`, or a YAML path (``config_path`` is an alias).
        predictor / refiner / allow_predictor_fallback: see :class:`GCPGPOptPlanner`; a mapping given as
            ``predictor`` is the ``predictor`` config section instead (``predictor={"checkpoint": "pgp"}``).
        any other key: a config override, dotted (``"casadi.enabled": True``) or a section mapping
        (``casadi={"enabled": True}``).
    """
    cfg_opt = options.pop("config", None)
    path = options.pop("config_path", None)
    predictor = options.pop("predictor", None)
    if isinstance(predictor, Mapping):
        options["predictor"], predictor = predictor, None
    refiner = options.pop("refiner", None)
    fallback = options.pop("allow_predictor_fallback", False)
    if not isinstance(fallback, bool):
        raise ValueError(f"make_gcpgp_opt: allow_predictor_fallback must be true or false, got {fallback!r}")
    if isinstance(cfg_opt, GCPGPOptConfig):
        if options:
            raise ValueError("make_gcpgp_opt: pass overrides or a config object, not both")
        return GCPGPOptPlanner(cfg_opt, predictor=predictor, refiner=refiner, allow_predictor_fallback=fallback)
    if isinstance(cfg_opt, str | Path):
        path = cfg_opt
    cfg = load_opt_config(path, overrides=options or None)
    return GCPGPOptPlanner(cfg, predictor=predictor, refiner=refiner, allow_predictor_fallback=fallback)


RULES_ONLY = {"predictor.enabled": False}
"""The ``gcpgp-opt-rules-only`` ablation: no GC-PGP modes (the rule-based proposals, the previous plan, the
emergency stop); without modes the progress term is normalised by the best gated progress and there is no tail."""
LEARNED_ONLY = {"candidates.rule_based": False}
"""The ``gcpgp-opt-learned-only`` ablation: no rule-based proposals (GC-PGP modes, the previous plan, the emergency
stop)."""


def _ablation(ablation: Mapping[str, Any], options: dict[str, Any]) -> GCPGPOptPlanner:
    """:func:`make_gcpgp_opt` with the ``ablation`` settings over any config and overrides given."""
    cfg_opt = options.get("config")
    if isinstance(cfg_opt, GCPGPOptConfig):
        for key, value in ablation.items():
            section, name = key.split(".")
            cfg_opt = dataclasses.replace(
                cfg_opt, **{section: dataclasses.replace(getattr(cfg_opt, section), **{name: value})}
            )
        return make_gcpgp_opt(**{**options, "config": cfg_opt})
    for key in ablation:
        section, name = key.split(".")
        nested = options.get(section)
        if key in options or (isinstance(nested, Mapping) and name in nested):
            raise ValueError(f"this gcpgp-opt ablation sets {key} itself")
    return make_gcpgp_opt(**options, **ablation)


def make_gcpgp_opt_rules_only(**options: Any) -> GCPGPOptPlanner:
    """Registry factory (``"gcpgp-opt-rules-only"``): :func:`make_gcpgp_opt` with :data:`RULES_ONLY`."""
    return _ablation(RULES_ONLY, options)


def make_gcpgp_opt_learned_only(**options: Any) -> GCPGPOptPlanner:
    """Registry factory (``"gcpgp-opt-learned-only"``): :func:`make_gcpgp_opt` with :data:`LEARNED_ONLY`."""
    return _ablation(LEARNED_ONLY, options)
