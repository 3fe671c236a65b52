"""``cr-idm``: TUM's CommonRoad IDM planner (``commonroad-idm-planner`` 0.2.1: a path-velocity decomposition, the
Intelligent Driver Model along a fixed reference path), unmodified, behind our planner API. Install it with
``pip install gcpgp-opt[peers]`` (see ``docs/peers.md``); without it, building the planner raises
:class:`~gcpgp_opt.planners.peers.PeerMissing`.

Every 0.1 s step:

1. (first step) Reference path: our route centreline, extended straight past both ends
   (:func:`~gcpgp_opt.planners.cr_peer.extended_path`), vertices ``path_step_m`` apart; each step the peer gets
   the part around the ego (``window_behind_m`` / ``window_margin_m``) as its ``IDMPath``
   (``IDMPathFactory.generate_idm_path_from_np_2d_positional_array``: arc length, orientation, curvature).
2. The CommonRoad scenario: the lane graph's lanelets and the agents observed now within ``obstacle_radius_m``,
   predicted at constant velocity. Stopped agents are dynamic obstacles standing still (the peer, at its
   default ``ignore_static_obstacles=True``, drives through static obstacles; a car queued at a junction is
   traffic, not a parked object); only ``AgentType.STATIC`` objects are static.
3. A planning problem at the ego's box centre (:func:`~gcpgp_opt.planners.cr_scene.planning_problem`), the
   peer's default ``IDMConfig`` with the overrides in :data:`CONFIG_OVERRIDES`, and the peer's plan over its
   default horizon (10 steps = 1 s: the lead-vehicle search and the IDM integration).
4. Output: the peer's box-centre states (0.1 s apart, on the reference path) -> our rear-axle
   :class:`Trajectory`, continued to 8 s (the harness's minimum) along the reference path at the last
   planned speed. The simulator's LQR tracker looks 1 s ahead, so it follows the peer's own states only.

A step where the peer raises or returns non-finite states (its follow mode divides by the gap to the lead,
which can reach zero) gets our fallback (the previous plan shifted, or a stop) and is counted
(:class:`~gcpgp_opt.planners.cr_peer.CommonRoadPeer`). The IDM has no feasibility or collision check of its own.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gcpgp_opt.maps.lane_graph import polyline_arclength
from gcpgp_opt.planners.base import MIN_HORIZON_S, PlannerInitialization
from gcpgp_opt.planners.centerline import CenterlineError
from gcpgp_opt.planners.cr_peer import CommonRoadPeer, PeerAdapterConfig, trajectory_from_states
from gcpgp_opt.planners.peers import require_peer
from gcpgp_opt.types import EgoStates, FloatArray, Trajectory, VehicleParameters, wrap_angle

CONFIG_OVERRIDES = {
    "v_desired": "the desired speed: the speed limit of the lane under the ego (peer default 30 m/s)",
    "vehicle_length, vehicle_width": "our ego's box (peer default 5 m x 1.8 m; only the peer's own collision "
    "report reads them)",
}
"""The only changes to the peer's default configuration (``IDMConfigFactory.generate_default_config()``)."""

PEER_HORIZON_S = 1.0
"""[s] the peer's default planning horizon (``planning_horizon`` 10 steps of 0.1 s), kept."""


@dataclass(frozen=True)
class CRIDMConfig(PeerAdapterConfig):
    """``cr-idm`` adapter settings (:class:`~gcpgp_opt.planners.cr_peer.PeerAdapterConfig`).

    The peer places every planned state on the nearest reference-path vertex, so the vertex spacing
    ``path_step_m`` is the plan's position resolution: a step (``v * 0.11 s``, eleven 0.01 s Euler sub-steps)
    shorter than half of it leaves the state on the same vertex (with 1 m, the route planner's default spacing,
    every step below 4.5 m/s). 0.1 m keeps that below 0.45 m/s.

    Attributes (beside the shared ones):
        window_behind_m: [m] reference path kept behind the ego centre each step.
        window_margin_m: [m] reference path kept ahead beyond ``max(v, desired) * 1 s`` (the peer's horizon):
            the lead-vehicle search range. The peer's step time grows with the path's vertex count (it looks up
            the lanelet under every vertex for its speed limits), so each step gets this part of the path.
    """

    path_step_m: float = 0.1
    window_behind_m: float = 10.0
    window_margin_m: float = 100.0

    def __post_init__(self) -> None:
        super().__post_init__()
        for field in ("window_behind_m", "window_margin_m"):
            v = getattr(self, field)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"CRIDMConfig.{field} must be finite and >= 0, got {v}")


def idm_config(params: VehicleParameters, desired_speed: float) -> Any:
    """The peer's default ``IDMConfig`` with :data:`CONFIG_OVERRIDES` applied."""
    from commonroad_idm_planner.configuration.planner_config import IDMConfigFactory

    return replace(
        IDMConfigFactory.generate_default_config(),
        v_desired=float(desired_speed),
        vehicle_length=float(params.length),
        vehicle_width=float(params.width),
    )


def continued_along(
    points: FloatArray, traj_xy: FloatArray, speed: float, dt: float, num_steps: int
) -> tuple[FloatArray, FloatArray]:
    """The ``num_steps`` positions (K, 2) [m] and headings (K,) [rad] after ``traj_xy``'s last one, ``dt`` [s]
    apart at ``speed`` [m/s] (clipped at 0) along the polyline ``points`` (P, 2), from the vertex nearest to it
    (clamped at the polyline's end)."""
    s = polyline_arclength(points)
    i = int(np.argmin(np.hypot(points[:, 0] - traj_xy[-1, 0], points[:, 1] - traj_xy[-1, 1])))
    sq = np.minimum(s[i] + max(speed, 0.0) * dt * np.arange(1, num_steps + 1), s[-1])
    seg = np.diff(points, axis=0)
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    k = np.clip(np.searchsorted(s, sq, side="right") - 1, 0, len(seg) - 1)
    xy = np.stack([np.interp(sq, s, points[:, 0]), np.interp(sq, s, points[:, 1])], axis=-1)
    return xy, heading[k]


