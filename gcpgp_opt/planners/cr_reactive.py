"""``cr-reactive``: TUM's CommonRoad reactive planner (``commonroad-reactive-planner`` 2025.1, a sampling-based
Frenet planner), unmodified, behind our planner API. Install it with ``pip install gcpgp-opt[peers]`` (see
``docs/peers.md``); without it, building the planner raises :class:`~gcpgp_opt.planners.peers.PeerMissing`.

Every 0.1 s step:

1. (first step) Reference path: our route centreline (:func:`~gcpgp_opt.planners.centerline.route_centerline`,
   the PDM one: successors-only Dijkstra over on-route lanes), extended straight past both ends
   (:func:`extended_path`, ``path_extension_m``), handed to the peer's own
   ``create_coordinate_system`` (its default spline smoothing and resampling). The CommonRoad scene: the whole
   lane graph as a lanelet network (:mod:`gcpgp_opt.planners.cr_scene`) and the peer's road-boundary obstacle
   built from it once (``commonroad_dc`` ``create_road_boundary_obstacle``).
2. Obstacles: the agents observed now within ``obstacle_radius_m`` of the ego, predicted at constant velocity
   over the horizon (static / stopped agents as static obstacles) -> the peer's collision checker.
3. Initial state: our rear-axle pose, speed, acceleration, steering angle and yaw rate; the desired speed is
   the speed limit of the lane under the ego (``default_speed_mps`` where none).
4. ``ReactivePlanner.plan()`` with the peer's default configuration (``ReactivePlannerConfiguration()``: its
   cost function, 4 sampling levels, d in [-3, 3] m, t_min 0.4 s, kinematic checks) except the overrides in
   :data:`CONFIG_OVERRIDES` (documented there), on the peer's own collision checker behind :class:`SliceMemo`
   (each time slice computed once per step; the same answers).
5. Output: the peer's rear-axle states (0.1 s, 8 s) -> our :class:`Trajectory`; the simulator's LQR tracker
   follows it like every other planner's.

No solution (``plan()`` returns None, or the peer raises, e.g. the ego is outside its curvilinear frame): our
fallback is the previous plan shifted by 0.1 s with a 3 m/s^2 braking tail to 8 s (the simulator's own
fallback), or a 3 m/s^2 straight stop when there is none. The peer's own fallback (a standstill trajectory,
planned by the peer when the ego is stopped and no sample is feasible) is its normal output. A moving ego whose
current box already collides (:func:`starts_in_collision`) is a no-solution step found without calling
``plan()``. Step report: ``fallback.no_solution`` (``fallback.initial_collision`` of them: that case) /
``fallback.peer_error`` / ``fallback.no_reference`` (no route lane under the ego,
so no reference path; 0/1 each, summed by the benchmark), ``fallback.shifted_plan`` /
``fallback.stop`` (which of our fallbacks ran), ``time_ms.scene`` (obstacles -> CommonRoad) and
``time_ms.peer`` (the peer's ``reset`` + ``plan``), ``desired_speed``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gcpgp_opt.maps.builders import straight
from gcpgp_opt.planners.base import MIN_HORIZON_S, AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.planners.centerline import CenterlineError, RoutePath, route_centerline
from gcpgp_opt.planners.peers import require_peer
from gcpgp_opt.sim.simulator import _shifted_fallback, braking_trajectory
from gcpgp_opt.types import EgoStates, FloatArray, Trajectory, VehicleParameters, wrap_angle

CONFIG_OVERRIDES = {
    "planning.time_steps_computation": "80 (peer default 60 = 6 s; our planners must plan >= 8 s)",
    "debug.multiproc": "False (peer default True with 6 workers; the benchmark runs one planner per core)",
    "debug.logging_level": "ERROR (peer default INFO logs every sample level of every step)",
    "vehicle.*": "our ego's box and axles (peer default: BMW 320i, 4.51 m x 1.61 m)",
}
"""The only changes to the peer's default configuration, with the reason for each."""


