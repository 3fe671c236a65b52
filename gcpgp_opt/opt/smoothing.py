"""Glue from a selected candidate to the solvers: reference path, corridor, ST bounds, QPs, ruckig, CasADi.

Everything is expressed in the Frenet frame of the route reference path (:class:`RouteFrame`; station s
[m] of the rear axle, lateral offset l [m], left +):

1. **Path** (:meth:`Smoother.plan_path`): the Apollo piecewise-jerk QP l(s) on ``n_knots`` knots from the
   ego's station; the knot spacing is the smallest configured one covering the candidate's reach (one
   persistent QP per spacing, warm-started). Corridor = lane area around the path (the path's lanes and their
   on-route neighbours) minus half the ego width and the clearance, narrowed around static objects on the side
   the candidate passes them; curvature bounds from the steering-angle limit, |l'''| from the steering-rate
   limit. ``l_ref`` = the candidate's offset. Failure -> the raw candidate path (counted).
2. **Speed** (:meth:`Smoother.plan_speed`): the piecewise-jerk QP s(t) on the 81-knot grid with
   ``v <= min(speed limit, sqrt(a_lat / |kappa|))`` along the smoothed path, station upper bounds from lead
   objects (gap + time gap), crossing objects (yield windows, unless the candidate clears the conflict
   before), merging objects (behind them at the lead gap from their entry on), RED
   connectors on the path (stop before the stop line when that is still possible) and the path end;
   ``s_ref`` / ``v_ref`` from the candidate. Failure -> ruckig cruise / stop (counted).
3. **Profile** (:meth:`Smoother.profile`): ruckig tracks the QP knots (``track``) or, after a speed-QP
   failure, cruises / stops; a profile that overruns the ST upper bound is replaced by a stop before it.
   The profile lives in the **arc length** sigma of the planned path (:class:`ArcLength`, the Frenet metric
   ``d sigma / d s = sqrt((1 - kappa_r l)^2 + l'^2)``), the QPs and ST bounds in reference stations s: the knots
   are mapped s -> sigma, so ruckig's speed, acceleration and jerk limits are the executed plan's own.
   ruckig's own error chain ends in an emergency stop with the configured limits (counted).
   With the optional **CasADi** stage (:class:`CasadiStage`, between the speed QP and ruckig), the QP plan
   (l(s) with the QP's own s(t)) is refined by a kinematic-bicycle NLP over its first seconds; the refined
   poses are projected back to the frame (:func:`refined_reference`), so ruckig then tracks the *refined*
   stations and speeds along the *refined* path. Any CasADi failure keeps the QP path and knots (counted).
4. **Compose** (:func:`compose`): sigma(t) -> s(t) with l(s) -> Cartesian poses and curvature; speed and
   acceleration are ruckig's (:func:`compose_stations` composes a station profile, e.g. the QP's own, with
   ``v = s' f``, ``a = s'' f + s'^2 f'``).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import shapely

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.opt.config import GCPGPOptConfig, SpeedQPConfig
from gcpgp_opt.planners.centerline import RoutePath
from gcpgp_opt.planners.forecast import ObjectForecast
from gcpgp_opt.types import FloatArray, VehicleParameters, wrap_angle
from solvers.path_qp import PathQP, PathQPProblem, PathQPResult, PathQPWeights, lateral_jerk_limit
from solvers.reference_path import ReferencePath
from solvers.ruckig_profile import LongitudinalLimits, ProfileResult, RuckigProfiler
from solvers.speed_qp import SpeedQP, SpeedQPProblem, SpeedQPResult, SpeedQPWeights, curvature_speed_limit
from solvers.status import SolveStatus

_RELAXED_CORRIDOR_M = 1.0  # [m] corridor widening of the path-QP retry that keeps the lateral-acceleration bound
_CORRIDOR_STEP_M = 1.0  # [m] station spacing of the precomputed lane corridor
_CORRIDOR_HALF_SPAN_M = 10.0  # [m] normals are cast this far to each side
_DEFAULT_HALF_LANE_M = 1.75  # [m] corridor half width where no lane polygon is found


# ------------------------------------------------------------------------------------------------ frame
@dataclass(frozen=True)
class RouteFrame:
    """Route reference path and static per-station data (built once per centreline).

    Attributes:
        ref: spline reference path (s from 0 at the centreline start).
        centerline: the route centreline it was built from.
        grid_s: (G,) [m] stations of the corridor samples.
        left_l, right_l: (G,) [m] lateral extent of the lane area (left +) at ``grid_s``.
        lane_end_s: (L,) [m] station where each centreline lane ends.
        speed_limit: (L,) [m/s] speed limit of each centreline lane (inf when unknown).
        connectors: ((lane id, s_start [m], s_end [m]), ...) lane connectors along the path.
        route_end: the path ends where the route ends (the ego must stop before it).
        end_s: [m] station of the centreline's end; the reference path runs on straight beyond it when the
            route ends there (:meth:`build` ``extension_m``: plans may look past the end of a cropped map).
    """

    ref: ReferencePath
    centerline: RoutePath
    grid_s: FloatArray
    left_l: FloatArray
    right_l: FloatArray
    lane_end_s: FloatArray
    speed_limit: FloatArray
    connectors: tuple[tuple[str, float, float], ...]
    route_end: bool
    end_s: float = np.inf

    def __post_init__(self) -> None:
        g = self.grid_s.shape
        if self.left_l.shape != g or self.right_l.shape != g:
            raise ValueError("RouteFrame corridor arrays must match grid_s")
        if self.lane_end_s.shape != self.speed_limit.shape:
            raise ValueError("RouteFrame lane_end_s and speed_limit must match")

    @classmethod
    def build(
        cls,
        graph: LaneGraph,
        centerline: RoutePath,
        on_route: Collection[str],
        ds: float,
        default_speed_limit: float,
        route_last_roadblock: str | None = None,
        max_curvature: float | None = None,
        max_deviation: float = 0.5,
        max_curvature_rate: float | None = None,
        rate_max_deviation: float | None = None,
        extension_m: float = 0.0,
    ) -> RouteFrame:
        """Reference path (spline at ``ds``), lane corridor, speed limits and connector spans of a centreline.

        ``extension_m`` [m]: where the route ends with the centreline, its reference path continues straight for
        this long past the end (the corridor and speed limit of the last lane carry on): whether the plan may
        enter it is the speed plan's route-end rule (:meth:`Smoother.speed_bounds`).

        ``max_curvature`` [1/m] / ``max_deviation`` [m] / ``max_curvature_rate`` [1/m^2] / ``rate_max_deviation``
        [m]: see
        :meth:`ReferencePath.from_polyline` (a smoothing fit where the interpolating spline curves more than the
        car can steer, or its curvature jumps at a kinked join).
        """
        last = centerline.lane_ids[-1]
        route_end = route_last_roadblock is not None and graph.lanes[last].roadblock_id == route_last_roadblock
        points = centerline.points
        if route_end and extension_m > 0.0:
            d = points[-1] - points[-2]
            d = d / max(float(np.hypot(*d)), 1e-9)
            steps = np.arange(1, int(np.ceil(extension_m / ds)) + 1)[:, None] * ds
            points = np.vstack([points, points[-1] + steps * d[None]])
        ref = ReferencePath.from_polyline(
            points, ds, max_curvature, max_deviation, max_curvature_rate, rate_max_deviation
        )
        end_s = float(ref.project(centerline.points[-1:])[0][0]) if points is not centerline.points else ref.length
        on = set(on_route)
        lanes = set(centerline.lane_ids)
        for lid in centerline.lane_ids:
            lane = graph.lanes[lid]
            for nb in (lane.left_neighbor, lane.right_neighbor):
                if nb is not None and nb in on:
                    lanes.add(nb)
        area = shapely.union_all([graph.lanes[lid].polygon for lid in sorted(lanes)])
        grid = np.arange(0.0, end_s + 1e-9, _CORRIDOR_STEP_M)
        left, right = _corridor_extent(ref, area, grid)
        ends = centerline.lane_end_s(graph) * (end_s / max(centerline.length, 1e-9))
        limits = np.array(
            [
                lim if (lim := graph.speed_limit(lid)) is not None else default_speed_limit
                for lid in centerline.lane_ids
            ],
            np.float64,
        )
        starts = np.concatenate([[0.0], ends[:-1]])
        conns = tuple(
            (lid, float(s0), float(s1))
            for lid, s0, s1 in zip(centerline.lane_ids, starts, ends, strict=True)
            if graph.lanes[lid].is_connector
        )
        return cls(ref, centerline, grid, left, right, ends, limits, conns, bool(route_end), end_s)

    def speed_limit_at(self, s: FloatArray) -> FloatArray:
        """[m/s] speed limit at stations s (the last lane's beyond the end)."""
        i = np.minimum(np.searchsorted(self.lane_end_s, s, side="right"), len(self.lane_end_s) - 1)
        return np.asarray(self.speed_limit[i])

    def corridor_at(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(right_l, left_l) [m] lane extent at stations s."""
        return np.interp(s, self.grid_s, self.right_l), np.interp(s, self.grid_s, self.left_l)


def _corridor_extent(ref: ReferencePath, area: Any, grid: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Lateral extent (left +) of ``area`` along normals of the reference at stations ``grid``."""
    x, y, h, _ = ref.interpolate(grid)
    nx, ny = -np.sin(h), np.cos(h)
    span = _CORRIDOR_HALF_SPAN_M
    lines = shapely.linestrings(
        np.stack([np.stack([x - span * nx, y - span * ny], -1), np.stack([x + span * nx, y + span * ny], -1)], axis=1)
    )
    cut = shapely.intersection(lines, area)
    left = np.full(grid.shape, _DEFAULT_HALF_LANE_M)
    right = np.full(grid.shape, -_DEFAULT_HALF_LANE_M)
    for i, geom in enumerate(cut):
        if geom is None or geom.is_empty:
            continue
        parts = getattr(geom, "geoms", [geom])
        best: tuple[float, float, float] | None = None
        for part in parts:
            c = np.asarray(part.coords) if part.geom_type == "LineString" else np.zeros((0, 2))
            if c.shape[0] < 2:
                continue
            t = (c[:, 0] - x[i]) * nx[i] + (c[:, 1] - y[i]) * ny[i]
            lo, hi = float(t.min()), float(t.max())
            gap = 0.0 if lo <= 0.0 <= hi else min(abs(lo), abs(hi))
            if best is None or gap < best[0]:
                best = (gap, lo, hi)
        if best is not None:
            right[i], left[i] = min(best[1], -0.5), max(best[2], 0.5)
    return left, right


# ------------------------------------------------------------------------------------------------ plans
@dataclass(frozen=True)
class PathPlan:
    """Lateral plan l(s) on knots (n,) [m]; ``qp`` holds the QP solution (None for a raw candidate path)."""

    s: FloatArray
    l: FloatArray
    dl: FloatArray
    ddl: FloatArray
    qp: PathQPResult | None = None

    def sample(self, s_query: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(l, dl, ddl) at stations ``s_query`` (held constant beyond the knots)."""
        sq = np.asarray(s_query, np.float64)
        if self.qp is not None:
            sc = np.clip(sq, self.s[0], self.s[-1])
            l, dl, ddl = self.qp.sample(sc)
            beyond = sq > self.s[-1]
            return l, np.where(beyond, 0.0, dl), np.where(beyond, 0.0, ddl)
        return np.interp(sq, self.s, self.l), np.interp(sq, self.s, self.dl), np.interp(sq, self.s, self.ddl)


@dataclass(frozen=True)
class SpeedPlan:
    """Speed QP inputs/outputs on the output grid (T,).

    Attributes:
        t: (T,) [s]; v_max: (T,) [m/s]; s_hi: (T,) [m] station upper bound relative to s0 (inf = none);
        s_hard: (T,) [m] the part of s_hi from objects and red lights (for the profile check);
        result: the QP solution (None when the QP was disabled or failed);
        v_ref: (T,) [m/s] candidate speed; s_ref: (T,) [m] candidate station relative to s0;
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


@dataclass(frozen=True)
class ObjectsInFrame:
    """Forecast objects in the reference frame, (O, T) arrays: station, lateral offset, half extents along /
    across the path, speed along the path [m/s]; ``is_red_light`` / ``is_static`` (O,)."""

    s: FloatArray
    l: FloatArray
    half_lon: FloatArray
    half_lat: FloatArray
    v_along: FloatArray
    dheading: FloatArray
    is_red_light: np.ndarray
    is_static: np.ndarray

    @classmethod
    def build(cls, ref: ReferencePath, forecast: ObjectForecast, num_samples: int) -> ObjectsInFrame:
        o = forecast.num_objects
        n = min(num_samples, forecast.time_s.shape[0])
        if o == 0:
            z = np.zeros((0, n))
            return cls(z, z, z, z, z, z, np.zeros(0, bool), np.zeros(0, bool))
        xy = np.stack([forecast.x[:, :n], forecast.y[:, :n]], axis=-1).reshape(-1, 2)
        s, l = ref.project(xy)
        s, l = s.reshape(o, n), l.reshape(o, n)
        _, _, hr, _ = ref.interpolate(s)
        dh = wrap_angle(forecast.heading[:, :n] - hr)
        c, sn = np.abs(np.cos(dh)), np.abs(np.sin(dh))
        ln, wd = forecast.length[:, None], forecast.width[:, None]
        half_lon = 0.5 * ln * c + 0.5 * wd * sn
        half_lat = 0.5 * ln * sn + 0.5 * wd * c
        v_along = np.where(forecast.is_static[:, None], 0.0, forecast.speed[:, None] * np.cos(dh))
        return cls(s, l, half_lon, half_lat, v_along, dh, forecast.is_red_light.copy(), forecast.is_static.copy())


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
    """Persistent solvers (one path QP per knot spacing, one speed QP, one ruckig profiler) and their glue."""

    cfg: GCPGPOptConfig
    params: VehicleParameters
    _path_qps: dict[float, PathQP] = field(default_factory=dict, init=False, repr=False)
    _speed_qp: SpeedQP = field(init=False, repr=False)
    _speed_qp_soft: SpeedQP | None = field(init=False, repr=False)
    _speed_qp_tail: SpeedQP | None = field(init=False, repr=False)
    _profiler: RuckigProfiler = field(init=False, repr=False)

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
        return self._speed_qp.t

    def _path_qp(self, ds: float) -> PathQP:
        qp = self._path_qps.get(ds)
        if qp is None:
            p = self.cfg.path_qp
            w = PathQPWeights(w_l=p.w_l, w_dl=p.w_dl, w_ddl=p.w_ddl, w_dddl=p.w_dddl, w_ref=p.w_ref)
            qp = PathQP(p.n_knots, ds, w, osqp_settings={"max_iter": p.osqp_max_iter})
            self._path_qps[ds] = qp
        return qp

    # -------------------------------------------------------------------------------------------- 1. path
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
        n = p.n_knots
        reach = max(float(cand_s[-1]) - s0, speed * self.cfg.horizon_s, 10.0) + 5.0
        ds = next((d for d in p.ds_options_m if (n - 1) * d >= reach), p.ds_options_m[-1])
        s_k: FloatArray = s0 + ds * np.arange(n, dtype=np.float64)
        order = np.argsort(cand_s, kind="stable")
        l_ref = np.interp(s_k, cand_s[order], cand_l[order])
        # approach the candidate's offset from the ego's own along a smoothstep over the blend distance: a
        # candidate 1 m to the side (PDM's offset proposals) must not become a swerve at speed
        blend = max(p.lateral_blend_min_m, p.lateral_blend_s * max(speed, 0.0))
        u = np.clip((s_k - s0) / blend, 0.0, 1.0)
        l_ref = l_ref + (1.0 - u * u * (3.0 - 2.0 * u)) * (float(init[0]) - l_ref[0])
        raw = _raw_path(s_k, l_ref, init)
        if not p.enabled:
            return raw, False
        half = 0.5 * self.params.width + p.clearance_m
        right, left = frame.corridor_at(s_k)
        lane_lo, lane_hi = right + half, left - half
        _, _, _, kappa_ref = frame.ref.interpolate(s_k)
        kappa_steer = np.full_like(kappa_ref, math.tan(p.max_steer_rad) / self.params.wheel_base)
        # lateral acceleration of the path at the speed it is driven (the ego's or the candidate's, whichever is
        # higher): lateral manoeuvres stay comfortable at speed; the road's own curvature is always allowed
        cand_v = np.gradient(cand_s[order], self.cfg.dt_s) if cand_s.shape[0] >= 2 else np.zeros_like(cand_s)
        v_k = np.maximum(np.interp(s_k, cand_s[order], np.maximum(cand_v, 0.0)), max(speed, 0.0))
        kappa_lat = p.lat_accel_max_mps2 / np.maximum(v_k, 1.0) ** 2
        kappa_max = np.minimum(kappa_steer, np.maximum(kappa_lat, np.abs(kappa_ref) + p.kappa_margin_1pm))
        dddl = lateral_jerk_limit(p.max_steer_rate_radps, self.params.wheel_base, speed, min_speed=2.0)
        init_c = (float(init[0]), float(np.clip(init[1], -p.dl_max, p.dl_max)), float(init[2]))
        # what the vehicle can reach laterally from its state (half the jerk-limited envelope)
        dist = s_k - s0
        centre = init_c[0] + init_c[1] * dist
        envelope = 0.5 * (0.5 * abs(init_c[2]) * dist**2 + dddl * dist**3 / 6.0) + 0.05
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
        # speed limit along the smoothed path (curvature of the composed path)
        ps = s0 + np.arange(0.0, max(float(s_ref[-1]), v0 * c.horizon_s, 10.0) + 10.0, 1.0)
        l, dl, ddl = path.sample(ps)
        _, _, _, kappa = frame.ref.frenet_to_cartesian(ps, l, dl, ddl)
        # legal limit, lateral acceleration sqrt(a_lat / |k|) and yaw rate w / |k| (floored), per station
        ak = np.maximum(np.abs(kappa), 1e-9)
        v_curve = np.maximum(
            np.minimum(np.sqrt(sq.a_lat_max_mps2 / ak), sq.yaw_rate_max_radps / ak), sq.v_curve_min_mps
        )
        v_station = np.minimum(v_curve, frame.speed_limit_at(ps))
        if arc is not None:
            v_station = v_station / arc.factor_at(ps - s0)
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
                gap = _lead_gap(sq, va[o], rear[o, 0] - prm.front_length, t[:n])
                bound = np.where(mask, rear[o] - prm.front_length - gap, np.inf)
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
    ) -> tuple[SpeedPlan, bool]:
        """Solve the speed QP on ``plan``'s bounds (returns (plan with result, fell_back)).

        ``tail``: the reference carries the learned tail; its QP twin (``tail.station_weight``) is used when
        configured (an infeasible twin falls back to the hard, then the softened QP).
        """
        sq = self.cfg.speed_qp
        if not sq.enabled:
            return plan, False
        v0 = max(float(init[0]), 0.0)
        a_max = min(sq.a_max_mps2, plan.a_max)
        a0 = float(np.clip(init[1], sq.a_min_mps2, sq.a_max_mps2))
        if a0 < 0.0:  # a state that must undershoot v = 0 (v0 < a0^2 / 2j) makes v >= 0 infeasible: soften a0
            a0 = max(a0, -math.sqrt(2.0 * sq.j_max_mps3 * v0))
        # the slowest profile the QP can reach from (v0, a0): jerk down to a_min, then brake; a speed limit below it
        # (an ego already too fast for the next curve, or still accelerating) would make the QP infeasible
        a_fast = np.maximum(a0 - sq.j_max_mps3 * plan.t, sq.a_min_mps2)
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
        qp = self._speed_qp_tail if tail and self._speed_qp_tail is not None else self._speed_qp
        res = _solve_retry(qp, prob)
        if not res.status.has_solution and qp is not self._speed_qp:
            qp = self._speed_qp
            res = _solve_retry(qp, prob)
        if not res.status.has_solution and self._speed_qp_soft is not None:
            qp = self._speed_qp_soft
            res = _solve_retry(qp, prob)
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
            prob = dataclasses.replace(prob, v_max=vmax2, v_ref=np.minimum(prob.v_ref, vmax2))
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
        a0 = float(np.clip(init[1], rk["a_min"], rk["a_max"]))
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


# ------------------------------------------------------------------------------------------------ arc length
_ARC_STEP_M = 0.5  # [m] station spacing of the arc-length table
_MIN_FACTOR = 0.05  # [-] floor of d sigma / d s (1 - kappa_r l -> 0 only at the reference's centre of curvature)


@dataclass(frozen=True)
class ArcLength:
    """Arc length sigma of the planned path l(s) as a function of the reference station (both from the ego).

    ruckig's profile lives in sigma (the distance the rear axle actually travels), so its speed, acceleration
    and jerk limits are the executed plan's own; the QPs and the ST bounds live in reference stations s.
    ``d sigma / d s = sqrt((1 - kappa_r l)^2 + l'^2)`` (the Frenet metric), integrated with the trapezoid rule.

    Attributes:
        s: (M,) [m] stations relative to the planning station s0, from 0, strictly increasing.
        sigma: (M,) [m] arc length from the ego, strictly increasing.
        factor: (M,) [-] d sigma / d s; beyond the table both maps continue with the last factor.
    """

    s: FloatArray
    sigma: FloatArray
    factor: FloatArray
    dfactor: FloatArray = field(init=False, repr=False)  # (M,) [1/m] d factor / d s (finite differences)

    def __post_init__(self) -> None:
        if not (self.s.ndim == 1 and self.s.shape == self.sigma.shape == self.factor.shape and self.s.shape[0] >= 2):
            raise ValueError("ArcLength arrays must be (M,) with M >= 2")
        if not (np.all(np.diff(self.s) > 0) and np.all(np.diff(self.sigma) > 0) and np.all(self.factor > 0)):
            raise ValueError("ArcLength must be strictly increasing with a positive factor")
        object.__setattr__(self, "dfactor", np.gradient(self.factor, self.s))

    @classmethod
    def build(cls, ref: ReferencePath, path: PathPlan, s0: float, length: float) -> ArcLength:
        """Table over stations [0, ``length``] [m] relative to ``s0`` along reference ``ref``."""
        n = max(int(math.ceil(max(length, 1.0) / _ARC_STEP_M)) + 1, 2)
        s_rel = np.arange(n, dtype=np.float64) * _ARC_STEP_M
        l, dl, _ = path.sample(s0 + s_rel)
        _, _, _, kr = ref.interpolate(s0 + s_rel)
        f = np.maximum(np.sqrt((1.0 - kr * l) ** 2 + dl**2), _MIN_FACTOR)
        sigma = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * _ARC_STEP_M)])
        return cls(s_rel, sigma, f)

    def to_sigma(self, s_rel: FloatArray) -> FloatArray:
        """Arc length [m] at stations ``s_rel`` [m] (relative to s0; negative / beyond: last factor)."""
        q = np.asarray(s_rel, np.float64)
        out = np.interp(q, self.s, self.sigma)
        out = np.where(q > self.s[-1], self.sigma[-1] + (q - self.s[-1]) * self.factor[-1], out)
        return np.where(q < 0.0, q * self.factor[0], out)

    def to_station(self, sigma: FloatArray) -> FloatArray:
        """Stations [m] relative to s0 at arc lengths ``sigma`` [m] (inverse of :meth:`to_sigma`)."""
        q = np.asarray(sigma, np.float64)
        out = np.interp(q, self.sigma, self.s)
        out = np.where(q > self.sigma[-1], self.s[-1] + (q - self.sigma[-1]) / self.factor[-1], out)
        return np.where(q < 0.0, q / self.factor[0], out)

    def factor_at(self, s_rel: FloatArray) -> FloatArray:
        """d sigma / d s [-] at stations ``s_rel`` [m] (held beyond the table)."""
        return np.interp(np.asarray(s_rel, np.float64), self.s, self.factor)

    def dfactor_at(self, s_rel: FloatArray) -> FloatArray:
        """d^2 sigma / d s^2 [1/m] at stations ``s_rel`` (finite differences of the table; 0 beyond it)."""
        q = np.asarray(s_rel, np.float64)
        return np.where((q < 0.0) | (q > self.s[-1]), 0.0, np.interp(q, self.s, self.dfactor))


