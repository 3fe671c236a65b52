"""Benchmark runner: planners x scenarios -> simulate -> score, serially, in local processes, or on Dask.

One *task* is one scenario with every requested planner (the map's lazy indices are then built once per
scenario and process). A task is a plain picklable value: the scenario travels as its ``.npz`` bytes
(:mod:`gcpgp_opt.scenarios.io`), so the serial, process-pool and Dask paths run exactly the same code on exactly
the same data and give identical results for the same seed (the simulator has no RNG; results are sorted by
scenario order, then planner order).

Per planner x scenario (:func:`run_task`):

1. build a fresh planner by registry name (``log-replay`` gets ``scenario=``); a planner that cannot be built
   at all is refused before the run (below), one that cannot be built for a particular scenario is a failure
   of that scenario (score 0);
2. :func:`gcpgp_opt.sim.simulator.simulate` in the requested mode (the simulator catches planner exceptions,
   NaN or too-short trajectories, records them in ``history.failures`` and executes a fallback);
3. score: closed loop -> :func:`~gcpgp_opt.metrics.aggregate.score_closed_loop`, open loop ->
   :func:`~gcpgp_opt.metrics.aggregate.score_open_loop` (a failed history scores 0);
4. a scenario the simulator cannot run (``history.error``) scores 0 and is listed in the summary's
   ``errors``; it is never dropped.

**Before the first scenario** :func:`run_benchmark` checks the whole request and refuses it with one
:class:`BenchmarkError` line (nothing written, nothing overwritten): planner names; ``--num-scenarios`` in
[1, :data:`MAX_NUM_SCENARIOS`]; ``--max-iterations`` >= :func:`min_max_iterations` (4); every planner config file
(only planners that take one, UTF-8, a YAML mapping, every number finite); every planner built once with its
options and its ``preflight()`` run (a checkpoint that cannot be loaded fails here; ``log-replay`` is built on
the first scenario); the output directory (:func:`prepare_output`).

**With an output directory** the run is resumable and loses nothing: ``OUT/run.json`` records the request and
the run's state (``running`` / ``interrupted`` / ``failed`` / ``complete``), every finished scenario is appended
to ``OUT/results.jsonl`` (one JSON line per scenario with every planner's :meth:`ScenarioResult.to_dict`,
flushed and fsync-ed) as it finishes, and at the end ``summary.json``, ``timings.json`` and ``scenarios.csv``
are written (each atomically). Ctrl-C (``KeyboardInterrupt``; SIGTERM arrives as its subclass
:class:`Terminated`), lost workers or an error stop the run after writing those files from the saved scenarios,
marked ``"partial": true``; :class:`BenchmarkInterrupted` / :class:`BenchmarkFailed` say how many were saved.
``resume=True`` continues such a run (the request must be the same, else one line) and runs only the missing
scenarios; the final files equal those of an uninterrupted run (timings aside).

**Lost workers** never hang a run. A ``--workers`` pool that loses a worker process (SIGKILL, the OOM killer) is
replaced and its unfinished scenarios run again, at most :data:`POOL_RESTARTS` times (a one-line warning each);
on Dask the scheduler reruns the tasks of a worker that died (``distributed.scheduler.allowed-failures``) and
every task gets ``retries=`` :data:`DASK_TASK_RETRIES` for exceptions. A run that cannot go on (the pool broke
once more, the Dask cluster has had no worker or no answering scheduler for ``dask_worker_timeout_s``, the
scheduler gave up on a task: ``KilledWorker``) fails with :class:`BenchmarkFailed`, one line, its finished
scenarios saved as for Ctrl-C.

The request and result types (:class:`BenchmarkConfig`, :class:`ScenarioResult`, :class:`BenchmarkRun`) are in
:mod:`gcpgp_opt.benchmark.results` and importable from here too; aggregation and the output files are in
:mod:`gcpgp_opt.benchmark.report`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import signal
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcpgp_opt.benchmark.results import (  # noqa: F401  (the run types stay importable from the runner)
    MAX_NUM_SCENARIOS,
    BenchmarkConfig,
    BenchmarkError,
    BenchmarkRun,
    ScenarioResult,
    finite_mean,
    min_max_iterations,
)
from gcpgp_opt.provenance import environment, git_commit
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.sim.history import SimulationHistory, SimulationMode


class Terminated(KeyboardInterrupt):
    """A stop signal other than SIGINT (``gcpgp-opt benchmark`` raises it for SIGTERM in the main thread): handled
    exactly like Ctrl-C, with the signal's number kept for the exit status (128 + ``signum``)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal_name(signum))
        self.signum = int(signum)


def stopped_how(signum: int) -> str:
    """``interrupted`` (SIGINT, Ctrl-C) or ``terminated (SIGTERM)``: how a run stopped by the signal ``signum`` is
    named in messages."""
    return "interrupted" if signum == signal.SIGINT else f"terminated ({signal_name(signum)})"


