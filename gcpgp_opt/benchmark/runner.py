"""Benchmark runner: planners x scenarios -> simulate -> score, serially, in local processes, or on Dask.

One *task* is one scenario with every requested planner (the map's lazy indices are then built once per
scenario and process). A task is a plain picklable value: the scenario travels as its ``.npz`` bytes
(:mod:`gcpgp_opt.scenarios.io`), so the serial, process-pool and Dask paths run exactly the same code on exactly
the same data and give identical results for the same seed (the simulator has no RNG; results are sorted by
scenario order, then planner order).

Per planner x scenario (:func:`run_task`):

1. build a fresh planner by registry name (``log-replay`` gets ``scenario=``); a planner that cannot be built is
   a failure of that scenario (score 0);
2. :func:`gcpgp_opt.sim.simulator.simulate` in the requested mode (the simulator catches planner exceptions,
   NaN or too-short trajectories, records them in ``history.failures`` and executes a fallback);
3. score: closed loop -> :func:`~gcpgp_opt.metrics.aggregate.score_closed_loop`, open loop ->
   :func:`~gcpgp_opt.metrics.aggregate.score_open_loop` (a failed history scores 0);
4. a scenario the simulator cannot run (``history.error``) scores 0 and is listed in the summary's
   ``errors``; it is never dropped.

Aggregation and the output files are in :mod:`gcpgp_opt.benchmark.report`.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.sim.history import SimulationHistory, SimulationMode


class BenchmarkError(ValueError):
    """A benchmark request that cannot run (bad option, missing optional dependency, no scenarios)."""


MAX_NUM_SCENARIOS = 100_000
"""Upper bound of ``--num-scenarios`` (every scenario of a run is held in memory, about 1 MB each)."""


def min_max_iterations() -> int:
    """Lower bound of ``--max-iterations``: ``gcpgp_opt.metrics.comfort.MIN_SAMPLES`` (4), the samples the comfort
    metric needs; a shorter closed-loop history could never be scored."""
    from gcpgp_opt.metrics.comfort import MIN_SAMPLES

    return max(2, int(MIN_SAMPLES))


@dataclass(frozen=True)
class BenchmarkConfig:
    """What to run.

    Attributes:
        planners: registry names, in table order.
        mode: simulation mode.
        suite: synthetic suite name (ignored when ``scenario_dir`` is set; then it is reported as ``commonroad``).
        num_scenarios: number of scenarios (the first N of the suite; for CommonRoad, N taken round-robin
            over the recorded files).
        seed: suite seed.
        scenario_dir: CommonRoad files or directories instead of a synthetic suite (a single path is accepted
            and stored as a 1-tuple; empty = the synthetic suite).
        split: ``all``, ``dev`` or ``eval``: which part of the recorded files (by file,
            :func:`gcpgp_opt.scenarios.real_traffic.split_of`); ignored for synthetic suites.
        raw_tracks: keep the recorded tracks unsmoothed (default: smoothed at load,
            :mod:`gcpgp_opt.scenarios.track_filter`).
        strict: abort on an unreadable CommonRoad file instead of skipping and naming it.
        workers: local worker processes (1 = serial in this process).
        dask_scheduler: address of a Dask scheduler (overrides ``workers``).
        render: number of scenarios (the first K) for which every planner writes an animated GIF.
        max_iterations: simulate at most this many iterations per scenario.
        cache_dir: scenario cache directory for the synthetic suite loader.
        progress: show tqdm progress bars.
        planner_options: per planner name, keyword options for ``build_planner``.
    """

    planners: tuple[str, ...]
    mode: SimulationMode = SimulationMode.CLOSED_LOOP_NONREACTIVE
    suite: str = "synthetic-intersections"
    num_scenarios: int = 100
    seed: int = 0
    scenario_dir: Path | Sequence[Path] | None = ()
    split: str = "all"
    raw_tracks: bool = False
    strict: bool = False
    workers: int = 1
    dask_scheduler: str | None = None
    render: int = 0
    max_iterations: int | None = None
    cache_dir: Path | None = None
    progress: bool = False
    planner_options: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", SimulationMode(self.mode))
        dirs = self.scenario_dir
        dirs = () if dirs is None else (dirs,) if isinstance(dirs, (str, os.PathLike)) else tuple(dirs)
        object.__setattr__(self, "scenario_dir", tuple(Path(d) for d in dirs))
        if self.split not in ("all", "dev", "eval"):
            raise BenchmarkError(f"--split must be all, dev or eval, got {self.split!r}")
        if not self.planners:
            raise BenchmarkError("at least one planner is needed")
        if len(set(self.planners)) != len(self.planners):
            raise BenchmarkError(f"duplicate planner names in {list(self.planners)}")
        if not 1 <= self.num_scenarios <= MAX_NUM_SCENARIOS:
            raise BenchmarkError(f"--num-scenarios must be in [1, {MAX_NUM_SCENARIOS}], got {self.num_scenarios}")
        if self.workers < 1:
            raise BenchmarkError(f"--workers must be >= 1, got {self.workers}")
        if self.render < 0:
            raise BenchmarkError(f"--render must be >= 0, got {self.render}")
        least = min_max_iterations()
        if self.max_iterations is not None and self.max_iterations < least:
            raise BenchmarkError(
                f"--max-iterations must be >= {least} (the comfort metric needs {least} samples), "
                f"got {self.max_iterations}"
            )

    @property
    def scenario_dirs(self) -> tuple[Path, ...]:
        """The CommonRoad paths (empty: the synthetic suite)."""
        return tuple(self.scenario_dir or ())  # type: ignore[arg-type]  # a tuple after __post_init__

    @property
    def suite_name(self) -> str:
        return "commonroad" if self.scenario_dirs else self.suite


@dataclass(frozen=True)
class ScenarioTask:
    """One unit of work: one scenario (as ``.npz`` bytes) with every planner.

    Attributes:
        index: scenario position in the run (results are sorted by it).
        scenario_npz: the scenario file's bytes.
        planners: registry names; planner_options: per-name build options.
        mode / max_iterations: simulation settings.
        render_dir: write one GIF per planner there (None: no rendering).
    """

    index: int
    scenario_npz: bytes
    planners: tuple[str, ...]
    mode: SimulationMode
    max_iterations: int | None = None
    planner_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    render_dir: str | None = None


@dataclass(frozen=True)
class ScenarioResult:
    """One planner on one scenario.

    Attributes:
        planner, index, scenario_id, scenario_type: identification.
        score: scenario score in [0, 1] (0 when failed).
        metrics: metric name -> value (``nan`` = not computable).
        failed: the planner failed (exception / NaN / too short at some step, or could not be built) or the
            scenario could not be simulated.
        failure: one-line reason (None when not failed).
        error: the simulation error when the scenario could not be simulated at all.
        num_iterations: iterations simulated.
        runtimes_ms: (I,) planner wall time per step [ms].
        fallbacks: ``fallback.*`` step-report counters summed over the steps.
        violations: ``violations.*`` step-report counters (1 = the returned plan broke that configured limit
            at that step) summed over the steps.
        stage_ms: ``time_ms.*`` step-report stages -> per-step values [ms].
        metrics_ms: [ms] wall time of scoring the history.
        simulate_s: [s] wall time of the simulation.
        render_path: written GIF, if any.
    """

    planner: str
    index: int
    scenario_id: str
    scenario_type: str
    score: float
    metrics: dict[str, float]
    failed: bool
    failure: str | None
    error: str | None
    num_iterations: int
    runtimes_ms: tuple[float, ...]
    fallbacks: dict[str, float]
    stage_ms: dict[str, tuple[float, ...]]
    metrics_ms: float
    simulate_s: float
    render_path: str | None = None
    extras: dict[str, float] = field(default_factory=dict)
    violations: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Strict-JSON form (a ``results.jsonl`` record): tuples as lists, non-finite floats as the strings
        ``"nan"`` / ``"inf"`` / ``"-inf"``; :meth:`from_dict` restores an equal result (floats bit-exact)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in _FLOAT_FIELDS:
                out[f.name] = _enc(v)
            elif f.name in _FLOAT_MAPS:
                out[f.name] = {str(k): _enc(x) for k, x in v.items()}
            elif f.name == "runtimes_ms":
                out[f.name] = [_enc(x) for x in v]
            elif f.name == "stage_ms":
                out[f.name] = {str(k): [_enc(x) for x in xs] for k, xs in v.items()}
            else:
                out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ScenarioResult:
        """The result of a :meth:`to_dict` document.

        Raises:
            ValueError: missing or unknown keys, or values of the wrong type.
        """
        names = {f.name for f in fields(cls)}
        required = {f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING}
        if not isinstance(d, dict) or set(d) - names or required - set(d):
            raise ValueError(f"not a ScenarioResult record (keys {sorted(d) if isinstance(d, dict) else d!r})")

        def opt_str(v: Any) -> str | None:
            if v is not None and not isinstance(v, str):
                raise ValueError(f"expected a string or null, got {v!r}")
            return v

        def fmap(v: Any) -> dict[str, float]:
            if not isinstance(v, dict):
                raise ValueError(f"expected a mapping, got {v!r}")
            return {str(k): _dec(x) for k, x in v.items()}

        return cls(
            planner=str(d["planner"]),
            index=_int(d["index"]),
            scenario_id=str(d["scenario_id"]),
            scenario_type=str(d["scenario_type"]),
            score=_dec(d["score"]),
            metrics=fmap(d["metrics"]),
            failed=_bool(d["failed"]),
            failure=opt_str(d["failure"]),
            error=opt_str(d["error"]),
            num_iterations=_int(d["num_iterations"]),
            runtimes_ms=tuple(_dec(x) for x in _list(d["runtimes_ms"])),
            fallbacks=fmap(d["fallbacks"]),
            stage_ms={str(k): tuple(_dec(x) for x in _list(xs)) for k, xs in _mapping(d["stage_ms"]).items()},
            metrics_ms=_dec(d["metrics_ms"]),
            simulate_s=_dec(d["simulate_s"]),
            render_path=opt_str(d.get("render_path")),
            extras=fmap(d.get("extras", {})),
            violations=fmap(d.get("violations", {})),
        )


_FLOAT_FIELDS = ("score", "metrics_ms", "simulate_s")
_FLOAT_MAPS = ("metrics", "fallbacks", "extras", "violations")
_NON_FINITE = {"nan": float("nan"), "inf": float("inf"), "-inf": float("-inf")}


def _enc(v: float) -> float | str:
    v = float(v)
    if math.isfinite(v):
        return v
    return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")


def _dec(v: Any) -> float:
    if isinstance(v, str) and v in _NON_FINITE:
        return _NON_FINITE[v]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"expected a number, got {v!r}")
    return float(v)


def _int(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"expected an integer, got {v!r}")
    return v


def _bool(v: Any) -> bool:
    if not isinstance(v, bool):
        raise ValueError(f"expected true/false, got {v!r}")
    return v


def _list(v: Any) -> list[Any]:
    if not isinstance(v, list):
        raise ValueError(f"expected a list, got {v!r}")
    return v


def _mapping(v: Any) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ValueError(f"expected a mapping, got {v!r}")
    return v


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
        "track_smoothing": "none" if config.raw_tracks else scenarios[0].metadata.get("track_smoothing", "")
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
    """The scenario's ``.npz`` file as bytes."""
    from gcpgp_opt.scenarios.io import save_scenario

    with tempfile.TemporaryDirectory(prefix="gcpgp-bench-") as tmp:
        path = save_scenario(scenario, Path(tmp) / "scenario.npz")
        return Path(path).read_bytes()