@contextmanager
def root_logging_kept() -> Iterator[None]:
    """Undo what the peer's planner constructor does to the root logger (``logging.basicConfig``)."""
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    try:
        yield
    finally:
        root.handlers[:] = handlers
        root.setLevel(level)


class CRIDMPlanner(CommonRoadPeer):
    """The CommonRoad IDM planner behind our API (module docstring)."""

    name = "cr-idm"
    config_class = CRIDMConfig
    static_speed_mps = 0.0

    config: CRIDMConfig

    def __init__(self, config: CRIDMConfig | None = None, **options: Any) -> None:
        require_peer("cr-idm", "commonroad_idm_planner", "commonroad-idm-planner")
        super().__init__(config, **options)
        self._points: FloatArray | None = None
        self._planner: Any = None
        self._live: Any = None

    def initialize(self, initialization: PlannerInitialization) -> None:
        super().initialize(initialization)
        self._points = None
        self._planner = None
        self._live = None

    def _plan(self, scenario: Any, ego: EgoStates, desired: float) -> tuple[Trajectory | None, str]:
        """(trajectory, "ok") or (None, "no_solution" | "peer_error" | "no_reference")."""
        assert self._init is not None
        init = self._init
        try:
            path = self._idm_path(ego, desired)
            pp = self._planning_problem(ego, desired)
            cfg = idm_config(init.ego_params, desired)
            with warnings.catch_warnings(), np.errstate(all="ignore"):  # its divisions by a zero gap
                warnings.simplefilter("ignore", RuntimeWarning)
                states = list(self._peer_plan(scenario, pp, cfg, path).state_list)
        except CenterlineError:  # no route lane under the ego: no reference path to give the peer
            return None, "no_reference"
        except Exception:  # the peer's own errors: count, fall back
            return None, "peer_error"
        traj = self._to_trajectory(states)
        if traj is None or traj.duration_s < MIN_HORIZON_S - 1e-6:
            return None, "no_solution"
        return traj, "ok"

    def _to_trajectory(self, states: list[Any]) -> Trajectory | None:
        """The peer's box-centre states continued to ``horizon_steps`` (module docstring) as our rear-axle
        trajectory; None when a state is not finite."""
        assert self._init is not None and self._points is not None
        dt, d = self._init.dt, self._init.ego_params.rear_axle_to_center
        peer = trajectory_from_states(states, dt)  # centre poses for now
        if len(states) < 2 or not peer.is_finite():
            return None
        k = self.config.horizon_steps + 1 - len(states)
        v_end = float(peer.velocity[-1])
        xy, heading = continued_along(self._points, peer.xy(), v_end, dt, max(k, 0))
        x = np.concatenate([peer.x, xy[:, 0]])
        y = np.concatenate([peer.y, xy[:, 1]])
        h = np.concatenate([peer.heading, wrap_angle(heading)])
        return Trajectory(
            time_s=np.arange(len(x), dtype=np.float64) * dt,
            x=x - d * np.cos(h),
            y=y - d * np.sin(h),
            heading=h,
            velocity=np.concatenate([peer.velocity, np.full(len(xy), max(v_end, 0.0))]),
            acceleration=np.concatenate([peer.acceleration, np.zeros(len(xy))]),
        )

    def _peer_plan(self, scenario: Any, pp: Any, cfg: Any, path: Any) -> Any:
        """The peer's plan of this step: its planner is built on the first step and then re-planned with the
        public ``update_config`` / ``re_plan`` on the same scenario object, whose obstacles are replaced by this
        step's. (The constructor also builds a collision checker with the road boundary, 0.3-0.5 s a step on a
        junction, which only the peer's ``check_collision`` reads; the plans are the same as a new planner's.)"""
        from commonroad_idm_planner.idm_planner import IDMPlanner

        if self._planner is None:
            with root_logging_kept():
                self._planner = IDMPlanner(scenario, pp, cfg, path, logging_level=logging.ERROR)
            self._live = scenario
            return self._planner.plan()
        live = self._live
        live.remove_obstacle(list(live.obstacles))
        if scenario.obstacles:
            live.add_objects(list(scenario.obstacles))
        self._planner.update_config(cfg)
        return self._planner.re_plan(pp, path)

    def _idm_path(self, ego: EgoStates, desired: float) -> Any:
        """The peer's ``IDMPath`` of this step: our extended route centreline (built on the first step) from
        ``window_behind_m`` behind the ego centre to ``max(v, desired) * 1 s + window_margin_m`` ahead."""
        from commonroad_idm_planner.idm_path import IDMPathFactory

        if self._points is None:
            self._points = self._reference_points(ego)
        cfg, pts = self.config, self._points
        cx, cy = self._center(ego)
        i = int(np.argmin(np.hypot(pts[:, 0] - cx, pts[:, 1] - cy)))
        ahead = max(float(ego.velocity[0]), desired) * PEER_HORIZON_S + cfg.window_margin_m
        lo = max(i - int(round(cfg.window_behind_m / cfg.path_step_m)), 0)
        hi = min(i + int(round(ahead / cfg.path_step_m)) + 1, len(pts))
        return IDMPathFactory.generate_idm_path_from_np_2d_positional_array(pts[lo:hi])


def make_cr_idm(**options: Any) -> CRIDMPlanner:
    """Registry factory: ``CRIDMPlanner`` with :class:`CRIDMConfig` options."""
    return CRIDMPlanner(**options)