def signal_name(signum: int) -> str:
    """``SIGTERM`` for 15 (``signal <n>`` for a number without a name)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class BenchmarkInterrupted(Exception):
    """The run was stopped (Ctrl-C, or the signal ``signum``: SIGTERM) after saving ``saved`` of ``total`` scenarios
    in ``out_dir``."""

    def __init__(self, saved: int, total: int, out_dir: Path, signum: int = signal.SIGINT) -> None:
        super().__init__(f"{stopped_how(signum)}: {saved} of {total} scenarios saved in {out_dir}")
        self.saved, self.total, self.out_dir, self.signum = saved, total, out_dir, int(signum)


class WorkersLost(RuntimeError):
    """The run's workers are gone and it cannot go on (one line, raised by the executors): a process pool that
    lost a worker process more than :data:`POOL_RESTARTS` times, a Dask cluster without a worker (or without an
    answering scheduler) for ``BenchmarkConfig.dask_worker_timeout_s``, a scenario on which the Dask scheduler gave
    up (``KilledWorker``). :func:`run_benchmark` turns it into :class:`BenchmarkFailed`."""


class BenchmarkFailed(Exception):
    """The run stopped part-way because its workers were lost (``reason``, one line) after ``saved`` of ``total``
    scenarios; with an output directory they are saved there (``results.jsonl``, partial ``summary.json``) and
    ``--resume`` continues the run. ``run`` holds the finished scenarios."""

    def __init__(self, reason: str, saved: int, total: int, out_dir: Path | None, run: BenchmarkRun) -> None:
        where = (
            f"{saved} of {total} scenarios saved in {out_dir} (summary.json marked partial); continue with --resume"
            if out_dir is not None
            else f"{saved} of {total} scenarios finished"
        )
        super().__init__(f"{reason}; {where}")
        self.reason, self.saved, self.total, self.out_dir, self.run = reason, saved, total, out_dir, run


@dataclass(frozen=True)
class ScenarioTask:
    """One unit of work: one scenario (as ``.npz`` bytes) with every planner.

    Attributes:
        index: scenario position in the run (results are sorted by it).
        scenario_npz: the scenario file's bytes.
        planners: registry names; planner_options: per-name build options.
        mode / max_iterations: simulation settings.
        render_dir: write one GIF per planner there (None: no rendering).
        scenario_id: the scenario's id (for messages only).
    """

    index: int
    scenario_npz: bytes
    planners: tuple[str, ...]
    mode: SimulationMode
    max_iterations: int | None = None
    planner_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    render_dir: str | None = None
    scenario_id: str = ""


# ------------------------------------------------------------------------------------------------ loading
def select_balanced(scenarios: Sequence[Scenario], num: int, seed: int) -> list[Scenario]:
    """At most ``num`` scenarios, balanced over their source files and over scenario types, deterministic given
    ``seed``.

    Each file's scenarios are grouped by type and each group shuffled (``numpy.random.default_rng(seed)``);
    then the files are visited round-robin (in their reading order) and each visit takes one scenario of the
    type taken least often so far among the types that file still has (ties: type name). With ``num`` at
    least the number of scenarios, every scenario is taken.
    """
    rng = np.random.default_rng(seed)
    pools: dict[str, dict[str, list[Scenario]]] = {}
    for sc in scenarios:
        stype = str(getattr(sc.scenario_type, "value", sc.scenario_type))
        pools.setdefault(sc.source, {}).setdefault(stype, []).append(sc)
    for by_type in pools.values():
        for stype in sorted(by_type):
            group = by_type[stype]
            by_type[stype] = [group[i] for i in rng.permutation(len(group))]
    taken: dict[str, int] = {}
    out: list[Scenario] = []
    while len(out) < num and any(any(g for g in by_type.values()) for by_type in pools.values()):
        for by_type in pools.values():
            avail = [t for t, g in by_type.items() if g]
            if not avail:
                continue
            stype = min(avail, key=lambda t: (taken.get(t, 0), t))
            out.append(by_type[stype].pop(0))
            taken[stype] = taken.get(stype, 0) + 1
            if len(out) == num:
                break
    return out


SPLIT_RULE = "by file: eval when the first 32 bits of SHA-256(file name) are odd, else dev"


EXPERT_OUTSIDE_M = 0.3
"""[m] an expert footprint corner farther than this from the drivable area counts as outside (the metric's
tolerance)."""


def expert_outside_drivable_m(scenario: Scenario) -> float:
    """[m] largest distance of the recorded expert's footprint corners from the map's drivable area over the
    simulated iterations (0 when the expert stays on it; the expert future beyond them often leaves the mapped
    section and is not scored)."""
    import shapely

    from gcpgp_opt.metrics.boxes import ego_footprint

    k = slice(scenario.num_history, scenario.num_history + scenario.num_iterations)
    corners = ego_footprint(scenario.ego, scenario.ego_params)[k].reshape(-1, 2)
    dist = shapely.distance(scenario.map.drivable_area, shapely.points(corners))
    return float(np.max(dist)) if len(dist) else 0.0


def _dataset_record(config: BenchmarkConfig, report: Any, scenarios: Sequence[Scenario]) -> dict[str, Any]:
    """What a CommonRoad run was drawn from (``dataset`` in summary.json): paths, split, files per part."""
    files: dict[str, list[str]] = {"dev": [], "eval": []}
    for f in report.files:
        files[f.split].append(f.file)
    types: dict[str, int] = {}
    for sc in scenarios:
        t = str(getattr(sc.scenario_type, "value", sc.scenario_type))
        types[t] = types.get(t, 0) + 1
    return {
        "paths": [str(p) for p in config.scenario_dirs],
        "split": config.split,
        "split_rule": SPLIT_RULE,
        "track_smoothing": "none"
        if config.raw_tracks
        else scenarios[0].metadata.get("track_smoothing", "")
        if scenarios
        else "",
        "files_read": files,
        "files_failed": [{"path": p, "reason": r} for p, r in report.failed],
        "num_candidates": int(report.num_routed),
        "selection": "balanced over files and scenario types (numpy default_rng(seed))",
        "scenario_types": dict(sorted(types.items())),
        "expert_outside_drivable": {
            "threshold_m": EXPERT_OUTSIDE_M,
            "scenario_ids": [sc.scenario_id for sc in scenarios if expert_outside_drivable_m(sc) > EXPERT_OUTSIDE_M],
        },
    }


def load_scenarios(config: BenchmarkConfig) -> tuple[list[Scenario], list[str], dict[str, Any]]:
    """The scenarios of a run, the load problems worth reporting (CommonRoad skips, unreadable files) and the
    dataset record (CommonRoad: :func:`_dataset_record`; synthetic suites: ``{}``)."""
    notes: list[str] = []
    dataset: dict[str, Any] = {}
    if config.scenario_dirs:
        from gcpgp_opt.scenarios.commonroad import load_commonroad_scenarios
        from gcpgp_opt.scenarios.track_filter import TrackSmoothing

        scenarios, report = load_commonroad_scenarios(
            list(config.scenario_dirs),
            seed=config.seed,
            progress=config.progress,
            smoothing=None if config.raw_tracks else TrackSmoothing(),
            split=config.split,
            strict=config.strict,
        )
        for reason, n in sorted(report.skipped.items()):
            notes.append(f"commonroad: {n} candidate(s) skipped: {reason}")
        for _path, reason in report.failed:
            notes.append(f"commonroad: file skipped: {reason}")
        for f in report.files:
            if not f.num_selected:
                why = ", ".join(f"{k}: {v}" for k, v in f.skipped) or "no recorded vehicle drives long enough"
                notes.append(f"commonroad: {f.file}: no usable ego ({why})")
        scenarios = select_balanced(scenarios, config.num_scenarios, config.seed)
        dataset = _dataset_record(config, report, scenarios)
    else:
        from gcpgp_opt.scenarios.suite import load_suite

        scenarios = load_suite(
            config.suite,
            config.num_scenarios,
            config.seed,
            cache_dir=config.cache_dir,
            workers=config.workers if config.dask_scheduler is None else 1,
            progress=config.progress,
        )
    if not scenarios:
        where = ", ".join(str(p) for p in config.scenario_dirs) if config.scenario_dirs else config.suite
        why = f": {'; '.join(notes)}" if notes else ""
        raise BenchmarkError(f"no scenarios to run from {where} (split {config.split}){why}")
    return list(scenarios), notes, dataset


def scenario_bytes(scenario: Scenario) -> bytes:
    """The scenario's ``.npz`` file as bytes, built in memory: no temporary file that a killed run or worker
    could leave behind in ``TMPDIR`` (found by ``benchmarks/fault_injection.py``)."""
    from gcpgp_opt.scenarios.io import scenario_to_bytes

    return scenario_to_bytes(scenario)


def scenario_from_bytes(data: bytes) -> Scenario:
    """The scenario of :func:`scenario_bytes`, read in memory."""
    from gcpgp_opt.scenarios.io import scenario_from_bytes as decode

    return decode(data)


def make_tasks(
    config: BenchmarkConfig,
    scenarios: Sequence[Scenario],
    out_dir: Path | None,
    indices: Sequence[int] | None = None,
) -> list[ScenarioTask]:
    """One task per scenario (or per scenario of ``indices``, positions in ``scenarios``)."""
    render_dir = str(out_dir / "renders") if out_dir is not None and config.render > 0 else None
    chosen = range(len(scenarios)) if indices is None else indices
    return [
        ScenarioTask(
            index=i,
            scenario_npz=scenario_bytes(scenarios[i]),
            planners=tuple(config.planners),
            mode=config.mode,
            max_iterations=config.max_iterations,
            planner_options=dict(config.planner_options),
            render_dir=render_dir if i < config.render else None,
            scenario_id=scenarios[i].scenario_id,
        )
        for i in chosen
    ]


# ------------------------------------------------------------------------------------------------ one task
def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def _nan_metrics(mode: SimulationMode) -> dict[str, float]:
    from gcpgp_opt.metrics.aggregate import CLOSED_LOOP_KEYS, OPEN_LOOP_KEYS

    keys = OPEN_LOOP_KEYS if mode == SimulationMode.OPEN_LOOP else CLOSED_LOOP_KEYS
    return {k: float("nan") for k in keys}


def _step_stats(
    history: SimulationHistory,
) -> tuple[dict[str, float], dict[str, float], dict[str, float], dict[str, tuple[float, ...]]]:
    """(fallback, violation and origin counters, per-stage step times) summed / collected over the steps."""
    counters: dict[str, dict[str, float]] = {"fallback.": {}, "violations.": {}, "origin.": {}}
    stages: dict[str, list[float]] = {}
    for rep in history.step_reports:
        for key, val in rep.items():
            v = float(val)
            if not math.isfinite(v):
                continue
            prefix = key[: key.find(".") + 1]
            if prefix in counters:
                counters[prefix][key] = counters[prefix].get(key, 0.0) + v
            elif prefix == "time_ms.":
                stages.setdefault(key[len("time_ms.") :], []).append(v)
    fallbacks, violations, origins = (dict(sorted(c.items())) for c in counters.values())
    return fallbacks, violations, origins, {k: tuple(v) for k, v in sorted(stages.items())}


def run_planner_on_scenario(
    scenario: Scenario,
    planner_name: str,
    mode: SimulationMode,
    *,
    index: int = 0,
    max_iterations: int | None = None,
    planner_options: dict[str, Any] | None = None,
    render_dir: str | None = None,
) -> ScenarioResult:
    """Build, simulate and score one planner on one scenario (never raises for planner problems)."""
    from gcpgp_opt.metrics.aggregate import score_closed_loop, score_open_loop
    from gcpgp_opt.planners.registry import build_planner
    from gcpgp_opt.sim.simulator import simulate

    opts = dict(planner_options or {})
    base = dict(
        planner=planner_name,
        index=index,
        scenario_id=scenario.scenario_id,
        scenario_type=str(getattr(scenario.scenario_type, "value", scenario.scenario_type)),
    )
    try:
        if planner_name == "log-replay":
            opts["scenario"] = scenario
        planner = build_planner(planner_name, **opts)
    except Exception as exc:
        return ScenarioResult(
            **base,  # type: ignore[arg-type]
            score=0.0,
            metrics=_nan_metrics(mode),
            failed=True,
            failure=f"planner could not be built: {_one_line(exc)}",
            error=None,
            num_iterations=0,
            runtimes_ms=(),
            fallbacks={},
            stage_ms={},
            metrics_ms=0.0,
            simulate_s=0.0,
        )
    t0 = time.perf_counter()
    history = simulate(scenario, planner, mode, max_iterations=max_iterations)
    t1 = time.perf_counter()
    try:
        result = score_open_loop(history) if mode == SimulationMode.OPEN_LOOP else score_closed_loop(history)
        score, metrics = float(result.score), {k: float(v) for k, v in result.metrics.items()}
        failed, failure = bool(result.failed), result.failure
    except Exception as exc:  # a metric bug must not kill the run: score 0, reported
        score, metrics, failed = 0.0, _nan_metrics(mode), True
        failure = f"scoring failed: {_one_line(exc)}"
    t2 = time.perf_counter()
    if history.error is not None:
        failed, score = True, 0.0
        failure = failure or history.error
    fallbacks, violations, origins, stages = _step_stats(history)
    render_path = None
    if render_dir is not None and history.error is None and history.num_iterations > 0:
        try:
            from gcpgp_opt.benchmark.report import render_history

            render_path = str(render_history(history, Path(render_dir) / f"{scenario.scenario_id}__{planner_name}.gif"))
        except Exception:  # rendering is best effort: counted, never fails the run
            fallbacks["fallback.render_failed"] = fallbacks.get("fallback.render_failed", 0.0) + 1.0
    return ScenarioResult(
        **base,  # type: ignore[arg-type]
        score=score if not failed else 0.0,
        metrics=metrics,
        failed=failed,
        failure=failure if failed else None,
        error=history.error,
        num_iterations=history.num_iterations,
        violations=violations,
        origins=origins,
        runtimes_ms=tuple(float(v) for v in history.runtime_ms()),
        fallbacks=fallbacks,
        stage_ms=stages,
        metrics_ms=(t2 - t1) * 1e3,
        simulate_s=t1 - t0,
        render_path=render_path,
        extras=_history_extras(history),
    )


def _history_extras(history: Any) -> dict[str, float]:
    """Per-scenario statistics beyond the nuPlan metrics (``extras`` in summary.json): the share of plans whose
    8 s point is > 5 m from every on-route lane centreline (route compliance, GC-PGP paper) and ``tpi_m``, the
    temporal plan instability [m] of the run's consecutive plans (nan with fewer than 2 plans)."""
    from gcpgp_opt.metrics.planning import off_route_plan_share, temporal_plan_instability

    if history.error is not None or not history.trajectories:
        return {}
    sc = history.scenario
    lines = [sc.map.lanes[lid].centerline for lid in sorted(sc.route.on_route_lane_ids) if lid in sc.map.lanes]
    try:
        tpi = float(temporal_plan_instability(history.trajectories, history.dt))
    except (ValueError, IndexError):  # plans without comparable samples: not computable
        tpi = float("nan")
    return {"off_route_plan_share": off_route_plan_share(history.trajectories, lines), "tpi_m": tpi}