def scenario_from_bytes(data: bytes) -> Scenario:
    from gcpgp_opt.scenarios.io import load_scenario

    with tempfile.TemporaryDirectory(prefix="gcpgp-bench-") as tmp:
        path = Path(tmp) / "scenario.npz"
        path.write_bytes(data)
        return load_scenario(path)


def make_tasks(config: BenchmarkConfig, scenarios: Sequence[Scenario], out_dir: Path | None) -> list[ScenarioTask]:
    render_dir = str(out_dir / "renders") if out_dir is not None and config.render > 0 else None
    return [
        ScenarioTask(
            index=i,
            scenario_npz=scenario_bytes(sc),
            planners=tuple(config.planners),
            mode=config.mode,
            max_iterations=config.max_iterations,
            planner_options=dict(config.planner_options),
            render_dir=render_dir if i < config.render else None,
        )
        for i, sc in enumerate(scenarios)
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
) -> tuple[dict[str, float], dict[str, float], dict[str, tuple[float, ...]]]:
    """(fallback counters, violation counters, per-stage step times) summed / collected over the steps."""
    fallbacks: dict[str, float] = {}
    violations: dict[str, float] = {}
    stages: dict[str, list[float]] = {}
    for rep in history.step_reports:
        for key, val in rep.items():
            v = float(val)
            if key.startswith("fallback.") and math.isfinite(v):
                fallbacks[key] = fallbacks.get(key, 0.0) + v
            elif key.startswith("violations.") and math.isfinite(v):
                violations[key] = violations.get(key, 0.0) + v
            elif key.startswith("time_ms.") and math.isfinite(v):
                stages.setdefault(key[len("time_ms.") :], []).append(v)
    return (
        dict(sorted(fallbacks.items())),
        dict(sorted(violations.items())),
        {k: tuple(v) for k, v in sorted(stages.items())},
    )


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
    fallbacks, violations, stages = _step_stats(history)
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
    8 s point is > 5 m from every on-route lane centreline (route compliance, GC-PGP paper)."""
    from gcpgp_opt.metrics.planning import off_route_plan_share

    if history.error is not None or not history.trajectories:
        return {}
    sc = history.scenario
    lines = [sc.map.lanes[lid].centerline for lid in sorted(sc.route.on_route_lane_ids) if lid in sc.map.lanes]
    return {"off_route_plan_share": off_route_plan_share(history.trajectories, lines)}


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


def _run_serial(tasks: Sequence[ScenarioTask], progress: bool) -> list[list[ScenarioResult]]:
    return [run_task(t) for t in _progress(tasks, len(tasks), progress)]


def _run_processes(tasks: Sequence[ScenarioTask], workers: int, progress: bool) -> list[list[ScenarioResult]]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    out: dict[int, list[ScenarioResult]] = {}
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = {pool.submit(run_task, t): t.index for t in tasks}
        for fut in _progress(as_completed(futures), len(futures), progress):
            out[futures[fut]] = fut.result()
    return [out[t.index] for t in tasks]


def _run_dask(tasks: Sequence[ScenarioTask], address: str, progress: bool) -> list[list[ScenarioResult]]:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:
        raise BenchmarkError(
            "--dask-scheduler needs dask distributed; install it with pip install 'gcpgp-opt[distributed]'"
        ) from exc
    out: dict[int, list[ScenarioResult]] = {}
    with Client(address) as client:
        futures = client.map(run_task, list(tasks), pure=False)
        index = {f.key: t.index for f, t in zip(futures, tasks, strict=True)}
        for fut in _progress(as_completed(futures), len(futures), progress):
            out[index[fut.key]] = fut.result()
    return [out[t.index] for t in tasks]


@dataclass(frozen=True)
class BenchmarkRun:
    """Everything a run produced (before writing files).

    Attributes:
        config: the request.
        results: one :class:`ScenarioResult` per scenario x planner, sorted by (scenario index, planner order).
        notes: load problems (CommonRoad skips, unreadable files).
        dataset: what a CommonRoad run was drawn from (paths, split, files per part; ``{}`` for synthetic).
        wall_time_s: [s] total wall time (loading excluded: ``load_time_s``).
        load_time_s: [s] scenario loading / generation time.
    """

    config: BenchmarkConfig
    results: list[ScenarioResult]
    notes: list[str]
    wall_time_s: float
    load_time_s: float
    dataset: dict[str, Any] = field(default_factory=dict)


def run_benchmark(
    config: BenchmarkConfig,
    out_dir: str | os.PathLike[str] | None = None,
    scenarios: Sequence[Scenario] | None = None,
    on_loaded: Callable[[int], None] | None = None,
) -> BenchmarkRun:
    """Run the benchmark (scenarios are loaded from the config unless given).

    Raises:
        BenchmarkError / KeyError: bad request (unknown planner, no scenarios, dask missing).
    """
    from gcpgp_opt.planners.registry import available_planners

    known = set(available_planners())
    unknown = [p for p in config.planners if p not in known]
    if unknown:
        raise BenchmarkError(f"unknown planner(s) {unknown}; known planners: {', '.join(sorted(known))}")
    t0 = time.perf_counter()
    notes: list[str] = []
    dataset: dict[str, Any] = {}
    if scenarios is None:
        loaded, notes, dataset = load_scenarios(config)
    else:
        loaded = list(scenarios)[: config.num_scenarios]
        if not loaded:
            raise BenchmarkError("no scenarios to run")
    if on_loaded is not None:
        on_loaded(len(loaded))
    out = Path(out_dir) if out_dir is not None else None
    tasks = make_tasks(config, loaded, out)
    t1 = time.perf_counter()
    if config.dask_scheduler is not None:
        grouped = _run_dask(tasks, config.dask_scheduler, config.progress)
    elif config.workers > 1 and len(tasks) > 1:
        grouped = _run_processes(tasks, min(config.workers, len(tasks)), config.progress)
    else:
        grouped = _run_serial(tasks, config.progress)
    t2 = time.perf_counter()
    order = {p: i for i, p in enumerate(config.planners)}
    results = sorted((r for g in grouped for r in g), key=lambda r: (r.index, order[r.planner]))
    return BenchmarkRun(
        config=config, results=results, notes=notes, wall_time_s=t2 - t1, load_time_s=t1 - t0, dataset=dataset
    )


def finite_mean(values: Iterable[float]) -> float:
    """Mean of the finite values (nan when there are none)."""
    arr = np.asarray([v for v in values if math.isfinite(v)], np.float64)
    return float(arr.mean()) if arr.size else float("nan")
