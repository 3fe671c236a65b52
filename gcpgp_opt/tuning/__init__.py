"""Cost-weight tuning of gcpgp-opt (``gcpgp-opt tune``): search space as data, Optuna studies on a shared storage,
parallel workers (local processes or Dask), pruning, Pareto fronts, validation on unseen scenarios.

    from gcpgp_opt.tuning import TuneConfig, tune
    result = tune(TuneConfig(out="runs/tune", trials=40, objectives=("cls_nr", "tpi"), workers=2))
    print(result.validation["sentence"], result.overlay)
"""

from gcpgp_opt.tuning.api import tune
from gcpgp_opt.tuning.config import TuneConfig, TuneResult
from gcpgp_opt.tuning.output import write_overlay
from gcpgp_opt.tuning.space import DEFAULT_SPACE_PATH, SearchSpace, SpaceError, load_space

__all__ = [
    "DEFAULT_SPACE_PATH",
    "SearchSpace",
    "SpaceError",
    "TuneConfig",
    "TuneResult",
    "load_space",
    "tune",
    "write_overlay",
]
