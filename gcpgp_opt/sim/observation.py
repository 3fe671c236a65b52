"""Agent observations of the simulation: log replay (non-reactive) and IDM agents (reactive).

Every observation reports the scenario's tracks, in the scenario's order, one sample at a time
(:class:`~gcpgp_opt.types.AgentTracks` with T = 1); a track absent at an iteration has ``valid = False``.
Lifecycle: :meth:`AbstractObservation.reset` before iteration 0, :meth:`AbstractObservation.observe` at
iteration i, :meth:`AbstractObservation.update` to advance from iteration i to i + 1 (given the ego state
at i, as nuPlan's ``update_observation`` sees the history buffer before the new ego state is appended).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry.base import BaseGeometry
from shapely.strtree import STRtree

from gcpgp_opt.maps.lane_graph import LaneGraph, polyline_arclength
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.sim.idm import IDMParameters, idm_acceleration
from gcpgp_opt.types import AgentTracks, AgentType, EgoStates, FloatArray, TrafficLightStatus, wrap_angle


class AbstractObservation(abc.ABC):
    """Source of the agents the planner sees."""

    @abc.abstractmethod
    def reset(self) -> None:
        """Prepare iteration 0."""

    @abc.abstractmethod
    def observe(self, iteration: int) -> AgentTracks:
        """(N, 1) tracks at ``iteration``."""

    @abc.abstractmethod
    def update(self, iteration: int, ego_state: EgoStates) -> None:
        """Advance from ``iteration`` to ``iteration + 1``; ``ego_state`` (1,) is the ego at ``iteration``."""


class LogReplayObservation(AbstractObservation):
    """nuPlan's ``TracksObservation``: every object exactly as logged."""

    def __init__(self, scenario: Scenario) -> None:
        self._scenario = scenario

    def reset(self) -> None:
        """Nothing to reset (stateless)."""

    def observe(self, iteration: int) -> AgentTracks:
        sc = self._scenario
        if not 0 <= iteration < sc.num_iterations:
            raise ValueError(f"iteration {iteration} outside the scenario (0..{sc.num_iterations - 1})")
        return sc.agents.at(sc.index_of_iteration(iteration))

    def update(self, iteration: int, ego_state: EgoStates) -> None:
        """Log replay ignores the ego."""


OPEN_LOOP_TYPES = (AgentType.PEDESTRIAN, AgentType.STATIC)
"""Classes replayed from the log in reactive mode (nuPlan: pedestrian, barrier, czone sign, cone, generic)."""

MIN_PATH_LENGTH_M = 20.0
"""[m] route growth: keep at least this + target_velocity * headway of path ahead (nuPlan)."""

MAX_ROUTE_LANES = 5
"""Route deque length (nuPlan); only lanes the agent has fully left are dropped."""

AGENT_RADIUS_M = 100.0
"""[m] IDM agents farther than this from the ego centre are removed permanently."""

_SIMPLIFY_TOLERANCE_M = 0.02
"""[m] tolerance of the path simplification before buffering corridors / footprints."""

_STOP_LINE_DEPTH_M = 0.5
"""[m] depth of the synthetic stop polygon used for a signalised connector without a mapped stop line."""


def box_polygons(
    cx: npt.ArrayLike, cy: npt.ArrayLike, heading: npt.ArrayLike, length: npt.ArrayLike, width: npt.ArrayLike
) -> npt.NDArray[np.object_]:
    """(M,) shapely polygons of oriented boxes (centres [m], headings [rad], sizes [m]); vectorised."""
    cx, cy, h, ln, w = np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(a, np.float64)) for a in (cx, cy, heading, length, width))
    )
    c, s = np.cos(h), np.sin(h)
    hl, hw = ln / 2.0, w / 2.0
    lon = np.array([1.0, -1.0, -1.0, 1.0])
    lat = np.array([1.0, 1.0, -1.0, -1.0])
    dx = lon[None] * hl[:, None]
    dy = lat[None] * hw[:, None]
    xs = cx[:, None] + dx * c[:, None] - dy * s[:, None]
    ys = cy[:, None] + dx * s[:, None] + dy * c[:, None]
    return np.asarray(shapely.polygons(np.stack([xs, ys], axis=-1)))