def run_task(task: ScenarioTask) -> list[ScenarioResult]:
    """Run every planner of a task on its scenario (top-level, picklable: the worker entry point)."""
    try:
        scenario = scenario_from_bytes(task.scenario_npz)
    except Exception as exc:
        reason = f"scenario could not be loaded: {_one_line(exc)}"
        return [
            ScenarioResult(
                planner=p,
                index=task.index,
                scenario_id=f"#{task.index}",
                scenario_type="unknown",
                score=0.0,
                metrics=_nan_metrics(task.mode),
                failed=True,
                failure=reason,
                error=reason,
                num_iterations=0,
                runtimes_ms=(),
                fallbacks={},
                stage_ms={},
                metrics_ms=0.0,
                simulate_s=0.0,
            )
            for p in task.planners
        ]
    return [
        run_planner_on_scenario(
            scenario,
            p,
            task.mode,
            index=task.index,
            max_iterations=task.max_iterations,
            planner_options=task.planner_options.get(p),
            render_dir=task.render_dir,
        )
        for p in task.planners
    ]


# ------------------------------------------------------------------------------------------------ executors
def _progress(iterable: Iterable[Any], total: int, enabled: bool) -> Iterable[Any]:
    if not enabled:
        return iterable
    from gcpgp_opt.progress import progress_bar

    return progress_bar(iterable, total=total, desc="benchmark", unit="scenario")


ResultStream = Iterator[tuple[int, list[ScenarioResult]]]


