"""The Frenet frame of the route: reference path, lane corridor and speed limits (:class:`RouteFrame`), the
forecast objects in it (:class:`ObjectsInFrame`), a lateral plan l(s) (:class:`PathPlan`) and the arc length of
such a path (:class:`ArcLength`). Station s [m] of the rear axle along the reference path, lateral offset l [m],
left +.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.planners.centerline import RoutePath
from gcpgp_opt.planners.forecast import ObjectForecast
from gcpgp_opt.types import FloatArray, wrap_angle
from solvers.path_qp import PathQPResult
from solvers.reference_path import ReferencePath

_CORRIDOR_STEP_M = 1.0  # [m] station spacing of the precomputed lane corridor
_CORRIDOR_HALF_SPAN_M = 10.0  # [m] normals are cast this far to each side
_DEFAULT_HALF_LANE_M = 1.75  # [m] corridor half width where no lane polygon is found


# ------------------------------------------------------------------------------------------------ frame
@dataclass(frozen=True)
class ReferenceFit:
    """How :meth:`RouteFrame.build` fits the reference path (:meth:`ReferencePath.from_polyline`): a smoothing fit
    where the interpolating spline curves more than the car can steer, or its curvature jumps at a kinked join.

    Attributes:
        max_curvature: [1/m] curvature bound of the fit (None: always interpolate).
        max_deviation: [m] the fit never moves a vertex farther than this.
        max_curvature_rate: [1/m^2] bound on |dκ/ds| (None: no rate bound).
        rate_max_deviation: [m] the deviation cap when only the rate bound is broken (None: ``max_deviation``).
    """

    max_curvature: float | None = None
    max_deviation: float = 0.5
    max_curvature_rate: float | None = None
    rate_max_deviation: float | None = None

    def __post_init__(self) -> None:
        if self.max_curvature is not None and not (self.max_curvature > 0 and self.max_deviation > 0):
            raise ValueError("max_curvature and max_deviation must be > 0")
        if self.max_curvature_rate is not None and not (self.max_curvature_rate > 0 and self.max_deviation > 0):
            raise ValueError("max_curvature_rate and max_deviation must be > 0")
        if self.rate_max_deviation is not None and not self.rate_max_deviation > 0:
            raise ValueError("rate_max_deviation must be > 0")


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
        fit: ReferenceFit = ReferenceFit(),
        extension_m: float = 0.0,
    ) -> RouteFrame:
        """Reference path (spline at ``ds``), lane corridor, speed limits and connector spans of a centreline.

        ``extension_m`` [m]: where the route ends with the centreline, its reference path continues straight for
        this long past the end (the corridor and speed limit of the last lane carry on): whether the plan may
        enter it is the speed plan's route-end rule (:meth:`gcpgp_opt.opt.speed_plan.SpeedPlanner.speed_bounds`).

        ``fit``: the curvature / curvature-rate bounds of the reference fit (:class:`ReferenceFit`).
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
            points, ds, fit.max_curvature, fit.max_deviation, fit.max_curvature_rate, fit.rate_max_deviation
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
class ObjectsInFrame:
    """Forecast objects in the reference frame, (O, T) arrays: station, lateral offset, half extents along /
    across the path, speed along the path [m/s]; ``a_along`` (O,) [m/s^2] the measured acceleration along the
    path now (0 where not measured); ``is_red_light`` / ``is_static`` (O,)."""

    s: FloatArray
    l: FloatArray
    half_lon: FloatArray
    half_lat: FloatArray
    v_along: FloatArray
    dheading: FloatArray
    a_along: FloatArray
    is_red_light: np.ndarray
    is_static: np.ndarray

    def __post_init__(self) -> None:
        o = self.is_static.shape[0]
        if self.a_along.shape != (o,) or self.is_red_light.shape != (o,):
            raise ValueError(f"ObjectsInFrame: a_along / is_red_light must be ({o},)")

    @classmethod
    def build(
        cls, ref: ReferencePath, forecast: ObjectForecast, num_samples: int, accel: FloatArray | None = None
    ) -> ObjectsInFrame:
        """``accel``: (O,) [m/s^2] the objects' measured accelerations along their heading (None: 0)."""
        o = forecast.num_objects
        n = min(num_samples, forecast.time_s.shape[0])
        if o == 0:
            z = np.zeros((0, n))
            return cls(z, z, z, z, z, z, np.zeros(0), np.zeros(0, bool), np.zeros(0, bool))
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
        a = np.zeros(o) if accel is None else np.asarray(accel, np.float64)
        a_along = np.where(forecast.is_static, 0.0, a * np.cos(dh[:, 0]))
        return cls(
            s, l, half_lon, half_lat, v_along, dh, a_along, forecast.is_red_light.copy(), forecast.is_static.copy()
        )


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
