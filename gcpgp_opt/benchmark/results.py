"""What a benchmark run is made of: the request, one planner's result on one scenario, the whole run.

:class:`BenchmarkConfig` (validated when built: one :class:`BenchmarkError` line), :class:`ScenarioResult` (with
its strict-JSON ``results.jsonl`` form, :meth:`ScenarioResult.to_dict` / :meth:`ScenarioResult.from_dict`) and
:class:`BenchmarkRun`. :mod:`gcpgp_opt.benchmark.runner` produces them, :mod:`gcpgp_opt.benchmark.report`
aggregates and writes them; both import them from here (the runner re-exports them).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from gcpgp_opt.benchmark.cluster import local_workers
from gcpgp_opt.sim.history import SimulationMode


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
        dask_scheduler: address of a Dask scheduler, or ``local:N``: a LocalCluster of N one-thread worker
            processes started for the run and closed at its end (``local``: ``workers`` of them); overrides
            ``workers`` (:mod:`gcpgp_opt.benchmark.cluster`).
        dask_worker_timeout_s: [s] with ``dask_scheduler``: the run fails (``WorkersLost`` of
            :mod:`gcpgp_opt.benchmark.runner`, the finished scenarios kept) once the cluster has had no worker, or the
            scheduler has not answered, for this long while scenarios are left (an adaptive cluster that starts its
            workers slowly needs more).
        render: number of scenarios (the first K) for which every planner writes an animated GIF.
        max_iterations: simulate at most this many iterations per scenario.
        cache_dir: scenario cache directory for the synthetic suite loader.
        progress: show progress (a bar on a terminal, plain periodic lines elsewhere).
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
    dask_worker_timeout_s: float = 60.0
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
        if self.dask_scheduler is not None:
            local_workers(self.dask_scheduler, self.workers, BenchmarkError)
        if not (math.isfinite(self.dask_worker_timeout_s) and self.dask_worker_timeout_s > 0):
            raise BenchmarkError(
                f"--dask-worker-timeout must be a positive number of seconds, got {self.dask_worker_timeout_s}"
            )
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
        origins: ``origin.*`` step-report counters summed over the steps: steps whose returned plan came from a
            GC-PGP mode / rule-based proposal / emergency stop (gcpgp-opt; empty for planners without them).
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
    origins: dict[str, float] = field(default_factory=dict)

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
            origins=fmap(d.get("origins", {})),
        )


_FLOAT_FIELDS = ("score", "metrics_ms", "simulate_s")
_FLOAT_MAPS = ("metrics", "fallbacks", "extras", "violations", "origins")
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


@dataclass(frozen=True)
class BenchmarkRun:
    """Everything a run produced (before writing files).

    Attributes:
        config: the request.
        results: one :class:`ScenarioResult` per scenario x planner, sorted by (scenario index, planner order).
        notes: load problems (CommonRoad skips, unreadable files), planner notes, a partial or resumed run.
        dataset: what a CommonRoad run was drawn from (paths, split, files per part; ``{}`` for synthetic).
        wall_time_s: [s] total wall time (loading excluded: ``load_time_s``; a resumed run adds its parts).
        load_time_s: [s] scenario loading / generation time.
        partial: the run stopped before every scenario finished (``results`` holds the finished ones).
        planner_notes: per planner, what its preflight reported (e.g. an allowed predictor fallback).
    """

    config: BenchmarkConfig
    results: list[ScenarioResult]
    notes: list[str]
    wall_time_s: float
    load_time_s: float
    dataset: dict[str, Any] = field(default_factory=dict)
    partial: bool = False
    planner_notes: dict[str, list[str]] = field(default_factory=dict)


def finite_mean(values: Iterable[float]) -> float:
    """Mean of the finite values (nan when there are none)."""
    arr = np.asarray([v for v in values if math.isfinite(v)], np.float64)
    return float(arr.mean()) if arr.size else float("nan")