_LIMIT_PASSES = 3  # [-] speed-QP re-solves with the limits at the reached stations
_RETRY_TOLERANCE_SCALE = 10.0  # [-] OSQP eps_abs / eps_rel factor of a retry after the iteration cap


def _solve_retry(qp: SpeedQP, prob: SpeedQPProblem) -> SpeedQPResult:
    """One solve; at the iteration cap, one more from a cold start (the failed solve reset the warm start) with
    OSQP's tolerances x ``_RETRY_TOLERANCE_SCALE``: the ADMM iterate of a nearly active speed limit can creep
    for thousands of iterations at 1e-5 relative accuracy. The caller still checks the measured violation."""
    res = qp.solve(prob)
    if res.status is SolveStatus.MAX_ITER:
        res = qp.solve(prob, tolerance_scale=_RETRY_TOLERANCE_SCALE)
    return res


# ------------------------------------------------------------------------------------------------ compose
@dataclass(frozen=True)
class ComposedPlan:
    """The executed plan on the output grid (T,): rear-axle poses, curvature [1/m], speed, acceleration."""

    t: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    curvature: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    s: FloatArray


def compose(
    frame: RouteFrame, path: PathPlan, s0: float, profile: ProfileResult | SampledProfile, arc: ArcLength
) -> ComposedPlan:
    """An arc-length profile sigma(t) (ruckig's, from the ego) along l(s) -> Cartesian rear-axle poses.

    The plan's speed and acceleration are the profile's own (d sigma / dt, d^2 sigma / dt^2): ruckig's limits
    are the executed plan's limits, with no Frenet-factor distortion.
    """
    s = s0 + arc.to_station(profile.s)
    l, dl, ddl = path.sample(s)
    x, y, h, kappa = frame.ref.frenet_to_cartesian(s, l, dl, ddl)
    return ComposedPlan(profile.t, x, y, h, kappa, np.maximum(profile.v, 0.0), np.asarray(profile.a, np.float64), s)