def _iter_serial(tasks: Sequence[ScenarioTask], progress: bool) -> ResultStream:
    for t in _progress(tasks, len(tasks), progress):
        yield t.index, run_task(t)


POOL_RESTARTS = 2
"""How often a ``--workers`` run replaces its process pool after losing a worker process (SIGKILL, the
out-of-memory killer, a crash): the unfinished scenarios run again in a new pool; the next loss fails the run with
one line (:class:`WorkersLost`, the finished scenarios kept)."""

_log = logging.getLogger("gcpgp_opt.benchmark")


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


POOL_EXIT_WAIT_S = 5.0
"""[s] how long a broken pool's worker processes may take to end (the pool stops the survivors with SIGTERM)."""


def _lost_exitcode(procs: Sequence[Any]) -> int | None:
    """The exit code of the worker process whose end broke a pool: the first that is not the SIGTERM with which the
    pool stops the survivors (SIGTERM when all ended by it; None when none has ended within
    :data:`POOL_EXIT_WAIT_S`). Waits for them to end: a dead worker's exit code is known a moment after the pool
    has seen its end. The pool's own thread reaps the same processes meanwhile; a join that loses that race
    returns before the exit code is stored, so the codes are read again until all are known."""
    deadline = time.monotonic() + POOL_EXIT_WAIT_S
    for proc in procs:
        proc.join(timeout=max(0.0, deadline - time.monotonic()))
    while any(p.exitcode is None for p in procs) and time.monotonic() < deadline:
        time.sleep(0.01)
    codes = [p.exitcode for p in procs if p.exitcode is not None]
    return next((c for c in codes if c != -signal.SIGTERM), codes[0] if codes else None)


def _exit_reason(code: int | None) -> str:
    """``killed by SIGKILL, e.g. by the out-of-memory killer``, ``exit code 3``, ``exit status unknown``."""
    if code is None:
        return "exit status unknown"
    if code < 0:
        hint = ", e.g. by the out-of-memory killer" if -code == signal.SIGKILL else ""
        return f"killed by {signal_name(-code)}{hint}"
    return f"exit code {code}"


def _stop_pool(pool: Any, wait: bool) -> None:
    """Shut a process pool down; unless ``wait``, drop its queue and stop its workers now."""
    if wait:
        pool.shutdown(wait=True)
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout=10)


class _PoolBroken(Exception):
    """A worker process of the pool ended; ``exitcode`` is its exit code (:func:`_lost_exitcode`)."""

    def __init__(self, exitcode: int | None) -> None:
        super().__init__(_exit_reason(exitcode))
        self.exitcode = exitcode


def _iter_processes(tasks: Sequence[ScenarioTask], workers: int, progress: bool) -> ResultStream:
    """Run the tasks in a pool of ``workers`` spawned processes; a pool that loses a worker process is replaced
    (at most :data:`POOL_RESTARTS` times) and its unfinished tasks run again in the new one. A worker ended by
    SIGTERM stops the run as SIGTERM of the benchmark process does (:class:`Terminated`): it was asked to stop
    (``kill`` of the process group, a service manager stopping the whole control group)."""
    yield from _progress(_pool_results(tasks, workers), len(tasks), progress)


def _pool_results(tasks: Sequence[ScenarioTask], workers: int) -> ResultStream:
    pending = {t.index: t for t in tasks}  # removed as they finish
    losses = 0
    while pending:
        try:
            yield from _one_pool(pending, workers)
        except _PoolBroken as broken:
            if broken.exitcode == -signal.SIGTERM:
                raise Terminated(signal.SIGTERM) from None
            losses += 1
            if losses > POOL_RESTARTS:
                raise WorkersLost(
                    f"--workers {workers}: a worker process died for the {_ordinal(losses)} time ({broken}); "
                    f"the pool is not restarted again (at most {POOL_RESTARTS} restarts)"
                ) from None
            if pending:
                _log.warning(
                    "gcpgp-opt benchmark: a worker process died (%s); a new pool runs the %d unfinished "
                    "scenario(s) again (restart %d of at most %d)",
                    broken,
                    len(pending),
                    losses,
                    POOL_RESTARTS,
                )


def _one_pool(pending: dict[int, ScenarioTask], workers: int) -> ResultStream:
    """Run the ``pending`` tasks in one new pool, deleting each from ``pending`` as it is yielded; raises
    :class:`_PoolBroken` (after yielding the tasks finished until then) when a worker process ends."""
    import multiprocessing as mp
    from concurrent.futures import Future, ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    from gcpgp_opt.benchmark.cluster import one_thread_env, worker_init

    ctx = mp.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=ctx, initializer=worker_init)
    futures: dict[Future[list[ScenarioResult]], int] = {}
    finished = False
    try:
        try:
            with one_thread_env():  # the workers start on these submits and inherit one-thread BLAS / torch
                for i, t in pending.items():
                    futures[pool.submit(run_task, t)] = i
            for fut in as_completed(futures):
                results = fut.result()
                del pending[futures[fut]]
                yield futures[fut], results
        except BrokenProcessPool:
            code = _lost_exitcode(list((getattr(pool, "_processes", None) or {}).values()))
            for fut, i in futures.items():  # scenarios finished before the pool broke are kept
                if i in pending and fut.done() and not fut.cancelled() and fut.exception() is None:
                    del pending[i]
                    yield i, fut.result()
            raise _PoolBroken(code) from None
        finished = True
    finally:  # interrupted, failed or broken: drop the queue and stop the workers now (unsaved work is lost)
        _stop_pool(pool, wait=finished)


DASK_CONNECT_TIMEOUT_S = 10.0
"""[s] how long ``--dask-scheduler`` waits for the scheduler to answer before the run fails with one line."""

DASK_TASK_RETRIES = 2
"""Dask ``retries=`` of every task: a task that raises on a worker (a ``MemoryError``, say) runs again up to
twice. A task whose *worker dies* is rerun by the scheduler itself, up to ``distributed.scheduler.allowed-failures``
times (3 by default); then its future raises ``KilledWorker`` and the run fails with one line (:class:`WorkersLost`)."""

DASK_POLL_S = 0.1
"""[s] how often the Dask client looks for finished tasks."""

DASK_WORKER_CHECK_S = 1.0
"""[s] how often the Dask client asks the scheduler for its workers while no task finishes."""


def _iter_dask(
    tasks: Sequence[ScenarioTask], address: str, progress: bool, worker_timeout_s: float = 60.0, workers: int = 1
) -> ResultStream:
    """Run the tasks on the Dask scheduler at ``address``, or on a LocalCluster started here for ``local:N``
    (``local``: ``workers`` processes; closed when the stream ends, :func:`gcpgp_opt.benchmark.cluster.dask_client`);
    fails with :class:`WorkersLost` once the cluster has had no worker (or the scheduler has not answered) for
    ``worker_timeout_s`` while tasks are left, and when the scheduler gives up on a task (``KilledWorker``)."""
    from gcpgp_opt.benchmark.cluster import dask_client

    with dask_client(address, workers, timeout_s=DASK_CONNECT_TIMEOUT_S, error=BenchmarkError) as client:
        futures = client.map(run_task, list(tasks), pure=False, retries=DASK_TASK_RETRIES)
        index = {f.key: t for f, t in zip(futures, tasks, strict=True)}
        finished = False
        try:
            results = _dask_results(client, futures, index, address, worker_timeout_s)
            yield from _progress(results, len(futures), progress)
            finished = True
        finally:
            if not finished and client.status == "running":
                with contextlib.suppress(Exception):
                    client.cancel(futures)


