"""Learned planners built on the PGP model: ``pgp``, ``gcpgp``, ``filter-on-route``, ``node-features``,
``soft-mask``, ``hard-mask-train``.

Every step :class:`PGPPlanner` builds a :class:`~gcpgp_opt.predict.batch.PGPSample` from the planner input
(ego history, agent history, RED connectors) with the map and route given at initialisation (one
:class:`~gcpgp_opt.predict.features.MapNodeCache` per planner), runs the model under ``torch.inference_mode`` on one
thread with K = 1000 samples and a per-step generator seeded from ``(seed, iteration)``, takes one of the 10
modes and converts it from the ego rear-axle frame to the map frame and into a
:class:`~gcpgp_opt.types.Trajectory` (:func:`mode_to_trajectory`: the current pose at t = 0, the 16 waypoints
at 0.5 .. 8 s, a cubic spline through them clamped to the current velocity, sampled every 0.1 s; heading
from the spline tangent - GC-PGP's ``interpolate_yaw`` - held below 0.2 m/s; speed and acceleration by
differentiation).

Variants (the factory functions are registered lazily in :mod:`gcpgp_opt.planners.registry`):

=================  =====================================  ==============================================
name               weights (``checkpoints/<dir>/model.pt``)  inference
=================  =====================================  ==============================================
pgp                pgp                                    no route mask, most probable mode
gcpgp              pgp (same weights)                     hard route mask (+ on-route start node)
filter-on-route    pgp                                    no mask; most probable mode whose end point is
                                                          within 5 m of an on-route centreline, else the
                                                          mode closest to the route
node-features      node-features (on-route node feature)  no mask
soft-mask          soft-mask (learnt beta)                soft mask
hard-mask-train    hard-mask-train                        hard mask (also used in training)
=================  =====================================  ==============================================

Mode selection (``selection``; :class:`PGPPlannerOptions`):

* ``most-probable`` (PGP, and GC-PGP as published): the rank-1 mode.
* ``filter-on-route`` (tuplan_garage's ``filter_trajectories_by_endpoint``, the paper's "filter on route"
  baseline): the most probable mode whose 8 s waypoint lies within ``filter_radius_m`` (5 m) of an on-route
  lane centreline, else the mode closest to the route. It *selects* among the model's modes; no waypoint is
  moved. The ``filter-on-route`` planner always uses it; ``gcpgp``, ``node-features``, ``soft-mask`` and
  ``hard-mask-train`` take it as an option (``selection="filter-on-route"``, or ``selection:
  filter-on-route`` in a YAML file given as ``config``, e.g. ``gcpgp-opt benchmark --planners gcpgp
  --planner-config gcpgp=FILE.yaml``); ``pgp`` refuses it (PGP stays free of route information). Every
  filtered step is counted: ``fallback.route_filter.reselected`` = 1 when a mode other than the most
  probable one was taken, ``fallback.route_filter.no_mode_within`` = 1 when no mode ended within the radius.

Why the option exists for ``gcpgp`` (issue #4, measured on synthetic-intersections seed 0): the hard mask keeps
every sampled traversal on route, but the decoder does not follow a traversal's lateral geometry (with the
committed ``pgp`` weights a right-turn traversal whose last node is 12-47 m to the side decodes to
trajectories ending only 1-16 m to the side), so turns are under-cut and ~12 % of the selected plans still end
> 5 m from the route. Decoding the expert's own (ground-truth) traversal for all K samples still leaves 8.4 % of
the selected plans and 14.6 % of the samples off route (hard mask: 12.0 % / 14.4 %, no mask: 16.6 % / 22.1 %;
500 steps of 50 scenarios), so no traversal handling at inference can remove them; the remedy inside the
model is training (e.g. GC-PGP's stage of pre-training on ground-truth traversals), the remedy at inference is
this filter (measured: gcpgp 12.4 % -> 0.0 % off route, OLS 53.0 -> 54.4, 1,853 of 15,000 steps reselected).

Every step reports ``pgp.mode_index`` (sorted mode index taken) and ``pgp.end_route_distance_m`` [m]
(distance of the taken mode's 8 s waypoint to the nearest on-route lane centreline; nan without a route).

Failures never crash the simulation: a :class:`~gcpgp_opt.predict.features.FeatureError` or a model
failure (exception or non-finite output) gives a constant-deceleration stop along the route lane centreline
(:func:`stop_trajectory`), counted in :meth:`PGPPlanner.step_report` as ``fallback.features`` /
``fallback.model``; stage timings are ``time_ms.features`` / ``time_ms.model`` / ``time_ms.postprocess``.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import shapely
import torch
from scipy.interpolate import CubicSpline

from gcpgp_opt import resources
from gcpgp_opt.config import load_config
from gcpgp_opt.maps.lane_graph import LaneGraph, interpolate_polyline, project_on_polyline
from gcpgp_opt.maps.route import Route
from gcpgp_opt.planners.base import MIN_HORIZON_S, AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.predict.batch import FUTURE_STEPS, PGPBatch
from gcpgp_opt.predict.checkpoint import load_checkpoint
from gcpgp_opt.predict.features import FeatureConfig, FeatureError, MapNodeCache, build_sample, collate
from gcpgp_opt.predict.model import PGPModel
from gcpgp_opt.types import EgoStates, FloatArray, Trajectory, wrap_angle

CHECKPOINT_DIR = resources.CHECKPOINT_DIR
"""Committed checkpoints: ``checkpoints/<variant>/model.pt`` (see :mod:`gcpgp_opt.resources`)."""

MODE_TIMES_S: FloatArray = 0.5 * np.arange(1, FUTURE_STEPS + 1, dtype=np.float64)
"""(16,) [s] times of the model's waypoints (0.5 .. 8 s)."""

