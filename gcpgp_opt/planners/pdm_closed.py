"""PDM-Closed (Dauner et al. 2023; ``nuplan_benchmark.md`` §6.1), re-implemented on this project's stack.

Recipe, every 0.1 s step (numbers are :class:`PDMClosedConfig` defaults):

1. **Route** (first step): the scenario's :class:`~gcpgp_opt.maps.route.Route` is already repaired
   (``repair_route`` / ``find_route``: BFS splicing and gap filling as PDM's route correction).
2. **Centreline** (first step): Dijkstra over on-route lanes (successors only) through a 30-roadblock window
   from the lane containing the rear axle (:func:`~gcpgp_opt.planners.centerline.route_centerline`).
3. **Forecast**: objects within 50 m (vehicles <= 50, pedestrians <= 25, bicycles <= 10, static <= 50,
   nearest first; already-collided ones dropped) at constant velocity, and the RED on-route connectors as
   static boxes, every 0.1 s over 8 s.
4. **Proposals**: 3 paths (centreline shifted -1 / 0 / +1 m) x 5 IDM policies (target speed 0.2 .. 1.0 x the
   current lane's speed limit, fallback 15 m/s; s0 1 m, T 1.5 s, a_max 1.5, b 3.0, exponent 10), the rear axle
   following the path, unrolled 80 x 0.1 s (the first 40 are scored). Leader per proposal: the nearest object
   whose box intersects the path corridor (half ego width) ahead of the ego, within max target speed x 8 s,
   refreshed every 2 steps; lead speed = speed projected on the path (0 for static / red light); no leader =
   stop at the path end.
5. **Simulate** the 15 proposals with the simulator's own LQR tracker + kinematic bicycle
   (:meth:`~gcpgp_opt.sim.controller.TwoStageController.simulate_batch`) for 4 s.
6. **Score** (:func:`~gcpgp_opt.planners.pdm_scorer.score_proposals`): gates x weighted mean / 12.
7. **Select** the arg-max; **emergency brake** when its time to an at-fault collision is <= 2 s and the ego
   speed <= 5 m/s: a straight braking trajectory (P gain 10 above 0.2 m/s, PD 4 / 1 below, acceleration
   clipped to [-4.05, 2.40]; the PD part never accelerates and the stop is held).
8. **Output** the chosen proposal's 80-step IDM unroll (8 s at 0.1 s), rear-axle poses.

Step reports: ``time_ms.<stage>`` for centreline, forecast, proposals, simulate, score; ``emergency_brake``
(0/1) and ``best_score``; ``fallback.no_centerline`` when no lane could be found (then the planner brakes
straight ahead).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gcpgp_opt.planners.base import AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.planners.centerline import CenterlineError, RoutePath, frenet_boxes, route_centerline
from gcpgp_opt.planners.forecast import EgoBox, ForecastSettings, ObjectForecast, step_forecast
from gcpgp_opt.planners.pdm_scorer import PDMScorerConfig, ProposalScores, ScoringContext, score_proposals
from gcpgp_opt.sim.bicycle import BicycleState, KinematicBicycle
from gcpgp_opt.sim.controller import BicycleRollout, TwoStageController
from gcpgp_opt.sim.idm import IDMParameters, idm_acceleration
from gcpgp_opt.sim.tracker import LQRTracker
from gcpgp_opt.types import FloatArray, Trajectory, VehicleParameters, wrap_angle


@dataclass(frozen=True)
class PDMClosedConfig:
    """PDM-Closed settings (tuplan_garage ``pdm_closed_planner.yaml`` values)."""

    lateral_offsets_m: tuple[float, ...] = (-1.0, 0.0, 1.0)  # [m] path offsets (left +)
    target_fractions: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 1.0)  # [-] of the speed limit
    fallback_speed_limit: float = 15.0  # [m/s] when the lane has none
    min_gap: float = 1.0  # [m] s0
    headway: float = 1.5  # [s] T
    accel_max: float = 1.5  # [m/s^2]
    decel_max: float = 3.0  # [m/s^2]
    exponent: float = 10.0  # [-]
    dt_s: float = 0.1  # [s] proposal / simulation step
    num_scored_steps: int = 40  # [-] 4 s simulated and scored
    num_output_steps: int = 80  # [-] 8 s output
    leader_refresh_steps: int = 2  # [-] leader search every n steps
    corridor_horizon_s: float = 8.0  # [s] corridor length = max target speed x this
    window_roadblocks: int = 30  # [-] centreline search window
    forecast_radius_m: float = 50.0  # [m]
    max_vehicles: int = 50
    max_pedestrians: int = 25
    max_bicycles: int = 10
    max_static: int = 50
    red_light_depth_m: float = 2.0  # [m] red-light box length at the connector entry
    emergency_ttc_s: float = 2.0  # [s] brake when the best proposal collides (at fault) within this
    emergency_max_speed: float = 5.0  # [m/s] ... and the ego is not faster than this
    brake_gain: float = 10.0  # [1/s] P gain above brake_switch_speed
    brake_switch_speed: float = 0.2  # [m/s]
    brake_kp: float = 4.0  # [1/s] PD below the switch speed
    brake_kd: float = 1.0  # [-]
    brake_accel_min: float = -4.05  # [m/s^2]
    brake_accel_max: float = 2.40  # [m/s^2]
    path_step_m: float = 0.5  # [m] centreline vertex spacing

    def __post_init__(self) -> None:
        if not self.lateral_offsets_m or not self.target_fractions:
            raise ValueError("PDMClosedConfig needs at least one offset and one target fraction")
        if any(not 0 < f <= 1.5 for f in self.target_fractions):
            raise ValueError("target fractions must be in (0, 1.5]")
        for name in ("fallback_speed_limit", "min_gap", "headway", "accel_max", "decel_max", "exponent", "dt_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PDMClosedConfig.{name} must be positive")
        if not 2 <= self.num_scored_steps <= self.num_output_steps:
            raise ValueError("need 2 <= num_scored_steps <= num_output_steps")
        if self.num_output_steps * self.dt_s < 8.0 - 1e-9:
            raise ValueError("the output must span at least 8 s")
        if self.leader_refresh_steps < 1:
            raise ValueError("leader_refresh_steps must be >= 1")

    @property
    def num_proposals(self) -> int:
        return len(self.lateral_offsets_m) * len(self.target_fractions)


@dataclass(frozen=True)
class Proposals:
    """B IDM proposals along lateral paths (K = num_output_steps + 1 samples at dt).

    Attributes:
        time_s: (K,) [s].
        path_index: (B,) index into the offsets; target_speed: (B,) [m/s].
        s: (B, K) [m] rear-axle progress along its path.
        x, y, heading, velocity, acceleration: (B, K) rear-axle states.
    """

    time_s: FloatArray
    path_index: np.ndarray
    target_speed: FloatArray
    s: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    velocity: FloatArray
    acceleration: FloatArray

    def __post_init__(self) -> None:
        b, k = self.s.shape
        if self.time_s.shape != (k,) or self.path_index.shape != (b,) or self.target_speed.shape != (b,):
            raise ValueError("Proposals: inconsistent shapes")
        for name in ("x", "y", "heading", "velocity", "acceleration"):
            if getattr(self, name).shape != (b, k):
                raise ValueError(f"Proposals.{name} must be {(b, k)}")

    def trajectory(self, i: int) -> Trajectory:
        return Trajectory(
            time_s=self.time_s.copy(),
            x=self.x[i].copy(),
            y=self.y[i].copy(),
            heading=wrap_angle(self.heading[i]),
            velocity=self.velocity[i].copy(),
            acceleration=self.acceleration[i].copy(),
        )


def generate_proposals(
    paths: list[RoutePath],
    centerline: RoutePath,
    forecast: ObjectForecast,
    rear_xy: tuple[float, float],
    speed: float,
    speed_limit: float,
    config: PDMClosedConfig,
    params: VehicleParameters,
) -> Proposals:
    """Step 4 of the recipe: 3 paths x 5 IDM policies, vectorised over proposals and objects."""
    cfg = config
    n_p, n_f = len(paths), len(cfg.target_fractions)
    b = n_p * n_f
    k_out = cfg.num_output_steps
    dt = cfg.dt_s
    path_idx = np.repeat(np.arange(n_p), n_f)
    v0 = np.tile(np.asarray(cfg.target_fractions) * speed_limit, n_p)
    idm = IDMParameters(
        target_velocity=float(v0.max()),
        min_gap=cfg.min_gap,
        headway=cfg.headway,
        accel_max=cfg.accel_max,
        decel_max=cfg.decel_max,
        exponent=cfg.exponent,
    )
    lengths = np.array([p.length for p in paths])
    # ego progress on every path (via the centreline's arc length)
    s_c0 = float(centerline.project(np.asarray(rear_xy))[0])
    s_start = np.array([float(p.from_base_s(s_c0)) for p in paths])

    # objects in the centreline frame at the leader-refresh samples
    refresh = np.arange(0, k_out + 1, cfg.leader_refresh_steps)
    kf = forecast.time_s.shape[0]
    objs = _proposal_objects(paths, centerline, forecast, path_idx, np.minimum(refresh, kf - 1), params.width)
    horizon = float(v0.max()) * cfg.corridor_horizon_s

    s = np.empty((b, k_out + 1))
    v = np.empty((b, k_out + 1))
    a = np.zeros((b, k_out + 1))
    s[:, 0] = s_start[path_idx]
    v[:, 0] = max(speed, 0.0)
    front_off = params.front_length
    centre_off = params.rear_axle_to_center
    end_b = lengths[path_idx]
    lead_rear = end_b.copy()  # free road: a stop at the path end
    v_lead = np.zeros(b)
    for k in range(k_out):
        sk, vk = s[:, k], v[:, k]
        front = sk + front_off
        if k % cfg.leader_refresh_steps == 0:
            lead_rear, v_lead = _leaders(objs, k // cfg.leader_refresh_steps, sk + centre_off, front + horizon, end_b)
        acc = idm_acceleration(vk, np.maximum(lead_rear - front, 1e-3), v_lead, idm, target_velocity=v0)
        acc = np.minimum(np.maximum(acc, -cfg.decel_max), cfg.accel_max)
        vn = vk + acc * dt
        stop = vn < 0
        ds = 0.5 * (vk + vn) * dt
        if stop.any():
            ds = np.where(stop, np.where(acc < 0, vk**2 / (2.0 * np.maximum(-acc, 1e-9)), 0.0), ds)
        a[:, k] = acc
        v[:, k + 1] = np.maximum(vn, 0.0)
        s[:, k + 1] = sk + ds
    a[:, -1] = a[:, -2]
    x, y, hh = _path_poses(paths, path_idx, s)
    return Proposals(
        time_s=np.arange(k_out + 1, dtype=np.float64) * dt,
        path_index=path_idx,
        target_speed=v0,
        s=s,
        x=x,
        y=y,
        heading=hh,
        velocity=v,
        acceleration=a,
    )


@dataclass(frozen=True)
class _ProposalObjects:
    """The forecast objects as every proposal sees them at the R leader-refresh samples.

    Attributes:
        rear: (B, O, R) [m] object rear arc length on the proposal's path inside its corridor (inf outside).
        centre: (B, O, R) [m] object centre arc length on the proposal's path.
        speed: (O, R) [m/s] object speed along the centreline, clipped at 0 (static objects: 0).
    """

    rear: FloatArray
    centre: FloatArray
    speed: FloatArray


def _proposal_objects(
    paths: list[RoutePath],
    centerline: RoutePath,
    forecast: ObjectForecast,
    path_idx: np.ndarray,
    rk: np.ndarray,
    ego_width: float,
) -> _ProposalObjects | None:
    """The objects at forecast samples ``rk`` (R,) in every proposal's path frame (None: no objects); ``path_idx``
    (B,) the path of every proposal, ``ego_width`` [m] the corridor width."""
    if not forecast.num_objects:
        return None
    s_o, lat_o, hl_o, hw_o, dh_o = frenet_boxes(
        centerline,
        forecast.x[:, rk],
        forecast.y[:, rk],
        forecast.heading[:, rk],
        forecast.length[:, None],
        forecast.width[:, None],
    )  # (O, R)
    spd = np.where(forecast.is_static[:, None], 0.0, forecast.speed[:, None] * np.cos(dh_o))
    # per path: (P, O, R)
    offsets = np.array([p.offset_m for p in paths])
    s_path = np.stack([p.from_base_s(s_o) for p in paths])
    lat_path = lat_o[None] - offsets[:, None, None]
    in_corr = np.abs(lat_path) - hw_o[None] <= ego_width / 2.0
    rear_path = s_path - hl_o[None]
    return _ProposalObjects(
        rear=np.where(in_corr, rear_path, np.inf)[path_idx], centre=s_path[path_idx], speed=np.maximum(spd, 0.0)
    )


def _leaders(
    objs: _ProposalObjects | None, r: int, centre: FloatArray, reach: FloatArray, end: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(B,) [m] rear arc length and (B,) [m/s] speed of every proposal's leader at refresh sample r: the nearest
    object in the corridor whose centre is ahead of the ego's ``centre`` and whose rear is within ``reach``; the
    path ``end`` (standing) when none."""
    lead_rear = end.copy()
    v_lead = np.zeros(len(end))
    if objs is not None:
        rear_k = objs.rear[:, :, r]
        cand = np.where((objs.centre[:, :, r] > centre[:, None]) & (rear_k <= reach[:, None]), rear_k, np.inf)
        j = np.argmin(cand, axis=1)
        rj = cand[np.arange(len(end)), j]
        use = rj < lead_rear
        lead_rear = np.where(use, rj, lead_rear)
        v_lead = np.where(use, objs.speed[j, r], v_lead)
    return lead_rear, v_lead


