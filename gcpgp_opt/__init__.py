"""gcpgp-opt: a motion planner for automated driving and a nuPlan-style closed-loop benchmark.

The names a user needs, importable from the package root::

    import gcpgp_opt as g

    scenario = g.load_suite("synthetic-intersections", 1, 0)[0]
    planner = g.build_planner("gcpgp-opt", overrides={"cost": {"weights": {"progress": 6.0}}})
    history = g.simulate(scenario, planner, g.SimulationMode.CLOSED_LOOP_NONREACTIVE)
    print(g.score_closed_loop(history).score)

Each name is imported from its module on first use (``import gcpgp_opt`` alone imports neither numpy nor torch);
the modules stay importable directly (``gcpgp_opt.sim.simulator.simulate`` is ``gcpgp_opt.simulate``).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# public name -> the module that defines it
_EXPORTS: dict[str, str] = {
    # scenarios
    "Scenario": "gcpgp_opt.scenarios.scenario",
    "load_scenario": "gcpgp_opt.scenarios.io",
    "save_scenario": "gcpgp_opt.scenarios.io",
    "load_suite": "gcpgp_opt.scenarios.suite",
    "generate_suite": "gcpgp_opt.scenarios.suite",
    "load_commonroad_scenario": "gcpgp_opt.scenarios.commonroad",
    "load_commonroad_scenarios": "gcpgp_opt.scenarios.commonroad",
    # planners
    "AbstractPlanner": "gcpgp_opt.planners.base",
    "PlannerInitialization": "gcpgp_opt.planners.base",
    "PlannerInput": "gcpgp_opt.planners.base",
    "Trajectory": "gcpgp_opt.types",
    "available_planners": "gcpgp_opt.planners.registry",
    "build_planner": "gcpgp_opt.planners.registry",
    "register_planner": "gcpgp_opt.planners.registry",
    "GCPGPOptPlanner": "gcpgp_opt.opt.planner",
    "GCPGPOptConfig": "gcpgp_opt.opt.config",
    # simulation and scoring
    "SimulationMode": "gcpgp_opt.sim.history",
    "SimulationHistory": "gcpgp_opt.sim.history",
    "simulate": "gcpgp_opt.sim.simulator",
    "score_closed_loop": "gcpgp_opt.metrics.aggregate",
    "score_open_loop": "gcpgp_opt.metrics.aggregate",
    # benchmark
    "BenchmarkConfig": "gcpgp_opt.benchmark.results",
    "run_benchmark": "gcpgp_opt.benchmark.runner",
}

__all__ = [
    "AbstractPlanner",
    "BenchmarkConfig",
    "GCPGPOptConfig",
    "GCPGPOptPlanner",
    "PlannerInitialization",
    "PlannerInput",
    "Scenario",
    "SimulationHistory",
    "SimulationMode",
    "Trajectory",
    "available_planners",
    "build_planner",
    "generate_suite",
    "load_commonroad_scenario",
    "load_commonroad_scenarios",
    "load_scenario",
    "load_suite",
    "register_planner",
    "run_benchmark",
    "save_scenario",
    "score_closed_loop",
    "score_open_loop",
    "simulate",
]

if TYPE_CHECKING:
    from gcpgp_opt.benchmark.results import BenchmarkConfig
    from gcpgp_opt.benchmark.runner import run_benchmark
    from gcpgp_opt.metrics.aggregate import score_closed_loop, score_open_loop
    from gcpgp_opt.opt.config import GCPGPOptConfig
    from gcpgp_opt.opt.planner import GCPGPOptPlanner
    from gcpgp_opt.planners.base import AbstractPlanner, PlannerInitialization, PlannerInput
    from gcpgp_opt.planners.registry import available_planners, build_planner, register_planner
    from gcpgp_opt.scenarios.commonroad import load_commonroad_scenario, load_commonroad_scenarios
    from gcpgp_opt.scenarios.io import load_scenario, save_scenario
    from gcpgp_opt.scenarios.scenario import Scenario
    from gcpgp_opt.scenarios.suite import generate_suite, load_suite
    from gcpgp_opt.sim.history import SimulationHistory, SimulationMode
    from gcpgp_opt.sim.simulator import simulate
    from gcpgp_opt.types import Trajectory


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gcpgp_opt' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