HEADING_HOLD_SPEED_MPS = 0.2
"""[m/s] below this spline speed the heading is held (no heading from jitter)."""

SELECTIONS = ("most-probable", "filter-on-route")

ROUTE_FILTER_RADIUS_M = 5.0
"""[m] default end-point radius of ``filter-on-route`` (GC-PGP's threshold, the same as the off-route metric)."""


@dataclass(frozen=True)
class PGPPlannerOptions:
    """Inference options of a PGP-family planner (YAML: the ``config`` option of the factories).

    Attributes:
        selection: ``most-probable`` or ``filter-on-route`` (module docstring); None = the planner's default
            (``filter-on-route`` for the planner of that name, else ``most-probable``).
        filter_radius_m: [m] end-point distance to an on-route centreline accepted by ``filter-on-route``.
        num_samples: K sampled traversals per step (None = the model's, 1000).
        num_threads: torch threads during the forward (None = leave as is).
        fallback_decel: [m/s^2] deceleration of the counted fallback stop.
        resample_per_step: True (the paper's inference): a fresh generator seeded from ``(seed, iteration)``
            every step. False: common random numbers, the same ``seed`` every step, so consecutive steps draw
            the same uniforms and latents and their modes differ only where the inputs do (less plan-to-plan
            sampling noise).
    """

    selection: str | None = None
    filter_radius_m: float = ROUTE_FILTER_RADIUS_M
    num_samples: int | None = None
    num_threads: int | None = 1
    fallback_decel: float = 3.0
    resample_per_step: bool = True

    def __post_init__(self) -> None:
        if self.selection is not None and self.selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {SELECTIONS}, got {self.selection!r}")
        if not (math.isfinite(self.filter_radius_m) and self.filter_radius_m > 0):
            raise ValueError(f"filter_radius_m must be a positive finite distance [m], got {self.filter_radius_m}")
        if self.num_samples is not None and self.num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {self.num_samples}")
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"num_threads must be >= 1, got {self.num_threads}")
        if not (math.isfinite(self.fallback_decel) and self.fallback_decel > 0):
            raise ValueError(f"fallback_decel must be a positive deceleration [m/s^2], got {self.fallback_decel}")