def compose_stations(
    frame: RouteFrame, path: PathPlan, s0: float, profile: SampledProfile, arc: ArcLength
) -> ComposedPlan:
    """A station profile s(t) (the speed QP's, relative to ``s0``) along l(s) -> Cartesian poses.

    Speed ``v = s' f(s)`` and acceleration ``a = s'' f(s) + s'^2 f'(s)`` with ``f = d sigma / d s``.
    """
    s_rel = np.asarray(profile.s, np.float64)
    s = s0 + s_rel
    l, dl, ddl = path.sample(s)
    x, y, h, kappa = frame.ref.frenet_to_cartesian(s, l, dl, ddl)
    f = arc.factor_at(s_rel)
    v = np.maximum(profile.v * f, 0.0)
    a = profile.a * f + profile.v**2 * arc.dfactor_at(s_rel)
    return ComposedPlan(profile.t, x, y, h, kappa, v, a, s)


# ------------------------------------------------------------------------------------------------ CasADi
@dataclass(frozen=True)
class SampledProfile:
    """A station profile on a time grid (T,), relative to the planning station s0; ``sample`` interpolates.

    Same ``sample(t) -> (s, v, a)`` interface as the speed QP's result, so ruckig's knots can be taken from
    either. Attributes: t [s], s [m], v [m/s], a [m/s^2], all (T,).
    """

    t: FloatArray
    s: FloatArray
    v: FloatArray
    a: FloatArray

    def __post_init__(self) -> None:
        n = self.t.shape
        if any(getattr(self, k).shape != n for k in ("s", "v", "a")):
            raise ValueError("SampledProfile arrays must share the shape of t")

    def sample(self, t_query: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        tq = np.asarray(t_query, np.float64)
        return np.interp(tq, self.t, self.s), np.interp(tq, self.t, self.v), np.interp(tq, self.t, self.a)


def qp_plan(
    frame: RouteFrame, path: PathPlan, s0: float, result: SpeedQPResult, t: FloatArray, arc: ArcLength
) -> ComposedPlan:
    """The QP plan before ruckig: the speed QP's own s(t) on grid t with the path's l(s) (CasADi's reference)."""
    s, v, a = result.sample(t)
    prof = SampledProfile(t, np.maximum.accumulate(s), np.maximum(v, 0.0), a)
    return compose_stations(frame, path, s0, prof, arc)


def refined_reference(
    frame: RouteFrame,
    path: PathPlan,
    s0: float,
    qp: ComposedPlan,
    refined: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
) -> tuple[PathPlan, SampledProfile]:
    """Project a refined trajectory back to the frame: (path, station profile) for ruckig and compose.

    Args:
        frame, path, s0: the frame, the QP path and the planning station.
        qp: the QP plan on the output grid (T,) that was refined.
        refined: (x, y, v, a) of the first N + 1 <= T refined samples (rear axle) [m], [m/s], [m/s^2].

    Returns:
        The path with l(s) replaced by the refined offsets over the refined stretch (QP path beyond it, both on
        the QP path's stations plus the refined ones), and the station profile: refined stations / speeds
        over the refined samples, the QP's beyond them shifted to stay continuous.
    """
    rx, ry, rv, ra = (np.asarray(q, np.float64) for q in refined)
    n = rx.shape[0]
    rs, rl = frame.ref.project(np.stack([rx, ry], axis=-1))
    rs = np.maximum.accumulate(rs)
    # path: refined offsets on the refined (strictly increasing) stations, the QP path outside them
    keep = np.concatenate([[True], np.diff(rs) > 1e-3])
    rs_k, rl_k = rs[keep], rl[keep]
    if path.s.shape[0] and rs_k.shape[0] >= 2:
        outside = (path.s < rs_k[0]) | (path.s > rs_k[-1])
        s_k = np.concatenate([path.s[outside], rs_k])
        l_k = np.concatenate([path.sample(path.s[outside])[0], rl_k])
        order = np.argsort(s_k, kind="stable")
        s_k, l_k = s_k[order], l_k[order]
        dl = np.gradient(l_k, s_k) if s_k.shape[0] >= 2 else np.zeros_like(l_k)
        ddl = np.gradient(dl, s_k) if s_k.shape[0] >= 2 else np.zeros_like(l_k)
        new_path = PathPlan(s_k, l_k, dl, ddl, None)
    else:  # the refined stretch has no length (standing still): the QP path is kept
        new_path = path
    # station profile: rear-axle speed / acceleration -> station rates (divide by the Frenet factor)
    l, dl_r, _ = new_path.sample(rs)
    _, _, _, kr = frame.ref.interpolate(rs)
    factor = np.maximum(np.sqrt((1.0 - kr * l) ** 2 + dl_r**2), 1e-3)
    s_rel = np.concatenate([rs - s0, (qp.s[n:] - s0) + (rs[-1] - qp.s[n - 1])])
    v_st = np.concatenate([np.maximum(rv, 0.0) / factor, qp.velocity[n:]])
    a_st = np.concatenate([ra / factor, qp.acceleration[n:]])
    return new_path, SampledProfile(qp.t.copy(), np.maximum.accumulate(s_rel), v_st, a_st)