def _dask_problem(client: Any) -> str | None:
    """Why the cluster cannot run tasks now (no worker, no answer from the scheduler), or None."""
    if client.status != "running":
        return "the client lost its connection to the scheduler"
    try:
        workers = client.nthreads(callback_timeout=DASK_CONNECT_TIMEOUT_S)
    except Exception:  # TimeoutError, a comm error, a client closed meanwhile
        return "the scheduler does not answer"
    return None if workers else "no worker is connected to the scheduler"


def _dask_results(
    client: Any, futures: Sequence[Any], tasks: dict[Any, ScenarioTask], address: str, worker_timeout_s: float
) -> ResultStream:
    from concurrent.futures import CancelledError

    from distributed import KilledWorker, as_completed

    pending = as_completed(futures)
    checked, since = -math.inf, None  # time of the last worker check; since when the cluster cannot run tasks
    while not pending.is_empty():
        batch = pending.next_batch(block=False)
        for fut in batch:
            t = tasks[fut.key]
            try:
                results = fut.result()
            except KilledWorker as exc:
                n = int(getattr(exc, "allowed_failures", 0)) + 1
                raise WorkersLost(
                    f"--dask-scheduler {address}: scenario {t.scenario_id or '#' + str(t.index)}: {n} Dask worker(s) "
                    "died while running it and the scheduler gave up on it (KilledWorker; "
                    "distributed.scheduler.allowed-failures)"
                ) from None
            except CancelledError:
                raise WorkersLost(
                    f"--dask-scheduler {address}: scenario {t.scenario_id or '#' + str(t.index)} was cancelled "
                    "on the cluster (the scheduler lost it, or was restarted)"
                ) from None
            yield t.index, results
        if batch:
            since = None
            continue
        now = time.monotonic()
        if now - checked >= DASK_WORKER_CHECK_S:
            checked = now
            problem = _dask_problem(client)
            if problem is None:
                since = None
            elif since is None:
                since = now
            elif time.monotonic() - since >= worker_timeout_s:
                raise WorkersLost(
                    f"--dask-scheduler {address}: {problem} for {worker_timeout_s:g} s (--dask-worker-timeout), "
                    f"with {pending.count()} scenario(s) left"
                )
        time.sleep(DASK_POLL_S)


def _execute(config: BenchmarkConfig, tasks: Sequence[ScenarioTask]) -> ResultStream:
    """(scenario index, its results) as each task finishes (completion order)."""
    if not tasks:
        return iter(())
    if config.dask_scheduler is not None:
        return _iter_dask(tasks, config.dask_scheduler, config.progress, config.dask_worker_timeout_s, config.workers)
    if config.workers > 1 and len(tasks) > 1:
        return _iter_processes(tasks, min(config.workers, len(tasks)), config.progress)
    return _iter_serial(tasks, config.progress)


# ------------------------------------------------------------------------------------------------ validation
def _check_planner_names(config: BenchmarkConfig) -> None:
    from gcpgp_opt.planners.registry import available_planners

    known = set(available_planners())
    unknown = [p for p in config.planners if p not in known]
    if unknown:
        raise BenchmarkError(f"unknown planner(s) {unknown}; known planners: {', '.join(sorted(known))}")
    strays = sorted(set(config.planner_options) - set(config.planners))
    if strays:
        raise BenchmarkError(f"planner options for {strays}, which are not in the planners {list(config.planners)}")


def _non_finite(node: Any, where: str = "") -> tuple[str, float] | None:
    """The first (dotted key, value) holding a non-finite number in a YAML document."""
    if isinstance(node, float) and not math.isfinite(node):
        return where or "the document", node
    items: Iterable[tuple[str, Any]] = ()
    if isinstance(node, dict):
        items = ((f"{where}.{k}" if where else str(k), v) for k, v in node.items())
    elif isinstance(node, list):
        items = ((f"{where}[{i}]", v) for i, v in enumerate(node))
    for key, value in items:
        hit = _non_finite(value, key)
        if hit is not None:
            return hit
    return None


def check_config_file(planner: str, path: str | os.PathLike[str]) -> str:
    """Check a ``--planner-config`` file before any planner is built; returns its SHA-256.

    The planner must take a configuration file (:func:`gcpgp_opt.planners.registry.takes_config_file`); the
    file must exist, be UTF-8 text and a YAML mapping, and hold only finite numbers (``.inf`` / ``.nan`` are
    refused). Keys, types and ranges are checked when the planner is built with it (:func:`check_planners`).

    Raises:
        BenchmarkError: one line naming the file.
    """
    import yaml

    from gcpgp_opt.planners.registry import config_file_planners, takes_config_file

    p = Path(path)
    if not takes_config_file(planner):
        raise BenchmarkError(
            f"--planner-config {planner}={p}: planner {planner!r} takes no configuration file "
            f"(planners that do: {', '.join(config_file_planners())})"
        )
    if not p.is_file():
        raise BenchmarkError(f"--planner-config {planner}: no such file {p}")
    try:
        raw = p.read_bytes()
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BenchmarkError(f"{p}: not UTF-8 text (byte {exc.start} is {raw[exc.start : exc.start + 1]!r})") from exc
    except OSError as exc:
        raise BenchmarkError(f"{p}: cannot be read ({exc.strerror or exc})") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BenchmarkError(f"{p}: malformed YAML ({str(exc).splitlines()[0]})") from exc
    if data is not None and not isinstance(data, dict):
        raise BenchmarkError(f"{p}: top level must be a mapping, got {type(data).__name__}")
    hit = _non_finite(data)
    if hit is not None:
        raise BenchmarkError(f"{p}: {hit[0]} must be a finite number, got {hit[1]}")
    return hashlib.sha256(raw).hexdigest()


def _config_files(config: BenchmarkConfig) -> dict[str, str]:
    """SHA-256 of every planner's ``config`` file option (checked by :func:`check_config_file`)."""
    out: dict[str, str] = {}
    for name in config.planners:
        cfg = config.planner_options.get(name, {}).get("config")
        if isinstance(cfg, (str, os.PathLike)):
            out[name] = check_config_file(name, cfg)
    return out


def check_planners(
    config: BenchmarkConfig, names: Sequence[str], scenario: Scenario | None = None
) -> dict[str, list[str]]:
    """Build each planner of ``names`` once with its options and run its preflight (checkpoints load here).

    ``log-replay`` needs ``scenario`` (the run's first). Returns the planners' notes.

    Raises:
        BenchmarkError: one line per the first planner that cannot be built.
    """
    from gcpgp_opt.planners.registry import check_planner

    notes: dict[str, list[str]] = {}
    for name in names:
        opts = dict(config.planner_options.get(name, {}))
        if name == "log-replay":
            opts["scenario"] = scenario
        try:
            notes[name] = check_planner(name, **opts)
        except Exception as exc:
            raise BenchmarkError(f"planner {name!r} cannot be built: {_one_line(exc)}") from exc
    return notes


