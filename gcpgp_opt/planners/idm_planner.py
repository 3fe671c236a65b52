"""nuPlan's IDM planner (``nuplan_benchmark.md`` §4) with MOBIL lane changes where the route needs one.

Recipe, every step:

1. (first call) Lane path: Dijkstra over on-route lanes from the lane containing the ego, lane changes allowed
   (they cost a penalty), cut into successor-connected *segments* at each lane change. Target speed
   ``v0 = max(speed limit of the first lane or 10 m/s, current speed)``.
2. Obstacles: every observed object within 40 m of the ego centre (frozen at its current pose) and the
   first metres of every RED lane connector on the route (a stopped obstacle).
3. Lane change (MOBIL): while a segment ends in a lane change and the ego is beside the target lane, change
   when it is safe — the new follower's and the ego's own IDM accelerations after the change are
   ``>= -b_safe`` and both gaps are positive — and the MOBIL incentive
   ``a_ego' - a_ego + p (a_f' - a_f) + route_bias > a_threshold`` holds (``route_bias`` expresses that the
   route requires the change). The path then blends from the ego's lateral offset into the target lane with
   a quintic smooth-step over ``clip(v * lane_change_time, min, max)`` metres. If it is never safe, the
   current segment simply ends at the end of its last lane, so IDM stops there instead of cutting in.
4. IDM rollout 16 x 0.5 s along the path (centre progress; a_max 1.0, b 3.0, s0 1.0 m, T 1.5 s,
   exponent 4): leader = nearest obstacle intersecting the corridor (path from the ego's progress to
   ``progress + v0 * 8 s``, half-width = half the ego width) ahead of the ego; red light and static objects
   have speed 0, agents ``|v| cos(dheading)``; no leader = a stop at the end of the path.
5. Output resampled to 0.1 s over 8 s (piecewise constant acceleration), rear-axle poses.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.planners.base import AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.planners.centerline import (
    RoutePath,
    frenet_boxes,
    route_lane_sequence,
    split_at_lane_changes,
)
from gcpgp_opt.planners.forecast import ObjectForecast, constant_velocity_forecast, red_light_forecast
from gcpgp_opt.sim.idm import IDMParameters, idm_acceleration
from gcpgp_opt.types import FloatArray, Trajectory, VehicleParameters, wrap_angle


@dataclass(frozen=True)
class IDMPlannerConfig:
    """IDM planner settings (nuPlan ``idm_planner.yaml`` + MOBIL)."""

    target_velocity: float = 10.0  # [m/s] v0 when the first lane has no speed limit
    min_gap: float = 1.0  # [m] s0
    headway: float = 1.5  # [s] T
    accel_max: float = 1.0  # [m/s^2] a_max
    decel_max: float = 3.0  # [m/s^2] b
    exponent: float = 4.0  # [-] delta
    num_samples: int = 16  # [-] rollout samples
    sample_interval_s: float = 0.5  # [s] rollout step
    output_dt_s: float = 0.1  # [s] output sampling
    occupancy_radius_m: float = 40.0  # [m] obstacles considered around the ego centre
    corridor_horizon_s: float = 8.0  # [s] corridor length = v0 * this
    red_light_depth_m: float = 2.0  # [m] length of the red-light obstacle at a connector entry
    # MOBIL
    politeness: float = 0.3  # [-] p
    b_safe: float = 4.0  # [m/s^2] maximum imposed deceleration
    accel_threshold: float = 0.1  # [m/s^2] a_th
    route_bias: float = 1.0  # [m/s^2] bias towards a lane change the route requires
    lane_change_time_s: float = 4.0  # [s] lateral transition duration at the current speed
    lane_change_min_m: float = 12.0  # [m] shortest transition
    lane_change_max_m: float = 50.0  # [m] longest transition
    path_step_m: float = 0.5  # [m] path vertex spacing
    path_reference: str = "center"  # which ego point follows the path: "center" (nuPlan) or "rear_axle"

    def __post_init__(self) -> None:
        if self.path_reference not in ("center", "rear_axle"):
            raise ValueError(
                f"IDMPlannerConfig.path_reference must be 'center' or 'rear_axle', got {self.path_reference!r}"
            )
        for f in fields(self):
            if f.name == "path_reference":
                continue
            v = getattr(self, f.name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"IDMPlannerConfig.{f.name} must be finite and >= 0, got {v}")
        for name in ("min_gap", "headway", "accel_max", "decel_max", "exponent", "sample_interval_s", "output_dt_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"IDMPlannerConfig.{name} must be positive")
        if self.num_samples * self.sample_interval_s < 8.0 - 1e-9:
            raise ValueError("the IDM rollout must span at least 8 s")
        if self.lane_change_min_m > self.lane_change_max_m:
            raise ValueError("lane_change_min_m must be <= lane_change_max_m")

    @property
    def idm(self) -> IDMParameters:
        return IDMParameters(
            target_velocity=self.target_velocity,
            min_gap=self.min_gap,
            headway=self.headway,
            accel_max=self.accel_max,
            decel_max=self.decel_max,
            exponent=self.exponent,
        )


@dataclass(frozen=True)
class LeadState:
    """The leader seen from the ego on a path: gap [m] bumper to bumper (inf = none), speed [m/s]."""

    gap: float
    speed: float


@dataclass(frozen=True)
class MobilDecision:
    """Outcome of one MOBIL evaluation (accelerations [m/s^2]; gaps [m])."""

    safe: bool
    incentive: float
    change: bool
    a_ego_new: float
    a_follower_new: float
    gap_front: float
    gap_rear: float


def smoothstep5(u: FloatArray) -> FloatArray:
    """Quintic smooth step 10u^3 - 15u^4 + 6u^5 on [0, 1] (zero 1st/2nd derivatives at both ends)."""
    c = np.clip(u, 0.0, 1.0)
    return c**3 * (10.0 - 15.0 * c + 6.0 * c**2)


def blended_path(target: RoutePath, s0: float, d0: float, length: float, step: float) -> RoutePath:
    """Path from lateral offset ``d0`` [m] at target arc length ``s0`` into ``target`` over ``length`` [m]."""
    s_start = max(s0 - 2.0, 0.0)
    s = np.arange(s_start, target.length, step)
    if len(s) < 2 or s[-1] < target.length - 1e-6:
        s = np.append(s, target.length)
    xy, h = target.interpolate(s)
    w = d0 * (1.0 - smoothstep5((s - s0) / max(length, 1e-3)))
    pts = xy + w[:, None] * np.stack([-np.sin(h), np.cos(h)], axis=-1)
    return RoutePath(points=pts, lane_ids=target.lane_ids)


def idm_rollout(
    s0: float,
    v0: float,
    path_length: float,
    obstacles: tuple[FloatArray, FloatArray, FloatArray],
    params: IDMParameters,
    ego_half_length: float,
    num_steps: int,
    dt: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """IDM unroll along a path against frozen obstacles.

    Args:
        s0, v0: [m], [m/s] initial centre progress and speed.
        path_length: [m] the path end (free road = stop there).
        obstacles: corridor obstacles as (rear s [m], centre s [m], speed along the path [m/s]) (M,) arrays.
        params: IDM parameters (accelerations clipped to [-decel_max, accel_max]).
        ego_half_length: [m] centre to front bumper.
        num_steps, dt: rollout steps and step [s].

    Returns:
        s, v, a: (num_steps + 1,) progress [m], speed [m/s], and the acceleration applied from each sample
        [m/s^2] (last repeats).
    """
    rear, centre, speed = obstacles
    s = np.empty(num_steps + 1)
    v = np.empty(num_steps + 1)
    a = np.zeros(num_steps + 1)
    s[0], v[0] = s0, max(v0, 0.0)
    horizon = params.target_velocity * 8.0
    for k in range(num_steps):
        front = s[k] + ego_half_length
        ahead = (centre > s[k]) & (rear <= front + horizon)
        if np.any(ahead):
            gaps = rear[ahead] - front
            j = int(np.argmin(gaps))
            gap, vl = float(gaps[j]), float(speed[ahead][j])
        else:
            gap, vl = np.inf, 0.0
        end_gap = path_length - front
        if end_gap < gap:
            gap, vl = end_gap, 0.0
        acc = float(idm_acceleration(v[k], max(gap, 1e-3), vl, params))
        acc = min(max(acc, -params.decel_max), params.accel_max)
        vn = v[k] + acc * dt
        if vn < 0.0:
            # stops within the step: travel v^2 / (2|a|), then rest
            ds = v[k] ** 2 / (2.0 * abs(acc)) if acc < 0 else 0.0
            vn = 0.0
        else:
            ds = 0.5 * (v[k] + vn) * dt
        a[k] = acc
        s[k + 1], v[k + 1] = s[k] + ds, vn
    a[-1] = a[-2] if num_steps else 0.0
    return s, v, a


def resample_rollout(
    s: FloatArray, v: FloatArray, a: FloatArray, dt_in: float, dt_out: float, horizon_s: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Piecewise-constant-acceleration resampling of a rollout to ``dt_out`` over ``horizon_s`` [s].

    Returns (t, s, v, a) at the new samples; motion stops (v = 0) where the speed would turn negative.
    """
    n = int(round(horizon_s / dt_out))
    t = np.arange(n + 1) * dt_out
    k = np.clip((t / dt_in).astype(np.int64), 0, len(s) - 2)
    k = np.where(t >= (len(s) - 1) * dt_in - 1e-9, len(s) - 2, k)
    tau = t - k * dt_in
    ak = a[k]
    vk = v[k]
    t_stop = np.where(ak < 0, vk / np.maximum(-ak, 1e-12), np.inf)
    tau_c = np.minimum(tau, t_stop)
    ss = s[k] + vk * tau_c + 0.5 * ak * tau_c**2
    vv = np.maximum(vk + ak * tau_c, 0.0)
    aa = np.where(tau < t_stop, ak, 0.0)
    s_out = np.minimum(ss, s[np.minimum(k + 1, len(s) - 1)] + 1e-9)
    return np.asarray(t, np.float64), np.asarray(s_out, np.float64), np.asarray(vv, np.float64), aa


