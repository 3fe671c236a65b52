"""Optimisation back-end of the planner: reference path, path/speed QPs, ruckig profile CasADi refinement.

Pure numpy/scipy/osqp/qpsolvers/casadi/ruckig; never imports ``gcpgp_opt`` or torch. Importing this package
does no work and loads no solver library: the names below are resolved lazily on first attribute access.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "SolveStatus": "solvers.status",
    "ReferencePath": "solvers.reference_path",
    "PathQP": "solvers.path_qp",
    "PathQPProblem": "solvers.path_qp",
    "PathQPResult": "solvers.path_qp",
    "PathQPWeights": "solvers.path_qp",
    "solve_path_qp": "solvers.path_qp",
    "SpeedQP": "solvers.speed_qp",
    "SpeedQPProblem": "solvers.speed_qp",
    "SpeedQPResult": "solvers.speed_qp",
    "SpeedQPWeights": "solvers.speed_qp",
    "solve_speed_qp": "solvers.speed_qp",
    "st_upper_bound": "solvers.speed_qp",
    "curvature_speed_limit": "solvers.speed_qp",
    "RuckigProfiler": "solvers.ruckig_profile",
    "LongitudinalLimits": "solvers.ruckig_profile",
    "ProfileResult": "solvers.ruckig_profile",
    "FallbackLevel": "solvers.ruckig_profile",
    "BicycleRefiner": "solvers.casadi_refine",
    "RefineLimits": "solvers.casadi_refine",
    "RefineWeights": "solvers.casadi_refine",
    "RefineResult": "solvers.casadi_refine",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'solvers' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
