"""Constant-velocity object forecasts, red-light obstacles and vectorised oriented-box geometry.

Used by the IDM/MOBIL planner (frozen obstacles) and PDM-Closed (``nuplan_benchmark.md`` §6.1 step 5):
objects within a radius of the ego, capped per class (vehicles <= 50, pedestrians <= 25, bicycles <= 10,
static <= 50, nearest first), move at constant speed along their heading (the heading is flipped when the
velocity points backwards); static objects stay where they are. RED lane connectors of the route become
static pseudo-objects: a box covering the first ``depth`` metres of the connector (the ego must stop before
it), skipped when the ego is already inside the connector.

:func:`lane_following_forecast` (``gcpgp-opt``'s default) keeps the constant speed but moves vehicles and
bicycles in junctions (inside an intersection or on a connector; everywhere with ``junctions_only=False``) along
their lane: the matched lane's centreline and successors (at a split the successor whose turn
best matches the track's yaw rate, the straightest without one), the current lateral offset decaying over
``offset_decay_s``; tracks without a matching lane keep the constant-velocity path. A vehicle already turning
in a junction is then forecast to finish its turn instead of driving straight across the ego's path.
With ``accel_decay_s > 0`` (``gcpgp-opt`` drives with 0: constant speed) moving vehicles and bicycles keep their current
acceleration (the least-squares slope of the speed over ``accel_window_s``) decaying with that time constant
instead of a constant speed, along their lane where they follow one, else along their heading
(``benchmarks/forecast_accuracy.py`` measures both against the logs).

Box geometry (corners FL, RL, RR, FR; separating-axis tests) comes from :mod:`gcpgp_opt.metrics.boxes`,
so the planners and the evaluator share one implementation.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np
import numpy.typing as npt
import shapely

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.boxes import box_corners
from gcpgp_opt.types import AgentTracks, AgentType, BoolArray, FloatArray, IntArray, wrap_angle

ForecastMode = Literal["constant_velocity", "lane_following"]
"""Object forecast modes (``forecast.mode`` of the gcpgp-opt config)."""
FORECAST_MODES: tuple[str, ...] = get_args(ForecastMode)
"""Names accepted by :attr:`ForecastSettings.mode`."""

RED_LIGHT_TRACK_ID_BASE = -1_000_000
"""Red-light pseudo-objects get ids ``RED_LIGHT_TRACK_ID_BASE - i`` (never clash with log track ids >= 0)."""


# ------------------------------------------------------------------------------------------------ forecasts
@dataclass(frozen=True)
class ObjectForecast:
    """O objects over K forecast times (constant velocity).

    Attributes:
        time_s: (K,) [s] times relative to now (time_s[0] == 0).
        track_id: (O,) int64 (red-light pseudo-objects: ``<= RED_LIGHT_TRACK_ID_BASE``).
        agent_type: (O,) int64 :class:`AgentType` (red lights are STATIC).
        is_static: (O,) bool — static class or red light (never moves; "stopped track" in the fault rules).
        is_red_light: (O,) bool.
        x, y, heading: (O, K) [m, m, rad] box centre pose over time.
        length, width: (O,) [m] box size.
        speed: (O,) [m/s] speed along ``heading`` (>= 0; 0 for static objects).
    """

    time_s: FloatArray
    track_id: IntArray
    agent_type: IntArray
    is_static: BoolArray
    is_red_light: BoolArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    length: FloatArray
    width: FloatArray
    speed: FloatArray

    def __post_init__(self) -> None:
        o, k = self.track_id.shape[0], self.time_s.shape[0]
        for name in ("agent_type", "is_static", "is_red_light", "length", "width", "speed"):
            if getattr(self, name).shape != (o,):
                raise ValueError(f"ObjectForecast.{name} must be ({o},), got {getattr(self, name).shape}")
        for name in ("x", "y", "heading"):
            if getattr(self, name).shape != (o, k):
                raise ValueError(f"ObjectForecast.{name} must be ({o}, {k}), got {getattr(self, name).shape}")
        if k < 1 or abs(float(self.time_s[0])) > 1e-9:
            raise ValueError("ObjectForecast.time_s must start at 0")

    @property
    def num_objects(self) -> int:
        return int(self.track_id.shape[0])

    def corners(self) -> FloatArray:
        """(O, K, 4, 2) [m] box corners over time."""
        return box_corners(self.x, self.y, self.heading, self.length[:, None], self.width[:, None])

    def select(self, index: npt.ArrayLike) -> ObjectForecast:
        idx = np.asarray(index)
        return ObjectForecast(
            time_s=self.time_s,
            **{f: getattr(self, f)[idx] for f in self.__dataclass_fields__ if f != "time_s"},  # type: ignore[arg-type]
        )

    @classmethod
    def concatenate(cls, parts: Sequence[ObjectForecast]) -> ObjectForecast:
        t = parts[0].time_s
        return cls(
            time_s=t,
            **{f: np.concatenate([getattr(p, f) for p in parts]) for f in cls.__dataclass_fields__ if f != "time_s"},  # type: ignore[arg-type]
        )


def constant_velocity_forecast(
    agents: AgentTracks,
    ego_xy: Sequence[float],
    time_s: npt.ArrayLike,
    *,
    radius: float = 50.0,
    max_vehicles: int = 50,
    max_pedestrians: int = 25,
    max_bicycles: int = 10,
    max_static: int = 50,
    exclude_ids: Collection[int] = (),
    frozen: bool = False,
) -> ObjectForecast:
    """Forecast the objects observed at the **last** sample of ``agents``.

    Args:
        agents: (N, T) observed tracks; only valid objects at sample T-1 are used.
        ego_xy: [m] ego centre (distance filter).
        time_s: (K,) [s] forecast times (starting at 0).
        radius: [m] keep objects whose centre is within this distance.
        max_*: per-class caps (nearest first).
        exclude_ids: track ids to ignore (e.g. already collided).
        frozen: keep every object at its current pose (nuPlan IDM's frozen obstacles).
    """
    t = np.asarray(time_s, np.float64)
    k = agents.num_steps - 1
    valid = agents.valid[:, k].copy()
    if exclude_ids:
        valid &= ~np.isin(agents.track_id, np.fromiter(exclude_ids, np.int64))
    x0, y0 = agents.x[:, k], agents.y[:, k]
    dist = np.hypot(x0 - ego_xy[0], y0 - ego_xy[1])
    valid &= dist <= radius
    keep: list[IntArray] = []
    caps = {
        AgentType.VEHICLE: max_vehicles,
        AgentType.PEDESTRIAN: max_pedestrians,
        AgentType.BICYCLE: max_bicycles,
        AgentType.STATIC: max_static,
    }
    for typ, cap in caps.items():
        idx = np.flatnonzero(valid & (agents.agent_type == int(typ)))
        keep.append(idx[np.argsort(dist[idx], kind="stable")][:cap])
    sel = np.sort(np.concatenate(keep)).astype(np.int64)
    h = agents.heading[sel, k]
    vx, vy = agents.vx[sel, k], agents.vy[sel, k]
    static = agents.agent_type[sel] == int(AgentType.STATIC)
    speed = np.where(static, 0.0, np.hypot(vx, vy))
    backwards = (vx * np.cos(h) + vy * np.sin(h)) < 0
    h = np.where(backwards & ~static, h + np.pi, h)
    if frozen:
        speed_move = np.zeros_like(speed)
    else:
        speed_move = speed
    xs = agents.x[sel, k][:, None] + speed_move[:, None] * np.cos(h)[:, None] * t[None]
    ys = agents.y[sel, k][:, None] + speed_move[:, None] * np.sin(h)[:, None] * t[None]
    return ObjectForecast(
        time_s=t,
        track_id=agents.track_id[sel].astype(np.int64),
        agent_type=agents.agent_type[sel].astype(np.int64),
        is_static=static,
        is_red_light=np.zeros(len(sel), bool),
        x=xs,
        y=ys,
        heading=np.repeat(h[:, None], len(t), axis=1),
        length=agents.length[sel, k].astype(np.float64),
        width=agents.width[sel, k].astype(np.float64),
        speed=speed,
    )


@dataclass(frozen=True)
class LaneFollowingConfig:
    """Lane matching of :func:`lane_following_forecast`.

    Attributes:
        max_lateral_m: [m] largest distance from the lane centreline for a match.
        max_heading_rad: [rad] largest heading error against the lane for a match.
        min_speed_mps: [m/s] slower tracks keep the constant-velocity forecast (they barely move).
        yaw_window_s: [s] history span of the yaw-rate estimate that picks the successor at a split.
        offset_decay_s: [s] the current lateral offset from the centreline decays to 0 over this.
        junctions_only: move only objects inside an intersection, on a lane connector or turning (yaw rate
            >= ``turning_yaw_rate_radps``), where constant velocity is most wrong; objects driving straight on
            ordinary lanes keep the constant-velocity path, which there agrees with the lane anyway and does not
            depend on a lane match in dense traffic.
        turning_yaw_rate_radps: [rad/s] yaw rate that counts as turning.
        hold_lane: lane-association hysteresis (needs a :class:`ForecastMemory`): a track keeps the lane it was
            matched to at the previous step while that lane still matches, else it moves on to a matching
            successor of it, before the nearest matching lane is taken. Overlapping connectors at a junction
            entry otherwise swap "nearest" from one step to the next and the forecast flips between turning and
            going straight.
        accel_decay_s: [s] 0 = constant speed; else the track's current acceleration (the least-squares slope of
            its speed over ``accel_window_s``, clipped to [``accel_min_mps2``, ``accel_max_mps2``]; needs the whole
            window valid, else 0) decays with this time constant:
            v(t) = v0 + a0 tau (1 - exp(-t / tau)), never below 0 (moving vehicles and bicycles, along their lane
            where matched, else along their heading). An accelerating car leaving a junction is otherwise
            forecast metres behind where it will be.
        accel_min_mps2, accel_max_mps2: [m/s^2] bounds of the estimated acceleration.
    """

    max_lateral_m: float = 1.5
    max_heading_rad: float = 0.6
    min_speed_mps: float = 1.0
    yaw_window_s: float = 0.5
    offset_decay_s: float = 2.0
    junctions_only: bool = True
    turning_yaw_rate_radps: float = 0.1
    hold_lane: bool = False
    accel_decay_s: float = 0.0
    accel_window_s: float = 1.0
    accel_min_mps2: float = -4.0
    accel_max_mps2: float = 3.0

    def __post_init__(self) -> None:
        for name in ("max_lateral_m", "max_heading_rad", "yaw_window_s", "offset_decay_s", "turning_yaw_rate_radps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"LaneFollowingConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.min_speed_mps >= 0:
            raise ValueError(f"LaneFollowingConfig.min_speed_mps must be >= 0, got {self.min_speed_mps}")
        if not self.accel_window_s > 0:
            raise ValueError(f"LaneFollowingConfig.accel_window_s must be > 0, got {self.accel_window_s}")
        if not self.accel_decay_s >= 0:
            raise ValueError(f"LaneFollowingConfig.accel_decay_s must be >= 0, got {self.accel_decay_s}")
        if not self.accel_min_mps2 <= 0 <= self.accel_max_mps2:
            raise ValueError("LaneFollowingConfig needs accel_min_mps2 <= 0 <= accel_max_mps2")


def _turn_angle(centerline: FloatArray) -> float:
    d0, d1 = centerline[1] - centerline[0], centerline[-1] - centerline[-2]
    return float(wrap_angle(np.arctan2(d1[1], d1[0]) - np.arctan2(d0[1], d0[0])))


def _lane_polyline(
    graph: LaneGraph, lane_id: str, s0: float, needed: float, yaw_rate: float, speed: float
) -> FloatArray:
    """(P, 2) centreline from station ``s0`` of ``lane_id`` on through successors until ``needed`` [m]."""
    lane = graph.lanes[lane_id]
    cl = lane.centerline
    arc = lane.arclength
    start = lane.interpolate(np.array([s0]))[0]
    pieces = [start, cl[arc > s0 + 1e-6]]
    total = lane.length - s0
    cur = lane
    for _ in range(16):  # successor hops (loops in a map cannot run away)
        if total >= needed:
            break
        succ = [graph.lanes[i] for i in cur.successors if i in graph.lanes]
        if not succ:
            break
        if len(succ) > 1:
            # expected heading change over a successor: the yaw rate held while driving through it
            want = [float(np.clip(yaw_rate * ln.length / max(speed, 0.1), -np.pi / 2, np.pi / 2)) for ln in succ]
            cur = succ[int(np.argmin([abs(_turn_angle(ln.centerline) - w) for ln, w in zip(succ, want, strict=True)]))]
        else:
            cur = succ[0]
        pieces.append(cur.centerline[1:])
        total += cur.length
    return np.concatenate(pieces, axis=0)


def _sample_polyline(poly: FloatArray, dist: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(x, y, heading) at arc lengths ``dist`` (K,); straight extrapolation beyond the polyline's end."""
    seg = np.diff(poly, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    ok = seg_len > 1e-6
    poly = np.vstack([poly[:1], poly[1:][ok]])
    seg, seg_len = seg[ok], seg_len[ok]
    if seg.shape[0] == 0:
        return np.full(dist.shape, poly[0, 0]), np.full(dist.shape, poly[0, 1]), np.zeros(dist.shape)
    arc = np.concatenate([[0.0], np.cumsum(seg_len)])
    heads = np.arctan2(seg[:, 1], seg[:, 0])
    i = np.clip(np.searchsorted(arc, dist, side="right") - 1, 0, seg.shape[0] - 1)
    u = dist - arc[i]
    x = poly[i, 0] + np.cos(heads[i]) * u
    y = poly[i, 1] + np.sin(heads[i]) * u
    return x, y, heads[i]


@dataclass(frozen=True)
class ForecastMemory:
    """What a forecast carries from one planning step to the next (returned by :func:`step_forecast_tracked`).

    Attributes:
        lanes: track id -> the lane the track was matched to at that step (lane-association hysteresis).
    """

    lanes: Mapping[int, str] = field(default_factory=dict)


def _travel(speed: float, accel: float, t: FloatArray, tau: float) -> FloatArray:
    """[m] distance covered at times ``t`` (K,) from ``speed`` with a decaying ``accel`` (tau [s]; 0 = none)."""
    if tau <= 0.0 or accel == 0.0:
        return np.asarray(speed * t, np.float64)
    e = np.exp(-t / tau)
    v = speed + accel * tau * (1.0 - e)
    d = speed * t + accel * tau * (t - tau * (1.0 - e))
    if np.any(v < 0.0):  # stops: the distance stays where the speed reached 0
        k = int(np.argmax(v < 0.0))
        d = d.copy()
        d[k:] = d[k - 1] if k > 0 else 0.0
    return np.asarray(np.maximum.accumulate(np.maximum(d, 0.0)), np.float64)


def measured_accelerations(agents: AgentTracks, track_id: IntArray, window_s: float, dt: float) -> FloatArray:
    """(O,) [m/s^2] each track's current acceleration: the least-squares slope of its speed over the last
    ``window_s`` (recorded speeds are noisy: a two-point difference over half a second turns NGSIM's speed
    noise into metres of forecast error). 0 for an id that is not tracked or a window not wholly observed.

    Args:
        agents: the tracks observed so far (their last sample is now).
        track_id: (O,) ids to measure (e.g. a forecast's objects; red-light pseudo-objects give 0).
        window_s: [s] speed history fitted (> 0).
        dt: [s] sample spacing of ``agents``.
    """
    out = np.zeros(track_id.shape[0])
    k = agents.num_steps - 1
    back = max(1, int(round(window_s / dt)))
    if k - back < 0 or agents.num_agents == 0:
        return out
    row = {int(tid): i for i, tid in enumerate(agents.track_id)}
    tw = np.arange(back + 1) * dt
    weights = (tw - tw.mean()) / float(np.sum((tw - tw.mean()) ** 2))  # slope weights of a least-squares line
    rows = np.array([row.get(int(tid), -1) for tid in track_id], np.int64)
    known = rows >= 0
    known[known] = agents.valid[rows[known], k - back : k + 1].all(axis=1)
    if known.any():
        r = rows[known]
        speed = np.hypot(agents.vx[r, k - back : k + 1], agents.vy[r, k - back : k + 1])
        out[known] = speed @ weights
    return out


def _pick_lane(graph: LaneGraph, matches: Sequence[str], previous: str | None) -> str:
    """The matched lane to follow: the previous one, else a successor of it, else the nearest (matches[0])."""
    if previous is not None:
        if previous in matches:
            return previous
        prev_lane = graph.lanes.get(previous)
        if prev_lane is not None:
            for lid in matches:  # nearest first
                if lid in prev_lane.successors:
                    return lid
    return matches[0]


def lane_following_forecast(
    graph: LaneGraph,
    agents: AgentTracks,
    base: ObjectForecast,
    config: LaneFollowingConfig | None = None,
) -> tuple[ObjectForecast, int]:
    """Move the moving vehicles / bicycles of a constant-velocity forecast along their lanes (module docstring).

    Args:
        graph: the map.
        agents: (N, T) observed tracks whose last sample ``base`` was built from (yaw-rate history).
        base: the constant-velocity forecast (selection, speeds and sizes are kept).
        config: lane matching.

    Returns:
        (forecast, number of objects moved along a lane).
    """
    out, moved, _ = lane_following_forecast_tracked(graph, agents, base, config, ForecastMemory())
    return out, moved


def lane_following_forecast_tracked(
    graph: LaneGraph,
    agents: AgentTracks,
    base: ObjectForecast,
    config: LaneFollowingConfig | None,
    memory: ForecastMemory,
) -> tuple[ObjectForecast, int, ForecastMemory]:
    """:func:`lane_following_forecast` with the previous step's lane associations (``config.hold_lane``).

    Returns:
        (forecast, number of objects moved along a lane, this step's associations).
    """
    cfg = config or LaneFollowingConfig()
    t = base.time_s
    lanes: dict[int, str] = {}
    if base.num_objects == 0:
        return base, 0, ForecastMemory(lanes)
    k = agents.num_steps - 1
    row = {int(tid): i for i, tid in enumerate(agents.track_id)}
    dt = float(t[1] - t[0]) if t.shape[0] > 1 else 0.1
    back = max(1, int(round(cfg.yaw_window_s / dt)))
    x, y, h = base.x.copy(), base.y.copy(), base.heading.copy()
    decay = np.clip(1.0 - t / cfg.offset_decay_s, 0.0, 1.0)
    moved = 0
    movable = (~base.is_static) & np.isin(base.agent_type, (int(AgentType.VEHICLE), int(AgentType.BICYCLE)))
    tau = cfg.accel_decay_s
    accels = (
        np.clip(
            measured_accelerations(agents, base.track_id, cfg.accel_window_s, dt),
            cfg.accel_min_mps2,
            cfg.accel_max_mps2,
        )
        if tau > 0
        else np.zeros(base.num_objects)
    )
    objs = np.flatnonzero(movable if tau > 0 else movable & (base.speed >= cfg.min_speed_mps))
    laned = base.speed[objs] >= cfg.min_speed_mps
    inside = np.zeros(objs.shape, bool)
    if laned.any():
        inside[laned] = graph.in_intersection(np.stack([base.x[objs[laned], 0], base.y[objs[laned], 0]], axis=-1))
    for o, in_junction, try_lane in zip(objs, inside, laned, strict=True):
        xy0 = np.array([base.x[o, 0], base.y[o, 0]])
        h0 = float(base.heading[o, 0])
        tid = int(base.track_id[o])
        r = row.get(tid)
        speed = float(base.speed[o])
        dist = _travel(speed, float(accels[o]), t, tau)
        along_lane = False
        if try_lane:
            match = [
                m
                for m in graph.nearest_lanes(xy0, h0, max_heading_error=cfg.max_heading_rad)
                if m[1] <= cfg.max_lateral_m
            ]
            if match:
                lane_id = _pick_lane(graph, [m[0] for m in match], memory.lanes.get(tid) if cfg.hold_lane else None)
                lanes[tid] = lane_id
                yaw_rate = 0.0
                if r is not None and k - back >= 0 and agents.valid[r, k - back] and agents.valid[r, k]:
                    yaw_rate = float(wrap_angle(agents.heading[r, k] - agents.heading[r, k - back])) / (back * dt)
                turning = abs(yaw_rate) >= cfg.turning_yaw_rate_radps
                if not cfg.junctions_only or in_junction or turning or graph.lanes[lane_id].is_connector:
                    s_m = float(graph.lanes[lane_id].project(xy0[None])[0][0])
                    poly = _lane_polyline(graph, lane_id, s_m, float(dist[-1]) + 5.0, yaw_rate, speed)
                    px, py, ph = _sample_polyline(poly, dist)
                    off = xy0 - poly[0]
                    x[o], y[o], h[o] = px + off[0] * decay, py + off[1] * decay, ph
                    moved += 1
                    along_lane = True
        if not along_lane and tau > 0:  # straight on along the (velocity) heading with the decaying acceleration
            x[o], y[o] = xy0[0] + np.cos(h0) * dist, xy0[1] + np.sin(h0) * dist
    out = ObjectForecast(
        time_s=t,
        track_id=base.track_id,
        agent_type=base.agent_type,
        is_static=base.is_static,
        is_red_light=base.is_red_light,
        x=x,
        y=y,
        heading=h,
        length=base.length,
        width=base.width,
        speed=base.speed,
    )
    return out, moved, ForecastMemory(lanes)


def red_light_forecast(
    graph: LaneGraph,
    connector_ids: Collection[str],
    red: Collection[str],
    ego_xy: Sequence[float],
    time_s: npt.ArrayLike,
    *,
    depth: float = 2.0,
    radius: float = 50.0,
) -> ObjectForecast:
    """Static boxes covering the first ``depth`` [m] of every RED connector in ``connector_ids``.

    Connectors containing ``ego_xy`` (the ego is already inside) or whose entry is farther than ``radius``
    are skipped.
    """
    t = np.asarray(time_s, np.float64)
    ids = sorted(set(connector_ids) & set(red))
    rows: list[tuple[float, float, float, float]] = []
    for lid in ids:
        lane = graph.lanes[lid]
        if lane.length < 1e-3:
            continue
        d = min(depth, lane.length)
        (p,), (hh,) = lane.interpolate([d / 2.0])
        if np.hypot(p[0] - ego_xy[0], p[1] - ego_xy[1]) > radius:
            continue
        if shapely.intersects_xy(lane.polygon, float(ego_xy[0]), float(ego_xy[1])):
            continue
        rows.append((float(p[0]), float(p[1]), float(hh), max(lane.width, 1.0)))
    n = len(rows)
    arr = np.asarray(rows, np.float64).reshape(n, 4)
    return ObjectForecast(
        time_s=t,
        track_id=RED_LIGHT_TRACK_ID_BASE - np.arange(n, dtype=np.int64),
        agent_type=np.full(n, int(AgentType.STATIC), np.int64),
        is_static=np.ones(n, bool),
        is_red_light=np.ones(n, bool),
        x=np.repeat(arr[:, :1], len(t), axis=1),
        y=np.repeat(arr[:, 1:2], len(t), axis=1),
        heading=np.repeat(arr[:, 2:3], len(t), axis=1),
        length=np.full(n, float(depth)),
        width=arr[:, 3].copy(),
        speed=np.zeros(n),
    )


@dataclass(frozen=True)
class EgoBox:
    """The ego's box now: :func:`step_forecast` marks the tracks overlapping it as collided and keeps the objects
    near its centre.

    Attributes:
        x, y: [m] box centre.
        heading: [rad] box heading.
        length, width: [m] box size (> 0).
    """

    x: float
    y: float
    heading: float
    length: float
    width: float

    def __post_init__(self) -> None:
        if not (self.length > 0 and self.width > 0):
            raise ValueError(f"EgoBox length and width must be > 0 [m], got {self.length}, {self.width}")

    @property
    def centre(self) -> tuple[float, float]:
        """(x, y) [m]."""
        return (self.x, self.y)


@dataclass(frozen=True)
class ForecastSettings:
    """What :func:`step_forecast` forecasts: the radius and per-class caps of the constant-velocity forecast, the
    red-light boxes and the forecast mode.

    Attributes:
        radius: [m] objects (and red-light connector entries) within this distance of the ego centre (> 0).
        max_vehicles, max_pedestrians, max_bicycles, max_static: [-] per-class caps, nearest first (>= 0).
        red_light_depth: [m] length of the red-light box at a connector entry (> 0).
        mode: one of :data:`FORECAST_MODES`.
        lane_following: lane matching of ``mode == "lane_following"`` (None: the defaults).
    """

    radius: float
    max_vehicles: int
    max_pedestrians: int
    max_bicycles: int
    max_static: int
    red_light_depth: float
    mode: str = "constant_velocity"
    lane_following: LaneFollowingConfig | None = None

    def __post_init__(self) -> None:
        if self.mode not in FORECAST_MODES:
            raise ValueError(f"unknown forecast mode {self.mode!r}; expected one of {FORECAST_MODES}")
        if not self.radius > 0:
            raise ValueError(f"ForecastSettings.radius must be > 0 [m], got {self.radius}")
        if min(self.max_vehicles, self.max_pedestrians, self.max_bicycles, self.max_static) < 0:
            raise ValueError("ForecastSettings per-class caps must be >= 0")
        if not self.red_light_depth > 0:
            raise ValueError(f"ForecastSettings.red_light_depth must be > 0 [m], got {self.red_light_depth}")


def step_forecast(
    graph: LaneGraph,
    on_route_lane_ids: Collection[str],
    agents: AgentTracks,
    red_lights: Collection[str],
    ego: EgoBox,
    times: FloatArray,
    collided: set[int],
    settings: ForecastSettings,
) -> ObjectForecast:
    """One planning step's forecast (PDM recipe step 5, shared by ``pdm-closed`` and ``gcpgp-opt``).

    Tracks overlapping the ego box now are added to ``collided`` (the caller's per-scenario set: a track
    collides once and is then ignored), then the constant-velocity forecast of the remaining objects within
    ``settings.radius`` [m] (per-class caps) — moved along their lanes when ``settings.mode == "lane_following"``
    — is joined with the RED on-route connectors as static obstacles.
    """
    objects, _ = step_forecast_tracked(graph, on_route_lane_ids, agents, red_lights, ego, times, collided, settings)
    return objects


def step_forecast_tracked(
    graph: LaneGraph,
    on_route_lane_ids: Collection[str],
    agents: AgentTracks,
    red_lights: Collection[str],
    ego: EgoBox,
    times: FloatArray,
    collided: set[int],
    settings: ForecastSettings,
    memory: ForecastMemory | None = None,
) -> tuple[ObjectForecast, ForecastMemory]:
    """:func:`step_forecast` carrying a :class:`ForecastMemory` from the previous step: (forecast, memory).

    Tracks overlapping the ego box now are added to ``collided`` (the caller's per-scenario set: a track
    collides once and is then ignored), then the constant-velocity forecast of the remaining objects within
    ``settings.radius`` [m] (per-class caps) — moved along their lanes when ``settings.mode == "lane_following"``
    — is joined with the RED on-route connectors as static obstacles.
    """
    from gcpgp_opt.metrics.boxes import boxes_overlap

    k = agents.num_steps - 1
    centre = ego.centre
    if agents.num_agents:
        ego_c = box_corners(ego.x, ego.y, ego.heading, ego.length, ego.width)
        ag_c = box_corners(
            agents.x[:, k], agents.y[:, k], agents.heading[:, k], agents.length[:, k], agents.width[:, k]
        )
        hit = boxes_overlap(ego_c[None], ag_c) & agents.valid[:, k]
        collided.update(int(i) for i in agents.track_id[hit])
    objects = constant_velocity_forecast(
        agents,
        centre,
        times,
        radius=settings.radius,
        max_vehicles=settings.max_vehicles,
        max_pedestrians=settings.max_pedestrians,
        max_bicycles=settings.max_bicycles,
        max_static=settings.max_static,
        exclude_ids=collided,
    )
    mem = memory if memory is not None else ForecastMemory()
    if settings.mode == "lane_following":
        objects, _, mem = lane_following_forecast_tracked(graph, agents, objects, settings.lane_following, mem)
    connectors = [lid for lid in sorted(on_route_lane_ids) if graph.lanes[lid].is_connector]
    depth, radius = settings.red_light_depth, settings.radius
    red = red_light_forecast(graph, connectors, red_lights, centre, times, depth=depth, radius=radius)
    return ObjectForecast.concatenate([objects, red]), mem