def load_planner_options(path: str | os.PathLike[str]) -> PGPPlannerOptions:
    """:class:`PGPPlannerOptions` from a YAML file.

    Raises:
        ConfigError: missing file, unknown key, wrong type or a failed range check.
    """
    return load_config(PGPPlannerOptions, path)


class ModeSelection(NamedTuple):
    """Outcome of :meth:`PGPPlanner.select`.

    Attributes:
        mode: sorted mode index to execute.
        end_route_distance_m: [m] distance of that mode's last waypoint to the nearest on-route lane
            centreline (nan without route geometry).
        reselected: ``filter-on-route`` took a mode other than the most probable one.
        no_mode_within: ``filter-on-route`` found no mode within the radius (the closest was taken).
    """

    mode: int
    end_route_distance_m: float
    reselected: bool
    no_mode_within: bool


class ModelFailure(RuntimeError):
    """The model raised or produced non-finite modes."""


class ModePrediction(NamedTuple):
    """All modes of one planning step in the map frame.

    Attributes:
        modes_xy: (M, 16, 2) [m] rear-axle waypoints, map frame, sorted by probability (0 = best).
        probs: (M,) mode probabilities (sum to 1).
        times_s: (16,) [s] waypoint times relative to now (0.5 .. 8 s).
    """

    modes_xy: FloatArray
    probs: FloatArray
    times_s: FloatArray


def ego_to_map(xy: FloatArray, x0: float, y0: float, heading0: float) -> FloatArray:
    """(..., 2) points from the ego rear-axle frame (x forward, y left) to the map frame [m]."""
    c, s = np.cos(heading0), np.sin(heading0)
    p = np.asarray(xy, np.float64)
    return np.stack([x0 + c * p[..., 0] - s * p[..., 1], y0 + s * p[..., 0] + c * p[..., 1]], axis=-1)


def mode_to_trajectory(
    mode_xy: FloatArray,
    times_s: FloatArray,
    ego: EgoStates,
    dt: float = 0.1,
    horizon_s: float = MIN_HORIZON_S,
) -> Trajectory:
    """Map-frame waypoints (T, 2) at ``times_s`` (T,) -> a Trajectory from the current state every ``dt``.

    The current rear-axle pose is prepended at t = 0; x(t) and y(t) are cubic splines clamped at t = 0 to the
    current velocity vector (so the plan continues the current motion) and "not-a-knot" at the end; headings
    are the spline tangents (held when slower than ``HEADING_HOLD_SPEED_MPS``; the first is the current
    heading); velocity = spline speed, acceleration = its time derivative. Beyond the last waypoint the
    trajectory is extended at constant velocity up to ``horizon_s``.
    """
    if ego.time_s.shape != (1,):
        raise ValueError("mode_to_trajectory needs the single current ego state")
    p = np.asarray(mode_xy, np.float64)
    tw = np.asarray(times_s, np.float64)
    if p.shape != (tw.shape[0], 2) or not np.all(np.isfinite(p)):
        raise ValueError("mode waypoints must be a finite (T, 2) array matching times_s")
    x0, y0, h0 = float(ego.x[0]), float(ego.y[0]), float(ego.heading[0])
    v0 = float(ego.velocity[0])
    t = np.concatenate([[0.0], tw])
    pts = np.concatenate([[[x0, y0]], p])
    vel0 = (v0 * np.cos(h0), v0 * np.sin(h0))
    sx = CubicSpline(t, pts[:, 0], bc_type=((1, vel0[0]), "not-a-knot"))
    sy = CubicSpline(t, pts[:, 1], bc_type=((1, vel0[1]), "not-a-knot"))
    n = int(round(max(horizon_s, float(tw[-1])) / dt)) + 1
    tq: FloatArray = dt * np.arange(n, dtype=np.float64)
    inside = tq <= tw[-1] + 1e-9
    ti = np.where(inside, tq, tw[-1])
    x, y = sx(ti), sy(ti)
    vx, vy = sx(ti, 1), sy(ti, 1)
    # constant-velocity extension past the last waypoint
    extra = np.where(inside, 0.0, tq - tw[-1])
    x = x + vx * extra
    y = y + vy * extra
    speed = np.hypot(vx, vy)
    raw_h = np.arctan2(vy, vx)
    moving = speed >= HEADING_HOLD_SPEED_MPS
    moving[0] = False
    idx = np.maximum.accumulate(np.where(moving, np.arange(n), 0))
    heading = np.where(idx > 0, raw_h[idx], h0)
    heading[0] = h0
    # the spline speed is unsigned; keep the sign of a reversing start
    velocity = speed.copy()
    velocity[0] = v0
    acceleration = np.gradient(velocity, tq)
    return Trajectory(time_s=tq, x=x, y=y, heading=wrap_angle(heading), velocity=velocity, acceleration=acceleration)