@dataclass(frozen=True)
class CRReactiveConfig:
    """Adapter settings (the peer's own settings are its defaults, see :data:`CONFIG_OVERRIDES`).

    Attributes:
        horizon_steps: [-] peer planning steps of 0.1 s (80 = 8 s).
        obstacle_radius_m: [m] agents farther than this from the ego centre are not given to the peer.
        default_speed_mps: [m/s] desired speed where the lane has no speed limit.
        window_roadblocks: [-] roadblocks of the reference path (route window).
        path_step_m: [m] reference path vertex spacing before the peer's own resampling.
        path_extension_m: [m] straight extension of the reference path past its end (and a tenth of it before
            its start), along the end's heading: the peer's samples reach ``v * 8 s`` ahead, and one sample past
            the end of its curvilinear frame makes ``plan()`` raise (commonroad-clcs 2025.2 raises where the
            planner expects ``None``), which failed every step of a route that ends within reach.
    """

    horizon_steps: int = 80
    obstacle_radius_m: float = 100.0
    default_speed_mps: float = 10.0
    window_roadblocks: int = 30
    path_step_m: float = 0.5
    path_extension_m: float = 250.0

    def __post_init__(self) -> None:
        if self.horizon_steps * 0.1 < MIN_HORIZON_S - 1e-9:
            raise ValueError(f"CRReactiveConfig.horizon_steps must cover {MIN_HORIZON_S} s, got {self.horizon_steps}")
        for name in ("obstacle_radius_m", "default_speed_mps", "path_step_m", "path_extension_m"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"CRReactiveConfig.{name} must be positive and finite, got {v}")


def peer_config(params: VehicleParameters, horizon_steps: int) -> Any:
    """The peer's default ``ReactivePlannerConfiguration`` with :data:`CONFIG_OVERRIDES` applied."""
    from commonroad_rp.utility.config import ReactivePlannerConfiguration

    cfg = ReactivePlannerConfiguration()
    cfg.planning.time_steps_computation = int(horizon_steps)
    cfg.planning.planning_horizon = cfg.planning.dt * cfg.planning.time_steps_computation
    cfg.debug.multiproc = False
    cfg.debug.logging_level = "ERROR"
    veh = cfg.vehicle
    veh.length, veh.width = params.length, params.width
    veh.wb_rear_axle = params.rear_axle_to_center
    veh.wb_front_axle = params.wheel_base - params.rear_axle_to_center
    veh._update_computed_params()
    return cfg


class SliceMemo:
    """The peer's collision checker, each time slice computed once per step instead of once per pose checked.

    The peer's lazy check (``ReactivePlanner._check_collision_traj_sample``) asks ``time_slice(t)`` for every pose
    of every sample it tries, and a slice copies every object active at ``t`` (the road boundary alone is
    ~1500 rectangles on a synthetic junction: 0.5 ms; with 23 predicted agents 1.9 ms). A slice depends only on
    the checker's objects and ``t``, so the peer gets the same answers; adding an object drops the memo. Every
    other attribute is the wrapped ``pycrcc.CollisionChecker``'s.
    """

    def __init__(self, checker: Any) -> None:
        self._checker = checker
        self._slices: dict[int, Any] = {}

    def time_slice(self, time_step: int) -> Any:
        """The wrapped checker's ``time_slice(time_step)``, computed on the first call of this step."""
        if time_step not in self._slices:
            self._slices[time_step] = self._checker.time_slice(time_step)
        return self._slices[time_step]

    def add_collision_object(self, obj: Any) -> None:
        self._slices.clear()
        self._checker.add_collision_object(obj)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._checker, name)


def extended_path(points: FloatArray, ahead_m: float, behind_m: float, step_m: float) -> FloatArray:
    """(P', 2) [m] the polyline ``points`` with straight pieces of ``ahead_m`` past its last vertex and
    ``behind_m`` before its first, along the end segments' directions, vertices ``step_m`` apart."""

    def piece(anchor: FloatArray, toward: FloatArray, length: float) -> FloatArray:
        u = (anchor - toward) / max(float(np.hypot(*(anchor - toward))), 1e-9)
        return straight(anchor, anchor + length * u, step_m)[1:]

    return np.concatenate([piece(points[0], points[1], behind_m)[::-1], points, piece(points[-1], points[-2], ahead_m)])


PEER_STANDSTILL_MPS = 0.05
"""[m/s] at or below this initial speed the peer plans a standstill when no sample is feasible (its ``plan()``)."""


def starts_in_collision(planner: Any) -> bool:
    """True when the peer's ``plan()`` cannot return a trajectory because its initial pose already collides.

    Every sample the peer draws starts at its initial state, and its collision check of a sample stops at the
    first colliding pose; a moving ego (above :data:`PEER_STANDSTILL_MPS`) whose current box (the peer's
    vehicle box at its rear-axle state) is in collision therefore makes every sample of every level infeasible
    and ``plan()`` return None, after kinematic checks of all ~12,000 samples (30 s on a recorded highway ego
    whose box starts about 0.3 m over the mapped road edge). This answers the same without them.
    """
    import commonroad_dc.pycrcc as pycrcc

    x0, veh = planner.x_0, planner.vehicle_params
    if x0.velocity <= PEER_STANDSTILL_MPS:
        return False
    h = float(x0.orientation)
    cx = float(x0.position[0]) + veh.wb_rear_axle * np.cos(h)
    cy = float(x0.position[1]) + veh.wb_rear_axle * np.sin(h)
    box = pycrcc.RectOBB(0.5 * veh.length, 0.5 * veh.width, h, cx, cy)
    return bool(planner.collision_checker.time_slice(x0.time_step).collide(box))