def request_record(config: BenchmarkConfig, config_sha256: dict[str, str]) -> dict[str, Any]:
    """What decides a run's results (``run.json`` ``request``; ``--resume`` requires an equal one)."""
    return {
        "planners": list(config.planners),
        "mode": config.mode.value,
        "suite": config.suite_name,
        "scenario_dirs": [str(d.resolve()) for d in config.scenario_dirs],
        "split": config.split,
        "raw_tracks": bool(config.raw_tracks),
        "num_scenarios": int(config.num_scenarios),
        "seed": int(config.seed),
        "max_iterations": config.max_iterations,
        "planner_options": {
            k: {o: str(v) for o, v in sorted(opts.items())} for k, opts in sorted(config.planner_options.items())
        },
        "planner_config_sha256": dict(sorted(config_sha256.items())),
    }


# ------------------------------------------------------------------------------------------------ output
RUN_FORMAT = "gcpgp-opt-benchmark-run-v1"
RUN_FILE = "run.json"
RESULTS_FILE = "results.jsonl"
LOCK_FILE = ".gcpgp-opt-run.lock"
OUTPUT_FILES = ("summary.json", "timings.json", "scenarios.csv", RESULTS_FILE, RUN_FILE)
"""The files a run writes into its output directory (``renders/`` besides); nothing else there is touched."""


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _read_records(path: Path, ids: Sequence[str], planners: Sequence[str]) -> dict[int, list[ScenarioResult]]:
    """The saved scenarios of ``results.jsonl``; unreadable or foreign lines (a crash mid-write) are skipped."""
    out: dict[int, list[ScenarioResult]] = {}
    if not path.is_file():
        return out
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            rec = json.loads(line)
            index = rec["index"]
            results = [ScenarioResult.from_dict(r) for r in rec["results"]]
        except (ValueError, KeyError, TypeError):
            continue
        if not (isinstance(index, int) and 0 <= index < len(ids)) or rec.get("scenario_id") != ids[index]:
            continue
        if [r.planner for r in results] != list(planners) or any(r.index != index for r in results):
            continue
        out.setdefault(index, results)
    return out


def _read_bytes(path: Path) -> bytes | None:
    try:
        return path.read_bytes()
    except OSError:
        return None


def _record_line(index: int, scenario_id: str, results: Sequence[ScenarioResult]) -> str:
    doc = {"index": index, "scenario_id": scenario_id, "results": [r.to_dict() for r in results]}
    return json.dumps(doc, allow_nan=False, separators=(",", ":")) + "\n"


def _difference(old: dict[str, Any], new: dict[str, Any]) -> str | None:
    for key in sorted(set(old) | set(new), key=lambda k: (list(new).index(k) if k in new else len(new), k)):
        if old.get(key) != new.get(key):
            return f"{key}: {old.get(key)!r} then, {new.get(key)!r} now"
    return None