def _path_poses(paths: list[RoutePath], path_idx: np.ndarray, s: FloatArray) -> tuple[FloatArray, ...]:
    """(B, K) x, y [m] and heading [rad] of arc lengths ``s`` (B, K) on each proposal's path."""
    x = np.empty_like(s)
    y = np.empty_like(s)
    hh = np.empty_like(s)
    for pi, path in enumerate(paths):
        rows = path_idx == pi
        xy, head = path.interpolate(s[rows])
        x[rows], y[rows], hh[rows] = xy[..., 0], xy[..., 1], head
    return x, y, hh


def braking_trajectory(
    x: float, y: float, heading: float, speed: float, accel: float, config: PDMClosedConfig
) -> Trajectory:
    """Straight-line emergency stop from the current rear-axle state (step 7 of the recipe)."""
    cfg = config
    n = cfg.num_output_steps
    dt = cfg.dt_s
    v = np.empty(n + 1)
    a = np.empty(n + 1)
    s = np.zeros(n + 1)
    v[0] = max(speed, 0.0)
    a_prev = accel
    for k in range(n):
        if v[k] <= 1e-3:
            cmd = 0.0  # stopped: hold
        elif v[k] > cfg.brake_switch_speed:
            cmd = -cfg.brake_gain * v[k]
        else:
            # PD on the speed error; a brake never accelerates (the derivative kick would push it forward)
            cmd = min(-cfg.brake_kp * v[k] - cfg.brake_kd * a_prev, 0.0)
        cmd = float(np.clip(cmd, cfg.brake_accel_min, cfg.brake_accel_max))
        vn = v[k] + cmd * dt
        if vn <= 1e-3:
            cmd, vn = (-v[k] / dt if v[k] > 0 else 0.0), 0.0
        a[k] = cmd
        s[k + 1] = s[k] + 0.5 * (v[k] + vn) * dt
        v[k + 1] = vn
        a_prev = cmd
    a[n] = a[n - 1]
    c, sn = np.cos(heading), np.sin(heading)
    return Trajectory(
        time_s=np.arange(n + 1, dtype=np.float64) * dt,
        x=x + s * c,
        y=y + s * sn,
        heading=np.full(n + 1, float(wrap_angle(heading))),
        velocity=v,
        acceleration=a,
    )