@dataclass
class _IDMAgent:
    """Mutable state of one IDM agent (private to :class:`IDMAgentsObservation`)."""

    row: int  # index in the scenario's tracks
    route: list[str]
    path: FloatArray  # (P, 2) concatenated centrelines of ``route``
    cum: FloatArray  # (P,) arc length of ``path``
    progress: float  # [m] arc length of the box centre on ``path``
    velocity: float  # [m/s] >= 0
    length: float
    width: float
    geometry: BaseGeometry  # occupancy geometry: the box at start, then the projected footprint
    active: bool = True
    xyh: tuple[float, float, float] = (0.0, 0.0, 0.0)  # pose at ``progress`` (refreshed by ``refresh_pose``)
    coarse: FloatArray | None = None  # simplified ``path`` (a vertex subset) for corridor geometry
    coarse_cum: FloatArray | None = None  # arc lengths (on ``path``) of the ``coarse`` vertices

    def set_path(self, path: FloatArray) -> None:
        """Replace the path (same origin) and rebuild the simplified copy used for geometry."""
        self.path = path
        self.cum = polyline_arclength(path)
        simple = np.asarray(
            shapely.get_coordinates(
                shapely.simplify(shapely.LineString(path), _SIMPLIFY_TOLERANCE_M, preserve_topology=False)
            )
        )
        # the simplified vertices are a subset of the original ones, in order
        keep = np.zeros(len(path), bool)
        j = 0
        for q in simple:
            while j < len(path) and not (path[j, 0] == q[0] and path[j, 1] == q[1]):
                j += 1
            if j < len(path):
                keep[j] = True
        keep[0] = keep[-1] = True
        self.coarse = path[keep]
        self.coarse_cum = self.cum[keep]

    def refresh_pose(self) -> None:
        self.xyh = self.pose()

    @property
    def path_length(self) -> float:
        return float(self.cum[-1])

    def pose(self) -> tuple[float, float, float]:
        """Centre (x, y) [m] and heading [rad] at the current progress."""
        s = min(max(self.progress, 0.0), self.path_length)
        j = min(max(int(np.searchsorted(self.cum, s, side="right")) - 1, 0), len(self.cum) - 2)
        p0 = self.path[j]
        d = self.path[j + 1] - p0
        w = (s - self.cum[j]) / max(self.cum[j + 1] - self.cum[j], 1e-12)
        return float(p0[0] + w * d[0]), float(p0[1] + w * d[1]), float(np.arctan2(d[1], d[0]))

    def trimmed(self, s0: float, s1: float) -> FloatArray:
        """(Q >= 2, 2) path points between arc lengths s0 < s1 (clamped to the path)."""
        s0 = min(max(s0, 0.0), self.path_length)
        s1 = min(max(s1, 0.0), self.path_length)
        if s1 - s0 < 1e-3:
            s1 = min(s0 + 1e-3, self.path_length)
            s0 = s1 - 1e-3
        assert self.coarse is not None and self.coarse_cum is not None
        cc = self.coarse_cum
        i0 = int(np.searchsorted(cc, s0, side="right"))
        i1 = int(np.searchsorted(cc, s1, side="left"))
        ends = np.array([s0, s1])
        px = np.interp(ends, self.cum, self.path[:, 0])
        py = np.interp(ends, self.cum, self.path[:, 1])
        return np.concatenate([[[px[0], py[0]]], self.coarse[i0:i1], [[px[1], py[1]]]])


@dataclass(frozen=True)
class _Obstacles:
    """The M obstacles of one IDM-agents update: ego (kind 0), open-loop boxes (1), agents (2), stop lines (3).

    Attributes:
        geoms: (M,) shapely geometries.
        kind: (M,) int64 kind of each.
        agent_of: (M,) the agent index of kind-2 obstacles (-1: other kinds).
        owner: (M,) the agent whose route a kind-3 stop line is on (-1: other kinds).
        num_agents: the number of active agents.
    """

    geoms: npt.NDArray[np.object_]
    kind: npt.NDArray[np.int64]
    agent_of: np.ndarray
    owner: np.ndarray
    num_agents: int


def _nearest(
    obs: _Obstacles, corridors: npt.NDArray[np.object_], own: npt.NDArray[np.object_]
) -> tuple[npt.NDArray[np.int64], FloatArray]:
    """Per agent the nearest obstacle that intersects its corridor (not itself; stop lines only its own) and the
    distance [m] from its footprint (-1 / inf: none)."""
    tree = STRtree(obs.geoms)
    qi, oi = tree.query(corridors, predicate="intersects")
    keep = (obs.agent_of[oi] != qi) & ((obs.kind[oi] != 3) | (obs.owner[oi] == qi))
    qi, oi = qi[keep], oi[keep]
    dist = np.asarray(shapely.distance(own[qi], obs.geoms[oi]), np.float64) if len(qi) else np.zeros(0)
    best = np.full(obs.num_agents, -1, np.int64)
    best_d = np.full(obs.num_agents, np.inf)
    order = np.lexsort((dist, qi))
    first = np.ones(len(order), bool)
    first[1:] = qi[order][1:] != qi[order][:-1]
    sel = order[first]
    best[qi[sel]] = oi[sel]
    best_d[qi[sel]] = dist[sel]
    return best, best_d