class IDMPlanner(AbstractPlanner):
    """The nuPlan IDM baseline with MOBIL lane changes (see the module docstring)."""

    name = "idm"

    def __init__(self, config: IDMPlannerConfig | None = None, **options: Any) -> None:
        base = config or IDMPlannerConfig()
        self.config = replace(base, **options) if options else base
        self._init: PlannerInitialization | None = None
        self._segments: list[RoutePath] = []
        self._seg = 0
        self._lc_path: RoutePath | None = None
        self._lc_end_s = 0.0
        self._v0 = self.config.target_velocity
        self._report: dict[str, float] = {}

    # -------------------------------------------------------------------------------------------- API
    def initialize(self, initialization: PlannerInitialization) -> None:
        self._init = initialization
        self._segments = []
        self._seg = 0
        self._lc_path = None

    def step_report(self) -> dict[str, float]:
        return dict(self._report)

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        if self._init is None:
            raise RuntimeError("IDMPlanner.initialize must be called before planning")
        t0 = time.perf_counter()
        cfg = self.config
        graph = self._init.map
        params = self._init.ego_params
        ego = current_input.ego_state
        x, y, h, v = float(ego.x[0]), float(ego.y[0]), float(ego.heading[0]), float(ego.velocity[0])
        d = params.rear_axle_to_center
        cx, cy = x + d * np.cos(h), y + d * np.sin(h)
        # the point that follows the path and its distance to the front bumper
        on_rear = cfg.path_reference == "rear_axle"
        ref_xy = np.array([x, y]) if on_rear else np.array([cx, cy])
        ref_to_front = params.front_length if on_rear else params.length / 2.0
        if not self._segments:
            self._build_segments(graph, (x, y), h, v)
        t1 = time.perf_counter()

        obstacles = self._obstacles(current_input, (cx, cy))
        lane_change = 0.0
        path = self._active_path((cx, cy), v, obstacles, params)
        if self._lc_path is not None:
            lane_change = 1.0
        t2 = time.perf_counter()

        s_ego = float(path.project(ref_xy)[0])
        s_o, lat_o, hl_o, hw_o, dh_o = frenet_boxes(
            path, obstacles.x[:, 0], obstacles.y[:, 0], obstacles.heading[:, 0], obstacles.length, obstacles.width
        )
        corridor = np.abs(lat_o) - hw_o <= params.width / 2.0
        speed_along = obstacles.speed * np.cos(dh_o)
        sel = corridor & (s_o + hl_o >= s_ego + (0.0 if not on_rear else d))
        obs = (s_o[sel] - hl_o[sel], s_o[sel], np.maximum(speed_along[sel], 0.0))
        idm = replace(cfg.idm, target_velocity=self._v0)
        s, vv, a = idm_rollout(s_ego, v, path.length, obs, idm, ref_to_front, cfg.num_samples, cfg.sample_interval_s)
        horizon = cfg.num_samples * cfg.sample_interval_s
        t, s_out, v_out, a_out = resample_rollout(s, vv, a, cfg.sample_interval_s, cfg.output_dt_s, horizon)
        xy, heading = path.interpolate(s_out)
        # output rear-axle poses
        back = 0.0 if on_rear else d
        rx = xy[:, 0] - back * np.cos(heading)
        ry = xy[:, 1] - back * np.sin(heading)
        t3 = time.perf_counter()
        self._report = {
            "time_ms.route": (t1 - t0) * 1e3,
            "time_ms.lane_change": (t2 - t1) * 1e3,
            "time_ms.idm": (t3 - t2) * 1e3,
            "lane_change_active": lane_change,
            "lane_change_pending": float(self._lc_path is None and self._seg < len(self._segments) - 1),
        }
        return Trajectory(time_s=t, x=rx, y=ry, heading=wrap_angle(heading), velocity=v_out, acceleration=a_out)

    # -------------------------------------------------------------------------------------------- internals
    def _build_segments(self, graph: LaneGraph, xy: tuple[float, float], heading: float, v: float) -> None:
        assert self._init is not None
        route = self._init.route
        lanes = route_lane_sequence(
            graph, route, xy, heading, window_roadblocks=len(route.roadblock_ids) + 1, lane_changes=True
        )
        step = self.config.path_step_m
        self._segments = [RoutePath.from_lanes(graph, seg, step=step) for seg in split_at_lane_changes(graph, lanes)]
        self._seg = 0
        limit = graph.speed_limit(lanes[0])
        self._v0 = max(limit if limit is not None else self.config.target_velocity, v)

    def _obstacles(self, current_input: PlannerInput, center: tuple[float, float]) -> ObjectForecast:
        assert self._init is not None
        cfg = self.config
        t = np.zeros(1)
        agents = constant_velocity_forecast(
            current_input.agent_history,
            center,
            t,
            radius=cfg.occupancy_radius_m,
            max_vehicles=10_000,
            max_pedestrians=10_000,
            max_bicycles=10_000,
            max_static=10_000,
            frozen=True,
        )
        graph = self._init.map
        connectors = [lid for lid in self._init.route.on_route_lane_ids if graph.lanes[lid].is_connector]
        red = red_light_forecast(
            graph,
            connectors,
            current_input.red_lights,
            center,
            t,
            depth=cfg.red_light_depth_m,
            radius=cfg.occupancy_radius_m + cfg.corridor_horizon_s * self._v0,
        )
        return ObjectForecast.concatenate([agents, red])

    def _active_path(
        self, center: tuple[float, float], v: float, obstacles: ObjectForecast, params: VehicleParameters
    ) -> RoutePath:
        """The path to follow now; starts / finishes MOBIL lane changes (the only mutable planner state)."""
        cfg = self.config
        xy = np.array(center)
        if self._lc_path is not None:
            s_lc = float(self._lc_path.project(xy)[0])
            if s_lc < self._lc_end_s:
                return self._lc_path
            self._lc_path = None
            self._seg += 1
        if self._seg >= len(self._segments) - 1:
            return self._segments[self._seg]
        current, target = self._segments[self._seg], self._segments[self._seg + 1]
        s_t, lat_t = (float(a) for a in target.project(xy))
        first_len = float(target.lane_end_s(self._lane_graph())[0]) if target.lane_ids else target.length
        beside = -1e-6 <= s_t <= first_len + 1.0 and abs(lat_t) < 8.0
        if not beside:
            return current
        dec = self.mobil(current, target, xy, v, obstacles, params)
        if not dec.change:
            return current
        length = float(np.clip(v * cfg.lane_change_time_s, cfg.lane_change_min_m, cfg.lane_change_max_m))
        self._lc_path = blended_path(target, s_t, lat_t, length, cfg.path_step_m)
        end_xy, _ = target.interpolate(min(s_t + length, target.length))
        self._lc_end_s = float(self._lc_path.project(end_xy)[0]) - 1e-3
        return self._lc_path

    def _lane_graph(self) -> LaneGraph:
        assert self._init is not None
        return self._init.map

    def mobil(
        self,
        current: RoutePath,
        target: RoutePath,
        center: FloatArray,
        v: float,
        obstacles: ObjectForecast,
        params: VehicleParameters,
    ) -> MobilDecision:
        """MOBIL safety + incentive for changing from ``current`` to ``target`` now (see module docstring)."""
        cfg = self.config
        idm = replace(cfg.idm, target_velocity=self._v0)
        half_len = params.length / 2.0

        def lead_and_follow(path: RoutePath) -> tuple[LeadState, LeadState, float]:
            s_e = float(path.project(center)[0])
            s_o, lat_o, hl_o, hw_o, dh_o = frenet_boxes(
                path, obstacles.x[:, 0], obstacles.y[:, 0], obstacles.heading[:, 0], obstacles.length, obstacles.width
            )
            inside = np.abs(lat_o) - hw_o <= params.width / 2.0
            spd = np.maximum(obstacles.speed * np.cos(dh_o), 0.0)
            ahead = inside & (s_o >= s_e)
            behind = inside & (s_o < s_e) & ~obstacles.is_static
            if np.any(ahead):
                g = (s_o - hl_o) - (s_e + half_len)
                j = np.flatnonzero(ahead)[np.argmin(g[ahead])]
                lead = LeadState(float(g[j]), float(spd[j]))
            else:
                lead = LeadState(float(path.length - (s_e + half_len)), 0.0)
            if np.any(behind):
                g = (s_e - half_len) - (s_o + hl_o)
                j = np.flatnonzero(behind)[np.argmin(g[behind])]
                follow = LeadState(float(g[j]), float(spd[j]))
            else:
                follow = LeadState(np.inf, 0.0)
            return lead, follow, s_e

        def acc(vv: float, lead: LeadState) -> float:
            return float(idm_acceleration(vv, max(lead.gap, 1e-3), lead.speed, idm))

        lead_old, _, _ = lead_and_follow(current)
        lead_new, follow_new, _ = lead_and_follow(target)
        a_ego_old = acc(v, lead_old)
        a_ego_new = acc(v, lead_new)
        if np.isfinite(follow_new.gap):
            a_f_new = acc(follow_new.speed, LeadState(follow_new.gap, v))
            # before the change the follower follows the ego's new leader (gap = ego gap + ego length + rear gap)
            a_f_old = acc(follow_new.speed, LeadState(lead_new.gap + params.length + follow_new.gap, lead_new.speed))
        else:
            a_f_new = a_f_old = 0.0
        safe = bool(lead_new.gap > 0.0 and follow_new.gap > 0.0 and a_ego_new >= -cfg.b_safe and a_f_new >= -cfg.b_safe)
        incentive = a_ego_new - a_ego_old + cfg.politeness * (a_f_new - a_f_old) + cfg.route_bias
        return MobilDecision(
            safe=safe,
            incentive=incentive,
            change=safe and incentive > cfg.accel_threshold,
            a_ego_new=a_ego_new,
            a_follower_new=a_f_new,
            gap_front=lead_new.gap,
            gap_rear=follow_new.gap,
        )