class PDMClosedPlanner(AbstractPlanner):
    """PDM-Closed (see the module docstring). Options are :class:`PDMClosedConfig` fields."""

    name = "pdm-closed"

    def __init__(
        self,
        config: PDMClosedConfig | None = None,
        scorer_config: PDMScorerConfig | None = None,
        **options: Any,
    ) -> None:
        base = config or PDMClosedConfig()
        self.config = replace(base, **options) if options else base
        self.scorer_config = scorer_config or PDMScorerConfig()
        self._init: PlannerInitialization | None = None
        self._centerline: RoutePath | None = None
        self._paths: list[RoutePath] = []
        self._context: ScoringContext | None = None
        self._controller: TwoStageController | None = None
        self._collided: set[int] = set()
        self._report: dict[str, float] = {}
        self.last_scores: ProposalScores | None = None
        self.last_proposals: Proposals | None = None
        self.last_rollout: BicycleRollout | None = None

    def initialize(self, initialization: PlannerInitialization) -> None:
        self._init = initialization
        self._centerline = None
        self._paths = []
        self._context = None
        self._collided = set()
        params = initialization.ego_params
        bicycle = KinematicBicycle(params)
        self._controller = TwoStageController(LQRTracker(vehicle=params), bicycle)

    def step_report(self) -> dict[str, float]:
        return dict(self._report)

    # ------------------------------------------------------------------------------------------------ step
    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        if self._init is None or self._controller is None:
            raise RuntimeError("PDMClosedPlanner.initialize must be called before planning")
        cfg = self.config
        graph = self._init.map
        params = self._init.ego_params
        ego = current_input.ego_state
        x, y, h = float(ego.x[0]), float(ego.y[0]), float(ego.heading[0])
        v, acc0 = float(ego.velocity[0]), float(ego.acceleration[0])
        d = params.rear_axle_to_center
        centre = (x + d * np.cos(h), y + d * np.sin(h))
        report: dict[str, float] = {}
        t0 = time.perf_counter()

        # 2. centreline (first step)
        if self._centerline is None:
            try:
                self._centerline = route_centerline(
                    graph, self._init.route, (x, y), h, window_roadblocks=cfg.window_roadblocks, step=cfg.path_step_m
                )
            except CenterlineError:
                self._report = {"fallback.no_centerline": 1.0, "emergency_brake": 1.0}
                return braking_trajectory(x, y, h, v, acc0, cfg)
            self._paths = [self._centerline.offset(o) for o in cfg.lateral_offsets_m]
            self._context = ScoringContext.build(graph, self._centerline, self._init.route.on_route_lane_ids, params)
        centerline, context = self._centerline, self._context
        assert context is not None
        t1 = time.perf_counter()

        # 3. forecast (objects already overlapping the ego are "collided" and dropped for good)
        times = np.arange(cfg.num_output_steps + 1, dtype=np.float64) * cfg.dt_s
        forecast = self._forecast(current_input, centre, times, h, params)
        t2 = time.perf_counter()

        # 4. proposals
        s_c = float(centerline.project(np.array([x, y]))[0])
        speed_limit = self._speed_limit(centerline, s_c)
        proposals = generate_proposals(self._paths, centerline, forecast, (x, y), v, speed_limit, cfg, params)
        t3 = time.perf_counter()

        # 5. simulate the proposals with the simulator's tracker + bicycle
        initial = BicycleState.from_ego_states(ego)
        rollout = self._controller.simulate_batch(
            initial, proposals.time_s, proposals.x, proposals.y, proposals.heading, cfg.num_scored_steps, cfg.dt_s
        )
        t4 = time.perf_counter()

        # 6. score, 7. select / emergency brake
        scores = score_proposals(rollout, forecast, context, self.scorer_config)
        best = scores.best
        t5 = time.perf_counter()
        brake = bool(scores.time_to_collision_s[best] <= cfg.emergency_ttc_s and v <= cfg.emergency_max_speed)
        traj = braking_trajectory(x, y, h, v, acc0, cfg) if brake else proposals.trajectory(best)
        report.update(
            {
                "time_ms.centerline": (t1 - t0) * 1e3,
                "time_ms.forecast": (t2 - t1) * 1e3,
                "time_ms.proposals": (t3 - t2) * 1e3,
                "time_ms.simulate": (t4 - t3) * 1e3,
                "time_ms.score": (t5 - t4) * 1e3,
                "emergency_brake": float(brake),
                "best_score": float(scores.total[best]),
                "num_objects": float(forecast.num_objects),
            }
        )
        self._report = report
        self.last_scores, self.last_proposals, self.last_rollout = scores, proposals, rollout
        return traj

    # ------------------------------------------------------------------------------------------------ helpers
    def _forecast(
        self,
        current_input: PlannerInput,
        centre: tuple[float, float],
        times: FloatArray,
        heading: float,
        params: VehicleParameters,
    ) -> ObjectForecast:
        assert self._init is not None
        cfg = self.config
        return step_forecast(
            self._init.map,
            self._init.route.on_route_lane_ids,
            current_input.agent_history,
            current_input.red_lights,
            EgoBox(centre[0], centre[1], heading, params.length, params.width),
            times,
            self._collided,
            ForecastSettings(
                radius=cfg.forecast_radius_m,
                max_vehicles=cfg.max_vehicles,
                max_pedestrians=cfg.max_pedestrians,
                max_bicycles=cfg.max_bicycles,
                max_static=cfg.max_static,
                red_light_depth=cfg.red_light_depth_m,
            ),
        )

    def _speed_limit(self, centerline: RoutePath, s: float) -> float:
        """[m/s] speed limit of the centreline lane at arc length s (fallback when unknown)."""
        assert self._init is not None
        graph = self._init.map
        ends = centerline.lane_end_s(graph)
        i = min(int(np.searchsorted(ends, s, side="right")), len(ends) - 1)
        limit = graph.speed_limit(centerline.lane_ids[i])
        return float(limit) if limit is not None else self.config.fallback_speed_limit
