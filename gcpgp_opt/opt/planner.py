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
3. **Candidates** — modes + the previous executed plan shifted to now + PDM proposals (centreline ±1 m × IDM
   speed targets) + an emergency stop (:mod:`gcpgp_opt.opt.candidates`).
4. **Selection** — every candidate is rolled through the simulator's own LQR tracker + kinematic bicycle
   for 4 s and scored on that rollout: hard gates (at-fault collision, collision margin, drivable area,
   driving direction) × weighted terms (progress, TTC, comfort, speed limit, route deviation, mode
   probability, consistency with the previous plan) (:mod:`gcpgp_opt.opt.cost`); arg-max with hysteresis
   towards the previous plan, PDM's emergency brake (:mod:`gcpgp_opt.opt.selector`).
   **Tail** (``tail``) — the plan's long-horizon forecast from ``tail.start_s``: the probability-weighted mean
   station of the gated-in modes, filtered over the steps (or a second selection over the same scores).
5. **Initial state** — (v, a) from the previous plan at the current time unless it deviates from the
   measurement by more than the thresholds (Autoware's rule), else the measured speed.
6. **Path QP** — l(s) along the reference path (refitted by a smoothing spline where it curves more than the
   car can steer or its curvature jumps at a kinked join) towards the selected candidate's offset inside the
   lane corridor, curvature and steering-rate limits; failure -> a QP path along the centreline, then the raw
   candidate path (``fallback.path_qp``).
7. **Speed QP** — s(t) under speed and curvature limits, lead / crossing / red-light / path-end station
   bounds, towards the candidate's s(t), v(t); re-solved (up to 3 passes) with the curvature limit at the
   stations the solution reaches; a solve at the iteration cap is retried cold with relaxed tolerances;
   failure -> ruckig cruise / stop, capped by the curve limits it may reach (``fallback.speed_qp``).
   **CasADi** (optional, ``casadi.enabled``, between the speed QP and ruckig) refines the QP plan with a
   kinematic-bicycle NLP; ruckig then tracks the refined stations along the refined path; failure keeps the
   QP result (``fallback.casadi``).
8. **Ruckig** — the executed jerk-limited profile through the QP's 1 s knots (or cruise / stop / emergency);
   ruckig errors end in a safe stop (``fallback.ruckig``).
9. **Compose** — s(t) with l(s) to Cartesian rear-axle poses: an 8 s trajectory at 0.1 s from the current
   state. **Final check**: the composed plan differs from the scored candidate (tighter speed / acceleration
   bounds, yields), so it is rolled through the controller and re-gated; a failure smooths the next-best
   candidates (``selector.max_retries``), then the emergency stop (``fallback.final_check``); executed-plan
   limit checks (``violations.*``). With ``tail.decoupled`` steps 6-9 run a second time on the selected
   candidate with the tail as the speed reference (its speed QP tracks stations with ``tail.station_weight``
   from ``tail.start_s`` on): that plan is returned (re-gated in the same batched roll-out), the untailed one
   stays the planner's own (previous plan, consistency, initial state) — unless only the tail plan passes the
   check: then it is driven as well (``tail.driven``). Optional: ``selector.final_check_ttc`` (the check also
   keeps the candidate's TTC term; a plan that only loses TTC is driven when no retry keeps it, never a hard
   stop) and ``selector.crossings`` (whether a plan that fails after the speed QP yielded to a crossing object
   is retried on the candidate's own timing, or that timing comes first; ``selected.crossing_go``).

:meth:`GCPGPOptPlanner.step_report` returns ``time_ms.<stage>``, ``fallback.<stage>`` (1 when that stage
fell back this step), ``violations.<limit>`` (1 when the returned plan breaks a configured limit) and a few
diagnostics (selected kind, score, number of candidates).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcpgp_opt.opt.candidates import (
    CandidateKind,
    CandidateSet,
    emergency_candidate,
    predictor_candidates,
    previous_plan_candidate,
    rule_based_candidates,
    sample_trajectory,
)
from gcpgp_opt.opt.config import GCPGPOptConfig, load_opt_config
from gcpgp_opt.opt.cost import CandidateScores, score_candidates, with_progress_reference
from gcpgp_opt.opt.selector import Selection, select_candidate
from gcpgp_opt.opt.smoothing import (
    ArcLength,
    CasadiStage,
    ComposedPlan,
    ObjectsInFrame,
    PathPlan,
    Refiner,
    RouteFrame,
    SampledProfile,
    Smoother,
    compose,
    qp_plan,
    refined_reference,
)
from gcpgp_opt.planners.base import AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.planners.centerline import CenterlineError, RoutePath, route_centerline
from gcpgp_opt.planners.forecast import ForecastMemory, ObjectForecast, step_forecast_tracked
from gcpgp_opt.planners.pdm_closed import PDMClosedConfig, braking_trajectory
from gcpgp_opt.planners.pdm_scorer import ScoringContext
from gcpgp_opt.sim.bicycle import BicycleState, KinematicBicycle
from gcpgp_opt.sim.controller import BicycleRollout, TwoStageController
from gcpgp_opt.sim.tracker import LQRTracker
from gcpgp_opt.types import FloatArray, Trajectory, wrap_angle
from solvers.speed_qp import SpeedQPResult

FALLBACK_STAGES = (
    "predictor",
    "path_qp",
    "speed_qp",
    "casadi",
    "ruckig",
    "ruckig_st",
    "final_check",
    "emergency_stop",
    "exception",
)
VIOLATIONS = ("lon_accel", "jerk", "lat_accel", "curvature")


class PredictorUnavailableError(ValueError):
    """The configured predictor cannot be built (e.g. its checkpoint is missing, corrupt or refused) and the
    planner was not made with ``allow_predictor_fallback=True``."""
_REBUILD_LATERAL_M = 5.0  # [m] rebuild the centreline when the ego is this far off it
_REBUILD_REMAINING_M = 40.0  # [m] ... or when less than this is left ahead of it (and more route exists)


@dataclass(frozen=True)
class _Smoothed:
    """Result of steps 6-9 for one candidate."""

    plan: ComposedPlan
    flags: dict[str, float]
    qp_result: SpeedQPResult | None
    timings: dict[str, float]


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
    """

    name = "gcpgp-opt"

    def __init__(
        self,
        config: GCPGPOptConfig | None = None,
        predictor: Any = None,
        refiner: Refiner | None = None,
        allow_predictor_fallback: bool = False,
    ) -> None:
        self.config = config if config is not None else load_opt_config()
        self.allow_predictor_fallback = bool(allow_predictor_fallback)
        self._injected_predictor = predictor
        self._injected_refiner = refiner
        self._init: PlannerInitialization | None = None
        self._report: dict[str, float] = {}
        self.last_error: str | None = None
        self.last_scores: CandidateScores | None = None
        self.last_candidates: CandidateSet | None = None
        self.last_selection: Selection | None = None
        self.last_forecast: ObjectForecast | None = None
        self.last_rollout: BicycleRollout | None = None
        self._reset()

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
        self._prev_tail: tuple[float, RouteFrame, FloatArray] | None = None  # (time [s], frame, stations (T,) [m])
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
        self._forecast_kwargs = cfg.forecast.step_kwargs()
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
            opts: dict[str, Any] = {"checkpoint": pc.checkpoint} if pc.checkpoint else {}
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
        return dict(self._report)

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
        assert self._init is not None
        cfg = self.config
        params = self._init.ego_params
        ego = current_input.ego_state
        x, y, h = float(ego.x[0]), float(ego.y[0]), float(ego.heading[0])
        v, a_meas = float(ego.velocity[0]), float(ego.acceleration[0])
        now = float(current_input.time_s)
        d = params.rear_axle_to_center
        centre = (x + d * np.cos(h), y + d * np.sin(h))
        t_grid = np.arange(cfg.num_steps + 1, dtype=np.float64) * cfg.dt_s
        rep: dict[str, float] = {f"fallback.{k}": 0.0 for k in FALLBACK_STAGES}
        tm: dict[str, float] = {}
        t0 = time.perf_counter()

        # 1. features: centreline / frame, forecast, ego Frenet state
        frame = self._ensure_frame(x, y, h)
        assert self._centerline is not None and self._context is not None
        forecast = self._forecast(current_input, centre, h, t_grid)
        s0, l0 = (float(q[0]) for q in frame.ref.project(np.array([[x, y]])))
        objects = ObjectsInFrame.build(frame.ref, forecast, cfg.num_steps + 1)
        t1 = time.perf_counter()
        tm["features"] = t1 - t0

        # 2. GC-PGP modes
        parts: list[CandidateSet] = []
        modes = self._predict(current_input, (x, y, h), v, t_grid)
        if modes is None:
            rep["fallback.predictor"] = 1.0
            if self._predictor_unavailable:
                rep["fallback.predictor_unavailable"] = 1.0
        else:
            parts.append(modes)
        t2 = time.perf_counter()
        tm["predictor"] = t2 - t1

        # 3. candidates: previous plan, PDM proposals, emergency stop
        pc = cfg.predictor
        if cfg.candidates.previous_plan and self._prev_traj is not None:
            parts.append(
                previous_plan_candidate(
                    self._prev_traj,
                    now - self._prev_time,
                    (x, y, h),
                    t_grid,
                    cfg.candidates.previous_blend_s,
                    self._prev_probability,
                )
            )
        s_c = float(self._centerline.project(np.array([x, y]))[0])
        limit = float(frame.speed_limit_at(np.array([s_c]))[0])
        parts.append(
            rule_based_candidates(
                self._centerline,
                self._paths,
                forecast,
                (x, y),
                v,
                limit,
                cfg.candidates,
                params,
                cfg.num_steps,
                cfg.dt_s,
                pc.rule_based_probability,
            )
        )
        parts.append(
            emergency_candidate(
                self._centerline, (x, y, h), v, cfg.candidates.emergency_decel_mps2, t_grid, pc.rule_based_probability
            )
        )
        cands = CandidateSet.concatenate(parts)
        t3 = time.perf_counter()
        tm["candidates"] = t3 - t2

        # 4. selection on the controller rollout
        rollout = self._controller.simulate_batch(
            BicycleState.from_ego_states(ego),
            t_grid,
            cands.x,
            cands.y,
            cands.heading,
            cfg.selector.rollout_steps,
            cfg.dt_s,
        )
        t4 = time.perf_counter()
        tm["rollout"] = t4 - t3
        rs, rl = frame.ref.project(np.stack([rollout.x.ravel(), rollout.y.ravel()], axis=-1))
        shape = rollout.x.shape
        speed_limit = frame.speed_limit_at(rs).reshape(shape)
        prev_xy = self._previous_xy(now, t_grid)
        is_mode = cands.kind == int(CandidateKind.PREDICTOR)
        scores = score_candidates(
            rollout,
            cands.probability,
            forecast,
            self._context,
            speed_limit,
            rl.reshape(shape),
            prev_xy,
            cfg.gates,
            cfg.cost,
            pc,
            frozenset(self._collided),
            (cands.x, cands.y),
            is_mode,
        )
        sel = select_candidate(scores, cands.kind, v, cfg.selector)
        idx = sel.index if sel.index >= 0 else int(np.flatnonzero(cands.kind == int(CandidateKind.EMERGENCY))[0])
        if sel.emergency:
            rep["fallback.emergency_stop"] = 1.0
        # 4b. learned tail (``tail``): a second selection over the same scores, progress normalised by the
        # modes' expected progress; its stations become the speed reference from tail.start_s on
        tail_s, tail_idx = None, -1
        if cfg.tail.enabled and not sel.emergency and int(cands.kind[idx]) != int(CandidateKind.EMERGENCY):
            modes_in = np.flatnonzero(is_mode & (scores.gate > 0))
            if modes_in.size:
                # probability-weighted mean station of the gated-in modes (each mode's stations monotone)
                w_m = np.maximum(cands.probability[modes_in], 1e-9)
                xy_m = np.stack([cands.x[modes_in], cands.y[modes_in]], axis=-1).reshape(-1, 2)
                st_m = np.maximum.accumulate(frame.ref.project(xy_m)[0].reshape(modes_in.size, -1), axis=1)
                tail_s = self._filter_tail(now, frame, np.maximum.accumulate(np.average(st_m, axis=0, weights=w_m)))
                tail_idx = int(modes_in[np.argmax(w_m)])
            else:  # the second selection's candidate
                tail_scores = with_progress_reference(
                    scores,
                    cands.probability,
                    is_mode,
                    cfg.cost,
                    cfg.tail.progress_reference_min_fraction,
                )
                tsel = select_candidate(tail_scores, cands.kind, v, cfg.selector)
                if not tsel.emergency and tsel.index >= 0 and tsel.index != idx:
                    tail_idx = tsel.index
                    ts = frame.ref.project(np.stack([cands.x[tail_idx], cands.y[tail_idx]], axis=-1))[0]
                    tail_s = np.maximum.accumulate(ts)
        if tail_s is None:
            self._prev_tail = None  # the filter restarts when no tail is used (after an emergency stop as well)
        t5 = time.perf_counter()
        tm["scoring"] = t5 - t4

        # 5. initial (v, a): Autoware's rule
        v_init, a_init, replanned = self._initial_state(now, x, y, v, a_meas)

        # 6.-9. path QP, speed QP, ruckig, compose on the selection; the composed plan is rolled through the
        # controller and re-gated (it differs from the scored candidate), else the next-best candidate is tried
        emergency = sel.emergency or int(cands.kind[idx]) == int(CandidateKind.EMERGENCY)
        order = [idx]
        if not emergency and cfg.selector.final_check:
            ranked = [int(j) for j in np.argsort(-scores.score, kind="stable") if int(j) != idx and scores.score[j] > 0]
            order += ranked[: cfg.selector.max_retries]
        t_stage = {"path_qp": 0.0, "speed_qp": 0.0, "casadi": 0.0, "ruckig": 0.0, "compose": 0.0, "final_check": 0.0}
        plan = None
        # decoupled tail (PDM-Hybrid): the selection's plan is the driven one and the planner's own state
        # (previous plan, consistency, initial state); the returned plan is the same candidate smoothed again with
        # the tail's reference, re-gated on the controller roll-out (else the driven plan is returned). Both are
        # checked in one batched roll-out.
        want_tail = tail_s is not None and not emergency
        tail_st: _Smoothed | None = None
        tail_ok = tail_driven = False

        def smooth_tail(j: int) -> _Smoothed:
            """Candidate j smoothed with the decoupled tail's reference (stage times added)."""
            st = self._smooth(frame, cands, j, False, s0, (l0, h), (v_init, a_init), objects, current_input, tail_s)
            for k, val in st.timings.items():
                t_stage[k] += val
            return st

        def attempt(j: int) -> tuple[_Smoothed, _Smoothed | None, list[bool]]:
            """Candidate j smoothed (and with the tail, for the selection), then the final check's verdict for
            each plan (keeps every hard gate); no verdicts without the check."""
            st = self._smooth(frame, cands, j, emergency, s0, (l0, h), (v_init, a_init), objects, current_input)
            for k, val in st.timings.items():
                t_stage[k] += val
            if emergency or not cfg.selector.final_check:
                return st, None, []
            checked, tst = [st.plan], None
            if want_tail and j == order[0]:
                tst = smooth_tail(j)
                checked.append(tst.plan)
            tc = time.perf_counter()
            gates_ok = self._final_check(checked, ego, forecast, t_grid, float(cands.probability[j]))
            t_stage["final_check"] += time.perf_counter() - tc
            return st, tst, gates_ok

        for j in order:
            st, tst, gates_ok = attempt(j)
            plan, flags, qp_result, idx = st.plan, st.flags, st.qp_result, j
            if not gates_ok:
                break  # emergency profile, or no final check
            if tst is not None:
                tail_st, tail_ok = tst, gates_ok[1]
            if gates_ok[0]:
                break
            if len(gates_ok) > 1 and gates_ok[1] and tst is not None:
                # the driven plan fails its check but the same candidate smoothed with the tail passes it: that
                # plan is driven and returned (the planner's state carries the tail this step)
                plan, flags, qp_result = tst.plan, tst.flags, tst.qp_result
                tail_driven = True
                break
            rep["fallback.final_check"] = 1.0
        else:
            # no smoothed plan keeps the gates: stop as hard as the configured limits allow
            e = int(np.flatnonzero(cands.kind == int(CandidateKind.EMERGENCY))[0])
            st = self._smooth(frame, cands, e, True, s0, (l0, h), (v_init, a_init), objects, current_input)
            plan, flags, qp_result, idx = st.plan, st.flags, st.qp_result, e
            rep["fallback.emergency_stop"] = 1.0
        assert plan is not None
        out_plan = plan
        tail_used = tail_s is not None and idx == order[0]
        if tail_used and want_tail:
            if not cfg.selector.final_check:
                tail_st = smooth_tail(idx)
                tail_ok = True
            if tail_st is not None and tail_ok:
                if plan is not tail_st.plan:  # (else the tail plan is driven as well: tail.driven)
                    out_plan = tail_st.plan
                    flags = {k: max(v, tail_st.flags[k]) for k, v in flags.items()}
            else:
                tail_used = False
        rep["fallback.path_qp"] = flags["path_qp"]
        rep["fallback.speed_qp"] = flags["speed_qp"]
        rep["fallback.ruckig"] = flags["ruckig"]
        rep["fallback.ruckig_st"] = flags["ruckig_st"]
        if emergency:
            rep["fallback.emergency_stop"] = 1.0
        rep["fallback.casadi"] = flags["casadi"]
        tm.update(t_stage)
        traj = _trajectory(out_plan)
        stopped_hard = rep["fallback.emergency_stop"] > 0 and int(cands.kind[idx]) == int(CandidateKind.EMERGENCY)
        for k, val in executed_violations(out_plan, cfg, emergency=stopped_hard).items():
            rep[f"violations.{k}"] = val
        self._prev_traj, self._prev_time = (traj if out_plan is plan else _trajectory(plan)), now
        self._prev_qp = qp_result
        self._prev_probability = float(cands.probability[idx])
        self._prev_emergency = bool(rep["fallback.emergency_stop"] > 0)
        for k, val in tm.items():
            rep[f"time_ms.{k}"] = val * 1e3
        rep["time_ms.total"] = (time.perf_counter() - t0) * 1e3
        rep.update(
            {
                "selected.kind": float(cands.kind[idx]),
                "selected.score": float(scores.score[idx]),
                "selected.kept_previous": float(sel.kept_previous),
                "num_candidates": float(cands.num),
                "num_objects": float(forecast.num_objects),
                "init.replanned": float(replanned),
                "tail.used": float(tail_used),
                "tail.driven": float(tail_driven),
                "tail.kind": float(cands.kind[tail_idx]) if tail_idx >= 0 else -1.0,
            }
        )
        self._report = rep
        self.last_scores, self.last_candidates, self.last_selection = scores, cands, sel
        self.last_forecast, self.last_rollout = forecast, rollout
        self.last_error = None
        return traj

    # -------------------------------------------------------------------------------------------- smoothing
    def _smooth(
        self,
        frame: RouteFrame,
        cands: CandidateSet,
        j: int,
        emergency: bool,
        s0: float,
        lh: tuple[float, float],
        init: tuple[float, float],
        objects: ObjectsInFrame,
        current_input: PlannerInput,
        tail_s: FloatArray | None = None,
    ) -> _Smoothed:
        """Steps 6-9 for candidate j: path QP, speed QP (or the emergency profile), ruckig, compose.

        ``tail_s`` (T,) [m]: stations of the tail (``tail``), the speed reference from ``tail.start_s`` on.
        """
        cfg = self.config
        tm: dict[str, float] = {}
        t0 = time.perf_counter()
        l0, h = lh
        cs, cl = frame.ref.project(np.stack([cands.x[j], cands.y[j]], axis=-1))
        cs = np.maximum.accumulate(cs)
        dl0 = float(np.tan(wrap_angle(h - frame.ref.interpolate(np.array([s0]))[2][0])))
        path, fb_path = self._smoother.plan_path(frame, s0, (l0, dl0, 0.0), cs, cl, objects, init[0])
        t1 = time.perf_counter()
        tm["path_qp"] = t1 - t0
        qp_result = None
        fb_speed = fb_casadi = False
        t_casadi = 0.0
        # arc length of the planned path: ruckig's profile (and so the executed plan's v, a, jerk) lives in it
        reach = max(
            float(path.s[-1]) - s0,
            float(cs[-1]) - s0,
            init[0] * cfg.horizon_s + 0.5 * cfg.limits.a_max_mps2 * cfg.horizon_s**2,
        )
        arc = ArcLength.build(frame.ref, path, s0, reach + 20.0)
        if emergency:
            prof, flags = self._smoother.emergency_profile(init)
            t2 = time.perf_counter()
        else:
            cs = self._blend_tail(cs, tail_s)
            cand_v = np.maximum(np.gradient(cs, cfg.dt_s), 0.0)
            f0 = float(arc.factor[0])
            init_st = (init[0] / f0, init[1] / f0)  # the QPs work in station rates ds/dt
            bounds = self._smoother.speed_bounds(
                frame, path, s0, init_st[0], cs, cand_v, objects, current_input.red_lights, arc
            )
            splan, fb_speed = self._smoother.plan_speed(bounds, init_st, tail=tail_s is not None)
            qp_result = splan.result
            reference = None
            if self._refinement_on():
                tc = time.perf_counter()
                path, reference = self._refine(frame, path, s0, qp_result, current_input, arc)
                fb_casadi = reference is None
                if reference is not None:
                    arc = ArcLength.build(frame.ref, path, s0, reach + 20.0)
                t_casadi = time.perf_counter() - tc
            t2 = time.perf_counter()
            prof, flags = self._smoother.profile(splan, init, arc, reference)
        t3 = time.perf_counter()
        tm["speed_qp"], tm["casadi"], tm["ruckig"] = t2 - t1 - t_casadi, t_casadi, t3 - t2
        plan = compose(frame, path, s0, prof, arc)
        tm["compose"] = time.perf_counter() - t3
        all_flags = {"path_qp": float(fb_path), "speed_qp": float(fb_speed), "casadi": float(fb_casadi), **flags}
        return _Smoothed(plan, all_flags, qp_result, tm)

    def _filter_tail(self, now: float, frame: RouteFrame, tail_s: FloatArray) -> FloatArray:
        """First-order filter of the mode-mean tail stations (T,) [m] over the replanning steps.

        ``tail.previous_weight`` w: the new tail is (1 - w) x this step's mean + w x the previous (filtered)
        tail at the same absolute times, continued at its last speed beyond its end. The modes are sampled
        anew every step (with common random numbers, from the same draws but new inputs); the filter keeps
        their noise out of the plan end (temporal plan instability) without anchoring to the driven plan.
        Restarts when the reference path is rebuilt.
        """
        w = self.config.tail.previous_weight
        shifted = self._shifted_tail(now, frame, tail_s.shape[0]) if w > 0 else None
        out = tail_s
        if shifted is not None:
            # the filtered tail keeps this step's start (the ego's station): only the increments are filtered
            inc = (1.0 - w) * np.diff(tail_s) + w * np.maximum(np.diff(shifted), 0.0)
            out = np.concatenate([tail_s[:1], tail_s[0] + np.cumsum(inc)])
        self._prev_tail = (now, frame, out)
        return out

    def _shifted_tail(self, now: float, frame: RouteFrame, n: int) -> FloatArray | None:
        """The previous filtered tail at this step's n absolute times (continued at its last speed beyond its
        end); None without one on this reference path."""
        prev = self._prev_tail
        if prev is None or prev[1] is not frame or not now > prev[0]:
            return None
        t_prev, _, s_prev = prev
        dt = self.config.dt_s
        t_abs = now + np.arange(n) * dt
        t_old = t_prev + np.arange(s_prev.shape[0]) * dt
        v_end = (s_prev[-1] - s_prev[-2]) / dt
        return np.asarray(np.interp(t_abs, t_old, s_prev) + np.maximum(t_abs - t_old[-1], 0.0) * max(v_end, 0.0))

    def _blend_tail(self, cs: FloatArray, tail_s: FloatArray | None) -> FloatArray:
        """Stations (T,) that follow ``cs`` until ``tail.start_s`` and ``tail_s`` after the ramp.

        The stations are blended with a smoothstep weight, so the plan ends where the tail ends (a stable end
        point); monotone (a tail far behind the main plan makes the reference stand still for a while instead of
        reversing).
        """
        if tail_s is None:
            return cs
        tc = self.config.tail
        t_w = np.arange(cs.shape[0]) * self.config.dt_s
        u = np.clip((t_w - tc.start_s) / tc.ramp_s, 0.0, 1.0)
        w = u * u * (3.0 - 2.0 * u)
        return np.asarray(np.maximum.accumulate((1.0 - w) * cs + w * tail_s), np.float64)

    def _final_check(
        self,
        plans: list[ComposedPlan],
        ego: Any,
        forecast: ObjectForecast,
        t_grid: FloatArray,
        probability: float,
    ) -> list[bool]:
        """Per composed plan: whether it keeps every hard gate when rolled through the controller.

        The plans are rolled out and scored in one batch; each verdict is the product of the benchmark's own
        gates (at-fault collision, drivable area, direction) — exactly what a one-plan check gives, whose margin
        gate is lifted whenever it alone fails (the lexicographic margin of :func:`score_candidates`).
        """
        cfg = self.config
        assert self._context is not None
        k = len(plans)
        roll = self._controller.simulate_batch(
            BicycleState.from_ego_states(ego),
            t_grid,
            np.stack([p.x for p in plans]),
            np.stack([p.y for p in plans]),
            np.stack([p.heading for p in plans]),
            cfg.selector.rollout_steps,
            cfg.dt_s,
        )
        n = roll.x.shape[1]
        sc = score_candidates(
            roll,
            np.full(k, probability),
            forecast,
            self._context,
            np.full((k, n), np.inf),
            np.zeros((k, n)),
            None,
            cfg.gates,
            cfg.cost,
            cfg.predictor,
            frozenset(self._collided),
        )
        # an at-fault collision of the forecast beyond the horizon is left to the next steps' re-planning
        late = sc.time_to_collision_s > cfg.selector.final_check_horizon_s + 1e-9
        at_fault = np.where(late, 1.0, sc.gates["at_fault"])
        g = at_fault * sc.gates["drivable"] * sc.gates["direction"]
        return [bool(v > 0) for v in g]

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
            max_curvature=self._reference_max_curvature(),
            max_deviation=cfg.path_qp.reference_max_deviation_m,
            max_curvature_rate=cfg.path_qp.reference_max_curvature_rate_1pm2 or None,
            rate_max_deviation=cfg.path_qp.reference_rate_max_deviation_m,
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
            centre,
            heading,
            params.length,
            params.width,
            times,
            self._collided,
            **self._forecast_kwargs,
            memory=self._forecast_memory,
        )
        return objects

    def _predict(
        self, current_input: PlannerInput, pose: tuple[float, float, float], speed: float, t_grid: FloatArray
    ) -> CandidateSet | None:
        if self._predictor is None:
            return None
        try:
            modes_xy, probs, times = self._predictor.predict_modes(current_input)
            probs = np.asarray(probs, np.float64)
            keep = np.sort(np.argsort(-probs, kind="stable")[: self.config.predictor.max_modes])
            return predictor_candidates(np.asarray(modes_xy)[keep], probs[keep], np.asarray(times), pose, speed, t_grid)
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

    def _refinement_on(self) -> bool:
        return self.config.casadi.enabled or self._injected_refiner is not None

    def _refine(
        self,
        frame: RouteFrame,
        path: PathPlan,
        s0: float,
        qp_result: SpeedQPResult | None,
        current_input: PlannerInput,
        arc: ArcLength,
    ) -> tuple[PathPlan, SampledProfile | None]:
        """Optional CasADi stage between the speed QP and ruckig: (path, refined station profile).

        The QP plan (path QP l(s) with the speed QP's s(t)) is refined by the kinematic-bicycle NLP from the
        ego's state; its poses are projected back to the frame. Returns (QP path, None) — a counted fallback —
        when the stage is unavailable, the speed QP gave no solution, or the solve fails / is not finite.
        """
        ref = self._refiner
        if ref is None or qp_result is None:
            return path, None
        qp = qp_plan(frame, path, s0, qp_result, self._smoother.t, arc)
        ego = current_input.ego_state
        state = (
            float(qp.x[0]),
            float(qp.y[0]),
            float(qp.heading[0]),
            float(qp.velocity[0]),
            float(qp.acceleration[0]),
            float(ego.steering_angle[0]),
        )
        try:
            ok, rx, ry, _, rv, ra, _ = ref.refine(state, qp.x, qp.y, qp.heading, qp.velocity)
        except Exception:  # a solver exception is a counted fallback, never a crash
            return path, None
        n = min(int(ref.horizon) + 1, qp.t.shape[0])
        arrays = [np.asarray(q, np.float64)[:n] for q in (rx, ry, rv, ra)]
        if not ok or any(q.shape[0] != n or not np.all(np.isfinite(q)) for q in arrays):
            return path, None
        new_path, reference = refined_reference(frame, path, s0, qp, (arrays[0], arrays[1], arrays[2], arrays[3]))
        return new_path, reference

    def _brake(self, current_input: PlannerInput, reason: str) -> Trajectory:
        """Straight braking trajectory after an unexpected error (counted as ``fallback.exception``)."""
        ego = current_input.ego_state
        self.last_error = reason
        rep = {f"fallback.{k}": 0.0 for k in FALLBACK_STAGES}
        rep["fallback.exception"] = 1.0
        rep["fallback.emergency_stop"] = 1.0
        self._report = rep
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
        # a braking reflex like an emergency stop: the next step starts from the measured state (never from a
        # speed-QP plan of an earlier step)
        self._prev_qp = None
        self._prev_emergency = True
        return traj


def make_gcpgp_opt(**options: Any) -> GCPGPOptPlanner:
    """Registry factory (``"gcpgp-opt"``).

    Options:
        config: a :class:`GCPGPOptConfig`, or a YAML path (``config_path`` is an alias).
        predictor / refiner / allow_predictor_fallback: see :class:`GCPGPOptPlanner`.
        any other key: a config override, dotted (``"casadi.enabled": True``) or a section mapping
        (``casadi={"enabled": True}``).
    """
    cfg_opt = options.pop("config", None)
    path = options.pop("config_path", None)
    predictor = options.pop("predictor", None)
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