def _leader_states(
    agents: list[_IDMAgent],
    obs: _Obstacles,
    best: npt.NDArray[np.int64],
    best_d: FloatArray,
    ego_speed: float,
    ego_heading: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(speeds (A,) [m/s], gaps (A,) [m] to the nearest obstacle or the path end, leader speeds (A,) [m/s] along
    each agent's heading; static obstacles stand still)."""
    kind, agent_of = obs.kind, obs.agent_of
    n_ag = len(agents)
    v = np.array([a.velocity for a in agents])
    headings = np.array([a.xyh[2] for a in agents])
    gap = np.empty(n_ag)
    v_lead = np.zeros(n_ag)
    for j, a in enumerate(agents):
        o = best[j]
        if o < 0:
            gap[j] = (a.path_length - a.progress) - a.length / 2.0
            continue
        gap[j] = best_d[j]
        if kind[o] == 0:
            v_lead[j] = ego_speed * np.cos(float(wrap_angle(ego_heading - headings[j])))
        elif kind[o] == 2:
            other = int(agent_of[o])
            v_lead[j] = v[other] * np.cos(float(wrap_angle(headings[other] - headings[j])))
    return v, gap, v_lead


class IDMAgentsObservation(AbstractObservation):
    """nuPlan's ``IDMAgents`` (reactive agents, ``nuplan_benchmark.md`` §3.4).

    * At :meth:`reset`, every VEHICLE track valid at iteration 0 becomes an IDM agent snapped to the baseline
      of the lane containing its centre (min heading error; connectors only when no lane contains it); it is
      dropped if off the map or if its snapped box overlaps the ego, an open-loop object or an agent already
      placed. Initial speed = |v| from the log.
    * PEDESTRIAN and STATIC tracks are replayed from the log. BICYCLE tracks and vehicles that appear after
      iteration 0 are never observed (nuPlan quirk, kept on purpose: cyclists vanish in CLS-R).
    * Each :meth:`update` (iteration i -> i + 1): agents farther than 100 m from the ego centre are removed for
      good; each agent grows its route while less than ``20 m + v0 T`` of path is left (an outgoing
      connector with a light must be GREEN, others must not be RED; least curvature at the start wins);
      its target speed becomes the speed limit of the route's last lane; the leader is the nearest (polygon
      distance from the agent's own occupancy geometry) of the ego box, open-loop boxes, other agents'
      projected footprints and stop lines of RED connectors on its route that intersect its remaining path
      buffered by half its width (flat caps). Leader speed: ego / agents -> speed projected on the agent
      heading; stop lines and open-loop objects -> 0. Free road: leader at the path end with
      ``length_rear = L / 2``. Then forward Euler: ``progress += v dt``, ``v = max(v + dt clip(v_dot, -b,
      a_max), 0)``, ``gap = max(distance - length_rear, s0)``.
    * An agent's occupancy geometry is its box at iteration 0, afterwards its projected footprint (path from
      ``progress - L/2`` to ``progress + L/2 + v T`` buffered by half its width, united with the box).

    Deviation from the devkit (documented): all agents are updated from the same snapshot of the others'
    geometries (Jacobi) instead of one after another (Gauss-Seidel); this vectorises the geometry work and
    makes the result independent of the agent order. Traffic lights and open-loop objects are those of the
    iteration being entered (i + 1), the ego is the one of iteration i (as in nuPlan).
    """

    def __init__(self, scenario: Scenario, params: IDMParameters | None = None) -> None:
        self._scenario = scenario
        self.params = (
            params
            if params is not None
            else IDMParameters(
                target_velocity=10.0, min_gap=1.0, headway=1.5, accel_max=1.0, decel_max=2.0, exponent=4.0
            )
        )
        self._agents: list[_IDMAgent] = []
        self._iteration = -1
        self._first_update = True
        self._stop_polygons: dict[str, list[BaseGeometry]] = {}
        self.num_dropped_off_map = 0
        self.num_dropped_overlap = 0
        self.num_removed_far = 0
        types = np.asarray(scenario.agents.agent_type)
        self._open_loop_rows = np.flatnonzero(np.isin(types, [int(t) for t in OPEN_LOOP_TYPES]))

    # ------------------------------------------------------------------ set-up
    def reset(self) -> None:
        sc = self._scenario
        graph = sc.map
        k0 = sc.index_of_iteration(0)
        tracks = sc.agents
        ego = sc.ego.index(k0)
        self._agents = []
        self._iteration = 0
        self._first_update = True
        self.num_dropped_off_map = self.num_dropped_overlap = self.num_removed_far = 0
        placed: list[BaseGeometry] = [self._ego_polygon(ego)]
        ol = self._open_loop_rows[tracks.valid[self._open_loop_rows, k0]]
        placed.extend(
            box_polygons(
                tracks.x[ol, k0], tracks.y[ol, k0], tracks.heading[ol, k0], tracks.length[ol, k0], tracks.width[ol, k0]
            )
        )
        rows = np.flatnonzero((tracks.agent_type == int(AgentType.VEHICLE)) & tracks.valid[:, k0])
        for r in rows:
            xy = np.array([tracks.x[r, k0], tracks.y[r, k0]])
            heading = float(tracks.heading[r, k0])
            lane_id = self._starting_lane(graph, xy, heading)
            if lane_id is None:
                self.num_dropped_off_map += 1
                continue
            lane = graph.lanes[lane_id]
            s, _, _ = lane.project(xy)
            length, width = float(tracks.length[r, k0]), float(tracks.width[r, k0])
            agent = _IDMAgent(
                row=int(r),
                route=[lane_id],
                path=lane.centerline,
                cum=lane.arclength,
                progress=float(s[0]),
                velocity=float(np.hypot(tracks.vx[r, k0], tracks.vy[r, k0])),
                length=length,
                width=width,
                geometry=shapely.Point(0, 0),
            )
            agent.set_path(lane.centerline)
            agent.refresh_pose()
            x, y, h = agent.xyh
            box = box_polygons(x, y, h, length, width)[0]
            if any(box.intersects(g) for g in placed):
                self.num_dropped_overlap += 1
                continue
            agent.geometry = box
            placed.append(box)
            self._agents.append(agent)

    @staticmethod
    def _starting_lane(graph: LaneGraph, xy: FloatArray, heading: float) -> str | None:
        containing = graph.lanes_containing(xy)
        lanes = [lid for lid in containing if not graph.lanes[lid].is_connector]
        cands = lanes or [lid for lid in containing if graph.lanes[lid].is_connector]
        if not cands:
            return None
        errs = [abs(float(wrap_angle(graph.lanes[lid].project(xy)[2][0] - heading))) for lid in cands]
        return cands[int(np.argmin(errs))]

    def _ego_polygon(self, ego: EgoStates) -> BaseGeometry:
        p = self._scenario.ego_params
        d = p.rear_axle_to_center
        h = float(ego.heading[0])
        cx = float(ego.x[0]) + d * np.cos(h)
        cy = float(ego.y[0]) + d * np.sin(h)
        return box_polygons(cx, cy, h, p.length, p.width)[0]

    # ------------------------------------------------------------------ observation
    def observe(self, iteration: int) -> AgentTracks:
        if iteration != self._iteration:
            raise ValueError(f"IDM agents are at iteration {self._iteration}, cannot observe iteration {iteration}")
        sc = self._scenario
        tracks = sc.agents
        k = sc.index_of_iteration(iteration)
        n = tracks.num_agents
        out = {f: np.zeros((n, 1)) for f in ("x", "y", "heading", "vx", "vy", "length", "width")}
        valid = np.zeros((n, 1), bool)
        ol = self._open_loop_rows
        for f in out:
            out[f][ol, 0] = getattr(tracks, f)[ol, k]
        valid[ol, 0] = tracks.valid[ol, k]
        for a in self._agents:
            if not a.active:
                continue
            x, y, h = a.xyh
            r = a.row
            out["x"][r, 0], out["y"][r, 0], out["heading"][r, 0] = x, y, h
            out["vx"][r, 0], out["vy"][r, 0] = a.velocity * np.cos(h), a.velocity * np.sin(h)
            out["length"][r, 0], out["width"][r, 0] = a.length, a.width
            valid[r, 0] = True
        return AgentTracks(track_id=tracks.track_id, agent_type=tracks.agent_type, valid=valid, **out)

    @property
    def num_active(self) -> int:
        return sum(a.active for a in self._agents)

    # ------------------------------------------------------------------ propagation
    def update(self, iteration: int, ego_state: EgoStates) -> None:
        if iteration != self._iteration:
            raise ValueError(f"IDM agents are at iteration {self._iteration}, cannot update from {iteration}")
        sc = self._scenario
        graph = sc.map
        dt = sc.dt
        k_next = sc.index_of_iteration(iteration + 1)
        lights = sc.traffic_lights.at(k_next)
        red = {lid for lid, st in lights.items() if st == TrafficLightStatus.RED}
        green = {lid for lid, st in lights.items() if st == TrafficLightStatus.GREEN}
        par = self.params
        # ego (iteration i) and range filter
        ego_poly = self._ego_polygon(ego_state)
        ego_center = np.array(ego_poly.centroid.coords[0])
        ego_speed = float(np.hypot(ego_state.velocity[0], ego_state.lateral_velocity[0]))
        ego_heading = float(ego_state.heading[0])
        self._drop_far(ego_center)
        agents = [a for a in self._agents if a.active]
        if not agents:
            self._iteration = iteration + 1
            return
        # route growth, target speeds, occupancy geometries, corridors
        targets = np.empty(len(agents))
        for j, a in enumerate(agents):
            targets[j] = self._plan_route(graph, a, green, red)
        if not self._first_update:
            fps = self._projected_footprints(agents)
            for a, fp in zip(agents, fps, strict=True):
                a.geometry = fp
        self._first_update = False
        own = np.array([a.geometry for a in agents], dtype=object)
        corridors = self._corridors(agents)
        obs = self._obstacles(graph, agents, own, ego_poly, red, k_next)
        best, best_d = _nearest(obs, corridors, own)
        v, gap, v_lead = _leader_states(agents, obs, best, best_d, ego_speed, ego_heading)
        gap = np.maximum(gap, par.min_gap)
        v_dot = idm_acceleration(v, gap, v_lead, par, target_velocity=targets)
        v_dot = np.clip(v_dot, -par.decel_max, par.accel_max)
        for j, a in enumerate(agents):
            a.progress = min(a.progress + v[j] * dt, a.path_length)
            a.velocity = max(float(v[j] + dt * v_dot[j]), 0.0)
            a.refresh_pose()
        self._iteration = iteration + 1

    # ------------------------------------------------------------------ helpers
    def _drop_far(self, ego_center: FloatArray) -> None:
        """Deactivate the agents beyond ``AGENT_RADIUS_M`` of the ego's centre."""
        for a in self._agents:
            if a.active:
                x, y, _ = a.xyh
                if np.hypot(x - ego_center[0], y - ego_center[1]) > AGENT_RADIUS_M:
                    a.active = False
                    self.num_removed_far += 1

    def _obstacles(
        self,
        graph: LaneGraph,
        agents: list[_IDMAgent],
        own: npt.NDArray[np.object_],
        ego_poly: BaseGeometry,
        red: set[str],
        k_next: int,
    ) -> _Obstacles:
        """The ego, the open-loop boxes at ``k_next``, the agents and the stop lines of red connectors on routes."""
        tracks = self._scenario.agents
        ol = self._open_loop_rows[tracks.valid[self._open_loop_rows, k_next]]
        ol_polys = (
            box_polygons(
                tracks.x[ol, k_next],
                tracks.y[ol, k_next],
                tracks.heading[ol, k_next],
                tracks.length[ol, k_next],
                tracks.width[ol, k_next],
            )
            if len(ol)
            else np.zeros(0, dtype=object)
        )
        stop_geoms: list[BaseGeometry] = []
        stop_owner: list[int] = []
        for j, a in enumerate(agents):
            for lid in a.route:
                if lid in red:
                    for g in self._stop_polygons_of(graph, lid):
                        stop_geoms.append(g)
                        stop_owner.append(j)
        n_ag = len(agents)
        n_ol = len(ol_polys)
        geoms = np.concatenate([np.array([ego_poly], dtype=object), ol_polys, own, np.array(stop_geoms, dtype=object)])
        kind = np.concatenate([[0], np.full(n_ol, 1), np.full(n_ag, 2), np.full(len(stop_geoms), 3)]).astype(np.int64)
        agent_of = np.concatenate([[-1], np.full(n_ol, -1), np.arange(n_ag), np.full(len(stop_geoms), -1)])
        owner = np.concatenate([[-1], np.full(n_ol, -1), np.full(n_ag, -1), np.asarray(stop_owner, np.int64)])
        return _Obstacles(geoms=geoms, kind=kind, agent_of=agent_of, owner=owner, num_agents=n_ag)

    def _plan_route(self, graph: LaneGraph, a: _IDMAgent, green: set[str], red: set[str]) -> float:
        """Grow the route (nuPlan's ``plan_route``); returns the agent's target speed [m/s]."""
        par = self.params
        changed = False
        for _ in range(16):
            target = self._target_velocity(graph, a.route[-1])
            if a.path_length - a.progress >= MIN_PATH_LENGTH_M + target * par.headway:
                break
            options = []
            for nxt in graph.lanes[a.route[-1]].successors:
                lane = graph.lanes[nxt]
                if lane.has_traffic_light:
                    if nxt in green:
                        options.append(nxt)
                elif nxt not in red:
                    options.append(nxt)
            options = [o for o in options if o not in a.route]
            if not options:
                break
            curv = [self._start_curvature(graph, o) for o in options]
            a.route.append(options[int(np.argmin(curv))])
            changed = True
        # drop lanes left behind (keep at most MAX_ROUTE_LANES)
        while len(a.route) > MAX_ROUTE_LANES:
            first_len = graph.lanes[a.route[0]].length
            if a.progress - a.length / 2.0 <= first_len:
                break
            a.route.pop(0)
            a.progress -= first_len
            changed = True
        if changed:
            a.set_path(graph.concatenate_centerlines(a.route))
        return self._target_velocity(graph, a.route[-1])

    def _target_velocity(self, graph: LaneGraph, lane_id: str) -> float:
        lim = graph.speed_limit(lane_id)
        return float(lim) if lim is not None and lim > 0 else float(self.params.target_velocity)

    @staticmethod
    def _start_curvature(graph: LaneGraph, lane_id: str) -> float:
        lane = graph.lanes[lane_id]
        cum = lane.arclength
        j = int(np.clip(np.searchsorted(cum, 3.0), 1, len(cum) - 1))
        h = lane.headings  # h[i] = heading of segment i (towards vertex i + 1)
        return abs(float(wrap_angle(h[j - 1] - h[0]))) / max(float(cum[j]), 1e-6)

    def _stop_polygons_of(self, graph: LaneGraph, lane_id: str) -> list[BaseGeometry]:
        if lane_id not in self._stop_polygons:
            polys = [sl.polygon for sl in graph.stop_lines_for(lane_id)]
            if not polys:
                lane = graph.lanes[lane_id]
                depth = min(_STOP_LINE_DEPTH_M, lane.length)
                xy, _ = lane.interpolate(np.linspace(0.0, depth, 3))
                polys = [shapely.LineString(xy).buffer(lane.width / 2.0, cap_style="flat")]
            self._stop_polygons[lane_id] = polys
        return self._stop_polygons[lane_id]

    def _corridors(self, agents: list[_IDMAgent]) -> npt.NDArray[np.object_]:
        """Remaining path of every agent buffered by half its width (flat caps)."""
        lines = [a.trimmed(a.progress, a.path_length) for a in agents]
        return self._buffer_lines(lines, np.array([a.width / 2.0 for a in agents]))

    def _projected_footprints(self, agents: list[_IDMAgent]) -> npt.NDArray[np.object_]:
        hw = self.params.headway
        lines = [a.trimmed(a.progress - a.length / 2.0, a.progress + a.length / 2.0 + a.velocity * hw) for a in agents]
        buffered = self._buffer_lines(lines, np.array([a.width / 2.0 for a in agents]))
        poses = np.array([a.xyh for a in agents])
        boxes = box_polygons(
            poses[:, 0], poses[:, 1], poses[:, 2], [a.length for a in agents], [a.width for a in agents]
        )
        return np.asarray(shapely.union(buffered, boxes))

    @staticmethod
    def _buffer_lines(lines: list[FloatArray], half_widths: FloatArray) -> npt.NDArray[np.object_]:
        coords = np.concatenate(lines)
        idx = np.repeat(np.arange(len(lines)), [len(p) for p in lines])
        ls = shapely.linestrings(coords, indices=idx)
        return np.asarray(shapely.buffer(ls, half_widths, cap_style="flat"))


__all__ = ["AbstractObservation", "IDMAgentsObservation", "LogReplayObservation", "box_polygons"]