def _route_polyline(graph: LaneGraph, route: Route, xy: tuple[float, float], heading: float) -> FloatArray | None:
    """Centreline ahead of the ego along on-route lanes (nearest aligned lane, then on-route successors)."""
    try:
        start = graph.nearest_lane(xy, heading, max_distance=5.0)
    except LookupError:
        return None
    lanes = [start]
    length = graph.lanes[start].length
    while length < 200.0 and len(lanes) < 50:
        succ = graph.lanes[lanes[-1]].successors
        if not succ:
            break
        on = [s for s in succ if route.is_on_route(s)]
        nxt = (on or list(succ))[0]
        if nxt in lanes:
            break
        lanes.append(nxt)
        length += graph.lanes[nxt].length
    return graph.concatenate_centerlines(lanes)


def stop_trajectory(
    ego: EgoStates,
    path: FloatArray | None,
    decel: float = 3.0,
    dt: float = 0.1,
    horizon_s: float = MIN_HORIZON_S,
    blend_m: float = 10.0,
) -> Trajectory:
    """Constant-deceleration stop from the current state, along ``path`` (P, 2) when given, else straight.

    The lateral offset from the path at the start fades out linearly over ``blend_m`` [m] of travel, so the
    first sample is exactly the current pose. ``decel`` [m/s^2] > 0.
    """
    if decel <= 0:
        raise ValueError("decel must be positive")
    x0, y0, h0 = float(ego.x[0]), float(ego.y[0]), float(ego.heading[0])
    v0 = max(float(ego.velocity[0]), 0.0)
    n = int(round(horizon_s / dt)) + 1
    t: FloatArray = dt * np.arange(n, dtype=np.float64)
    t_stop = v0 / decel
    tc = np.minimum(t, t_stop)
    s = v0 * tc - 0.5 * decel * tc**2
    v = np.maximum(v0 - decel * t, 0.0)
    a = np.where(t < t_stop, -decel, 0.0)
    if path is None or len(path) < 2:
        xy = np.stack([x0 + s * np.cos(h0), y0 + s * np.sin(h0)], axis=-1)
        h = np.full(n, h0)
    else:
        # extend the path straight so the stop distance always fits
        end_h = float(np.arctan2(*(path[-1] - path[-2])[::-1]))
        ext = path[-1] + np.outer([50.0, 100.0], [np.cos(end_h), np.sin(end_h)])
        p = np.concatenate([path, ext])
        s0, _, _ = project_on_polyline(p, np.array([[x0, y0]]))
        pts, hs = interpolate_polyline(p, s0[0] + s)
        base, _ = interpolate_polyline(p, s0[:1])
        w = np.clip(1.0 - s / blend_m, 0.0, 1.0)[:, None]
        xy = pts + w * (np.array([x0, y0]) - base[0])
        h = wrap_angle(h0 + (1.0 - w[:, 0]) * wrap_angle(hs - h0))
    return Trajectory(time_s=t, x=xy[:, 0], y=xy[:, 1], heading=wrap_angle(h), velocity=v, acceleration=a)


