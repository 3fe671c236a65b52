"""Urban Driver planner.

Planner (:class:`UrbanDriverPlanner`, registered as ``urban-driver``, ``urban-driver-520k``,
``urban-driver-150k``): the predicted x/y are taken to the map frame and converted like the PGP planners
(:func:`gcpgp_opt.predict.planners.mode_to_trajectory`: current state prepended, spline through the
waypoints, heading/speed from the spline, 0.1 s, >= 8 s; the predicted headings are trained but not used).
A :class:`UrbanDriverFeatureError` or a model failure gives the braking trajectory along the route lane
(``stop_trajectory``), counted as ``fallback.features`` / ``fallback.model`` in
:meth:`UrbanDriverPlanner.step_report`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gcpgp_opt.planners.base import AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.predict.features import FeatureError
from gcpgp_opt.predict.planners import (
    CHECKPOINT_DIR,
    MODE_TIMES_S,
    _route_polyline,
    _torch_threads,
    ego_to_map,
    mode_to_trajectory,
    stop_trajectory,
)
from gcpgp_opt.predict.urban_driver.checkpoint import load_checkpoint
from gcpgp_opt.predict.urban_driver.config import PRESETS, UrbanDriverFeatureConfig
from gcpgp_opt.predict.urban_driver.features import MapPolylineCache, UrbanDriverFeatures, features_from_planner_input
from gcpgp_opt.predict.urban_driver.model import UrbanDriverModel
from gcpgp_opt.types import (
    FloatArray,
    Trajectory,
)


class UrbanDriverPlanner(AbstractPlanner):
    """Runs the Urban Driver network every step (open-loop imitation policy; see the module docstring).

    Args:
        model: trained model (put in eval mode).
        feature_config: the feature config it was trained with.
        name: registry name.
        seed: kept for the registry interface (inference is deterministic: no sampling, no dropout).
        num_threads: torch threads during the forward (restored afterwards; None = leave as is).
        fallback_decel: [m/s^2] deceleration of the fallback stop along the route lane.
    """

    def __init__(
        self,
        model: UrbanDriverModel,
        feature_config: UrbanDriverFeatureConfig,
        name: str = "urban-driver",
        seed: int = 0,
        num_threads: int | None = 1,
        fallback_decel: float = 3.0,
    ) -> None:
        if model.config.feature_dim != feature_config.feature_dim:
            raise ValueError("model and feature config disagree on feature_dim")
        if not fallback_decel > 0:
            raise ValueError("fallback_decel must be positive")
        self.model = model.eval()
        self.feature_config = feature_config
        self.name = name
        self.seed = int(seed)
        self.num_threads = num_threads
        self.fallback_decel = float(fallback_decel)
        self._init: PlannerInitialization | None = None
        self._cache: MapPolylineCache | None = None
        self._report: dict[str, float] = {}

    def initialize(self, initialization: PlannerInitialization) -> None:
        self._init = initialization
        self._cache = MapPolylineCache.build(initialization.map, self.feature_config.densify_step_m)
        self._report = {}

    def _require_init(self) -> tuple[PlannerInitialization, MapPolylineCache]:
        if self._init is None or self._cache is None:
            raise RuntimeError(f"planner {self.name!r}: initialize() must be called before planning")
        return self._init, self._cache

    def features(self, current_input: PlannerInput) -> UrbanDriverFeatures:
        """The model input for this step (raises :class:`UrbanDriverFeatureError`)."""
        init, cache = self._require_init()
        return features_from_planner_input(init, current_input, self.feature_config, cache)

    def predict(self, features: UrbanDriverFeatures) -> FloatArray:
        """(16, 3) ego-frame x, y, heading at 0.5 .. 8 s; raises RuntimeError on a failing / non-finite model."""
        with _torch_threads(self.num_threads), torch.no_grad():
            out = self.model(features.to_torch())[0].double().numpy()
        if not np.all(np.isfinite(out)):
            raise RuntimeError("non-finite Urban Driver output")
        return out

    def _fallback(self, current_input: PlannerInput) -> Trajectory:
        init, _ = self._require_init()
        ego = current_input.ego_state
        path = _route_polyline(init.map, init.route, (float(ego.x[0]), float(ego.y[0])), float(ego.heading[0]))
        return stop_trajectory(ego, path, decel=self.fallback_decel, dt=init.dt)

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        init, _ = self._require_init()
        rep = {"fallback.features": 0.0, "fallback.model": 0.0, "time_ms.features": 0.0, "time_ms.model": 0.0}
        self._report = rep
        t0 = time.perf_counter()
        try:
            feats = self.features(current_input)
        except FeatureError:
            rep["time_ms.features"] = 1e3 * (time.perf_counter() - t0)
            rep["fallback.features"] = 1.0
            return self._fallback(current_input)
        t1 = time.perf_counter()
        rep["time_ms.features"] = 1e3 * (t1 - t0)
        try:
            pred = self.predict(feats)
        except (RuntimeError, ValueError, IndexError):
            rep["time_ms.model"] = 1e3 * (time.perf_counter() - t1)
            rep["fallback.model"] = 1.0
            return self._fallback(current_input)
        rep["time_ms.model"] = 1e3 * (time.perf_counter() - t1)
        ego = current_input.ego_state
        xy = ego_to_map(pred[:, :2], float(ego.x[0]), float(ego.y[0]), float(ego.heading[0]))
        traj = mode_to_trajectory(xy, MODE_TIMES_S, ego, dt=init.dt)
        if not traj.is_finite():
            rep["fallback.model"] = 1.0
            return self._fallback(current_input)
        return traj

    def step_report(self) -> dict[str, float]:
        return dict(self._report)


def _make(name: str, checkpoint: str | None, seed: int, **options: Any) -> UrbanDriverPlanner:
    path = Path(checkpoint) if checkpoint is not None else CHECKPOINT_DIR / name / "model.pt"
    ck = load_checkpoint(path, expected_model_config=PRESETS[name])
    return UrbanDriverPlanner(ck.model, ck.feature_config, name=name, seed=seed, **options)


def make_urban_driver(checkpoint: str | None = None, seed: int = 0, **options: Any) -> UrbanDriverPlanner:
    """Urban Driver, devkit size (2.2 M parameters; ``checkpoints/urban-driver/model.pt``)."""
    return _make("urban-driver", checkpoint, seed, **options)


def make_urban_driver_520k(checkpoint: str | None = None, seed: int = 0, **options: Any) -> UrbanDriverPlanner:
    """Urban Driver with d = 128, h = 468 (519,592 parameters; ``checkpoints/urban-driver-520k``)."""
    return _make("urban-driver-520k", checkpoint, seed, **options)


def make_urban_driver_150k(checkpoint: str | None = None, seed: int = 0, **options: Any) -> UrbanDriverPlanner:
    """Urban Driver with d = 64, h = 256 (150,128 parameters; ``checkpoints/urban-driver-150k``)."""
    return _make("urban-driver-150k", checkpoint, seed, **options)