def _rp_state(ego: EgoStates) -> Any:
    """Our current ego state (rear axle) as the peer's initial state (time step 0)."""
    from commonroad_rp.state import ReactivePlannerState

    return ReactivePlannerState(
        time_step=0,
        position=np.array([float(ego.x[0]), float(ego.y[0])]),
        orientation=float(ego.heading[0]),
        velocity=max(float(ego.velocity[0]), 0.0),
        acceleration=float(ego.acceleration[0]),
        steering_angle=float(ego.steering_angle[0]),
        yaw_rate=float(ego.yaw_rate[0]),
    )


def trajectory_from_states(states: list[Any], dt: float) -> Trajectory:
    """The peer's output states (rear axle, ``dt`` [s] apart, the first = now) as our :class:`Trajectory`."""
    xy = np.array([np.asarray(s.position, float)[:2] for s in states])
    return Trajectory(
        time_s=np.arange(len(states), dtype=np.float64) * dt,
        x=xy[:, 0],
        y=xy[:, 1],
        heading=wrap_angle(np.array([float(s.orientation) for s in states])),
        velocity=np.array([float(s.velocity) for s in states]),
        acceleration=np.array([float(getattr(s, "acceleration", 0.0) or 0.0) for s in states]),
    )


class CRReactivePlanner(AbstractPlanner):
    """The CommonRoad reactive planner behind our API (module docstring)."""

    name = "cr-reactive"

    def __init__(self, config: CRReactiveConfig | None = None, **options: Any) -> None:
        require_peer("cr-reactive", "commonroad_rp", "commonroad-reactive-planner")
        base = config or CRReactiveConfig()
        self.config = replace(base, **options) if options else base
        self._init: PlannerInitialization | None = None
        self._scene: dict[str, Any] = {}
        self._reference: RoutePath | None = None
        self._planner: Any = None
        self._previous: Trajectory | None = None
        self._report: dict[str, float] = {}

    def initialize(self, initialization: PlannerInitialization) -> None:
        from gcpgp_opt.planners.cr_scene import lanelet_network

        self._init = initialization
        self._scene = {"map": lanelet_network(initialization.map)}
        self._reference = None
        self._planner = None
        self._previous = None

    def step_report(self) -> dict[str, float]:
        return dict(self._report)

    # ------------------------------------------------------------------------------------------------ step
    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        if self._init is None:
            raise RuntimeError("CRReactivePlanner.initialize must be called before planning")
        ego = current_input.ego_state
        t0 = time.perf_counter()
        scenario, desired = self._step_scenario(current_input)
        t1 = time.perf_counter()
        traj, outcome = self._plan(scenario, ego, desired)
        t2 = time.perf_counter()
        self._report = {
            "fallback.no_solution": float(outcome in ("no_solution", "initial_collision")),
            "fallback.initial_collision": float(outcome == "initial_collision"),
            "fallback.peer_error": float(outcome == "peer_error"),
            "fallback.no_reference": float(outcome == "no_reference"),
            "time_ms.scene": (t1 - t0) * 1e3,
            "time_ms.peer": (t2 - t1) * 1e3,
            "desired_speed": desired,
        }
        if traj is None:
            traj = self._fallback(ego)
        self._previous = traj
        return traj

    def _step_scenario(self, current_input: PlannerInput) -> tuple[Any, float]:
        """This step's CommonRoad scenario (lanelets + obstacles) and the desired speed [m/s]."""
        from commonroad.scenario.scenario import Scenario

        from gcpgp_opt.planners.cr_scene import obstacles

        assert self._init is not None
        cr_map = self._scene["map"]
        ego = current_input.ego_state
        params = self._init.ego_params
        h = float(ego.heading[0])
        center = (
            float(ego.x[0]) + params.rear_axle_to_center * np.cos(h),
            float(ego.y[0]) + params.rear_axle_to_center * np.sin(h),
        )
        scenario = Scenario(self._init.dt)
        scenario.add_objects(cr_map.network)
        obs = obstacles(
            current_input.agent_history,
            center,
            self.config.obstacle_radius_m,
            self.config.horizon_steps,
            self._init.dt,
            cr_map.next_free_id + 1,
        )
        if obs:
            scenario.add_objects(obs)
        return scenario, self._desired_speed(center, h)

    def _desired_speed(self, center: tuple[float, float], heading: float) -> float:
        assert self._init is not None
        graph = self._init.map
        try:
            limit = graph.speed_limit(graph.nearest_lane(center, heading=heading))
        except (LookupError, ValueError):
            limit = None
        return float(limit) if limit is not None and limit > 0 else self.config.default_speed_mps

    def _plan(self, scenario: Any, ego: EgoStates, desired: float) -> tuple[Trajectory | None, str]:
        """(trajectory, "ok") or (None, "no_solution" | "initial_collision" | "peer_error" | "no_reference")."""
        try:
            planner = self._peer(scenario, ego, desired)
            planner.set_collision_checker(scenario, road_boundary_obstacle=self._scene["boundary"])
            planner.reset(
                initial_state_cart=_rp_state(ego),
                collision_checker=SliceMemo(planner.collision_checker),
                coordinate_system=planner.coordinate_system,
            )
            planner.set_desired_velocity(desired_velocity=desired, current_speed=max(float(ego.velocity[0]), 0.0))
            if starts_in_collision(planner):
                return None, "initial_collision"
            result = planner.plan()
        except CenterlineError:  # no route lane under the ego: no reference path to give the peer
            return None, "no_reference"
        except Exception:  # the peer's own errors (e.g. ego outside its curvilinear frame): count, fall back
            return None, "peer_error"
        if result is None:
            return None, "no_solution"
        traj = trajectory_from_states(list(result[0].state_list), self._init.dt if self._init else 0.1)
        if traj.duration_s < MIN_HORIZON_S - 1e-6 or not traj.is_finite():
            return None, "no_solution"
        return traj, "ok"

    def _peer(self, scenario: Any, ego: EgoStates, desired: float) -> Any:
        """The peer planner, built on the first step (reference path, road boundary, configuration)."""
        if self._planner is not None:
            return self._planner
        from commonroad_dc.boundary.boundary import create_road_boundary_obstacle
        from commonroad_rp.reactive_planner import ReactivePlanner
        from commonroad_rp.utility.utils_coordinate_system import create_coordinate_system

        from gcpgp_opt.planners.cr_scene import planning_problem

        assert self._init is not None
        init, cfg = self._init, self.config
        x, y, h = float(ego.x[0]), float(ego.y[0]), float(ego.heading[0])
        if self._reference is None:
            self._reference = route_centerline(
                init.map, init.route, (x, y), h, window_roadblocks=cfg.window_roadblocks, step=cfg.path_step_m
            )
        d = init.ego_params.rear_axle_to_center
        pp = planning_problem(
            self._scene["map"].next_free_id,
            (x + d * np.cos(h), y + d * np.sin(h)),
            h,
            float(ego.velocity[0]),
            float(ego.acceleration[0]),
            init.mission_goal,
            desired,
        )
        rp_cfg = peer_config(init.ego_params, cfg.horizon_steps)
        rp_cfg.update(scenario=scenario, planning_problem=pp)
        _, self._scene["boundary"] = create_road_boundary_obstacle(scenario)
        planner = ReactivePlanner(rp_cfg)
        with np.errstate(divide="ignore", invalid="ignore"):  # the peer's curvature division on straight paths
            ext = cfg.path_extension_m
            co = create_coordinate_system(extended_path(self._reference.points, ext, 0.1 * ext, cfg.path_step_m))
        planner.set_reference_path(coordinate_system=co)
        self._planner = planner
        return planner

    def _fallback(self, ego: EgoStates) -> Trajectory:
        """Our fallback (module docstring); counts which one ran in the step report."""
        assert self._init is not None
        dt = self._init.dt
        shifted = None if self._previous is None else _shifted_fallback(self._previous, dt, dt, 1.0)
        self._report["fallback.shifted_plan"] = float(shifted is not None)
        self._report["fallback.stop"] = float(shifted is None)
        if shifted is not None:
            return shifted
        return braking_trajectory(
            float(ego.x[0]), float(ego.y[0]), float(ego.heading[0]), float(ego.velocity[0]), dt=dt
        )


def make_cr_reactive(**options: Any) -> CRReactivePlanner:
    """Registry factory: ``CRReactivePlanner`` with :class:`CRReactiveConfig` options."""
    return CRReactivePlanner(**options)
