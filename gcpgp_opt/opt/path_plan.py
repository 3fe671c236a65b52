"""Step 6 of the planner, the path: the Apollo piecewise-jerk QP l(s) on ``n_knots`` knots from the ego's station.

The knot spacing is the smallest configured one covering the candidate's reach. Corridor = lane area around the
path (the path's lanes and their on-route neighbours) minus half the ego width and the clearance, narrowed around
static objects on the side the candidate passes them, and widened to what the ego can reach from its lateral
state under the steering-rate and lateral-acceleration bounds; curvature bounds from the lateral acceleration at
the driven speed and the steering-angle limit, |d^3 l / ds^3| from the steering-rate limit. ``l_ref`` = the
candidate's offset. Failure -> the raw candidate path (counted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcpgp_opt.opt.config import GCPGPOptConfig
from gcpgp_opt.opt.route_frame import ObjectsInFrame, PathPlan, RouteFrame
from gcpgp_opt.types import FloatArray, VehicleParameters
from solvers.path_qp import PathQP, PathQPProblem, PathQPWeights, lateral_jerk_limit

_RELAXED_CORRIDOR_M = 1.0  # [m] corridor widening of the path-QP retry that keeps the lateral-acceleration bound
_ENVELOPE_ROOM_M = 40.0  # [m] stretch whose curvature room (bound minus road curvature) sizes the reachable envelope
_MIN_ROOM_1PM = 1e-4  # [1/m] curvature room floor of the reachable envelope


def reachable_offset(dist: FloatArray, dddl_max: float, room: float) -> FloatArray:
    """(N,) [m] largest lateral deviation from the straight continuation after ``dist`` (N,) [m], from l'' = 0, with
    |l'''| <= ``dddl_max`` [1/m^2] and |l''| <= ``room`` [1/m] (floored at 1e-4): a jerk ramp, then the curvature
    bound held."""
    room = max(room, _MIN_ROOM_1PM)
    d1 = room / max(dddl_max, 1e-12)
    ramp = dddl_max * dist**3 / 6.0
    held = dddl_max * d1**3 / 6.0 + 0.5 * dddl_max * d1**2 * (dist - d1) + 0.5 * room * (dist - d1) ** 2
    return np.asarray(np.where(dist <= d1, ramp, held), np.float64)


# ------------------------------------------------------------------------------------------------ path planner
@dataclass
class PathPlanner:
    """The lateral plan l(s): one persistent path QP per knot spacing (warm-started), its attempts and fallbacks."""

    cfg: GCPGPOptConfig
    params: VehicleParameters
    _path_qps: dict[float, PathQP] = field(default_factory=dict, init=False, repr=False)

    def _path_qp(self, ds: float) -> PathQP:
        qp = self._path_qps.get(ds)
        if qp is None:
            p = self.cfg.path_qp
            w = PathQPWeights(w_l=p.w_l, w_dl=p.w_dl, w_ddl=p.w_ddl, w_dddl=p.w_dddl, w_ref=p.w_ref)
            qp = PathQP(p.n_knots, ds, w, osqp_settings={"max_iter": p.osqp_max_iter})
            self._path_qps[ds] = qp
        return qp

    # -------------------------------------------------------------------------------------------- 1. path
    def _knots(
        self, s0: float, l0: float, cand_s: FloatArray, cand_l: FloatArray, speed: float
    ) -> tuple[float, FloatArray, FloatArray, FloatArray]:
        """(knot spacing [m], knot stations (N,) [m], reference offsets (N,) [m], blend weight (N,) [-]): the
        smallest configured spacing covering the candidate's reach; the candidate's offset approached from the
        ego's own ``l0`` along a smoothstep over the blend distance (a candidate 1 m to the side, PDM's offset
        proposals, must not become a swerve at speed)."""
        p = self.cfg.path_qp
        n = p.n_knots
        reach = max(float(cand_s[-1]) - s0, speed * self.cfg.horizon_s, 10.0) + 5.0
        ds = next((d for d in p.ds_options_m if (n - 1) * d >= reach), p.ds_options_m[-1])
        s_k: FloatArray = s0 + ds * np.arange(n, dtype=np.float64)
        order = np.argsort(cand_s, kind="stable")
        l_ref = np.interp(s_k, cand_s[order], cand_l[order])
        blend = max(p.lateral_blend_min_m, p.lateral_blend_s * max(speed, 0.0))
        u = np.clip((s_k - s0) / blend, 0.0, 1.0)
        l_ref = l_ref + (1.0 - u * u * (3.0 - 2.0 * u)) * (l0 - l_ref[0])
        return ds, s_k, l_ref, u

    def plan_path(
        self,
        frame: RouteFrame,
        s0: float,
        init: tuple[float, float, float],
        cand_s: FloatArray,
        cand_l: FloatArray,
        objects: ObjectsInFrame,
        speed: float,
    ) -> tuple[PathPlan, bool]:
        """Lateral plan from the ego's station ``s0`` (returns (plan, fell_back)).

        Attempts, in order, until one solves: the candidate's offsets under the lateral-acceleration and then
        the steering curvature bound (with and without static-object nudges, then a widened corridor); the
        centreline approached from the ego's offset under the steering bound (fell_back = True); the candidate's
        raw offsets (fell_back = True).
        """
        p = self.cfg.path_qp
        ds, s_k, l_ref, u = self._knots(s0, float(init[0]), cand_s, cand_l, speed)
        order = np.argsort(cand_s, kind="stable")
        raw = _raw_path(s_k, l_ref, init)
        if not p.enabled:
            return raw, False
        half = 0.5 * self.params.width + p.clearance_m
        lane_lo, lane_hi = (b + sign * half for b, sign in zip(frame.corridor_at(s_k), (1.0, -1.0), strict=True))
        kappa_ref, kappa_steer, kappa_max = self._curvature_bounds(frame, s_k, cand_s[order], speed)
        dddl = lateral_jerk_limit(p.max_steer_rate_radps, self.params.wheel_base, speed, min_speed=2.0)
        init_c = (float(init[0]), float(np.clip(init[1], -p.dl_max, p.dl_max)), float(init[2]))
        # what the vehicle can reach laterally from its state: half the envelope that the steering rate and the
        # lateral-acceleration bound leave (a corridor it cannot reach under that bound would only leave the
        # steering-limit attempts: a sharp correction of a lateral drift at speed)
        dist = s_k - s0
        centre = init_c[0] + init_c[1] * dist
        near = dist < _ENVELOPE_ROOM_M
        near[:2] = True
        room = float(np.min((kappa_max - np.abs(kappa_ref))[near]))
        jerk_only = 0.5 * abs(init_c[2]) * dist**2 + dddl * dist**3 / 6.0
        envelope = 0.5 * np.minimum(jerk_only, reachable_offset(dist, dddl, room)) + 0.05
        qp = self._path_qp(ds)
        # attempts (curvature bound, static-object nudges, corridor widening): then without the nudges; then the
        # lane corridor widened by ``_RELAXED_CORRIDOR_M`` (a comfortable correction that crosses the lane line a
        # little beats a sharp one inside it; the final check still gates the drivable area); then the steering
        # limit alone (a heading error at speed may not be correctable within the lateral-acceleration bound)
        attempts = [
            (kappa_max, True, 0.0),
            (kappa_max, False, 0.0),
            (kappa_max, False, _RELAXED_CORRIDOR_M),
            (kappa_steer, True, 0.0),
            (kappa_steer, False, 0.0),
        ]
        # last: the candidate's offsets replaced by the centreline (approached from the ego's offset) — a
        # smooth, steerable path when the candidate's own offsets are not (a jagged mode); still a fallback
        l_centre = (1.0 - u * u * (3.0 - 2.0 * u)) * float(init[0])
        tries = [(km, nudge, widen, l_ref) for km, nudge, widen in attempts]
        tries += [(kappa_steer, False, 0.0, l_centre), (kappa_steer, False, _RELAXED_CORRIDOR_M, l_centre)]
        for i_try, (km, nudge, widen, l_ref) in enumerate(tries):
            init_k = (init_c[0], init_c[1], float(np.clip(init[2], -km[0] - kappa_ref[0], km[0] - kappa_ref[0])))
            lo, hi = lane_lo - widen, lane_hi + widen
            if nudge:
                lo, hi = _nudge_static(s_k, lo, hi, l_ref, objects, half, self.params, p.static_speed_mps)
            lo = np.minimum(np.minimum(lo, l_ref - 0.05), centre + envelope - 0.05)
            hi = np.maximum(np.maximum(hi, l_ref + 0.05), centre - envelope + 0.05)
            prob = PathQPProblem(
                ds=ds,
                l_lo=lo,
                l_hi=hi,
                kappa_ref=kappa_ref,
                l_ref=l_ref,
                init=init_k,
                kappa_max=km,
                dddl_max=dddl,
                dl_max=p.dl_max,
                end_state=(float(l_ref[-1]), 0.0, 0.0),
                s0=s0,
            )
            res = qp.solve(prob)
            if res.status.has_solution and res.max_violation <= p.max_violation and np.all(np.isfinite(res.l)):
                return PathPlan(res.s, res.l, res.dl, res.ddl, res), i_try >= len(attempts)
        return raw, True

    def _curvature_bounds(
        self, frame: RouteFrame, s_k: FloatArray, cand_s: FloatArray, speed: float
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(reference curvature, steering bound, lateral-acceleration bound), each (N,) [1/m] at the knots ``s_k``
        (N,) [m]; ``cand_s`` (T,) [m] the candidate's sorted stations, ``speed`` [m/s] the ego's."""
        p = self.cfg.path_qp
        _, _, _, kappa_ref = frame.ref.interpolate(s_k)
        kappa_steer = np.full_like(kappa_ref, math.tan(p.max_steer_rad) / self.params.wheel_base)
        # lateral acceleration of the path at the speed it is driven (the ego's or the candidate's, whichever is
        # higher): lateral manoeuvres stay comfortable at speed; the road's own curvature is always allowed
        cand_v = np.gradient(cand_s, self.cfg.dt_s) if cand_s.shape[0] >= 2 else np.zeros_like(cand_s)
        v_k = np.maximum(np.interp(s_k, cand_s, np.maximum(cand_v, 0.0)), max(speed, 0.0))
        kappa_lat = p.lat_accel_max_mps2 / np.maximum(v_k, 1.0) ** 2
        # the road's own curvature is always allowed, plus a margin that stays under the executed-plan limit
        # (limits.lat_accel_max_mps2) where the road leaves room for it
        kappa_lim = self.cfg.limits.lat_accel_max_mps2 / np.maximum(v_k, 1.0) ** 2
        kappa_road = np.abs(kappa_ref)
        kappa_room = np.minimum(kappa_road + p.kappa_margin_1pm, np.maximum(kappa_road, kappa_lim))
        return kappa_ref, kappa_steer, np.minimum(kappa_steer, np.maximum(kappa_lat, kappa_room))


def _raw_path(s_k: FloatArray, l_ref: FloatArray, init: tuple[float, float, float]) -> PathPlan:
    """The candidate's own offsets as a path (finite-difference derivatives); starts at the ego's offset."""
    l = l_ref.copy()
    # blend from the ego's offset into the candidate over the first knots so the path starts at the ego
    w = np.clip(1.0 - (s_k - s_k[0]) / max(10.0, s_k[-1] - s_k[0]) * 4.0, 0.0, 1.0)
    l = l + w * (init[0] - l[0])
    dl = np.gradient(l, s_k)
    ddl = np.gradient(dl, s_k)
    return PathPlan(s_k, l, dl, ddl, None)


def _nudge_static(
    s_k: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    l_ref: FloatArray,
    obj: ObjectsInFrame,
    half: float,
    params: VehicleParameters,
    static_speed: float,
) -> tuple[FloatArray, FloatArray]:
    """Narrow the corridor around static objects on the side the candidate passes them (skip if blocking)."""
    if obj.s.shape[0] == 0:
        return lo, hi
    lo, hi = lo.copy(), hi.copy()
    s0, l0, hl0, hw0 = obj.s[:, 0], obj.l[:, 0], obj.half_lon[:, 0], obj.half_lat[:, 0]
    static = (obj.is_static | (np.abs(obj.v_along[:, 0]) < static_speed)) & ~obj.is_red_light
    for o in np.flatnonzero(static):
        span = (s_k >= s0[o] - hl0[o] - params.front_length) & (s_k <= s0[o] + hl0[o] + params.rear_length)
        if not span.any():
            continue
        side = float(np.mean(l_ref[span])) - l0[o]
        if side >= 0:
            new_lo = np.where(span, np.maximum(lo, l0[o] + hw0[o] + half), lo)
            if np.all(new_lo <= hi) and np.all(l_ref[span] >= new_lo[span]):
                lo = new_lo
        else:
            new_hi = np.where(span, np.minimum(hi, l0[o] - hw0[o] - half), hi)
            if np.all(lo <= new_hi) and np.all(l_ref[span] <= new_hi[span]):
                hi = new_hi
    return lo, hi