class RunOutput:
    """An output directory checked by :func:`prepare_output`; :meth:`start` claims it, :meth:`append` saves a
    scenario, :meth:`finish` writes the summary files. Nothing is written before :meth:`start` (but the
    directory itself, which :meth:`discard` removes again while empty)."""

    def __init__(
        self, path: Path, request: dict[str, Any], resume: bool, overwrite: bool, created: list[Path], doc: Any
    ) -> None:
        self.path, self.request, self.resume, self.overwrite = path, request, resume, overwrite
        self._created = created
        self._doc: dict[str, Any] | None = doc
        self._run_bytes = _read_bytes(path / RUN_FILE)
        self._fh: Any = None
        self._lock_fd: int | None = None
        self._ids: list[str] = []
        self.previous_wall_time_s = float(doc.get("wall_time_s", 0.0)) if isinstance(doc, dict) and resume else 0.0
        self.commits: list[str] = list(doc.get("git_commits", [])) if isinstance(doc, dict) and resume else []
        self.environments: list[Any] = list(doc.get("environments", [])) if isinstance(doc, dict) and resume else []

    def discard(self) -> None:
        """Remove the directories :func:`prepare_output` created, while they are empty (a refused request)."""
        for d in self._created:
            with contextlib.suppress(OSError):
                d.rmdir()

    def _lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return
        fd = os.open(self.path / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            raise BenchmarkError(f"--out {self.path} is in use by another benchmark run") from exc
        self._lock_fd = fd

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            with contextlib.suppress(OSError):
                (self.path / LOCK_FILE).unlink()
            os.close(self._lock_fd)
            self._lock_fd = None

    def _write_run(self, state: str, wall_time_s: float, saved: int) -> None:
        doc = {
            "format": RUN_FORMAT,
            "state": state,
            "request": self.request,
            "scenario_ids": self._ids,
            "num_saved": saved,
            "wall_time_s": wall_time_s,
            "git_commits": self.commits,
            "environments": self.environments,
        }
        _write_atomic(self.path / RUN_FILE, json.dumps(doc, indent=1, allow_nan=False) + "\n")

    def start(self, scenario_ids: Sequence[str]) -> dict[int, list[ScenarioResult]]:
        """Claim the directory (an exclusive lock) and open ``results.jsonl``; returns the saved scenarios of a
        resumed run.

        Raises:
            BenchmarkError: the directory is in use, changed since it was checked, or a resumed run's scenarios
                differ from this request's.
        """
        self._lock()
        try:
            if _read_bytes(self.path / RUN_FILE) != self._run_bytes:
                raise BenchmarkError(f"--out {self.path} changed while the request was checked; run it again")
            self._ids = list(scenario_ids)
            saved: dict[int, list[ScenarioResult]] = {}
            planners = list(self.request["planners"])
            if self.resume:
                assert self._doc is not None
                old = list(self._doc.get("scenario_ids", []))
                if old != self._ids:
                    k = next((i for i, (a, b) in enumerate(zip(old, self._ids, strict=False)) if a != b), None)
                    where = f"#{k}: {old[k]} then, {self._ids[k]} now" if k is not None else f"{len(old)} then, "
                    where += "" if k is not None else f"{len(self._ids)} now"
                    raise BenchmarkError(
                        f"--resume: the scenarios of the run in {self.path} differ from this request's ({where})"
                    )
                saved = _read_records(self.path / RESULTS_FILE, self._ids, planners)
            elif self._doc is not None or self.overwrite:
                for name in OUTPUT_FILES:
                    if self._doc is not None or name in (RESULTS_FILE, RUN_FILE):
                        with contextlib.suppress(FileNotFoundError):
                            (self.path / name).unlink()
                if self._doc is not None and (self.path / "renders").is_dir():
                    for gif in (self.path / "renders").glob("*.gif"):
                        gif.unlink()
            commit = git_commit()
            if not self.commits or self.commits[-1] != commit:
                self.commits.append(commit)
            env = environment()
            if not self.environments or self.environments[-1] != env:
                self.environments.append(env)
            self._write_run("running", self.previous_wall_time_s, len(saved))
            _write_atomic(
                self.path / RESULTS_FILE,
                "".join(_record_line(i, self._ids[i], saved[i]) for i in sorted(saved)),
            )
            self._fh = (self.path / RESULTS_FILE).open("a", encoding="utf-8")
            return saved
        except BaseException:
            self._unlock()
            raise

    def append(self, index: int, results: Sequence[ScenarioResult]) -> None:
        """Save one finished scenario (flushed to disk before the next one is taken)."""
        self._fh.write(_record_line(index, self._ids[index], results))
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def finish(self, run: BenchmarkRun, state: str) -> None:
        """Write ``summary.json`` / ``timings.json`` / ``scenarios.csv`` and the run's state; release the lock."""
        from gcpgp_opt.benchmark.report import write_outputs

        try:
            if self._fh is not None:
                self._fh.close()
                self._fh = None
            write_outputs(run, self.path)
            saved = len({r.index for r in run.results})
            self._write_run(state, run.wall_time_s, saved)
        finally:
            self._unlock()


def _out_path(out_dir: str | os.PathLike[str], resume: bool, overwrite: bool) -> Path:
    """The output directory's path, refused when empty, when both flags are given or when it names a file."""
    if str(out_dir).strip() == "":
        raise BenchmarkError("--out must name a directory, got an empty path")
    if resume and overwrite:
        raise BenchmarkError("--resume and --overwrite exclude each other")
    path = Path(out_dir)
    if path.exists() and not path.is_dir():
        raise BenchmarkError(f"--out {path} is an existing file, not a directory; nothing was written")
    return path


def _make_out_dir(path: Path, resume: bool) -> list[Path]:
    """Create the missing directory ``path`` (refused with ``resume``); returns the directories created,
    deepest first."""
    if resume:
        raise BenchmarkError(f"--resume: {path} does not exist, so there is no run to resume")
    created: list[Path] = []
    p = path
    while not p.exists() and p != p.parent:
        created.append(p)
        p = p.parent
    try:
        path.mkdir(parents=True)
    except OSError as exc:
        raise BenchmarkError(f"--out {path} cannot be created ({exc.strerror or exc})") from exc
    return created


def _writable_entries(path: Path) -> list[str]:
    """The sorted entry names of ``path`` (the lock file left out), after a probe file shows it is writable."""
    try:
        fd, probe = tempfile.mkstemp(dir=path, prefix=".gcpgp-opt-probe-")
        os.close(fd)
        os.unlink(probe)
        return sorted(e.name for e in path.iterdir() if e.name != LOCK_FILE)
    except OSError as exc:
        raise BenchmarkError(f"--out {path} is not writable ({exc.strerror or exc})") from exc


def _run_document(path: Path, entries: list[str], overwrite: bool) -> Any:
    """The previous run's ``run.json`` (None: none; with ``overwrite`` an unreadable one reads as an empty run)."""
    if RUN_FILE not in entries:
        return None
    try:
        doc = json.loads((path / RUN_FILE).read_text(encoding="utf-8"))
        ok = isinstance(doc, dict) and doc.get("format") == RUN_FORMAT and isinstance(doc.get("request"), dict)
        if not ok:
            raise ValueError(f"not a {RUN_FORMAT} document")
    except (OSError, ValueError) as exc:
        if not overwrite:
            raise BenchmarkError(
                f"--out {path}: {RUN_FILE} is unreadable ({_one_line(exc)}); pass --overwrite to start over"
            ) from exc
        doc = {"format": RUN_FORMAT, "request": {}}
    return doc


def _check_reuse(
    path: Path, doc: Any, entries: list[str], request: dict[str, Any], resume: bool, overwrite: bool
) -> None:
    """Refuse to resume anything but the same request's run, and to write over a run or other files without
    ``overwrite``."""
    if resume:
        if doc is None:
            raise BenchmarkError(f"--resume: {path} holds no benchmark run ({RUN_FILE} missing)")
        diff = _difference(doc["request"], request)
        if diff is not None:
            raise BenchmarkError(
                f"--resume: the run in {path} was made with another request ({diff}); "
                "repeat its options or start over with --overwrite"
            )
        return
    if overwrite:
        return
    if doc is not None:
        if doc.get("state") == "complete":
            raise BenchmarkError(
                f"--out {path} holds a finished benchmark run; pass --overwrite to replace it or choose another --out"
            )
        ids = [str(i) for i in doc.get("scenario_ids") or []]
        saved = len(_read_records(path / RESULTS_FILE, ids, list(doc["request"].get("planners") or [])))
        raise BenchmarkError(
            f"--out {path} holds an interrupted benchmark run ({saved} of {len(ids)} scenarios saved); "
            "pass --resume to continue it or --overwrite to start over"
        )
    if entries:
        raise BenchmarkError(
            f"--out {path} is not empty ({len(entries)} entries, e.g. {entries[0]}) and holds no benchmark "
            "run; pass --overwrite to write into it anyway (other files are kept) or choose a new or "
            "empty directory"
        )


def prepare_output(
    out_dir: str | os.PathLike[str], request: dict[str, Any], *, resume: bool = False, overwrite: bool = False
) -> RunOutput:
    """Check (and create) a run's output directory before anything runs.

    Refused with one line: an empty path; an existing file; a directory that cannot be created or written; a
    directory holding a previous run (finished or interrupted) unless ``overwrite`` (start over) or ``resume``
    (continue it: the request must equal the one in its ``run.json``); a non-empty directory holding no run
    unless ``overwrite`` (its other files are kept; files named like :data:`OUTPUT_FILES` are replaced).

    Raises:
        BenchmarkError: one line; nothing was written (a directory created here is removed again by
            :meth:`RunOutput.discard`).
    """
    path = _out_path(out_dir, resume, overwrite)
    created = [] if path.exists() else _make_out_dir(path, resume)
    out = RunOutput(path, request, resume, overwrite, created, None)
    try:
        entries = _writable_entries(path)
        doc = _run_document(path, entries, overwrite)
        _check_reuse(path, doc, entries, request, resume, overwrite)
        out = RunOutput(path, request, resume, overwrite, created, doc)
    except BaseException:
        out.discard()
        raise
    return out


# ------------------------------------------------------------------------------------------------ the run
@dataclass(frozen=True)
class _LoadedRun:
    """What a run holds before its first task.

    Attributes:
        scenarios: the scenarios to run (index = scenario index of the run).
        notes: notes of the scenario loading (the run's notes are appended here).
        dataset: the dataset record (empty for given scenarios).
        planner_notes: planner name -> notes of its checks.
        done: scenario index -> results of the scenarios a resumed run already finished.
    """

    scenarios: list[Scenario]
    notes: list[str]
    dataset: dict[str, Any]
    planner_notes: dict[str, list[str]]
    done: dict[int, list[ScenarioResult]]

    def __post_init__(self) -> None:
        if not self.scenarios:
            raise ValueError("_LoadedRun needs at least one scenario")


@dataclass(frozen=True)
class _Outcome:
    """How a run's task loop ended.

    Attributes:
        state: ``"complete"``, ``"interrupted"`` (Ctrl-C, SIGTERM) or ``"failed"``.
        tasks_start_s: [s] ``time.perf_counter()`` when the tasks started (None: they never did).
        stop: the Ctrl-C or :class:`Terminated` (SIGTERM) that interrupted the run.
        lost: the :class:`WorkersLost` that ended it.
        failure: any other exception (re-raised once the partial files are written).
    """

    state: str
    tasks_start_s: float | None
    stop: KeyboardInterrupt | None
    lost: WorkersLost | None
    failure: BaseException | None

    def __post_init__(self) -> None:
        if self.state not in ("complete", "interrupted", "failed"):
            raise ValueError(f"_Outcome.state: unknown state {self.state!r}")


def _check_request(config: BenchmarkConfig, out_dir: object, resume: bool, overwrite: bool) -> dict[str, str]:
    """Planner names, dask and the output flags; returns the SHA-256 of the planners' config files."""
    _check_planner_names(config)
    if config.dask_scheduler is not None:
        from gcpgp_opt.benchmark.cluster import NEEDS_DISTRIBUTED

        try:
            import distributed  # noqa: F401
        except ImportError as exc:
            raise BenchmarkError(NEEDS_DISTRIBUTED) from exc
    sha = _config_files(config)
    if out_dir is None and (resume or overwrite):
        raise BenchmarkError("resume / overwrite need an output directory")
    return sha


def _load_run(config: BenchmarkConfig, scenarios: Sequence[Scenario] | None, output: RunOutput | None) -> _LoadedRun:
    """Check the planners, load the scenarios (unless given) and start the output; a failure discards the
    output directory."""
    notes: list[str] = []
    dataset: dict[str, Any] = {}
    try:
        planner_notes = check_planners(config, [p for p in config.planners if p != "log-replay"])
        if scenarios is None:
            loaded, notes, dataset = load_scenarios(config)
        else:
            loaded = list(scenarios)[: config.num_scenarios]
            if not loaded:
                raise BenchmarkError("no scenarios to run")
        if "log-replay" in config.planners:
            planner_notes.update(check_planners(config, ["log-replay"], scenario=loaded[0]))
        ids = [sc.scenario_id for sc in loaded]
        done = output.start(ids) if output is not None else {}
    except BaseException:
        if output is not None:
            output.discard()
        raise
    return _LoadedRun(loaded, notes, dataset, planner_notes, done)


def _run_tasks(
    config: BenchmarkConfig,
    loaded: _LoadedRun,
    out: Path | None,
    todo: list[int],
    output: RunOutput | None,
) -> _Outcome:
    """Run the scenarios ``todo``, adding each one's results to ``loaded.done`` (and saving them to
    ``output``) as they come; every exception ends the loop and is reported in the outcome."""
    state = "complete"
    failure: BaseException | None = None
    stop: KeyboardInterrupt | None = None
    lost: WorkersLost | None = None
    stream: ResultStream | None = None
    t1: float | None = None
    try:
        tasks = make_tasks(config, loaded.scenarios, out, indices=todo)
        t1 = time.perf_counter()
        stream = _execute(config, tasks)
        for index, results in stream:
            loaded.done[index] = results
            if output is not None:
                output.append(index, results)
    except KeyboardInterrupt as exc:
        state, stop = "interrupted", exc
    except WorkersLost as exc:
        state, lost = "failed", exc
    except BaseException as exc:  # saved scenarios are kept; the partial files are written before re-raising
        state, failure = "failed", exc
    finally:
        close = getattr(stream, "close", None)
        if callable(close):
            close()
    return _Outcome(state, t1, stop, lost, failure)


def _partial_note(outcome: _Outcome, num_done: int, num_scenarios: int) -> str:
    """The note of a run that left scenarios unfinished (why, and how to continue it)."""
    why = f"{outcome.state}: {outcome.lost}" if outcome.lost is not None else outcome.state
    if isinstance(outcome.stop, Terminated):
        why = f"{outcome.state} by {signal_name(outcome.stop.signum)}"
    return f"partial run: {num_done} of {num_scenarios} scenarios ({why}); continue it with --resume"


def _finish(run: BenchmarkRun, outcome: _Outcome, output: RunOutput | None, num_done: int, num_scenarios: int) -> None:
    """Write the output files (``partial`` ones for an unfinished run), then raise what ended the run early."""
    if output is not None:
        try:
            output.finish(run, "interrupted" if outcome.state == "complete" and run.partial else outcome.state)
        except Exception:
            if outcome.failure is None and outcome.state == "complete":
                raise
    if outcome.failure is not None:
        raise outcome.failure
    if outcome.lost is not None:
        path = output.path if output is not None else None
        raise BenchmarkFailed(str(outcome.lost), num_done, num_scenarios, path, run)
    if outcome.stop is not None:
        if output is None:
            raise outcome.stop
        raise BenchmarkInterrupted(num_done, num_scenarios, output.path, getattr(outcome.stop, "signum", signal.SIGINT))


def run_benchmark(
    config: BenchmarkConfig,
    out_dir: str | os.PathLike[str] | None = None,
    scenarios: Sequence[Scenario] | None = None,
    on_loaded: Callable[[int], None] | None = None,
    *,
    resume: bool = False,
    overwrite: bool = False,
) -> BenchmarkRun:
    """Run the benchmark (scenarios are loaded from the config unless given).

    The request is checked completely before the first scenario runs (module docstring). With ``out_dir`` the
    results are saved per scenario and the output files written at the end (:func:`prepare_output`,
    :class:`RunOutput`); ``resume`` continues an interrupted run there, ``overwrite`` replaces a previous one.

    Raises:
        BenchmarkError: bad request (unknown planner, bad config file, unbuildable planner, bad output directory,
            no scenarios, dask missing); one line.
        BenchmarkInterrupted: Ctrl-C or :class:`Terminated` (SIGTERM) with ``out_dir`` (the finished scenarios
            are saved, ``partial`` files written); without ``out_dir`` the ``KeyboardInterrupt`` propagates.
        BenchmarkFailed: the workers were lost (:class:`WorkersLost`: a process pool that kept losing worker
            processes, a Dask cluster without workers for ``dask_worker_timeout_s``, ``KilledWorker``); the
            finished scenarios are saved and the ``partial`` files written as for Ctrl-C.
    """
    sha = _check_request(config, out_dir, resume, overwrite)
    output = None
    if out_dir is not None:
        output = prepare_output(out_dir, request_record(config, sha), resume=resume, overwrite=overwrite)
    t0 = time.perf_counter()
    loaded = _load_run(config, scenarios, output)
    num_scenarios, done = len(loaded.scenarios), loaded.done
    if on_loaded is not None:
        on_loaded(num_scenarios)
    planner_notes = {name: loaded.planner_notes.get(name, []) for name in config.planners}
    notes = loaded.notes
    notes.extend(f"{name}: {n}" for name, ns in planner_notes.items() for n in ns)
    if output is not None and len(set(output.commits)) > 1:
        notes.append(f"resumed run: its parts ran at commits {', '.join(output.commits)}")
    out = Path(out_dir) if out_dir is not None else None
    outcome = _run_tasks(config, loaded, out, [i for i in range(num_scenarios) if i not in done], output)
    t2 = time.perf_counter()
    t1 = t2 if outcome.tasks_start_s is None else outcome.tasks_start_s
    order = {p: i for i, p in enumerate(config.planners)}
    results = sorted((r for g in done.values() for r in g), key=lambda r: (r.index, order[r.planner]))
    partial = len(done) < num_scenarios
    if partial:
        notes.append(_partial_note(outcome, len(done), num_scenarios))
    run = BenchmarkRun(
        config=config,
        results=results,
        notes=notes,
        wall_time_s=(output.previous_wall_time_s if output is not None else 0.0) + (t2 - t1),
        load_time_s=t1 - t0,
        dataset=loaded.dataset,
        partial=partial,
        planner_notes=planner_notes,
    )
    _finish(run, outcome, output, len(done), num_scenarios)
    return run