@contextlib.contextmanager
def _torch_threads(n: int | None) -> Iterator[None]:
    if n is None:
        yield
        return
    old = torch.get_num_threads()
    if old != n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if old != n:
            torch.set_num_threads(old)


class PGPPlanner(AbstractPlanner):
    """A PGP-family planner (see the module docstring for the variants).

    Args:
        model: trained model (put in eval mode here).
        feature_config: the feature config the model was trained with.
        name: registry name (reports).
        route_conditioning: model forward override (None = the model's own variant).
        seed: base seed of the per-step generators.
        options: the inference options (:class:`PGPPlannerOptions`: selection, K, torch threads, route-filter
            radius, fallback deceleration, per-step resampling); None = the defaults. A ``selection`` of None
            means ``most-probable`` here (the factories resolve the per-planner default before).
    """

    def __init__(
        self,
        model: PGPModel,
        feature_config: FeatureConfig,
        name: str = "pgp",
        route_conditioning: str | None = None,
        seed: int = 0,
        options: PGPPlannerOptions | None = None,
    ) -> None:
        opts = options if options is not None else PGPPlannerOptions()
        selection = opts.selection or "most-probable"
        if selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}")
        if model.config.node_feat_size != feature_config.num_node_features:
            raise ValueError("model and feature config disagree on the node feature count")
        model.effective_mode(route_conditioning)  # validates the override
        self.model = model.eval()
        self.feature_config = feature_config
        self.name = name
        self.route_conditioning = route_conditioning
        self.selection = selection
        self.seed = int(seed)
        self.num_samples = opts.num_samples
        self.num_threads = opts.num_threads
        self.filter_radius_m = float(opts.filter_radius_m)
        self.fallback_decel = float(opts.fallback_decel)
        self.resample_per_step = bool(opts.resample_per_step)
        self._init: PlannerInitialization | None = None
        self._cache = MapNodeCache(max_maps=1)
        self._route_geom: shapely.Geometry | None = None
        self._report: dict[str, float] = {}

    # ------------------------------------------------------------------ API
    def initialize(self, initialization: PlannerInitialization) -> None:
        self._init = initialization
        self._cache = MapNodeCache(max_maps=1)
        lanes = [
            initialization.map.lanes[lid].centerline
            for lid in initialization.route.on_route_lane_ids
            if lid in initialization.map.lanes
        ]
        self._route_geom = shapely.MultiLineString(lanes) if lanes else None
        self._report = {}

    def _require_init(self) -> PlannerInitialization:
        if self._init is None:
            raise RuntimeError(f"planner {self.name!r}: initialize() must be called before planning")
        return self._init

    def _features(self, current_input: PlannerInput) -> PGPBatch:
        init = self._require_init()
        sample = build_sample(
            init.map,
            init.route,
            current_input.ego_history,
            current_input.agent_history,
            current_input.red_lights,
            self.feature_config,
            node_cache=self._cache,
        )
        return collate([sample])

    def _run_model(self, batch: PGPBatch, iteration: int) -> tuple[FloatArray, FloatArray]:
        step = int(iteration) if self.resample_per_step else 0
        gen = torch.Generator().manual_seed(self.seed * 1_000_003 + step)
        try:
            with _torch_threads(self.num_threads), torch.inference_mode():
                out = self.model(
                    batch,
                    generator=gen,
                    route_conditioning=self.route_conditioning,
                    num_samples=self.num_samples,
                )
        except (RuntimeError, ValueError, IndexError) as exc:
            raise ModelFailure(f"{type(exc).__name__}: {exc}") from exc
        modes = out.modes[0].double().numpy()
        probs = out.probs[0].double().numpy()
        if not (np.all(np.isfinite(modes)) and np.all(np.isfinite(probs))):
            raise ModelFailure("non-finite model output")
        return modes, probs

    def predict_modes(self, current_input: PlannerInput) -> ModePrediction:
        """All M modes with probabilities, map frame (rear axle), for the current input.

        Raises:
            FeatureError: the features cannot be built (e.g. no lane near the ego).
            ModelFailure: the model raised or returned non-finite values.
        """
        batch = self._features(current_input)
        modes, probs = self._run_model(batch, current_input.iteration)
        ego = current_input.ego_state
        return ModePrediction(
            modes_xy=ego_to_map(modes, float(ego.x[0]), float(ego.y[0]), float(ego.heading[0])),
            probs=probs,
            times_s=MODE_TIMES_S.copy(),
        )

    def select(self, pred: ModePrediction) -> ModeSelection:
        """The mode to execute (``selection`` rule) with its end-point distance to the route and the filter's
        counters (module docstring). Without route geometry every rule takes the most probable mode."""
        best = int(np.argmax(pred.probs))
        if self._route_geom is None:
            return ModeSelection(best, float("nan"), False, False)
        d = np.asarray(shapely.distance(shapely.points(pred.modes_xy[:, -1]), self._route_geom), np.float64)
        if self.selection == "most-probable":
            return ModeSelection(best, float(d[best]), False, False)
        ok = d <= self.filter_radius_m
        if np.any(ok):
            k = int(np.flatnonzero(ok)[np.argmax(pred.probs[ok])])
            return ModeSelection(k, float(d[k]), k != best, False)
        k = int(np.argmin(d))
        return ModeSelection(k, float(d[k]), k != best, True)

    def select_mode(self, pred: ModePrediction) -> int:
        """Index of the mode to execute (``selection`` rule)."""
        return self.select(pred).mode

    def _fallback(self, current_input: PlannerInput) -> Trajectory:
        init = self._require_init()
        ego = current_input.ego_state
        path = _route_polyline(init.map, init.route, (float(ego.x[0]), float(ego.y[0])), float(ego.heading[0]))
        return stop_trajectory(ego, path, decel=self.fallback_decel, dt=init.dt)

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        init = self._require_init()
        rep = {
            "fallback.features": 0.0,
            "fallback.model": 0.0,
            "time_ms.features": 0.0,
            "time_ms.model": 0.0,
            "time_ms.postprocess": 0.0,
        }
        self._report = rep
        t0 = time.perf_counter()
        try:
            batch = self._features(current_input)
        except FeatureError:
            rep["time_ms.features"] = 1e3 * (time.perf_counter() - t0)
            rep["fallback.features"] = 1.0
            return self._fallback(current_input)
        t1 = time.perf_counter()
        rep["time_ms.features"] = 1e3 * (t1 - t0)
        try:
            modes, probs = self._run_model(batch, current_input.iteration)
        except ModelFailure:
            rep["time_ms.model"] = 1e3 * (time.perf_counter() - t1)
            rep["fallback.model"] = 1.0
            return self._fallback(current_input)
        t2 = time.perf_counter()
        rep["time_ms.model"] = 1e3 * (t2 - t1)
        ego = current_input.ego_state
        pred = ModePrediction(
            modes_xy=ego_to_map(modes, float(ego.x[0]), float(ego.y[0]), float(ego.heading[0])),
            probs=probs,
            times_s=MODE_TIMES_S.copy(),
        )
        sel = self.select(pred)
        k = sel.mode
        rep["pgp.mode_index"] = float(k)
        rep["pgp.end_route_distance_m"] = sel.end_route_distance_m
        if self.selection == "filter-on-route":
            rep["fallback.route_filter.reselected"] = float(sel.reselected)
            rep["fallback.route_filter.no_mode_within"] = float(sel.no_mode_within)
        traj = mode_to_trajectory(pred.modes_xy[k], pred.times_s, ego, dt=init.dt)
        if not traj.is_finite():
            rep["fallback.model"] = 1.0
            traj = self._fallback(current_input)
        rep["time_ms.postprocess"] = 1e3 * (time.perf_counter() - t2)
        return traj

    def step_report(self) -> dict[str, float]:
        return dict(self._report)


