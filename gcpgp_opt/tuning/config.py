"""The request and the result of a tuning run (:class:`TuneConfig`, :class:`TuneResult`) and the small helpers
the run's modules share."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcpgp_opt.benchmark.cluster import local_workers
from gcpgp_opt.opt.config import DEFAULT_CONFIG_PATH
from gcpgp_opt.tuning import study as st
from gcpgp_opt.tuning.space import DEFAULT_SPACE_PATH
from gcpgp_opt.tuning.study import PRUNERS, SAMPLERS, TuneError

REQUEST_FILE = "tune.json"


@dataclass(frozen=True)
class TuneConfig:
    """One tuning run (checked in ``__post_init__``, one-line :class:`TuneError`).

    Attributes:
        out: output folder (new, empty, or holding this study: then the run resumes it).
        trials: finished (complete or pruned) trials the study should hold at the end.
        objectives: names from :data:`gcpgp_opt.tuning.study.OBJECTIVES`; one = single-objective.
        space / base: search-space YAML; config YAML the trials start from (and the validation baseline).
        scenario_dir / num_real: CommonRoad paths (dev part only) and how many dev egos to tune on.
        suite / synthetic_seed / num_synthetic: synthetic tuning scenarios (seed None: none, unless no
            ``scenario_dir``, then seed 7).
        validation / validation_seed: validation scenarios per data source (0: no validation); synthetic seed
            (None: ``synthetic_seed + 1``).
        max_iterations: simulated iterations per scenario (None: all).
        chunk_size: scenarios per intermediate value (pruning step).
        sampler / pruner / sampler_seed: :func:`gcpgp_opt.tuning.study.make_sampler` / ``make_pruner``.
        storage / study_name: Optuna storage (None: ``sqlite:///OUT/study.db``) and study name.
        workers / dask_scheduler: local worker processes; a Dask scheduler address instead, or ``local:N``: a
            LocalCluster of N one-thread processes started here and closed at the end (``local``: ``workers``
            of them; :mod:`gcpgp_opt.benchmark.cluster`).
        pick: rule choosing the written trial (:mod:`gcpgp_opt.tuning.output`).
        progress / plots: show the progress line; draw the pictures.
    """

    out: Path
    trials: int = 20
    objectives: tuple[str, ...] = ("cls_nr",)
    space: Path = DEFAULT_SPACE_PATH
    base: Path = DEFAULT_CONFIG_PATH
    scenario_dir: tuple[Path, ...] = ()
    split: str = "dev"
    num_real: int = 20
    suite: str = "synthetic-intersections"
    synthetic_seed: int | None = None
    num_synthetic: int = 10
    validation: int = 10
    validation_seed: int | None = None
    max_iterations: int | None = None
    chunk_size: int = 5
    sampler: str = "tpe"
    pruner: str = "median"
    sampler_seed: int = 0
    storage: str | None = None
    study_name: str = "gcpgp-opt-tune"
    workers: int = 1
    dask_scheduler: str | None = None
    pick: str = "first"
    progress: bool = True
    plots: bool = True
    cache_dir: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "scenario_dir", tuple(Path(p) for p in self.scenario_dir))
        object.__setattr__(self, "objectives", st.check_objectives(self.objectives))
        if self.split != "dev":
            raise TuneError(f"--split {self.split}: tuning reads only the dev part of the recorded files (never eval)")
        if self.synthetic_seed is None and not self.scenario_dir:
            object.__setattr__(self, "synthetic_seed", 7)
        if 0 in (self.synthetic_seed, self.validation_seed):
            raise TuneError("seed 0 is the measurement seed; tune and validate on other seeds (e.g. --seed 7)")
        for name in ("trials", "num_real", "num_synthetic", "chunk_size", "workers"):
            if getattr(self, name) < 1:
                raise TuneError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.validation < 0 or (self.max_iterations is not None and self.max_iterations < 4):
            raise TuneError("validation must be >= 0 and max_iterations >= 4 (the comfort metric needs 4 samples)")
        if self.dask_scheduler is not None:
            local_workers(self.dask_scheduler, self.workers, TuneError)
        if self.sampler not in SAMPLERS or self.pruner not in PRUNERS:
            raise TuneError(f"sampler must be one of {SAMPLERS} and pruner one of {PRUNERS}")

    @property
    def storage_url(self) -> str:
        return self.storage or f"sqlite:///{(self.out / 'study.db').resolve()}"

    @property
    def val_seed(self) -> int | None:
        if self.synthetic_seed is None:
            return None
        return self.validation_seed if self.validation_seed is not None else self.synthetic_seed + 1


@dataclass(frozen=True)
class TuneResult:
    """What a run produced: the picked trial, the overlay and the validation verdict."""

    out: Path
    overlay: Path
    trial: int
    values: tuple[float, ...]
    params: dict[str, Any]
    validation: dict[str, Any]
    files: tuple[Path, ...]


def bench_config(cfg: TuneConfig, **kw: Any) -> Any:
    from gcpgp_opt.benchmark.runner import BenchmarkConfig

    return BenchmarkConfig(
        planners=(st.PLANNER,), max_iterations=cfg.max_iterations, cache_dir=cfg.cache_dir, progress=False, **kw
    )


def summary_json(out: Path, doc: dict[str, Any]) -> None:
    """Merge ``doc`` into ``OUT/tune.json`` next to the request."""
    path = out / REQUEST_FILE
    old = json.loads(path.read_text())
    path.write_text(json.dumps({**old, **doc}, indent=2, default=str) + "\n")
