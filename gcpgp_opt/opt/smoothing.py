"""Glue from a selected candidate to the solvers (steps 6-9 of the planner), in the Frenet frame of the route
reference path (:mod:`gcpgp_opt.opt.route_frame`; station s [m] of the rear axle, lateral offset l [m], left +):

1. **Path** (:meth:`PathPlanner.plan_path` in :mod:`gcpgp_opt.opt.path_plan`): the piecewise-jerk QP l(s) inside the
   lane corridor under curvature and steering-rate bounds. Failure -> the raw candidate path (counted).
2. **Speed** (:meth:`SpeedPlanner.speed_bounds` / :meth:`SpeedPlanner.plan_speed` in
   :mod:`gcpgp_opt.opt.speed_plan`): the piecewise-jerk QP s(t) under speed, curvature and station bounds (leads,
   crossing and merging objects, RED connectors, the route end). Failure -> ruckig cruise / stop (counted).
3. **Profile** (:meth:`Smoother.profile`, this module): ruckig tracks the QP knots (``track``) or, after a
   speed-QP failure, cruises / stops; a profile that overruns the ST upper bound is replaced by a stop before it.
   The profile lives in the **arc length** sigma of the planned path (:class:`ArcLength`, the Frenet metric
   ``d sigma / d s = sqrt((1 - kappa_r l)^2 + l'^2)``), the QPs and ST bounds in reference stations s: the knots
   are mapped s -> sigma, so ruckig's speed, acceleration and jerk limits are the executed plan's own.
   ruckig's own error chain ends in an emergency stop with the configured limits (counted).
   With the optional **CasADi** stage (:class:`CasadiStage`, between the speed QP and ruckig), the QP plan
   (l(s) with the QP's own s(t)) is refined by a kinematic-bicycle NLP over its first seconds; the refined
   poses are projected back to the frame (:func:`refined_reference`), so ruckig then tracks the *refined*
   stations and speeds along the *refined* path. Any CasADi failure keeps the QP path and knots (counted).
4. **Compose** (:func:`compose`, :mod:`gcpgp_opt.opt.composition`): sigma(t) -> s(t) with l(s) -> Cartesian
   poses and curvature; speed and acceleration are ruckig's.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from gcpgp_opt.opt.composition import (
    ComposedPlan,
    SampledProfile,
    compose,
    compose_stations,
    qp_plan,
    refined_reference,
)
from gcpgp_opt.opt.config import GCPGPOptConfig
from gcpgp_opt.opt.path_plan import PathPlanner
from gcpgp_opt.opt.route_frame import ArcLength, ObjectsInFrame, PathPlan, RouteFrame
from gcpgp_opt.opt.speed_plan import SpeedPlan, SpeedPlanner, _braking_stations
from gcpgp_opt.types import FloatArray, VehicleParameters
from solvers.ruckig_profile import LongitudinalLimits, ProfileResult, RuckigProfiler
from solvers.speed_qp import SpeedQPResult
from solvers.status import SolveStatus

__all__ = [
    "ArcLength",
    "CasadiStage",
    "ComposedPlan",
    "ObjectsInFrame",
    "PathPlan",
    "PathPlanner",
    "Refiner",
    "RouteFrame",
    "SampledProfile",
    "Smoother",
    "SpeedPlan",
    "SpeedPlanner",
    "_braking_stations",
    "compose",
    "compose_stations",
    "qp_plan",
    "refined_reference",
]


class Refiner(Protocol):
    """Optional refinement stage: returns (ok, x, y, heading, v, a) over its N + 1 samples, or ok = False."""

    horizon: int

    def refine(
        self,
        state: tuple[float, float, float, float, float, float],
        x: FloatArray,
        y: FloatArray,
        heading: FloatArray,
        v: FloatArray,
    ) -> tuple[bool, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, str]: ...


class CasadiStage:
    """Adapter of :class:`solvers.casadi_refine.BicycleRefiner` (imported only when the stage is enabled)."""

    def __init__(self, horizon: int, dt: float, params: VehicleParameters, cfg: GCPGPOptConfig) -> None:
        mod = importlib.import_module("solvers.casadi_refine")
        lim = cfg.limits
        rk = cfg.ruckig_limits()
        limits = mod.RefineLimits(
            v_max=lim.v_max_mps,
            a_min=rk["a_min"],
            a_max=rk["a_max"],
            jerk_max=rk["j_max"],
            steer_max=cfg.path_qp.max_steer_rad,
            steer_rate_max=cfg.path_qp.max_steer_rate_radps,
            a_lat_max=cfg.speed_qp.a_lat_max_mps2,
        )
        self.horizon = int(horizon)
        self._solver = mod.BicycleRefiner(
            horizon=self.horizon,
            dt=dt,
            wheel_base=params.wheel_base,
            limits=limits,
            max_cpu_time_s=cfg.casadi.max_cpu_time_s,
        )

    def refine(
        self,
        state: tuple[float, float, float, float, float, float],
        x: FloatArray,
        y: FloatArray,
        heading: FloatArray,
        v: FloatArray,
    ) -> tuple[bool, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, str]:
        n = self.horizon + 1
        res = self._solver.solve(np.asarray(state), x[:n], y[:n], heading[:n], v[:n])
        ok = bool(res.status.has_solution) and bool(np.all(np.isfinite(res.x)))
        return ok, res.x, res.y, res.heading, res.v, res.a, str(res.message)


# ------------------------------------------------------------------------------------------------ smoother
@dataclass
class Smoother:
    """The persistent solvers of steps 6-8 (path planner, speed planner, one ruckig profiler) and their glue."""

    cfg: GCPGPOptConfig
    params: VehicleParameters
    path: PathPlanner = field(init=False, repr=False)
    speed: SpeedPlanner = field(init=False, repr=False)
    _profiler: RuckigProfiler = field(init=False, repr=False)

    def __post_init__(self) -> None:
        c = self.cfg
        self.path = PathPlanner(c, self.params)
        self.speed = SpeedPlanner(c, self.params)
        rk = c.ruckig_limits()
        lim = c.limits
        self._profiler = RuckigProfiler(
            limits=LongitudinalLimits(v_max=lim.v_max_mps, a_max=rk["a_max"], a_min=rk["a_min"], j_max=rk["j_max"]),
            emergency_limits=LongitudinalLimits(
                v_max=max(lim.v_max_mps, 40.0), a_max=lim.a_max_mps2, a_min=lim.a_min_mps2, j_max=lim.j_max_mps3
            ),
            dt=c.dt_s,
            n_samples=c.num_steps + 1,
        )

    @property
    def t(self) -> FloatArray:
        """(T,) [s] the output grid."""
        return self.speed.t

    # -------------------------------------------------------------------------------------------- 3. profile
    def profile(
        self,
        plan: SpeedPlan,
        init: tuple[float, float],
        arc: ArcLength,
        reference: SampledProfile | None = None,
    ) -> tuple[ProfileResult, dict[str, float]]:
        """Executed jerk-limited profile in arc length sigma from the ego; returns (profile, fallback flags).

        ``init`` = the ego's (speed [m/s], acceleration [m/s^2]) along its path. The speed QP's station knots
        (or those of ``reference``, the CasADi-refined station profile) are mapped to arc length with ``arc``
        (sigma, v f, a f); the ST checks map the profile back to stations.
        """
        c = self.cfg
        rk = c.ruckig_limits()
        v0 = max(float(init[0]), 0.0)
        a0 = float(np.clip(init[1], rk["a_min"], c.limits.a_max_mps2))  # the measured start, as in the speed QP
        if a0 < 0.0:  # as in the speed QP: a deceleration that must overshoot v = 0 (v0 < a0^2 / 2j) is softened
            a0 = max(a0, -math.sqrt(2.0 * rk["j_max"] * v0))
        v_cap = float(max(np.max(plan.v_max) * float(np.max(arc.factor)), 0.5))
        slack = 1.0 + c.ruckig.limit_slack
        source: SpeedQPResult | SampledProfile | None = reference if reference is not None else plan.result
        a_hi, a_lo = min(rk["a_max"], plan.a_max * slack), rk["a_min"]
        if source is not None:
            # the knots' own arc-length acceleration a f + v^2 f' must stay reachable: ruckig limits tighter than
            # the tracked plan make segments infeasible (a position target it cannot reach without reversing)
            s_q, v_q, a_q = source.sample(plan.t)
            a_sig = a_q * arc.factor_at(s_q) + v_q**2 * arc.dfactor_at(s_q)
            a_hi = max(a_hi, float(np.max(a_sig)) * slack)
            a_lo = min(a_lo, float(np.min(a_sig)) * slack)
        self._profiler.limits = LongitudinalLimits(
            v_max=v_cap,
            a_max=min(c.limits.a_max_mps2, max(a_hi, a0, 0.3)),
            a_min=max(c.limits.a_min_mps2, a_lo),
            j_max=rk["j_max"],
        )
        flags = {"ruckig": 0.0, "ruckig_st": 0.0}
        s_stop = float(np.min(plan.s_hi))
        if source is not None:
            kt, s_k, v_k, a_k = _profile_knots(source, np.asarray(c.ruckig.knot_times_s))
            f_k = arc.factor_at(s_k)
            prof = self._profiler.track(v0, a0, kt, arc.to_sigma(s_k), v_k * f_k, a_k * f_k)
        else:
            prof = self._fallback_profile(plan, v0, a0, v_cap, s_stop, arc)
        if prof.status is SolveStatus.INVALID_INPUT or not np.all(np.isfinite(prof.s)):
            flags["ruckig"] = 1.0
            return self._safe_profile(v0), flags
        if prof.status is SolveStatus.FALLBACK:
            flags["ruckig"] = 1.0
        # ruckig knows no obstacles: a profile overrunning a hard ST bound is replaced by a stop before it
        planned = source.s if source is not None else 0.0  # both on the output grid plan.t
        limit = np.maximum(plan.s_hard, planned) + c.ruckig.st_tolerance_m
        if np.any(arc.to_station(prof.s) > limit):
            flags["ruckig_st"] = 1.0
            s_hard = max(float(np.min(plan.s_hard)), 0.0)
            stop = float(arc.to_sigma(np.array([s_hard]))[0])
            # a position-interface stop is time-optimal: it speeds up to v_max before braking, so v_max must
            # respect the curvature / legal limit everywhere up to the stop point (ruckig knows no curve)
            self._profiler.limits = dataclasses.replace(
                self._profiler.limits, v_max=self._speed_cap_until(plan, arc, s_hard, v_cap)
            )
            prof2 = self._profiler.stop_at(v0, a0, stop)
            if prof2.status is SolveStatus.INVALID_INPUT or not np.all(np.isfinite(prof2.s)):
                flags["ruckig"] = 1.0
                return self._safe_profile(v0), flags
            if prof2.status is SolveStatus.FALLBACK:
                flags["ruckig"] = 1.0
            prof = prof2
        return prof, flags

    def _fallback_profile(
        self, plan: SpeedPlan, v0: float, a0: float, v_cap: float, s_stop: float, arc: ArcLength
    ) -> ProfileResult:
        """Without a speed-QP solution: the fastest ruckig cruise (fractions of the candidate's speed) that stays
        below the ST upper bound, else a stop before the bound's minimum (stations mapped with ``arc``)."""
        # the cruise may run as far as its own speed takes it in the horizon (the ST bound varies in time, so its
        # minimum is no reach limit): the lowest limit on that stretch, settled in a few passes (it only falls)
        horizon = float(plan.t[-1])
        for _ in range(3):
            cap = self._speed_cap_until(plan, arc, max(v0, v_cap) * horizon, v_cap)
            if cap >= v_cap:
                break
            v_cap = cap
        self._profiler.limits = dataclasses.replace(self._profiler.limits, v_max=v_cap)
        v_target = float(min(plan.v_ref[min(30, len(plan.v_ref) - 1)], v_cap))
        tol = self.cfg.ruckig.st_tolerance_m
        for frac in (1.0, 0.75, 0.5, 0.25):
            prof = self._profiler.cruise(v0, a0, frac * v_target)
            if prof.status is SolveStatus.OPTIMAL and np.all(arc.to_station(prof.s) <= plan.s_hi + tol):
                return prof
        if np.isfinite(s_stop):
            return self._profiler.stop_at(v0, a0, float(arc.to_sigma(np.array([max(s_stop, 0.0)]))[0]))
        return self._profiler.cruise(v0, a0, 0.0)

    @staticmethod
    def _speed_cap_until(plan: SpeedPlan, arc: ArcLength, s_end: float, v_cap: float) -> float:
        """[m/s] arc-length speed cap of a single-limit ruckig profile that may run up to station ``s_end`` [m]
        (relative to s0; inf = the whole plan): the lowest station speed limit (curvature, legal) on [0, s_end]
        in arc-length rate, never above ``v_cap``, at least 0.5 m/s."""
        if plan.limit_s.size == 0:
            return v_cap
        on = plan.limit_s <= s_end
        if not np.any(on):
            on = np.zeros(plan.limit_s.shape, bool)
            on[0] = True
        v_sig = plan.limit_v[on] * arc.factor_at(plan.limit_s[on])
        return float(max(min(v_cap, float(np.min(v_sig))), 0.5))

    def emergency_profile(self, init: tuple[float, float]) -> tuple[ProfileResult, dict[str, float]]:
        """Stop as fast as the configured emergency limits allow (velocity interface to 0, ``limits.emergency_*``)."""
        lim = self.cfg.limits
        v0 = max(float(init[0]), 0.0)
        a0 = float(np.clip(init[1], lim.emergency_a_min_mps2, lim.a_max_mps2))
        self._profiler.limits = LongitudinalLimits(
            v_max=max(v0, 0.5), a_max=lim.a_max_mps2, a_min=lim.emergency_a_min_mps2, j_max=lim.emergency_j_max_mps3
        )
        prof = self._profiler.cruise(v0, a0, 0.0)
        flags = {"ruckig": 0.0, "ruckig_st": 0.0}
        if prof.status is SolveStatus.INVALID_INPUT or not np.all(np.isfinite(prof.s)):
            flags["ruckig"] = 1.0
            return self._safe_profile(v0), flags
        if prof.status is SolveStatus.FALLBACK:
            flags["ruckig"] = 1.0
        return prof, flags

    def _safe_profile(self, v0: float) -> ProfileResult:
        """Closed-form stop at the configured deceleration (the last resort when ruckig itself failed)."""
        lim = self.cfg.limits
        t = self.t
        dec = -lim.a_min_mps2
        ts = v0 / dec
        tc = np.minimum(t, ts)
        v = np.maximum(v0 - dec * tc, 0.0)
        s = v0 * tc - 0.5 * dec * tc**2
        a = np.where(t < ts, -dec, 0.0)
        from solvers.ruckig_profile import FallbackLevel

        return ProfileResult(
            SolveStatus.FALLBACK,
            FallbackLevel.CONSTANT_DECEL,
            t,
            s,
            v,
            a,
            np.zeros_like(t),
            self._profiler.emergency_limits,
            ts,
            int(np.searchsorted(t, ts)) if ts < t[-1] else -1,
            "safe profile",
        )


_STOP_SPEED_MPS = 0.05  # [m/s] a speed-QP knot this slow counts as standing still
_RESUME_M = 0.5  # [m] a standing knot followed by more progress than this is a touch-and-go, not a stop


def _profile_knots(
    res: SpeedQPResult | SampledProfile, knot_t: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Knots (t, s, v, a) for ruckig's ``track`` from the speed QP.

    A QP that comes to rest for good (no later knot more than ``_RESUME_M`` further on) ends the chain at its
    first standing knot, with the target (s_stop, 0, 0): a knot at rest with a slightly negative QP
    acceleration, or further knots at the same station, are states that ruckig (min velocity 0) rejects. A
    standing knot that the QP leaves again (touch and go) is dropped, so ruckig chains straight to the next
    moving knot instead of holding the stop for the rest of the horizon (the ST check afterwards still
    replaces a profile that overruns a hard bound).
    """
    s_k, v_k, a_k = res.sample(knot_t)
    v_k = np.maximum(v_k, 0.0)
    s_k = np.maximum.accumulate(s_k)
    kt = knot_t
    standing = v_k <= _STOP_SPEED_MPS
    resumes = np.zeros_like(standing)
    resumes[:-1] = (s_k[-1] - s_k[:-1] > _RESUME_M) & (v_k[-1] > _STOP_SPEED_MPS)
    keep = ~(standing & resumes)
    kt, s_k, v_k, a_k = knot_t[keep], s_k[keep], v_k[keep], a_k[keep]
    stopped = np.flatnonzero(v_k <= _STOP_SPEED_MPS)
    if stopped.size:
        j = int(stopped[0])
        kt, s_k, v_k, a_k = kt[: j + 1].copy(), s_k[: j + 1].copy(), v_k[: j + 1].copy(), a_k[: j + 1].copy()
        # rest where the QP profile reaches its lowest speed between the previous knot and that one (searching
        # from t = 0 would find an earlier touch-and-go dip and send the chain backwards)
        t_lo = float(kt[-2]) if kt.size > 1 else 0.0
        ts = np.linspace(t_lo, float(kt[-1]), 50)
        ss, vs, _ = res.sample(ts)
        s_rest = float(np.max(ss[: int(np.argmin(vs)) + 1]))
        s_k[-1] = max(s_rest, float(s_k[-2])) if kt.size > 1 else s_rest
        v_k[-1], a_k[-1] = 0.0, 0.0
    return np.asarray(kt, np.float64), s_k, v_k, a_k
