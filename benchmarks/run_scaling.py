"""Closed-loop run wall time with several workers against one: ``python benchmarks/run_scaling.py``.

Loads the scenarios once, then runs the benchmark twice in this process, as ``gcpgp-opt benchmark`` does:

1. one worker (serial, this process pinned to one BLAS / torch thread) on the first ``--single`` scenarios;
2. ``--workers`` worker processes (or ``--dask-scheduler local:N``) on all ``--num-scenarios``.

It prints, per planner: the parallel run's wall time beside the single-worker sum (the sum over its scenarios
of each one's simulation and scoring time, i.e. what one worker would have needed), their ratio (the speed-up,
ideal = workers), and the step median / p95 of the parallel run on the first ``--single`` scenarios beside
the serial run's on the same scenarios (ratio = how much workers slow each other down). Scenario loading is
timed apart and excluded. Scores of both runs must agree (the runs are deterministic); the script exits 1 if
they do not.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python benchmarks/run_scaling.py", description=__doc__.splitlines()[0])
    parser.add_argument("--planners", nargs="+", default=["gcpgp-opt"])
    parser.add_argument("--suite", default="synthetic-intersections")
    parser.add_argument("--num-scenarios", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7, help="suite / scene-selection seed (tuning seed by default)")
    parser.add_argument("--scenario-dir", nargs="+", default=None, metavar="PATH", help="CommonRoad scenes instead")
    parser.add_argument("--split", default="dev", choices=("all", "dev", "eval"), help="with --scenario-dir")
    parser.add_argument("--workers", type=int, default=2, help="worker processes of the parallel run")
    parser.add_argument("--dask-scheduler", default=None, help="e.g. local:2: the parallel run on Dask instead")
    parser.add_argument("--single", type=int, default=10, help="scenarios of the serial (one-worker) run")
    parser.add_argument("--max-iterations", type=int, default=None)
    return parser


def _config(args: argparse.Namespace, **overrides: Any) -> Any:
    from gcpgp_opt.benchmark.results import BenchmarkConfig

    base: dict[str, Any] = dict(
        planners=tuple(args.planners),
        suite=args.suite,
        num_scenarios=args.num_scenarios,
        seed=args.seed,
        scenario_dir=tuple(Path(p) for p in args.scenario_dir or ()),
        split=args.split,
        max_iterations=args.max_iterations,
    )
    base.update(overrides)
    return BenchmarkConfig(**base)


def _load(args: argparse.Namespace) -> tuple[list[Any], float]:
    import time

    from gcpgp_opt.benchmark.runner import load_scenarios

    t0 = time.perf_counter()
    scenarios = load_scenarios(_config(args))[0]
    return scenarios, time.perf_counter() - t0


def _steps(results: Sequence[Any], planner: str, first: int) -> Any:
    import numpy as np

    rows = [r for r in results if r.planner == planner and r.index < first]
    return np.concatenate([np.asarray(r.runtimes_ms[1:], dtype=float) for r in rows] or [np.zeros(0)])


def _scenario_s(results: Sequence[Any], planner: str) -> float:
    return float(sum(r.simulate_s + r.metrics_ms / 1000.0 for r in results if r.planner == planner))


def _report(args: argparse.Namespace, serial: Any, parallel: Any, load_s: float) -> int:
    import numpy as np

    label = args.dask_scheduler or f"--workers {args.workers}"
    n, m = len({r.index for r in parallel.results}), len({r.index for r in serial.results})
    print(f"scenario loading {load_s:.1f} s (excluded); parallel run ({label}) on {n} scenarios, serial on {m}")
    print(f"parallel run wall time {parallel.wall_time_s:.1f} s (all planners)")
    print(
        f"{'planner':14s} {'single-worker sum s':>20s} {'speed-up':>9s} {'step median ms 1w / Nw':>24s} "
        f"{'ratio':>6s} {'p95 ms 1w / Nw':>17s}"
    )
    total = 0.0
    for p in args.planners:
        single_sum = _scenario_s(parallel.results, p)
        total += single_sum
        s1, sn = _steps(serial.results, p, m), _steps(parallel.results, p, m)
        med1, medn = float(np.median(s1)), float(np.median(sn))
        p1, pn = float(np.percentile(s1, 95)), float(np.percentile(sn, 95))
        print(
            f"{p:14s} {single_sum:20.1f} {'':>9s} {med1:11.2f} / {medn:10.2f} {medn / med1:6.2f} {p1:8.1f} / {pn:6.1f}"
        )
    ideal = str(args.workers) if args.dask_scheduler is None else "the cluster's worker count"
    print(f"{'all':14s} {total:20.1f} {total / parallel.wall_time_s:9.2f}  (ideal {ideal})")
    scores_1 = {(r.planner, r.index): r.score for r in serial.results}
    scores_n = {(r.planner, r.index): r.score for r in parallel.results}
    differ = [k for k, v in scores_1.items() if k not in scores_n or scores_n[k] != v]
    if differ:
        print(f"scores differ between the serial and the parallel run: {differ[:5]}", file=sys.stderr)
        return 1
    print(f"scores of the {len(scores_1)} (planner, scenario) pairs of the serial run equal the parallel run's")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark (see the module docstring); returns the exit status."""
    from gcpgp_opt.benchmark.cluster import THREAD_VARS  # (imports neither numpy nor torch)

    for var in THREAD_VARS:
        os.environ[var] = "1"
    args = _parser().parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from gcpgp_opt.benchmark.runner import BenchmarkError, run_benchmark

    try:  # a bad request (planner name, scenario directory, ...) is refused in one line
        scenarios, load_s = _load(args)
        if not scenarios:
            raise BenchmarkError("no scenarios were loaded")
        m = min(args.single, len(scenarios))
        serial = run_benchmark(_config(args, num_scenarios=m, workers=1), scenarios=scenarios[:m])
        parallel = run_benchmark(
            _config(args, num_scenarios=len(scenarios), workers=args.workers, dask_scheduler=args.dask_scheduler),
            scenarios=scenarios,
        )
    except ValueError as exc:  # BenchmarkError and the config checks
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return _report(args, serial, parallel, load_s)


if __name__ == "__main__":
    raise SystemExit(main())
