"""Step 7 of the planner, the speed: the piecewise-jerk QP s(t) on the output grid.

``v <= min(speed limit, sqrt(a_lat / |kappa|))`` along the smoothed path, station upper bounds from lead objects
(gap + time gap; a close lead measured braking brakes on for a while, ``speed_qp.lead_brake_*``), crossing objects
(yield windows, unless the candidate clears the conflict before), merging objects (behind them at the lead gap from
their entry on), RED connectors on the path (stop before the stop line when that is still possible) and the route
end; ``s_ref`` / ``v_ref`` from the candidate, lowered to the station bound where it runs past it. Failure -> ruckig
cruise / stop (counted, :class:`~gcpgp_opt.opt.smoothing.Smoother`).
The command window bounds the speed at the controller's look-ahead so that its first command stays near the
measured acceleration (``speed_qp.command_*``, :meth:`SpeedPlanner._command_window`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection
from dataclasses import dataclass, field

import numpy as np

from gcpgp_opt.opt.config import GCPGPOptConfig, SpeedQPConfig
from gcpgp_opt.opt.route_frame import ArcLength, ObjectsInFrame, PathPlan, RouteFrame
from gcpgp_opt.types import FloatArray, VehicleParameters
from solvers.speed_qp import (
    SpeedQP,
    SpeedQPProblem,
    SpeedQPResult,
    SpeedQPWeights,
    curvature_speed_limit,
    reference_within_upper_bound,
)
from solvers.status import SolveStatus

_LIMIT_PASSES = 3  # [-] speed-QP re-solves with the limits at the reached stations
_WINDOW_MIN_WIDTH_MPS = 0.1  # [m/s] a command window squeezed by the speed bound keeps this width (no equality row)
_RETRY_TOLERANCE_SCALE = 10.0  # [-] OSQP eps_abs / eps_rel factor of a retry after the iteration cap


def _solve_retry(qp: SpeedQP, prob: SpeedQPProblem) -> SpeedQPResult:
    """One solve; at the iteration cap, an exact feasibility LP first: an infeasible problem is answered
    INFEASIBLE at once, a feasible one gets one more solve from a cold start (the failed solve reset the warm
    start) with OSQP's tolerances x ``_RETRY_TOLERANCE_SCALE``: the ADMM iterate of a nearly active speed limit
    can creep for thousands of iterations at 1e-5 relative accuracy. The caller still checks the measured
    violation."""
    res = qp.solve(prob)
    if res.status is not SolveStatus.MAX_ITER:
        return res
    if not qp.is_feasible(prob):
        return dataclasses.replace(res, status=SolveStatus.INFEASIBLE, message=f"{res.message}; infeasible (LP)")
    return qp.solve(prob, tolerance_scale=_RETRY_TOLERANCE_SCALE)


@dataclass(frozen=True)
class SpeedPlan:
    """Speed QP inputs/outputs on the output grid (T,).

    Attributes:
        t: (T,) [s]; v_max: (T,) [m/s]; s_hi: (T,) [m] station upper bound relative to s0 (inf = none);
        s_hard: (T,) [m] the part of s_hi from objects and red lights (for the profile check);
        result: the QP solution (None when the QP was disabled or failed);
        v_ref: (T,) [m/s] candidate speed; s_ref: (T,) [m] candidate station relative to s0 (both lowered to the
            envelope of ``s_hi`` where the candidate runs past it);
        limit_s, limit_v: (M,) station-based speed limit (stations relative to s0 [m], [m/s]);
        a_max: [m/s^2] acceleration bound of this cycle (lowered in turns, see ``centre_accel_max_mps2``).
    """

    t: FloatArray
    v_max: FloatArray
    s_hi: FloatArray
    s_hard: FloatArray
    v_ref: FloatArray
    s_ref: FloatArray
    result: SpeedQPResult | None
    limit_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    limit_v: FloatArray = field(default_factory=lambda: np.zeros(0))
    a_max: float = math.inf


def _braking_shortfall(t: FloatArray, v0: float, a: float, horizon: float = math.inf) -> tuple[FloatArray, FloatArray]:
    """A lead at speed ``v0`` [m/s] braking at ``a`` < 0 [m/s^2] for ``horizon`` [s] (or down to a stop) and at
    constant speed after: ((T,) [m] how far it falls behind its constant-speed forecast, (T,) [m/s] its speed)."""
    v0 = max(v0, 0.0)
    t_stop = min(v0 / -a, horizon)
    tb = np.minimum(t, t_stop)
    v = v0 + a * tb
    travel = v0 * tb + 0.5 * a * tb**2 + v * (t - tb)
    return v0 * t - travel, np.maximum(v, 0.0)


def _lead_gap(sq: SpeedQPConfig, v_lead: FloatArray, gap_now: float, t: FloatArray) -> FloatArray:
    """(T,) [m] bumper gap kept to a lead vehicle: ``standstill_gap_m + time_gap_s * v_lead``; a lead already
    closer than that (dense recorded traffic follows at well under 1 s) is given the gap it has now, which opens
    linearly to the full gap over ``gap_recovery_s`` instead of being restored at once by braking."""
    full = sq.standstill_gap_m + sq.time_gap_s * np.maximum(v_lead, 0.0)
    if sq.gap_recovery_s <= 0 or gap_now >= full[0]:
        return full
    g0 = max(gap_now, 0.0)
    return np.minimum(full, g0 + (full - g0) * np.clip(t / sq.gap_recovery_s, 0.0, 1.0))


def _braking_stations(t: FloatArray, v0: float, a_brake: float, j_max: float) -> FloatArray:
    """(T,) [m] the least station reachable at times ``t`` [s] from speed ``v0`` [m/s]: the deceleration ramps to
    ``a_brake`` [m/s^2] at ``j_max`` [m/s^3] and is held until standstill (the jerk-aware stop of the yield rules)."""
    dt = np.diff(t, prepend=t[0])
    decel = np.minimum(j_max * t, a_brake)
    v = np.maximum(v0 - np.cumsum(decel * dt), 0.0)
    return np.asarray(np.cumsum(0.5 * (v + np.concatenate([[v0], v[:-1]])) * dt), np.float64)


# ------------------------------------------------------------------------------------------------ speed planner
@dataclass
class SpeedPlanner:
    """The speed plan s(t): ST bounds and the persistent speed QPs (hard, L1-softened, the tail's twin)."""

    cfg: GCPGPOptConfig
    params: VehicleParameters
    _speed_qp: SpeedQP = field(init=False, repr=False)
    _speed_qp_soft: SpeedQP | None = field(init=False, repr=False)
    _speed_qp_tail: SpeedQP | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        c = self.cfg
        sq = c.speed_qp
        weights = SpeedQPWeights(w_s=sq.w_s, w_v=sq.w_v, w_a=sq.w_a, w_j=sq.w_j)
        # hard station bounds first (fast, exact); the L1-softened twin only when the hard one is infeasible
        osqp = {"max_iter": sq.osqp_max_iter}
        self._speed_qp = SpeedQP(n_knots=c.num_steps + 1, dt=c.dt_s, weights=weights, osqp_settings=osqp)
        self._speed_qp_soft = (
            SpeedQP(
                n_knots=c.num_steps + 1,
                dt=c.dt_s,
                weights=weights,
                soft_stop_weight=sq.soft_stop_weight,
                osqp_settings=osqp,
            )
            if sq.soft_stop_weight > 0
            else None
        )
        # the tail's twin: station tracking raised to ``tail.station_weight`` from ``tail.start_s`` on (smoothstep
        # over ``ramp_s``), so the plan ends where the tail ends whatever the driven part does before it
        tc = c.tail
        self._speed_qp_tail = None
        if tc.enabled and tc.station_weight > 0:
            t = c.dt_s * np.arange(c.num_steps + 1)
            u = np.clip((t - tc.start_s) / tc.ramp_s, 0.0, 1.0)
            w_s = sq.w_s + (tc.station_weight - sq.w_s) * u * u * (3.0 - 2.0 * u)
            self._speed_qp_tail = SpeedQP(
                n_knots=c.num_steps + 1, dt=c.dt_s, weights=weights, osqp_settings=osqp, station_weights=w_s
            )

    @property
    def t(self) -> FloatArray:
        """(T,) [s] the output grid."""
        return self._speed_qp.t

    # -------------------------------------------------------------------------------------------- 2. speed
    def speed_bounds(
        self,
        frame: RouteFrame,
        path: PathPlan,
        s0: float,
        v0: float,
        cand_s: FloatArray,
        cand_v: FloatArray,
        objects: ObjectsInFrame,
        red_connectors: Collection[str],
        arc: ArcLength | None = None,
    ) -> SpeedPlan:
        """v_max, s_hi and references on the output grid (step 2 of the module recipe).

        All speeds are station rates ds/dt (``v0`` included); with ``arc`` the legal and curvature limits,
        which bound the speed along the path, are divided by the Frenet factor d sigma / d s.
        """
        c = self.cfg
        sq = c.speed_qp
        t = self.t
        prm = self.params
        v_ref = np.clip(cand_v, 0.0, c.limits.v_max_mps)
        s_ref = np.maximum.accumulate(cand_s) - s0
        ps, kappa, v_station = self._station_limits(frame, path, s0, v0, s_ref, arc)
        vmax = curvature_speed_limit(c.dt_s, v_ref, ps - s0, np.zeros_like(ps), v_station, 1.0, 0.0, 0.0)
        vmax = np.minimum(vmax, c.limits.v_max_mps)
        # never ask for more braking than the QP can deliver (Apollo's retry with v <= max(limit, v0))
        vmax = np.maximum(vmax, v0 + 0.8 * sq.a_min_mps2 * t)
        v_ref = np.minimum(v_ref, vmax)
        s_hard = np.full(t.shape, np.inf)
        a_brake = -sq.a_min_mps2
        # stopping distance with a jerk-limited ramp to a_min (conservative: about v metres too long at a crawl)
        stop_dist = v0 * v0 / (2.0 * a_brake) + v0 * a_brake / sq.j_max_mps3
        # red lights: stop before the connector entry while that is still possible
        for lid, cs0, _ in frame.connectors:
            if lid not in red_connectors:
                continue
            d = cs0 - s0 - prm.front_length - sq.stop_margin_m
            if d < -0.5 or d < stop_dist:
                continue  # already past the line, or it cannot be stopped for any more (go through)
            s_hard = np.minimum(s_hard, d)
        # objects on the path
        n = min(objects.s.shape[1], t.shape[0])
        if objects.s.shape[0]:
            bound = self._object_bounds(path, s0, v0, cand_s, objects, n, stop_dist)
            s_hard = np.minimum(s_hard, bound)
        s_hi = s_hard.copy()
        if frame.route_end:
            # the stop before the route end is planned once it takes route_end_decel_mps2 (farther away the
            # road is taken to go on: a recorded map ends where the recording does)
            d_end = frame.end_s - s0 - prm.front_length - sq.stop_margin_m
            a_end = sq.route_end_decel_mps2
            if a_end <= 0.0 or d_end <= v0 * v0 / (2.0 * a_end) + v0 * a_end / sq.j_max_mps3:
                s_hi = np.minimum(s_hi, d_end)
        s_hi = np.maximum(s_hi, 0.0)
        s_hi[0] = max(s_hi[0], 0.0)
        # the candidate's profile as far as the bound lets it go (a reference past a slow lead holds the QP back)
        s_ref, v_ref = reference_within_upper_bound(t, s_ref, v_ref, s_hi)
        # the centre's longitudinal acceleration is a + d (omega^2 + alpha): leave room for the turn terms
        k_ref = np.interp(s_ref, ps - s0, kappa)
        omega = v_ref * k_ref
        alpha = np.gradient(omega, t)
        horizon = t <= 4.0
        extra = prm.rear_axle_to_center * float(np.max(np.maximum(omega**2 + np.sign(omega) * alpha, 0.0)[horizon]))
        a_max = float(np.clip(sq.centre_accel_max_mps2 - extra, 0.3, sq.a_max_mps2))
        return SpeedPlan(
            t,
            vmax,
            s_hi,
            s_hard,
            v_ref,
            s_ref,
            None,
            ps - s0,
            np.minimum(v_station, c.limits.v_max_mps),
            a_max,
        )

    def _station_limits(
        self, frame: RouteFrame, path: PathPlan, s0: float, v0: float, s_ref: FloatArray, arc: ArcLength | None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(stations (M,) [m], path curvature (M,) [1/m], speed limit (M,) [m/s]) every metre along the smoothed
        path: the legal limit, lateral acceleration sqrt(a_lat / |k|) and yaw rate w / |k| (floored); with
        ``arc`` divided by the Frenet factor (station rates)."""
        c = self.cfg
        sq = c.speed_qp
        ps = s0 + np.arange(0.0, max(float(s_ref[-1]), v0 * c.horizon_s, 10.0) + 10.0, 1.0)
        l, dl, ddl = path.sample(ps)
        _, _, _, kappa = frame.ref.frenet_to_cartesian(ps, l, dl, ddl)
        ak = np.maximum(np.abs(kappa), 1e-9)
        v_curve = np.maximum(
            np.minimum(np.sqrt(sq.a_lat_max_mps2 / ak), sq.yaw_rate_max_radps / ak), sq.v_curve_min_mps
        )
        v_station = np.minimum(v_curve, frame.speed_limit_at(ps))
        if arc is not None:
            v_station = v_station / arc.factor_at(ps - s0)
        return ps, kappa, v_station

    def _object_bounds(
        self,
        path: PathPlan,
        s0: float,
        v0: float,
        cand_s: FloatArray,
        obj: ObjectsInFrame,
        n: int,
        stop_dist: float,
    ) -> FloatArray:
        """s_hi bound (T,) [m] from lead, merging and crossing objects."""
        sq = self.cfg.speed_qp
        prm = self.params
        t = self.t
        out = np.full(t.shape, np.inf)
        s, l, hl, hw, va = (a[:, :n] for a in (obj.s, obj.l, obj.half_lon, obj.half_lat, obj.v_along))
        l_path, _, _ = path.sample(s.ravel())
        l_path = l_path.reshape(s.shape)
        on_path = np.abs(l - l_path) - hw <= 0.5 * prm.width + sq.corridor_margin_m
        rear = s - hl - s0  # object's rear edge relative to the ego rear axle
        ahead = rear > prm.front_length - 0.5
        relevant = on_path & ahead & ~obj.is_red_light[:, None]
        objs = np.flatnonzero(relevant.any(axis=1))
        entry = np.argmax(relevant[objs], axis=1)  # first sample on the path ahead
        is_lead = relevant[objs, 0] & (obj.is_static[objs] | (np.abs(obj.dheading[objs, 0]) < np.pi / 3))
        is_merge = ~is_lead & (np.abs(obj.dheading[objs, entry]) < np.pi / 3)
        # leads (0), then merging objects (1), then crossing objects (2), whose conflict with
        # the candidate is judged on the stations the lead / merge bounds leave it (a candidate slowed behind a
        # merging car may no longer clear the crossing car it would have passed before)
        kind_of = np.where(is_lead, 0, np.where(is_merge, 1, 2))
        order = np.argsort(kind_of, kind="stable")
        s_brake = _braking_stations(t, v0, -sq.a_min_mps2, sq.j_max_mps3) if is_merge.any() else None
        for o, kind in zip(objs[order], kind_of[order], strict=True):
            mask = relevant[o]
            if kind == 0:
                rear_o, v_lead = rear[o], va[o]
                a_lead = float(obj.a_along[o])
                close = rear_o[0] - prm.front_length < sq.standstill_gap_m + sq.lead_brake_headway_s * max(v0, 0.0)
                if sq.lead_braking and a_lead < -sq.lead_brake_min_mps2 and close:
                    lost, v_lead = _braking_shortfall(t[:n], float(va[o, 0]), a_lead, sq.lead_brake_horizon_s)
                    rear_o = rear_o - lost
                gap = _lead_gap(sq, v_lead, rear_o[0] - prm.front_length, t[:n])
                bound = np.where(mask, rear_o - prm.front_length - gap, np.inf)
                out[:n] = np.minimum(out[:n], bound)
                continue
            # crossing / merging object: yield over its occupancy window unless the candidate clears it first
            ti = np.flatnonzero(mask)
            t_enter, t_exit = float(t[ti[0]]), float(t[ti[-1]])
            if t_enter > sq.crossing_horizon_s:
                continue  # constant-velocity forecasts that far ahead are not worth yielding to (re-planned later)
            s_enter = float(np.min(rear[o, ti]))
            window = (t >= t_enter - sq.crossing_time_buffer_s) & (t <= t_exit + sq.crossing_time_buffer_s)
            # time-resolved conflict of the selected candidate with the object's occupied stretch (+ margins)
            c_rel = cand_s[ti] - s0
            if kind == 2:
                c_rel = np.minimum(c_rel, np.maximum(out[ti], 0.0))
            pad = sq.crossing_margin_m + np.abs(va[o, ti]) * sq.crossing_time_buffer_s
            conflict = (c_rel + prm.front_length >= rear[o, ti] - pad) & (
                c_rel - prm.rear_length <= s[o, ti] + hl[o, ti] - s0 + pad
            )
            if not conflict.any():
                continue  # the selected candidate passes before the object arrives or after it left
            if kind == 1 and s_brake is not None:
                # merging object (it enters the path driving along it): yielding means staying behind it from
                # its entry on at the lead gap, a bound that rises as it drives on (the suffix minimum over the
                # window: the ego's station never decreases), not a stop before its entry point
                gap = sq.standstill_gap_m + sq.time_gap_s * np.maximum(va[o], 0.0)
                behind = np.where(mask, rear[o] - prm.front_length - gap, np.inf)  # (n,)
                bound = np.full(t.shape, np.inf)
                bound[:n] = np.minimum.accumulate(behind[::-1])[::-1]
                bound[t > t_exit + sq.crossing_time_buffer_s] = np.inf
                if not np.any(s_brake > bound):
                    out = np.minimum(out, bound)
                    continue
                # too close to fall in behind it at the lead gap: yield before its entry point as to a crossing
                # object (below), while that is still possible
            stop = s_enter - prm.front_length - sq.crossing_margin_m
            if stop < stop_dist:
                continue  # cannot yield any more: the gates of the selection decide
            out = np.where(window, np.minimum(out, stop), out)
        return out

    def plan_speed(
        self,
        plan: SpeedPlan,
        init: tuple[float, float],
        tail: bool = False,
        measured: tuple[float, float] | None = None,
    ) -> tuple[SpeedPlan, bool]:
        """Solve the speed QP on ``plan``'s bounds (returns (plan with result, fell_back)).

        ``tail``: the reference carries the learned tail; its QP twin (``tail.station_weight``) is used when
        configured (an infeasible twin falls back to the hard, then the softened QP). ``measured``: the ego's
        measured (speed [m/s], acceleration [m/s^2]) in station rates, for the command window (``command_*``).
        """
        sq = self.cfg.speed_qp
        if not sq.enabled:
            return plan, False
        v0 = max(float(init[0]), 0.0)
        a_max = min(sq.a_max_mps2, plan.a_max)
        # the measured acceleration up to the executed-plan limit (a start above the QP's a_max is not cut to it:
        # a plan that begins below the ego's acceleration asks the controller for a step down)
        a0 = float(np.clip(init[1], sq.a_min_mps2, max(sq.a_max_mps2, self.cfg.limits.a_max_mps2)))
        if a0 < 0.0:  # a state that must undershoot v = 0 (v0 < a0^2 / 2j) makes v >= 0 infeasible: soften a0
            a0 = max(a0, -math.sqrt(2.0 * sq.j_max_mps3 * v0))
        # the slowest profile the QP can reach from (v0, a0): jerk down to a_min, then brake; a speed limit below it
        # (an ego already too fast for the next curve, or still accelerating) would make the QP infeasible
        # (with the command window: the slowest one whose command stays in the window, jerk 2 x step / look-ahead)
        j_floor = sq.j_max_mps3
        if sq.command_window and measured is not None:
            j_floor = min(j_floor, 2.0 * sq.command_step_max_mps2 / sq.command_lookahead_s)
        a_fast = np.maximum(a0 - j_floor * plan.t, sq.a_min_mps2)
        v_floor = v0 + np.concatenate([[0.0], np.cumsum(0.5 * (a_fast[1:] + a_fast[:-1]) * np.diff(plan.t))])
        v_floor = np.maximum(v_floor + 0.05, 0.0)
        if np.any(plan.v_max < v_floor):
            plan = dataclasses.replace(plan, v_max=np.maximum(plan.v_max, v_floor))
        prob = SpeedQPProblem(
            v_max=np.maximum(plan.v_max, 0.0),
            s_hi=plan.s_hi,
            s_lo=np.full(plan.t.shape, -np.inf),
            s_ref=plan.s_ref,
            v_ref=plan.v_ref,
            init=(0.0, v0, a0),
            a_min=sq.a_min_mps2,
            a_max=max(a_max, a0),
            j_min=-sq.j_max_mps3,
            j_max=sq.j_max_mps3,
        )
        window = self._command_window(prob, measured, v_floor)
        windowed = None if window is None else dataclasses.replace(prob, v_min=window[0], v_max=window[1])
        qp, res, prob = self._solve_chain(prob, windowed, tail)
        # further passes: the curvature / legal limit at the stations the QP actually reaches (v_max is indexed
        # by time through the reference's stations; a slower or faster solution meets the curves at other
        # times). Each pass only lowers v_max, so a few passes settle it; a pass without a solution is a
        # fallback (the previous pass's solution breaks the limit it added)
        for _ in range(_LIMIT_PASSES):
            if not (res.status.has_solution and plan.limit_s.size):
                break
            v_at = np.interp(res.s, plan.limit_s, plan.limit_v)
            v_at = np.maximum(np.maximum(v_at, v0 + 0.8 * sq.a_min_mps2 * plan.t), v_floor)
            if not np.any(res.v > v_at + 0.05):
                break
            vmax2 = np.minimum(prob.v_max, v_at)
            assert prob.v_min is not None
            prob = dataclasses.replace(
                prob, v_max=vmax2, v_min=np.minimum(prob.v_min, vmax2), v_ref=np.minimum(prob.v_ref, vmax2)
            )
            res = _solve_retry(qp, prob)
            plan = dataclasses.replace(plan, v_max=vmax2, v_ref=prob.v_ref)
        ok = (
            res.status.has_solution
            and res.max_violation <= sq.max_violation
            and bool(np.all(np.isfinite(res.s)))
            and bool(np.all(res.v >= -0.05))
        )
        if not ok:
            return plan, True
        return dataclasses.replace(plan, result=res), False

    def _solve_chain(
        self, prob: SpeedQPProblem, windowed: SpeedQPProblem | None, tail: bool
    ) -> tuple[SpeedQP, SpeedQPResult, SpeedQPProblem]:
        """(the QP that answered, its result, the problem it solved): the tail twin (if ``tail``), the hard QP,
        then the softened one; each with the command window first. A hard station bound outranks the window;
        a softened solution keeps the window only if it overruns the station bound by at most
        ``command_gap_loss_m`` more than without."""
        first = self._speed_qp_tail if tail and self._speed_qp_tail is not None else self._speed_qp
        hard = [first] if first is self._speed_qp else [first, self._speed_qp]
        res: SpeedQPResult | None = None
        for qp in hard:
            for p in (windowed, prob):
                if p is None:
                    continue
                res = _solve_retry(qp, p)
                if self._accepted(res) if p is windowed else res.status.has_solution:
                    return qp, res, p
        soft = self._speed_qp_soft
        if soft is None:
            assert res is not None
            return hard[-1], res, prob
        plain = _solve_retry(soft, prob)
        if windowed is not None:
            res_w = _solve_retry(soft, windowed)
            if self._accepted(res_w) and (
                not plain.status.has_solution
                or res_w.s_hi_violation <= max(plain.s_hi_violation, 0.0) + self.cfg.speed_qp.command_gap_loss_m
            ):
                return soft, res_w, windowed
        return soft, plain, prob

    def _accepted(self, res: SpeedQPResult) -> bool:
        """A solution within ``speed_qp.max_violation`` of the QP's own rows."""
        return res.status.has_solution and res.max_violation <= self.cfg.speed_qp.max_violation

    def _command_window(
        self, prob: SpeedQPProblem, measured: tuple[float, float] | None, v_floor: FloatArray
    ) -> tuple[FloatArray, FloatArray] | None:
        """(v_min, v_max) (T,) [m/s]: ``prob``'s speed bounds with the knot at ``command_lookahead_s`` kept where
        the controller's command stays within ``command_step_max_mps2`` of the measured acceleration, squeezed
        towards the speed bound and the slowest reachable speed where they leave no room (None: off, no
        measurement, or a window wholly below standstill)."""
        sq = self.cfg.speed_qp
        if not sq.command_window or measured is None:
            return None
        k = int(round(sq.command_lookahead_s / self.cfg.dt_s))
        if not 0 < k < prob.n:
            return None
        v_m, a_m = measured
        t_l = k * self.cfg.dt_s
        lo = v_m + t_l * (a_m - sq.command_step_max_mps2) / sq.command_gain
        hi = v_m + t_l * (a_m + sq.command_step_max_mps2) / sq.command_gain
        hi = min(hi, float(prob.v_max[k]))  # the speed bound first: the window shrinks towards it
        lo = min(max(lo, float(v_floor[k]), 0.0), hi - _WINDOW_MIN_WIDTH_MPS)
        if hi < 0.0:
            return None
        assert prob.v_min is not None
        v_min, v_max = prob.v_min.copy(), prob.v_max.copy()
        v_min[k], v_max[k] = max(v_min[k], lo), hi
        return v_min, v_max

    # -------------------------------------------------------------------------------------------- 3. profile
