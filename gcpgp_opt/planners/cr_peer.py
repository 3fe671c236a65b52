"""What the CommonRoad peer adapters (``cr-reactive``, ``cr-idm``) share: their settings, the reference path,
the step's CommonRoad scenario, the desired speed, our fallback and the step report.

A peer adapter subclasses :class:`CommonRoadPeer` and implements ``_plan(scenario, ego, desired)``, which returns
``(trajectory, "ok")`` or ``(None, outcome)`` with ``outcome`` one of :data:`OUTCOMES`. Every 0.1 s step:

1. The CommonRoad scenario: the whole lane graph as a lanelet network (built once per scenario,
   :mod:`gcpgp_opt.planners.cr_scene`) and the agents observed now within ``obstacle_radius_m`` of the ego,
   predicted at constant velocity over the horizon.
2. The desired speed: the speed limit of the lane under the ego (``default_speed_mps`` where none).
3. The peer plans (``_plan``).
4. No trajectory: our fallback, the previous plan shifted by 0.1 s with a 3 m/s^2 braking tail to 8 s (the
   simulator's own fallback for a failed step), or a 3 m/s^2 straight stop when there is no previous plan.

Step report: ``fallback.no_solution`` (``fallback.initial_collision`` of them: the ego's box already collides),
``fallback.peer_error`` (the peer raised), ``fallback.no_reference`` (no route lane under the ego, so no
reference path), 0/1 each and summed by the benchmark; ``fallback.shifted_plan`` / ``fallback.stop`` (which of
our fallbacks ran); ``time_ms.scene`` (obstacles -> CommonRoad), ``time_ms.peer`` (``_plan``) and
``desired_speed`` [m/s].
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gcpgp_opt.maps.builders import straight
from gcpgp_opt.maps.lane_graph import resample_polyline
from gcpgp_opt.planners.base import MIN_HORIZON_S, AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.planners.centerline import RoutePath, route_centerline
from gcpgp_opt.planners.cr_scene import STATIC_SPEED_MPS
from gcpgp_opt.sim.simulator import _shifted_fallback, braking_trajectory
from gcpgp_opt.types import EgoStates, FloatArray, Trajectory, wrap_angle

OUTCOMES = ("ok", "no_solution", "initial_collision", "peer_error", "no_reference")
"""What ``_plan`` may return beside its trajectory (:class:`CommonRoadPeer`)."""


@dataclass(frozen=True)
class PeerAdapterConfig:
    """Adapter settings of a CommonRoad peer (the peer's own settings are its defaults, see each adapter's
    ``CONFIG_OVERRIDES``).

    Attributes:
        horizon_steps: [-] peer planning steps of 0.1 s (80 = 8 s).
        obstacle_radius_m: [m] agents farther than this from the ego centre are not given to the peer.
        default_speed_mps: [m/s] desired speed where the lane has no speed limit.
        window_roadblocks: [-] roadblocks of the reference path (route window).
        path_step_m: [m] reference path vertex spacing before the peer's own processing.
        path_extension_m: [m] straight extension of the reference path past its end (and a tenth of it before
            its start), along the end's heading: a peer plans up to ``v * 8 s`` ahead, and recorded routes end
            within that reach.
    """

    horizon_steps: int = 80
    obstacle_radius_m: float = 100.0
    default_speed_mps: float = 10.0
    window_roadblocks: int = 30
    path_step_m: float = 0.5
    path_extension_m: float = 250.0

    def __post_init__(self) -> None:
        name = type(self).__name__
        if self.horizon_steps * 0.1 < MIN_HORIZON_S - 1e-9:
            raise ValueError(f"{name}.horizon_steps must cover {MIN_HORIZON_S} s, got {self.horizon_steps}")
        for field in ("obstacle_radius_m", "default_speed_mps", "path_step_m", "path_extension_m"):
            v = getattr(self, field)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"{name}.{field} must be positive and finite, got {v}")


def extended_path(points: FloatArray, ahead_m: float, behind_m: float, step_m: float) -> FloatArray:
    """(P', 2) [m] the polyline ``points`` with straight pieces of ``ahead_m`` past its last vertex and
    ``behind_m`` before its first, along the end segments' directions, vertices ``step_m`` apart."""

    def piece(anchor: FloatArray, toward: FloatArray, length: float) -> FloatArray:
        u = (anchor - toward) / max(float(np.hypot(*(anchor - toward))), 1e-9)
        return straight(anchor, anchor + length * u, step_m)[1:]

    return np.concatenate([piece(points[0], points[1], behind_m)[::-1], points, piece(points[-1], points[-2], ahead_m)])


def route_planner_smoothing(points: FloatArray, step_m: float) -> FloatArray:
    """(P', 2) [m] a polyline processed as ``commonroad-route-planner`` processes its reference paths (its own
    functions: resampled to 2 m, duplicate points removed, 4 rounds of Chaikin corner cutting), then resampled
    to vertices ``step_m`` apart. Recorded lane centrelines have sharp corners (dev ego USA_Lanker-2_1_T-1_281:
    about 80 deg within 3 m), and the curvilinear frame the reactive planner builds narrows its lateral domain
    on the inside of the sharpest turn along the whole path; below its 3 m lateral samples, every ``plan()``
    raised. Corners sharper than about 76 deg at 0.5 m vertices still do so after this smoothing.
    """
    from commonroad_route_planner.utility.polyline_operations import polyline_operations as pops
    from commonroad_route_planner.utility.route_util import chaikins_corner_cutting

    path = pops.remove_duplicate_points(pops.sample_polyline(np.asarray(points, np.float64), step=2))
    return resample_polyline(chaikins_corner_cutting(path), step_m)


def trajectory_from_states(states: list[Any], dt: float) -> Trajectory:
    """A peer's output states (``dt`` [s] apart, the first = now) as our :class:`Trajectory` (same poses)."""
    xy = np.array([np.asarray(s.position, float)[:2] for s in states])
    return Trajectory(
        time_s=np.arange(len(states), dtype=np.float64) * dt,
        x=xy[:, 0],
        y=xy[:, 1],
        heading=wrap_angle(np.array([float(s.orientation) for s in states])),
        velocity=np.array([float(s.velocity) for s in states]),
        acceleration=np.array([float(getattr(s, "acceleration", 0.0) or 0.0) for s in states]),
    )


class CommonRoadPeer(AbstractPlanner):
    """A CommonRoad peer behind our API (module docstring); subclasses implement ``_plan``."""

    config_class: type[PeerAdapterConfig] = PeerAdapterConfig
    static_speed_mps: float = STATIC_SPEED_MPS
    """[m/s] agents slower than this are given to the peer as static obstacles."""

    def __init__(self, config: PeerAdapterConfig | None = None, **options: Any) -> None:
        base = config or self.config_class()
        self.config = replace(base, **options) if options else base
        self._init: PlannerInitialization | None = None
        self._scene: dict[str, Any] = {}
        self._reference: RoutePath | None = None
        self._previous: Trajectory | None = None
        self._report: dict[str, float] = {}

    def initialize(self, initialization: PlannerInitialization) -> None:
        from gcpgp_opt.planners.cr_scene import lanelet_network

        self._init = initialization
        self._scene = {"map": lanelet_network(initialization.map)}
        self._reference = None
        self._previous = None

    def step_report(self) -> dict[str, float]:
        return dict(self._report)

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        if self._init is None:
            raise RuntimeError(f"{type(self).__name__}.initialize must be called before planning")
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

    def _plan(self, scenario: Any, ego: EgoStates, desired: float) -> tuple[Trajectory | None, str]:
        raise NotImplementedError

    def _center(self, ego: EgoStates) -> tuple[float, float]:
        """[m] the ego's box centre now."""
        assert self._init is not None
        d, h = self._init.ego_params.rear_axle_to_center, float(ego.heading[0])
        return float(ego.x[0]) + d * np.cos(h), float(ego.y[0]) + d * np.sin(h)

    def _planning_problem(self, ego: EgoStates, desired: float) -> Any:
        """The ego's CommonRoad planning problem now (:func:`~gcpgp_opt.planners.cr_scene.planning_problem`)."""
        from gcpgp_opt.planners.cr_scene import planning_problem

        assert self._init is not None
        return planning_problem(
            self._scene["map"].next_free_id,
            self._center(ego),
            float(ego.heading[0]),
            float(ego.velocity[0]),
            float(ego.acceleration[0]),
            self._init.mission_goal,
            desired,
        )

    def _step_scenario(self, current_input: PlannerInput) -> tuple[Any, float]:
        """This step's CommonRoad scenario (lanelets + obstacles) and the desired speed [m/s]."""
        from commonroad.scenario.scenario import Scenario

        from gcpgp_opt.planners.cr_scene import obstacles

        assert self._init is not None
        cr_map = self._scene["map"]
        center = self._center(current_input.ego_state)
        scenario = Scenario(self._init.dt)
        scenario.add_objects(cr_map.network)
        obs = obstacles(
            current_input.agent_history,
            center,
            self.config.obstacle_radius_m,
            self.config.horizon_steps,
            self._init.dt,
            cr_map.next_free_id + 1,
            static_speed_mps=self.static_speed_mps,
        )
        if obs:
            scenario.add_objects(obs)
        return scenario, self._desired_speed(center, float(current_input.ego_state.heading[0]))

    def _desired_speed(self, center: tuple[float, float], heading: float) -> float:
        assert self._init is not None
        graph = self._init.map
        try:
            limit = graph.speed_limit(graph.nearest_lane(center, heading=heading))
        except (LookupError, ValueError):
            limit = None
        return float(limit) if limit is not None and limit > 0 else self.config.default_speed_mps

    def _reference_points(self, ego: EgoStates) -> FloatArray:
        """(P, 2) [m] our route centreline from the ego's first pose, smoothed as the CommonRoad route planner
        smooths its paths (:func:`route_planner_smoothing`) and extended (:func:`extended_path`).

        Raises :class:`~gcpgp_opt.planners.centerline.CenterlineError` when no route lane is under the ego.
        """
        assert self._init is not None
        init, cfg = self._init, self.config
        if self._reference is None:
            pose = (float(ego.x[0]), float(ego.y[0]))
            self._reference = route_centerline(
                init.map,
                init.route,
                pose,
                float(ego.heading[0]),
                window_roadblocks=cfg.window_roadblocks,
                step=cfg.path_step_m,
            )
        ext = cfg.path_extension_m
        smooth = route_planner_smoothing(self._reference.points, cfg.path_step_m)
        return extended_path(smooth, ext, 0.1 * ext, cfg.path_step_m)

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
