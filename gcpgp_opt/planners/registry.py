"""Planner registry: names -> factories, imported lazily so that e.g. ``idm`` never imports torch.

:func:`check_planner` is what a benchmark runs once per planner before its first scenario: build it with the
run's options and call its ``preflight()`` when it has one (gcpgp-opt loads its predictor checkpoint there).
Only the planners in :func:`takes_config_file` accept ``config=<YAML path>`` (the others would silently keep
the path as their config object).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

from gcpgp_opt.planners.base import AbstractPlanner

PlannerFactory = Callable[..., AbstractPlanner]

# name -> "module:callable". The callable takes keyword options and returns a fresh planner.
_REGISTRY: dict[str, str | PlannerFactory] = {}
_CONFIG_FILE: set[str] = set()  # names whose factory takes ``config=<YAML path>``


def register_planner(name: str, factory: str | PlannerFactory, *, config_file: bool = False) -> None:
    """Register a factory (a callable or a lazy ``"module:attr"`` string). Duplicate names raise.

    ``config_file``: the factory takes ``config=<YAML path>`` (``--planner-config NAME=YAML``).
    """
    if name in _REGISTRY:
        raise ValueError(f"planner {name!r} is already registered")
    _REGISTRY[name] = factory
    if config_file:
        _CONFIG_FILE.add(name)


def takes_config_file(name: str) -> bool:
    """Whether planner ``name`` is configured by a YAML file (``config=<path>``)."""
    _ensure_builtin()
    return name in _CONFIG_FILE


def config_file_planners() -> list[str]:
    _ensure_builtin()
    return sorted(_CONFIG_FILE)


def available_planners() -> list[str]:
    _ensure_builtin()
    return sorted(_REGISTRY)


def build_planner(name: str, *, overrides: Mapping[str, Any] | None = None, **options: Any) -> AbstractPlanner:
    """A fresh planner instance by registry name.

    Args:
        name: a registry name (:func:`available_planners`).
        overrides: settings of the planner, as nested mappings or dotted keys (gcpgp-opt:
            ``{"cost": {"weights": {"progress": 6.0}}}`` or ``{"cost.weights.progress": 6.0}``, any key of
            ``configs/gcpgp_opt.yaml``); the same as passing them as keyword options.
        **options: the factory's options, e.g. ``config=<YAML path>`` for the planners of
            :func:`takes_config_file`.

    Raises:
        KeyError: unknown name (the message lists the known names).
        ValueError: a key given both in ``overrides`` and as a keyword option.
    """
    if overrides:
        both = sorted(set(overrides) & set(options))
        if both:
            raise ValueError(f"build_planner: {', '.join(both)} given both in overrides and as an option")
        options = {**options, **overrides}
    _ensure_builtin()
    if name not in _REGISTRY:
        raise KeyError(f"unknown planner {name!r}; known planners: {', '.join(sorted(_REGISTRY))}")
    factory = _REGISTRY[name]
    if isinstance(factory, str):
        mod, attr = factory.split(":")
        factory = getattr(importlib.import_module(mod), attr)
    return factory(**options)


def check_planner(name: str, **options: Any) -> list[str]:
    """Build planner ``name`` once with ``options`` and run its ``preflight()`` if it has one.

    Returns:
        the planner's notes (e.g. an allowed predictor fallback); ``[]`` when it has none.

    Raises:
        whatever building or the preflight raises (unknown name, bad option, unloadable checkpoint, ...).
    """
    planner = build_planner(name, **options)
    preflight = getattr(planner, "preflight", None)
    return [str(n) for n in preflight()] if callable(preflight) else []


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
    "gcpgp-opt-rules-only": "gcpgp_opt.opt.planner:make_gcpgp_opt_rules_only",
    "gcpgp-opt-learned-only": "gcpgp_opt.opt.planner:make_gcpgp_opt_learned_only",
    "urban-driver": "gcpgp_opt.predict.urban_driver.planner:make_urban_driver",
    "urban-driver-520k": "gcpgp_opt.predict.urban_driver.planner:make_urban_driver_520k",
    "urban-driver-150k": "gcpgp_opt.predict.urban_driver.planner:make_urban_driver_150k",
    # CommonRoad peers (the [peers] extra; a missing package raises PeerMissing when the planner is built)
    "cr-reactive": "gcpgp_opt.planners.cr_reactive:make_cr_reactive",
    "cr-idm": "gcpgp_opt.planners.cr_idm:make_cr_idm",
}


_BUILTIN_CONFIG_FILE = ("gcpgp-opt", "pgp", "gcpgp", "filter-on-route", "node-features", "soft-mask", "hard-mask-train")

_ABLATIONS_CONFIG_FILE = ("gcpgp-opt-rules-only", "gcpgp-opt-learned-only")  # the gcpgp-opt ablations


def _ensure_builtin() -> None:
    for name, target in _BUILTIN.items():
        if name not in _REGISTRY:
            _REGISTRY[name] = target
            if name in _BUILTIN_CONFIG_FILE or name in _ABLATIONS_CONFIG_FILE:
                _CONFIG_FILE.add(name)
