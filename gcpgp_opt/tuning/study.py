"""The Optuna side of ``gcpgp-opt tune``: objectives, storage, samplers, pruning and the trial workers.

* **Objectives** (:data:`OBJECTIVES`): ``cls_nr`` / ``cls_r`` (mean closed-loop score, non-reactive / reactive,
  maximised), ``ols`` (mean open-loop score, maximised), ``tpi`` (mean temporal plan instability [m] of the
  non-reactive runs, minimised). One objective is a single-objective study; several a multi-objective one.
* **Storage**: an RDB URL (``sqlite:///path``, Optuna's ``RDBStorage`` with a heartbeat, so a trial whose
  process was killed is marked failed once it has been silent for :data:`GRACE_S`) or a journal file (any other
  value: ``JournalFileStorage``; no heartbeat, a killed trial stays ``RUNNING`` in it). Every finished trial is
  committed as it ends, so a killed run loses at most the trials that were running.
* **Workers**: each worker (this process, a local process, a Dask task) opens the same storage and runs its share
  of the trials with its own sampler, seeded ``sampler_seed + 7919 x worker + finished trials at start``.
  Serial runs are deterministic for a given seed (the planner and the metrics are); parallel ones are not,
  because which trial finishes first, and so what the sampler has seen, depends on timing.
* **Pruning**: the scenarios run in chunks; after each chunk a single-objective trial reports the mean objective
  over its scenarios so far (step = scenarios run) and the pruner (``median``: Optuna's ``MedianPruner``) may stop
  it. Optuna does not prune multi-objective trials: there every trial runs all scenarios.
* Each trial stores its per-scenario values as the user attribute ``per_scenario`` (objective -> scenario id ->
  value) and ``scenarios_run``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from gcpgp_opt.benchmark.cluster import THREAD_VARS
from gcpgp_opt.errors import UserError
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.tuning.space import SearchSpace


@dataclass(frozen=True)
class Objective:
    """A study objective: the simulation mode it needs, its direction and its label."""

    mode: SimulationMode
    direction: str
    label: str


OBJECTIVES: dict[str, Objective] = {
    "cls_nr": Objective(SimulationMode.CLOSED_LOOP_NONREACTIVE, "maximize", "CLS-NR"),
    "cls_r": Objective(SimulationMode.CLOSED_LOOP_REACTIVE, "maximize", "CLS-R"),
    "ols": Objective(SimulationMode.OPEN_LOOP, "maximize", "OLS"),
    "tpi": Objective(SimulationMode.CLOSED_LOOP_NONREACTIVE, "minimize", "TPI [m]"),
}
SAMPLERS = ("tpe", "nsga2", "random")
PRUNERS = ("median", "none")
HEARTBEAT_S = 20
"""[s] RDB storage heartbeat of a running trial."""
GRACE_S = 120
"""[s] a running trial silent for this long (its process died) is marked failed by the next trial that starts."""
PLANNER = "gcpgp-opt"


class TuneError(UserError):
    """A tuning request that cannot run (one line)."""


def check_objectives(names: Sequence[str]) -> tuple[str, ...]:
    """``names`` as a tuple, each known and none twice (:class:`TuneError` otherwise)."""
    names = tuple(n.strip() for n in names)
    bad = [n for n in names if n not in OBJECTIVES]
    if not names or bad or len(set(names)) != len(names):
        raise TuneError(f"--objectives: expected distinct names from {', '.join(OBJECTIVES)}, got {','.join(names)}")
    return names


def modes_of(objectives: Sequence[str]) -> tuple[SimulationMode, ...]:
    """The simulation modes the objectives need, in a fixed order."""
    wanted = {OBJECTIVES[o].mode for o in objectives}
    return tuple(m for m in SimulationMode if m in wanted)


def open_storage(spec: str, heartbeat: bool = True) -> Any:
    """The Optuna storage named by ``spec``: an RDB URL (``sqlite:///...``) or a journal file path."""
    import warnings

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    if "://" in spec:
        kwargs: dict[str, Any] = {"heartbeat_interval": HEARTBEAT_S, "grace_period": GRACE_S} if heartbeat else {}
        engine = {"connect_args": {"timeout": 60}} if spec.startswith("sqlite") else None
        return optuna.storages.RDBStorage(spec, engine_kwargs=engine, **kwargs)
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    return JournalStorage(JournalFileBackend(spec))


def make_sampler(kind: str, seed: int, num_objectives: int, num_trials: int) -> Any:
    """Optuna sampler: TPE (multivariate; multi-objective TPE for several objectives), NSGA-II or random."""
    import optuna

    if kind == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=max(4, min(50, num_trials // 3)))
    if kind == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    startup = max(2, min(10, num_trials // 3))
    return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True, n_startup_trials=startup)


def make_pruner(kind: str, num_objectives: int) -> Any:
    """Optuna pruner: ``median`` (after 2 finished trials) for a single objective, else none."""
    import optuna

    if kind == "median" and num_objectives == 1:
        return optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=0)
    return optuna.pruners.NopPruner()


@dataclass(frozen=True)
class TrialJob:
    """Everything a worker needs to run trials (picklable: sent to local processes and Dask tasks).

    Attributes:
        storage / study_name: the shared study.
        space: the searched parameters; base: YAML the trials start from.
        objectives: objective names (:data:`OBJECTIVES`), in the study's order.
        scenarios_npz: the tuning scenarios as ``.npz`` bytes (``runner.scenario_bytes``), in evaluation order.
        max_iterations: simulate at most this many iterations per scenario.
        chunk_size: scenarios per reported intermediate value; sampler / pruner / sampler_seed / num_trials:
            as in :func:`make_sampler` and :func:`make_pruner`.
    """

    storage: str
    study_name: str
    space: SearchSpace
    base: str
    objectives: tuple[str, ...]
    scenarios_npz: tuple[bytes, ...]
    max_iterations: int | None
    chunk_size: int
    sampler: str
    pruner: str
    sampler_seed: int
    num_trials: int


def pin_threads() -> None:
    """One thread for torch and the BLAS libraries in a worker (the workers are the parallelism)."""
    for var in THREAD_VARS:
        os.environ[var] = "1"
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # torch only matters for the predictor
        pass


def objective_values(objectives: Sequence[str], per: dict[str, dict[str, float]]) -> list[float]:
    """The study values from per-objective per-scenario values (mean; TPI over the finite values, 0 if none)."""
    out = []
    for name in objectives:
        vals = [v for v in per[name].values() if math.isfinite(v)]
        out.append(sum(vals) / len(vals) if vals else (0.0 if name == "tpi" else float("nan")))
    return out


def _record(per: dict[str, dict[str, float]], objectives: Sequence[str], result: Any, mode: SimulationMode) -> None:
    for name in objectives:
        if OBJECTIVES[name].mode != mode:
            continue
        value = result.extras.get("tpi_m", float("nan")) if name == "tpi" else result.score
        per[name][result.scenario_id] = float(value)


def evaluate(trial: Any, job: TrialJob, scenarios: Sequence[Any]) -> float | list[float]:
    """Run one trial: every scenario in every needed mode, chunk by chunk (pruning after each chunk)."""
    import optuna

    from gcpgp_opt.benchmark.runner import run_planner_on_scenario

    options = {"config": job.base, **job.space.suggest(trial)}
    per: dict[str, dict[str, float]] = {name: {} for name in job.objectives}
    single = len(job.objectives) == 1
    for start in range(0, len(scenarios), job.chunk_size):
        for index, sc in enumerate(scenarios[start : start + job.chunk_size], start=start):
            for mode in modes_of(job.objectives):
                result = run_planner_on_scenario(
                    sc, PLANNER, mode, index=index, max_iterations=job.max_iterations, planner_options=options
                )
                _record(per, job.objectives, result, mode)
        done = min(len(scenarios), start + job.chunk_size)
        trial.set_user_attr("per_scenario", per)
        trial.set_user_attr("scenarios_run", done)
        values = objective_values(job.objectives, per)
        if single and done < len(scenarios):
            trial.report(values[0], step=done)
            if trial.should_prune():
                raise optuna.TrialPruned()
    return values[0] if single else values


def finished(study: Any) -> int:
    """Trials of ``study`` that finished (complete or pruned)."""
    from optuna.trial import TrialState

    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)))


def run_trials(job: TrialJob, num_trials: int, worker: int = 0) -> int:
    """Worker entry point (top-level, picklable): run ``num_trials`` trials of the shared study; returns them."""
    import warnings

    import optuna

    from gcpgp_opt.benchmark.runner import scenario_from_bytes

    pin_threads()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    scenarios = [scenario_from_bytes(b) for b in job.scenarios_npz]
    storage = open_storage(job.storage)
    probe = optuna.load_study(study_name=job.study_name, storage=storage)
    seed = job.sampler_seed + 7919 * worker + finished(probe)
    study = optuna.load_study(
        study_name=job.study_name,
        storage=storage,
        sampler=make_sampler(job.sampler, seed, len(job.objectives), job.num_trials),
        pruner=make_pruner(job.pruner, len(job.objectives)),
    )
    study.optimize(lambda t: evaluate(t, job, scenarios), n_trials=num_trials, gc_after_trial=False)
    return num_trials


def quotas(total: int, workers: int) -> list[int]:
    """``total`` trials shared by ``workers`` as evenly as possible (no zero shares)."""
    n = max(1, min(workers, total))
    return [total // n + (1 if i < total % n else 0) for i in range(n)]