# ---------------------------------------------------------------------- factories
def _load(variant_dir: str, checkpoint: str | None) -> tuple[PGPModel, FeatureConfig]:
    path = Path(checkpoint) if checkpoint is not None else resources.checkpoint_path(variant_dir)
    ck = load_checkpoint(path)
    return ck.model, ck.feature_config


def _options(name: str, options: dict[str, Any], fixed_selection: str | None) -> PGPPlannerOptions:
    """Planner options from ``config`` (a YAML path or a :class:`PGPPlannerOptions`) plus keyword overrides."""
    cfg = options.pop("config", None)
    if cfg is None:
        base = PGPPlannerOptions()
    elif isinstance(cfg, PGPPlannerOptions):
        base = cfg
    elif isinstance(cfg, str | os.PathLike):
        base = load_planner_options(cfg)
    else:
        raise ValueError(f"planner {name!r}: config must be a YAML path or PGPPlannerOptions, got {type(cfg).__name__}")
    known = set(asdict(base))
    unknown = sorted(set(options) - known)
    if unknown:
        raise ValueError(f"planner {name!r}: unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    opts = PGPPlannerOptions(**{**asdict(base), **options})
    if fixed_selection is not None and opts.selection not in (None, fixed_selection):
        raise ValueError(
            f"planner {name!r} always uses selection {fixed_selection!r}"
            + (" (PGP gets no route information; use 'filter-on-route')" if name == "pgp" else "")
        )
    chosen = fixed_selection or opts.selection or "most-probable"
    return PGPPlannerOptions(**{**asdict(opts), "selection": chosen})


def _make(
    name: str,
    variant_dir: str,
    checkpoint: str | None,
    seed: int,
    route_conditioning: str | None,
    options: dict[str, Any],
    fixed_selection: str | None = None,
) -> PGPPlanner:
    opts = _options(name, dict(options), fixed_selection)
    model, fcfg = _load(variant_dir, checkpoint)
    return PGPPlanner(model, fcfg, name=name, route_conditioning=route_conditioning, seed=seed, options=opts)


def make_pgp(checkpoint: str | None = None, seed: int = 0, **options: Any) -> PGPPlanner:
    """PGP: no route information, most probable mode (``checkpoints/pgp``; ``selection`` is fixed)."""
    return _make("pgp", "pgp", checkpoint, seed, "none", options, fixed_selection="most-probable")


def make_gcpgp(checkpoint: str | None = None, seed: int = 0, **options: Any) -> PGPPlanner:
    """GC-PGP: the PGP weights with the hard route mask at inference (most probable mode unless
    ``selection="filter-on-route"``; options: :class:`PGPPlannerOptions` fields or ``config`` = YAML path)."""
    return _make("gcpgp", "pgp", checkpoint, seed, "hard", options)


def make_filter_on_route(checkpoint: str | None = None, seed: int = 0, **options: Any) -> PGPPlanner:
    """PGP output filtered by end point within 5 m of an on-route centreline (``selection`` is fixed)."""
    return _make("filter-on-route", "pgp", checkpoint, seed, "none", options, fixed_selection="filter-on-route")


def make_node_features(checkpoint: str | None = None, seed: int = 0, **options: Any) -> PGPPlanner:
    """PGP trained with the on-route node feature (``checkpoints/node-features``)."""
    return _make("node-features", "node-features", checkpoint, seed, "none", options)


def make_soft_mask(checkpoint: str | None = None, seed: int = 0, **options: Any) -> PGPPlanner:
    """PGP trained with the learnable soft route mask (``checkpoints/soft-mask``)."""
    return _make("soft-mask", "soft-mask", checkpoint, seed, "soft", options)


def make_hard_mask_train(checkpoint: str | None = None, seed: int = 0, **options: Any) -> PGPPlanner:
    """PGP trained and run with the hard route mask (``checkpoints/hard-mask-train``)."""
    return _make("hard-mask-train", "hard-mask-train", checkpoint, seed, "hard", options)
