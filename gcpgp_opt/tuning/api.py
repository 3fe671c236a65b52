"""``tune(TuneConfig(...))``: the whole tuning run that ``gcpgp-opt tune`` makes (Python API).

Steps: check the request (search space against the base config, objectives, data, output folder) -> load the
tuning and validation scenarios through the benchmark's loader -> create or load the study -> run the missing
trials (this process, ``workers`` local processes or Dask tasks, all on one storage) with a progress line ->
pick a trial -> write the overlay, the pictures, ``report.md`` and ``tune.json`` -> run the picked config and the
base on the validation scenarios and compare them with the benchmark's paired bootstrap.

Data: the real-traffic **dev** part (``scenario_dir``; the eval part is refused) and/or a synthetic tuning seed
(never the measurement seed 0). Validation: the next ``validation`` dev egos of the same balanced selection
(other egos, same recordings) and/or ``validation`` synthetic scenarios of ``validation_seed``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import time
from collections.abc import Iterator, Sequence
from datetime import datetime
from typing import Any

from gcpgp_opt.benchmark.cluster import dask_client, one_thread_env
from gcpgp_opt.tuning import output
from gcpgp_opt.tuning import study as st
from gcpgp_opt.tuning.config import TuneConfig, TuneResult, bench_config
from gcpgp_opt.tuning.space import SearchSpace, load_space
from gcpgp_opt.tuning.study import TuneError

POLL_S = 2.0
"""[s] how often the progress line reads the study while workers run."""


def load_data(cfg: TuneConfig) -> tuple[list[Any], list[Any], str]:
    """(tuning scenarios, validation scenarios, a one-line description), through ``runner.load_scenarios``."""
    from gcpgp_opt.benchmark.runner import load_scenarios

    tuning: list[Any] = []
    val: list[Any] = []
    what = []
    if cfg.scenario_dir:
        n = cfg.num_real + cfg.validation
        real, _, _ = load_scenarios(bench_config(cfg, scenario_dir=cfg.scenario_dir, split="dev", num_scenarios=n))
        tuning, val = real[: cfg.num_real], real[cfg.num_real :]
        what.append(f"{len(tuning)} real dev egos")
    if cfg.synthetic_seed is not None:
        kw = {"suite": cfg.suite, "seed": cfg.synthetic_seed, "num_scenarios": cfg.num_synthetic}
        tuning += load_scenarios(bench_config(cfg, **kw))[0]
        what.append(f"{cfg.num_synthetic} {cfg.suite} seed {cfg.synthetic_seed}")
        if cfg.validation:
            val += load_scenarios(bench_config(cfg, suite=cfg.suite, seed=cfg.val_seed, num_scenarios=cfg.validation))[
                0
            ]
    if cfg.scenario_dir and len(val) < cfg.validation and cfg.synthetic_seed is None:
        what.append(f"only {len(val)} dev egos left for validation")
    return tuning, val, ", ".join(what)


def _request(cfg: TuneConfig, space: SearchSpace, tuning: Sequence[Any]) -> dict[str, Any]:
    """What must not change when a study is resumed (``tune.json``)."""
    return {
        "study_name": cfg.study_name,
        "storage": cfg.storage_url,
        "objectives": list(cfg.objectives),
        "space": [{**dataclasses.asdict(p), "choices": list(p.choices)} for p in space.parameters],
        "base_sha256": output.sha256_file(cfg.base),
        "tuning_scenarios": [sc.scenario_id for sc in tuning],
        "max_iterations": cfg.max_iterations,
        "chunk_size": cfg.chunk_size,
        "sampler": cfg.sampler,
        "pruner": cfg.pruner,
        "sampler_seed": cfg.sampler_seed,
    }


def open_study(cfg: TuneConfig) -> Any:
    """Create the study (or load it: a resume); its directions must match the objectives."""
    import optuna

    directions = [st.OBJECTIVES[o].direction for o in cfg.objectives]
    study = optuna.create_study(
        study_name=cfg.study_name,
        storage=st.open_storage(cfg.storage_url),
        directions=directions,  # type: ignore[arg-type]  # "maximize" / "minimize"
        load_if_exists=True,
    )
    have = [d.name.lower() for d in study.directions]
    if have != directions:
        raise TuneError(f"study {cfg.study_name!r} in {cfg.storage_url} optimises {have}, not {directions}")
    return study


def _postfix(study: Any, objectives: Sequence[str]) -> str:
    from optuna.trial import TrialState

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not done:
        return ""
    best = []
    for i, o in enumerate(objectives):
        pick = max if st.OBJECTIVES[o].direction == "maximize" else min
        best.append(f"{st.OBJECTIVES[o].label} {pick(t.values[i] for t in done):.4f}")
    return "best " + ", ".join(best)


@contextlib.contextmanager
def _progress(cfg: TuneConfig, study: Any, start: int) -> Iterator[Any]:
    from gcpgp_opt.progress import ProgressCounter

    counter = ProgressCounter(cfg.trials, desc="tune", unit="trial", initial=start) if cfg.progress else None

    def refresh() -> None:
        if counter is not None:
            counter.update(st.finished(study), _postfix(study, cfg.objectives))

    try:
        yield refresh
    finally:
        if counter is not None:
            refresh()
            counter.close()


DASK_WORKER_TIMEOUT_S = 60.0
"""[s] a Dask run stops (finished trials kept) once the cluster has had no worker for this long."""


def _wait(futures: Sequence[Any], refresh: Any, problem: Any = None) -> None:
    """Poll until every future is done, refreshing the progress line; re-raises a worker's error. ``problem()``
    (Dask) says why the cluster cannot run trials; one lasting :data:`DASK_WORKER_TIMEOUT_S` stops the wait."""
    since = None
    while not all(f.done() for f in futures):
        refresh()
        why = problem() if problem is not None else None
        since = None if why is None else since or time.monotonic()
        if since is not None and time.monotonic() - since >= DASK_WORKER_TIMEOUT_S:
            raise TuneError(f"Dask: {why} for {DASK_WORKER_TIMEOUT_S:g} s; finished trials are kept, rerun to resume")
        time.sleep(POLL_S)
    for f in futures:
        f.result()


def _run_local(job: st.TrialJob, shares: Sequence[int], refresh: Any) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from gcpgp_opt.benchmark.cluster import worker_init
    from gcpgp_opt.benchmark.runner import _stop_pool

    with one_thread_env():
        pool = ProcessPoolExecutor(len(shares), mp_context=mp.get_context("spawn"), initializer=worker_init)
        futures = [pool.submit(st.run_trials, job, n, i) for i, n in enumerate(shares)]
    ok = False
    try:
        _wait(futures, refresh)
        ok = True
    finally:
        _stop_pool(pool, wait=ok)


def _run_dask(job: st.TrialJob, cfg: TuneConfig, remaining: int, refresh: Any) -> None:
    """Run the trials on the Dask scheduler of ``cfg.dask_scheduler`` (an address, or ``local:N`` / ``local``: a
    LocalCluster started here and closed at the end, :func:`gcpgp_opt.benchmark.cluster.dask_client`)."""
    assert cfg.dask_scheduler is not None
    with dask_client(cfg.dask_scheduler, cfg.workers, timeout_s=10.0, error=TuneError) as client:
        n = cfg.workers if cfg.workers > 1 else max(1, len(client.nthreads()))
        shares = st.quotas(remaining, n)
        futures = [
            client.submit(
                st.run_trials, job, k, i, pure=False, retries=1, key=f"tune-{job.study_name}-{i}-{time.time_ns()}"
            )
            for i, k in enumerate(shares)
        ]
        from gcpgp_opt.benchmark.runner import _dask_problem

        _wait(futures, refresh, lambda: _dask_problem(client))


def run_study(cfg: TuneConfig, job: st.TrialJob, study: Any) -> None:
    """Run the trials still missing: here (1 worker), in local processes, or on Dask."""
    import optuna

    from gcpgp_opt.benchmark.runner import scenario_from_bytes

    start = st.finished(study)
    remaining = max(0, cfg.trials - start)
    with _progress(cfg, study, start) as refresh:
        if remaining == 0:
            return
        if cfg.dask_scheduler is not None:
            _run_dask(job, cfg, remaining, refresh)
        elif cfg.workers > 1 and remaining > 1:
            _run_local(job, st.quotas(remaining, cfg.workers), refresh)
        else:
            scenarios = [scenario_from_bytes(b) for b in job.scenarios_npz]
            seed = cfg.sampler_seed + start
            study.sampler = st.make_sampler(cfg.sampler, seed, len(cfg.objectives), cfg.trials)
            study.pruner = st.make_pruner(cfg.pruner, len(cfg.objectives))
            optuna.logging.set_verbosity(optuna.logging.WARNING)
            study.optimize(
                lambda t: st.evaluate(t, job, scenarios), n_trials=remaining, callbacks=[lambda s, t: refresh()]
            )


def tune(cfg: TuneConfig) -> TuneResult:
    """Run (or resume) the tuning study ``cfg`` and write its outputs (module docstring)."""
    from gcpgp_opt.benchmark.runner import scenario_bytes
    from gcpgp_opt.tuning import validate

    space = load_space(cfg.space, cfg.base)
    tuning, val, data = load_data(cfg)
    resumed = output.prepare_out(cfg.out, _request(cfg, space, tuning))
    study = open_study(cfg)
    if resumed and cfg.progress:
        print(
            f"tune: resuming study {cfg.study_name!r}: {st.finished(study)} of {cfg.trials} trials finished",
            file=sys.stderr,
        )
    job = st.TrialJob(
        storage=cfg.storage_url,
        study_name=cfg.study_name,
        space=space,
        base=str(cfg.base),
        objectives=cfg.objectives,
        scenarios_npz=tuple(scenario_bytes(sc) for sc in tuning),
        max_iterations=cfg.max_iterations,
        chunk_size=cfg.chunk_size,
        sampler=cfg.sampler,
        pruner=cfg.pruner,
        sampler_seed=cfg.sampler_seed,
        num_trials=cfg.trials,
    )
    since = datetime.now()  # Optuna stamps trials with naive local times
    run_study(cfg, job, study)
    picked = output.pick_trial(study, cfg.objectives, cfg.pick)
    verdict = validate.validate(cfg, val, dict(picked.params))
    return validate.write_outputs(cfg, study, picked, verdict, (data, len(tuning), len(val)), since)
