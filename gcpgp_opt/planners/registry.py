"""Planner registry: names -> factories, imported lazily so that e.g. ``idm`` never imports torch."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from gcpgp_opt.planners.base import AbstractPlanner

PlannerFactory = Callable[..., AbstractPlanner]

# name -> "module:callable". The callable takes keyword options and returns a fresh planner.
_REGISTRY: dict[str, str | PlannerFactory] = {}


def register_planner(name: str, factory: str | PlannerFactory) -> None:
    """Register a factory (a callable or a lazy ``"module:attr"`` string). Duplicate names raise."""
    if name in _REGISTRY:
        raise ValueError(f"planner {name!r} is already registered")
    _REGISTRY[name] = factory


def available_planners() -> list[str]:
    _ensure_builtin()
    return sorted(_REGISTRY)


def build_planner(name: str, **options: Any) -> AbstractPlanner:
    """A fresh planner instance by registry name.

    Raises:
        KeyError: unknown name (the message lists the known names).
    """
    _ensure_builtin()
    if name not in _REGISTRY:
        raise KeyError(f"unknown planner {name!r}; known planners: {', '.join(sorted(_REGISTRY))}")
    factory = _REGISTRY[name]
    if isinstance(factory, str):
        mod, attr = factory.split(":")
        factory = getattr(importlib.import_module(mod), attr)
    return factory(**options)


_BUILTIN: dict[str, str] = {
    "log-replay": "gcpgp_opt.planners.log_replay:LogReplayPlanner",
    "idm": "gcpgp_opt.planners.idm_planner:IDMPlanner",
    "pdm-closed": "gcpgp_opt.planners.pdm_closed:PDMClosedPlanner",
    "pgp": "gcpgp_opt.predict.planners:make_pgp",
    "gcpgp": "gcpgp_opt.predict.planners:make_gcpgp",
    "filter-on-route": "gcpgp_opt.predict.planners:make_filter_on_route",
    "node-features": "gcpgp_opt.predict.planners:make_node_features",
    "soft-mask": "gcpgp_opt.predict.planners:make_soft_mask",
    "hard-mask-train": "gcpgp_opt.predict.planners:make_hard_mask_train",
    "gcpgp-opt": "gcpgp_opt.opt.planner:make_gcpgp_opt",
    "urban-driver": "gcpgp_opt.predict.urban_driver:make_urban_driver",
    "urban-driver-520k": "gcpgp_opt.predict.urban_driver:make_urban_driver_520k",
    "urban-driver-150k": "gcpgp_opt.predict.urban_driver:make_urban_driver_150k",
}


def _ensure_builtin() -> None:
    for name, target in _BUILTIN.items():
        _REGISTRY.setdefault(name, target)
