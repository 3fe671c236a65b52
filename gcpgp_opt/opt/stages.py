"""The stages of one gcpgp-opt planning step, each taking and returning frozen dataclasses.

:class:`~gcpgp_opt.opt.planner.GCPGPOptPlanner` runs them in order (its ``_plan`` is the recipe):
:class:`Features` (step 1) -> predictor modes and :class:`~gcpgp_opt.opt.candidates.CandidateSet` (steps 2-3) ->
:class:`SelectionStage` -> :class:`Selected` (step 4, with the learned tail) -> :class:`ExecutionStage`
-> :class:`Executed` (steps 6-9: :class:`SmoothingStage` per tried candidate and :class:`FinalCheck` on the
controller roll-out). Each stage can be built and called on its own (the tests do).
"""

from __future__ import annotations

import math
import time
from collections.abc import Collection, Mapping
from dataclasses import dataclass

import numpy as np
import shapely

from gcpgp_opt.metrics.boxes import box_corners
from gcpgp_opt.opt.candidates import CandidateKind, CandidateSet
from gcpgp_opt.opt.config import GCPGPOptConfig
from gcpgp_opt.opt.cost import (
    CandidateInputs,
    CandidateScores,
    candidate_gates,
    score_candidates,
    with_progress_reference,
)
from gcpgp_opt.opt.selector import Selection, select_candidate
from gcpgp_opt.opt.smoothing import (
    ArcLength,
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
from gcpgp_opt.planners.forecast import ObjectForecast
from gcpgp_opt.planners.pdm_scorer import ScoringContext
from gcpgp_opt.sim.bicycle import BicycleState
from gcpgp_opt.sim.controller import BicycleRollout, TwoStageController
from gcpgp_opt.types import EgoStates, FloatArray, wrap_angle
from solvers.speed_qp import SpeedQPResult

SMOOTHING_STAGES = ("path_qp", "speed_qp", "casadi", "ruckig", "compose", "final_check")
"""Timed parts of steps 6-9 (``time_ms.<stage>`` of the step report)."""


@dataclass(frozen=True)
class Features:
    """Step 1: what the later stages read (T = num_steps + 1 output samples).

    Attributes:
        now: [s] planning time.
        ego: (1,) the measured ego state (rear axle).
        t_grid: (T,) [s] output times from 0.
        frame: the route frame (reference path, corridor, speed limits).
        context: the scoring context of the route (drivable area, on-route lanes).
        forecast: (O, T) object forecast (with RED on-route connectors as static boxes).
        objects: the forecast in the frame.
        collided: track ids the ego already collided with (ignored by the at-fault gate).
        red_lights: ids of the connectors that are RED now.
        s0: [m] ego station on the reference path; l0: [m] its lateral offset.
    """

    now: float
    ego: EgoStates
    t_grid: FloatArray
    frame: RouteFrame
    context: ScoringContext
    forecast: ObjectForecast
    objects: ObjectsInFrame
    collided: frozenset[int]
    red_lights: Collection[str]
    s0: float
    l0: float

    def __post_init__(self) -> None:
        if len(self.ego) != 1:
            raise ValueError("Features.ego must hold the current state only")
        if self.t_grid.ndim != 1 or self.t_grid.shape[0] < 2:
            raise ValueError("Features.t_grid must be (T,) with T >= 2")

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x [m], y [m], heading [rad]) of the rear axle."""
        e = self.ego
        return float(e.x[0]), float(e.y[0]), float(e.heading[0])

    @property
    def speed(self) -> float:
        """[m/s] measured speed."""
        return float(self.ego.velocity[0])


@dataclass(frozen=True)
class Selected:
    """Step 4: the scored candidates and the selection.

    Attributes:
        rollout: (K, R) the candidates rolled through the controller (R = rollout_steps + 1).
        scores: (K,) their scores.
        selection: the selector's outcome.
        index: the selected candidate (the emergency stop when the selector found none).
        emergency: the selected plan is an emergency stop (the selector's brake or the emergency candidate).
        tail_s: (T,) [m] the learned tail's stations on the reference path, or None (no tail this step).
        tail_index: the candidate that stands for the tail (-1: none).
        timings: [s] per timed part (``rollout``, ``scoring``).
    """

    rollout: BicycleRollout
    scores: CandidateScores
    selection: Selection
    index: int
    emergency: bool
    tail_s: FloatArray | None
    tail_index: int
    timings: Mapping[str, float]

    def __post_init__(self) -> None:
        if self.index < 0:
            raise ValueError("Selected.index must name a candidate")
        if self.tail_s is not None and self.tail_s.ndim != 1:
            raise ValueError("Selected.tail_s must be (T,)")


@dataclass(frozen=True)
class Smoothed:
    """Steps 6-9 for one candidate.

    Attributes:
        plan: the composed plan (T samples).
        flags: 1.0 per stage that fell back (``path_qp``, ``speed_qp``, ``casadi``, ``ruckig``, ``ruckig_st``).
        qp_result: the speed QP's solution (None: emergency profile or QP fallback).
        timings: [s] per stage of :data:`SMOOTHING_STAGES` (without ``final_check``).
        path: the path QP's lateral plan and whether it fell back (before any refinement): the same candidate
            smoothed again with the learned tail reuses it (the tail changes only the speed reference).
    """

    plan: ComposedPlan
    flags: Mapping[str, float]
    qp_result: SpeedQPResult | None
    timings: Mapping[str, float]
    path: tuple[PathPlan, bool]


@dataclass(frozen=True)
class Executed:
    """Steps 6-9 and the final check: the plan to drive and the plan to return.

    Attributes:
        driven: the plan the planner keeps as its own (previous plan, consistency, initial state).
        returned: the plan handed to the controller (the driven plan with the learned tail, or the driven one).
        flags: 1.0 per smoothing stage that fell back for either plan.
        qp_result: the driven plan's speed-QP solution.
        index: the candidate that was smoothed.
        tail_used: the returned plan carries the learned tail.
        tail_driven: the tail plan is driven as well (only it passed the final check).
        final_check_failed: a tried plan failed the final check.
        stopped: no tried plan kept the gates: the emergency stop was smoothed instead.
        timings: [s] per stage of :data:`SMOOTHING_STAGES`.
    """

    driven: ComposedPlan
    returned: ComposedPlan
    flags: Mapping[str, float]
    qp_result: SpeedQPResult | None
    index: int
    tail_used: bool
    tail_driven: bool
    final_check_failed: bool
    stopped: bool
    timings: Mapping[str, float]


def _emergency_index(cands: CandidateSet) -> int:
    return int(np.flatnonzero(cands.kind == int(CandidateKind.EMERGENCY))[0])


class TailFilter:
    """First-order filter of the tail stations over the replanning steps (``tail.previous_weight``).

    The new tail is (1 - w) x this step's stations + w x the previous (filtered) tail at the same absolute times,
    continued at its last speed beyond its end (only the increments are filtered: the tail keeps this step's
    start). The modes are sampled anew every step; the filter keeps their noise out of the plan end without
    anchoring to the driven plan. It restarts when the reference path is rebuilt or :meth:`reset` is called.
    """

    def __init__(self, previous_weight: float, dt_s: float) -> None:
        self.weight = previous_weight
        self.dt_s = dt_s
        self.state: tuple[float, RouteFrame, FloatArray] | None = None  # (time [s], frame, stations (T,) [m])

    def reset(self) -> None:
        self.state = None

    def filter(self, now: float, frame: RouteFrame, tail_s: FloatArray) -> FloatArray:
        """The filtered tail (T,) [m] of this step's stations ``tail_s`` (T,) [m]; becomes the state."""
        w = self.weight
        shifted = self._shifted(now, frame, tail_s.shape[0]) if w > 0 else None
        out = tail_s
        if shifted is not None:
            inc = (1.0 - w) * np.diff(tail_s) + w * np.maximum(np.diff(shifted), 0.0)
            out = np.concatenate([tail_s[:1], tail_s[0] + np.cumsum(inc)])
        self.state = (now, frame, out)
        return out

    def _shifted(self, now: float, frame: RouteFrame, n: int) -> FloatArray | None:
        """The previous filtered tail at this step's n absolute times; None without one on this frame."""
        prev = self.state
        if prev is None or prev[1] is not frame or not now > prev[0]:
            return None
        t_prev, _, s_prev = prev
        dt = self.dt_s
        t_abs = now + np.arange(n) * dt
        t_old = t_prev + np.arange(s_prev.shape[0]) * dt
        v_end = (s_prev[-1] - s_prev[-2]) / dt
        return np.asarray(np.interp(t_abs, t_old, s_prev) + np.maximum(t_abs - t_old[-1], 0.0) * max(v_end, 0.0))


class SelectionStage:
    """Step 4: roll every candidate through the controller, score it, select (with hysteresis and PDM's
    emergency brake) and derive the learned tail (``tail``)."""

    def __init__(self, cfg: GCPGPOptConfig, controller: TwoStageController, tail_filter: TailFilter) -> None:
        self.cfg = cfg
        self.controller = controller
        self.tail_filter = tail_filter

    def run(self, f: Features, cands: CandidateSet, prev_xy: FloatArray | None) -> Selected:
        """``prev_xy`` (T, 2) [m]: the previous plan at this step's times (NaN beyond it), or None."""
        cfg = self.cfg
        t0 = time.perf_counter()
        rollout = self.controller.simulate_batch(
            BicycleState.from_ego_states(f.ego),
            f.t_grid,
            cands.x,
            cands.y,
            cands.heading,
            cfg.selector.rollout_steps,
            cfg.dt_s,
        )
        t1 = time.perf_counter()
        scores = self._score(f, cands, rollout, prev_xy)
        sel = select_candidate(scores, cands.kind, f.speed, cfg.selector)
        idx = sel.index if sel.index >= 0 else _emergency_index(cands)
        emergency = sel.emergency or int(cands.kind[idx]) == int(CandidateKind.EMERGENCY)
        tail_s, tail_idx = None, -1
        if cfg.tail.enabled and not emergency:
            tail_s, tail_idx = self._tail(f, cands, scores, idx)
        if tail_s is None:
            self.tail_filter.reset()  # the filter restarts when no tail is used (after an emergency stop as well)
        timings = {"rollout": t1 - t0, "scoring": time.perf_counter() - t1}
        return Selected(rollout, scores, sel, idx, emergency, tail_s, tail_idx, timings)

    def _score(
        self, f: Features, cands: CandidateSet, rollout: BicycleRollout, prev_xy: FloatArray | None
    ) -> CandidateScores:
        cfg = self.cfg
        rs, rl = f.frame.ref.project(np.stack([rollout.x.ravel(), rollout.y.ravel()], axis=-1))
        shape = rollout.x.shape
        inputs = CandidateInputs(
            probability=cands.probability,
            speed_limit=f.frame.speed_limit_at(rs).reshape(shape),
            lateral_m=rl.reshape(shape),
            previous_xy=prev_xy,
            candidate_x=cands.x,
            candidate_y=cands.y,
            reference_mask=cands.kind == int(CandidateKind.PREDICTOR),
        )
        return score_candidates(rollout, inputs, f.forecast, f.context, cfg.gates, cfg.cost, cfg.predictor, f.collided)

    def _tail(
        self, f: Features, cands: CandidateSet, scores: CandidateScores, idx: int
    ) -> tuple[FloatArray | None, int]:
        """(tail stations (T,) [m] or None, the candidate standing for it or -1): the stations of the most
        probable gated-in mode (monotone, filtered), else the candidate of a second selection whose progress is
        normalised by the modes' expected progress."""
        cfg = self.cfg
        ref = f.frame.ref
        is_mode = cands.kind == int(CandidateKind.PREDICTOR)
        modes_in = np.flatnonzero(is_mode & (scores.gate > 0))
        if modes_in.size:
            top = int(modes_in[np.argmax(cands.probability[modes_in])])
            st = np.maximum.accumulate(ref.project(np.stack([cands.x[top], cands.y[top]], axis=-1))[0])
            return self.tail_filter.filter(f.now, f.frame, st), top
        tail_scores = with_progress_reference(
            scores, cands.probability, is_mode, cfg.cost, cfg.tail.progress_reference_min_fraction
        )
        tsel = select_candidate(tail_scores, cands.kind, f.speed, cfg.selector)
        if tsel.emergency or tsel.index < 0 or tsel.index == idx:
            return None, -1
        ts = ref.project(np.stack([cands.x[tsel.index], cands.y[tsel.index]], axis=-1))[0]
        return np.maximum.accumulate(ts), tsel.index


class SmoothingStage:
    """Steps 6-9 for one candidate: path QP, speed QP (or the emergency profile), optional refinement, ruckig,
    compose.

    Args:
        cfg: the configuration.
        smoother: the QP / ruckig stages.
        refiner: the refinement stage (None: unavailable, a counted fallback whenever ``refine`` is set).
        refine: run the refinement between the speed QP and ruckig.
    """

    def __init__(self, cfg: GCPGPOptConfig, smoother: Smoother, refiner: Refiner | None, refine: bool) -> None:
        self.cfg = cfg
        self.smoother = smoother
        self.refiner = refiner
        self.refine = refine

    def smooth(
        self,
        f: Features,
        cands: CandidateSet,
        j: int,
        emergency: bool,
        init: tuple[float, float],
        tail_s: FloatArray | None = None,
        path_plan: tuple[PathPlan, bool] | None = None,
    ) -> Smoothed:
        """Candidate ``j`` from the initial (v [m/s], a [m/s^2]) ``init``; ``tail_s`` (T,) [m]: the tail's
        stations, the speed reference from ``tail.start_s`` on; ``emergency``: the emergency profile;
        ``path_plan``: the path QP's result for this candidate and ``init`` (:attr:`Smoothed.path`) instead of
        solving it again."""
        cfg, frame, s0 = self.cfg, f.frame, f.s0
        t0 = time.perf_counter()
        cs, cl = frame.ref.project(np.stack([cands.x[j], cands.y[j]], axis=-1))
        cs = np.maximum.accumulate(cs)
        if path_plan is None:
            dl0 = float(np.tan(wrap_angle(f.pose[2] - frame.ref.interpolate(np.array([s0]))[2][0])))
            path_plan = self.smoother.path.plan_path(frame, s0, (f.l0, dl0, 0.0), cs, cl, f.objects, init[0])
        path, fb_path = path_plan
        t1 = time.perf_counter()
        # arc length of the planned path: ruckig's profile (and so the executed plan's v, a, jerk) lives in it
        reach = max(
            float(path.s[-1]) - s0,
            float(cs[-1]) - s0,
            init[0] * cfg.horizon_s + 0.5 * cfg.limits.a_max_mps2 * cfg.horizon_s**2,
        )
        arc = ArcLength.build(frame.ref, path, s0, reach + 20.0)
        qp_result, fb_speed, fb_casadi, t_casadi = None, False, False, 0.0
        if emergency:
            prof, flags = self.smoother.emergency_profile(init)
            t2 = time.perf_counter()
        else:
            cs = self.blend_tail(cs, tail_s)
            cand_v = np.maximum(np.gradient(cs, cfg.dt_s), 0.0)
            f0 = float(arc.factor[0])
            init_st = (init[0] / f0, init[1] / f0)  # the QPs work in station rates ds/dt
            speed = self.smoother.speed
            bounds = speed.speed_bounds(frame, path, s0, init_st[0], cs, cand_v, f.objects, f.red_lights, arc)
            measured = (f.speed / f0, float(f.ego.acceleration[0]) / f0)
            splan, fb_speed = speed.plan_speed(bounds, init_st, tail=tail_s is not None, measured=measured)
            qp_result = splan.result
            reference = None
            if self.refine:
                tc = time.perf_counter()
                path, reference = self._refine(f, path, qp_result, arc)
                fb_casadi = reference is None
                if reference is not None:
                    arc = ArcLength.build(frame.ref, path, s0, reach + 20.0)
                t_casadi = time.perf_counter() - tc
            t2 = time.perf_counter()
            prof, flags = self.smoother.profile(splan, init, arc, reference)
        t3 = time.perf_counter()
        plan = compose(frame, path, s0, prof, arc)
        tm = {
            "path_qp": t1 - t0,
            "speed_qp": t2 - t1 - t_casadi,
            "casadi": t_casadi,
            "ruckig": t3 - t2,
            "compose": time.perf_counter() - t3,
        }
        all_flags = {"path_qp": float(fb_path), "speed_qp": float(fb_speed), "casadi": float(fb_casadi), **flags}
        return Smoothed(plan, all_flags, qp_result, tm, path_plan)

    def blend_tail(self, cs: FloatArray, tail_s: FloatArray | None) -> FloatArray:
        """Stations (T,) [m] that follow ``cs`` (T,) until ``tail.start_s`` and ``tail_s`` (T,) after the ramp.

        The stations are blended with a smoothstep weight, so the plan ends where the tail ends (a stable end
        point); monotone (a tail far behind the main plan makes the reference stand still for a while instead of
        reversing).
        """
        if tail_s is None:
            return cs
        tc = self.cfg.tail
        t_w = np.arange(cs.shape[0]) * self.cfg.dt_s
        u = np.clip((t_w - tc.start_s) / tc.ramp_s, 0.0, 1.0)
        w = u * u * (3.0 - 2.0 * u)
        return np.asarray(np.maximum.accumulate((1.0 - w) * cs + w * tail_s), np.float64)

    def _refine(
        self, f: Features, path: PathPlan, qp_result: SpeedQPResult | None, arc: ArcLength
    ) -> tuple[PathPlan, SampledProfile | None]:
        """The refinement between the speed QP and ruckig: (path, refined station profile).

        The QP plan (path QP l(s) with the speed QP's s(t)) is refined by the kinematic-bicycle NLP from the
        ego's state; its poses are projected back to the frame. Returns (QP path, None) — a counted fallback —
        when the stage is unavailable, the speed QP gave no solution, or the solve fails / is not finite.
        """
        ref = self.refiner
        if ref is None or qp_result is None:
            return path, None
        qp = qp_plan(f.frame, path, f.s0, qp_result, self.smoother.t, arc)
        state = (
            float(qp.x[0]),
            float(qp.y[0]),
            float(qp.heading[0]),
            float(qp.velocity[0]),
            float(qp.acceleration[0]),
            float(f.ego.steering_angle[0]),
        )
        try:
            ok, rx, ry, _, rv, ra, _ = ref.refine(state, qp.x, qp.y, qp.heading, qp.velocity)
        except Exception:  # a solver exception is a counted fallback, never a crash
            return path, None
        n = min(int(ref.horizon) + 1, qp.t.shape[0])
        arrays = [np.asarray(q, np.float64)[:n] for q in (rx, ry, rv, ra)]
        if not ok or any(q.shape[0] != n or not np.all(np.isfinite(q)) for q in arrays):
            return path, None
        return refined_reference(f.frame, path, f.s0, qp, (arrays[0], arrays[1], arrays[2], arrays[3]))


class FinalCheck:
    """The composed plans rolled through the controller and re-gated (they differ from the scored candidate)."""

    def __init__(self, cfg: GCPGPOptConfig, controller: TwoStageController) -> None:
        self.cfg = cfg
        self.controller = controller

    def __call__(self, plans: list[ComposedPlan], f: Features) -> list[bool]:
        """Per plan: whether it keeps every hard gate.

        The plans are rolled out and gated in one batch (:func:`~gcpgp_opt.opt.cost.candidate_gates`: no soft
        term is computed); each verdict is the product of the benchmark's own gates (at-fault collision,
        drivable area, direction), not the margin gate, so it is what a one-plan check gives.
        """
        cfg = self.cfg
        roll = self.controller.simulate_batch(
            BicycleState.from_ego_states(f.ego),
            f.t_grid,
            np.stack([p.x for p in plans]),
            np.stack([p.y for p in plans]),
            np.stack([p.heading for p in plans]),
            cfg.selector.rollout_steps,
            cfg.dt_s,
        )
        gates = candidate_gates(roll, f.forecast, f.context, cfg.gates, cfg.cost, f.collided)
        # an at-fault collision of the forecast, or a corner off the drivable area, beyond the horizon is left to
        # the next steps' re-planning (the selected candidate kept both gates over the whole roll-out)
        late = gates.time_to_collision_s > cfg.selector.final_check_horizon_s + 1e-9
        at_fault = np.where(late, 1.0, gates.no_collision)
        drivable = gates.drivable_area
        if np.any(drivable <= 0):  # (re-checked only for a plan that failed over the whole roll-out)
            near = int(round(cfg.selector.final_check_horizon_s / cfg.dt_s)) + 1
            drivable = np.where(drivable > 0, 1.0, corners_on_drivable(roll, f.context, near))
        g = at_fault * drivable * gates.driving_direction
        return [bool(v > 0) for v in g]


def corners_on_drivable(roll: BicycleRollout, context: ScoringContext, steps: int) -> FloatArray:
    """(K,) 1.0 where all four ego corners of the first ``steps`` roll-out states lie on the drivable area."""
    p = context.ego_params
    x, y, h = roll.x[:, :steps], roll.y[:, :steps], roll.heading[:, :steps]
    d = p.rear_axle_to_center
    corners = box_corners(x + d * np.cos(h), y + d * np.sin(h), h, p.length, p.width).reshape(-1, 2)
    ok = np.asarray(shapely.intersects_xy(context.drivable_area, corners[:, 0], corners[:, 1]), bool)
    return np.asarray(ok.reshape(x.shape[0], -1).all(axis=1), np.float64)


class ExecutionStage:
    """Steps 6-9 with the final check: smooth the selection, re-gate it on the controller roll-out, try the
    next-best candidates (``selector.max_retries``) when it fails, then the emergency stop.

    With the learned tail the selection is smoothed twice: the driven plan without the tail (the planner's own
    state) and the returned plan with it, both checked in one batched roll-out; the returned plan falls back to
    the driven one when it fails, and is driven as well when only it passes.
    """

    def __init__(self, cfg: GCPGPOptConfig, smoothing: SmoothingStage, check: FinalCheck) -> None:
        self.cfg = cfg
        self.smoothing = smoothing
        self.check = check

    def run(self, f: Features, cands: CandidateSet, sel: Selected, init: tuple[float, float]) -> Executed:
        """``init``: the initial (v [m/s], a [m/s^2]) of the smoothed plans."""
        timings = dict.fromkeys(SMOOTHING_STAGES, 0.0)
        order = self._order(cands, sel)
        want_tail = sel.tail_s is not None and not sel.emergency
        tail_st: Smoothed | None = None
        tail_ok = tail_driven = failed = stopped = False
        for j in order:
            st, tst, gates_ok = self._attempt(f, cands, sel, init, j, want_tail and j == order[0], timings)
            chosen, idx = st, j
            if not gates_ok:
                break  # emergency profile, or no final check
            if tst is not None:
                tail_st, tail_ok = tst, gates_ok[1]
            if gates_ok[0]:
                break
            if len(gates_ok) > 1 and gates_ok[1] and tst is not None:
                # only the tail twin passes: it is driven and returned (the planner's state carries the tail)
                chosen, tail_driven = tst, True
                break
            failed = True
        else:
            # no smoothed plan keeps the gates: stop as hard as the configured limits allow
            idx = _emergency_index(cands)
            chosen, stopped = self._timed(f, cands, idx, True, init, None, timings), True
        returned, flags = chosen.plan, dict(chosen.flags)
        tail_used = sel.tail_s is not None and idx == order[0]
        if tail_used and want_tail:
            if not self.cfg.selector.final_check:
                tail_st, tail_ok = self._timed(f, cands, idx, False, init, sel.tail_s, timings, chosen.path), True
            if tail_st is not None and tail_ok:
                if chosen.plan is not tail_st.plan:  # (else the tail plan is driven as well)
                    returned = tail_st.plan
                    flags = {k: max(v, tail_st.flags[k]) for k, v in flags.items()}
            else:
                tail_used = False
        return Executed(
            chosen.plan, returned, flags, chosen.qp_result, idx, tail_used, tail_driven, failed, stopped, timings
        )

    def _order(self, cands: CandidateSet, sel: Selected) -> list[int]:
        """The candidates to try: the selection, then the next-best with a positive score."""
        order = [sel.index]
        if not sel.emergency and self.cfg.selector.final_check:
            score = sel.scores.score
            ranked = [int(j) for j in np.argsort(-score, kind="stable") if int(j) != sel.index and score[j] > 0]
            order += ranked[: self.cfg.selector.max_retries]
        return order

    def _timed(
        self,
        f: Features,
        cands: CandidateSet,
        j: int,
        emergency: bool,
        init: tuple[float, float],
        tail_s: FloatArray | None,
        timings: dict[str, float],
        path_plan: tuple[PathPlan, bool] | None = None,
    ) -> Smoothed:
        st = self.smoothing.smooth(f, cands, j, emergency, init, tail_s, path_plan)
        for k, val in st.timings.items():
            timings[k] += val
        return st

    def _attempt(
        self,
        f: Features,
        cands: CandidateSet,
        sel: Selected,
        init: tuple[float, float],
        j: int,
        with_tail: bool,
        timings: dict[str, float],
    ) -> tuple[Smoothed, Smoothed | None, list[bool]]:
        """Candidate j smoothed (and with the tail), then the final check's verdict per plan; no verdicts
        without the check or for an emergency profile."""
        st = self._timed(f, cands, j, sel.emergency, init, None, timings)
        if sel.emergency or not self.cfg.selector.final_check:
            return st, None, []
        checked, tst = [st.plan], None
        if with_tail:
            tst = self._timed(f, cands, j, False, init, sel.tail_s, timings, st.path)
            checked.append(tst.plan)
        tc = time.perf_counter()
        gates_ok = self.check(checked, f)
        timings["final_check"] += time.perf_counter() - tc
        return st, tst, gates_ok


_MOVING_MPS = 0.5  # [m/s] samples at least this fast are checked by the safety gates


@dataclass(frozen=True)
class SafetyVerdict:
    """The safety gates' verdict on one plan.

    Attributes:
        heading_error_rad: [rad] mean |plan heading - route heading| over the plan's moving samples, or the
            moving ego's own |heading - route heading| where that is larger (0: nothing moves).
        limit_ratio: [-] the largest ratio of the plan's speed, lateral acceleration or curvature (moving
            samples) to its configured limit.
        heading_ok: ``heading_error_rad`` <= ``safety.max_heading_error_rad``.
        limits_ok: ``limit_ratio`` <= ``safety.limit_factor``.
    """

    heading_error_rad: float
    limit_ratio: float
    heading_ok: bool
    limits_ok: bool

    def __post_init__(self) -> None:
        if not (self.heading_error_rad >= 0.0 and self.limit_ratio >= 0.0):
            raise ValueError("SafetyVerdict figures must be >= 0 (and not NaN)")

    @property
    def ok(self) -> bool:
        return self.heading_ok and self.limits_ok


class SafetyGate:
    """A returned plan that heads against the route, or that breaks the dynamic limits by far even after
    smoothing, is not driven (``safety``)."""

    def __init__(self, cfg: GCPGPOptConfig) -> None:
        self.cfg = cfg

    def __call__(self, f: Features, plan: ComposedPlan) -> SafetyVerdict:
        sc, lim = self.cfg.safety, self.cfg.limits
        moving = plan.velocity >= _MOVING_MPS
        err = 0.0
        if moving.any():
            s, _ = f.frame.ref.project(np.stack([plan.x[moving], plan.y[moving]], axis=-1))
            h_ref = f.frame.ref.interpolate(s)[2]
            err = float(np.mean(np.abs(wrap_angle(plan.heading[moving] - h_ref))))
        if f.speed >= _MOVING_MPS:  # the plan starts at the ego: a moving ego heading against the route as well
            h_ego = float(f.frame.ref.interpolate(np.array([f.s0]))[2][0])
            err = max(err, abs(float(wrap_angle(f.pose[2] - h_ego))))
        lat = plan.velocity**2 * np.abs(plan.curvature)
        curv = np.abs(plan.curvature[moving]) if moving.any() else np.zeros(1)
        ratio = max(
            float(np.max(plan.velocity)) / lim.v_max_mps,
            float(np.max(lat)) / lim.lat_accel_max_mps2,
            float(np.max(curv)) / lim.curvature_max_1pm,
        )
        if not np.isfinite(ratio):
            ratio = math.inf
        return SafetyVerdict(err, ratio, err <= sc.max_heading_error_rad, ratio <= sc.limit_factor)
