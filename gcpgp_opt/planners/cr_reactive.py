"""``cr-reactive``: TUM's CommonRoad reactive planner (``commonroad-reactive-planner`` 2025.1, a sampling-based
Frenet planner), unmodified, behind our planner API. Install it with ``pip install gcpgp-opt[peers]`` (see
``docs/peers.md``); without it, building the planner raises :class:`~gcpgp_opt.planners.peers.PeerMissing`.

Every 0.1 s step:

1. (first step) Reference path: our route centreline (:func:`~gcpgp_opt.planners.centerline.route_centerline`,
   the PDM one: successors-only Dijkstra over on-route lanes), extended straight past both ends
   (:func:`~gcpgp_opt.planners.cr_peer.extended_path`, ``path_extension_m``), handed to the peer's own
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
fallback and the step report of :class:`~gcpgp_opt.planners.cr_peer.CommonRoadPeer`. The peer's own fallback
(a standstill trajectory, planned by the peer when the ego is stopped and no sample is feasible) is its normal
output. A moving ego whose current box already collides (:func:`starts_in_collision`) is a no-solution step
found without calling ``plan()`` (``fallback.initial_collision``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gcpgp_opt.planners.base import MIN_HORIZON_S, PlannerInitialization
from gcpgp_opt.planners.centerline import CenterlineError
from gcpgp_opt.planners.cr_peer import CommonRoadPeer, PeerAdapterConfig, trajectory_from_states
from gcpgp_opt.planners.peers import require_peer
from gcpgp_opt.types import EgoStates, Trajectory, VehicleParameters

CONFIG_OVERRIDES = {
    "planning.time_steps_computation": "80 (peer default 60 = 6 s; our planners must plan >= 8 s)",
    "debug.multiproc": "False (peer default True with 6 workers; the benchmark runs one planner per core)",
    "debug.logging_level": "ERROR (peer default INFO logs every sample level of every step)",
    "vehicle.*": "our ego's box and axles (peer default: BMW 320i, 4.51 m x 1.61 m)",
}
"""The only changes to the peer's default configuration, with the reason for each."""


@dataclass(frozen=True)
class CRReactiveConfig(PeerAdapterConfig):
    """``cr-reactive`` adapter settings: :class:`~gcpgp_opt.planners.cr_peer.PeerAdapterConfig` (the peer's own
    settings are its defaults, see :data:`CONFIG_OVERRIDES`). The reference path's straight extension matters
    here: one sample past the end of the peer's curvilinear frame makes ``plan()`` raise (commonroad-clcs 2025.2
    raises where the planner expects ``None``), which failed every step of a route that ends within reach."""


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


class CRReactivePlanner(CommonRoadPeer):
    """The CommonRoad reactive planner behind our API (module docstring)."""

    name = "cr-reactive"
    config_class = CRReactiveConfig

    def __init__(self, config: CRReactiveConfig | None = None, **options: Any) -> None:
        require_peer("cr-reactive", "commonroad_rp", "commonroad-reactive-planner")
        super().__init__(config, **options)
        self._planner: Any = None

    def initialize(self, initialization: PlannerInitialization) -> None:
        super().initialize(initialization)
        self._planner = None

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

        assert self._init is not None
        init = self._init
        points = self._reference_points(ego)
        pp = self._planning_problem(ego, desired)
        rp_cfg = peer_config(init.ego_params, self.config.horizon_steps)
        rp_cfg.update(scenario=scenario, planning_problem=pp)
        _, self._scene["boundary"] = create_road_boundary_obstacle(scenario)
        planner = ReactivePlanner(rp_cfg)
        with np.errstate(divide="ignore", invalid="ignore"):  # the peer's curvature division on straight paths
            co = create_coordinate_system(points)
        planner.set_reference_path(coordinate_system=co)
        self._planner = planner
        return planner


def make_cr_reactive(**options: Any) -> CRReactivePlanner:
    """Registry factory: ``CRReactivePlanner`` with :class:`CRReactiveConfig` options."""
    return CRReactivePlanner(**options)
