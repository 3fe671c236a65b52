"""Per-step timing of the gcpgp-opt planner on one CPU thread: ``python benchmarks/opt_step_timing.py``.

Runs the planner closed loop (non-reactive) over a few ``synthetic-intersections`` scenarios (tuning seed 7
by default) and prints the median and p95 of the whole step (``time_ms.total`` of the step report, which is
the planner's own wall time) and of every stage, plus the fallback / violation counts. BLAS/OpenMP and torch
are pinned to one thread before anything numeric is imported. ``--toy`` times the hand-built two-lane road
of the tests (``tests/handbuilt.py::toy_scenario``) instead of the suite. ``--scenario-dir`` times recorded
CommonRoad scenes instead (loaded and balanced over files as ``gcpgp-opt benchmark --scenario-dir`` does, with
``--split``, dev by default). ``--profile FILE`` runs the whole simulation under cProfile, writes the stats to
FILE and prints the top functions by cumulative time. ``--set KEY=VALUE`` overrides a planner setting (dotted key,
a YAML value), e.g. ``--set tail.enabled=false``.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python benchmarks/opt_step_timing.py", description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="synthetic-intersections")
    parser.add_argument("--num-scenarios", type=int, default=3)
    parser.add_argument("--seed", type=int, default=7, help="suite / scene-selection seed (tuning seed by default)")
    parser.add_argument("--iterations", type=int, default=150, help="simulated iterations per scenario")
    parser.add_argument("--toy", action="store_true", help="use the hand-built toy scenario instead of the suite")
    parser.add_argument(
        "--scenario-dir", nargs="+", default=None, metavar="PATH", help="CommonRoad files or folders instead"
    )
    parser.add_argument("--split", default="dev", choices=("all", "dev", "eval"), help="with --scenario-dir")
    parser.add_argument("--profile", type=Path, default=None, metavar="FILE", help="cProfile stats to FILE")
    parser.add_argument("--profile-top", type=int, default=40, help="with --profile: functions printed")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    return parser


def _scenarios(args: argparse.Namespace) -> list[Any]:
    if args.toy:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from handbuilt import toy_scenario

        return [toy_scenario(num_iterations=min(args.iterations, 150))]
    if args.scenario_dir:
        from gcpgp_opt.benchmark.results import BenchmarkConfig
        from gcpgp_opt.benchmark.runner import load_scenarios

        cfg = BenchmarkConfig(
            planners=("gcpgp-opt",),
            num_scenarios=args.num_scenarios,
            seed=args.seed,
            scenario_dir=tuple(Path(p) for p in args.scenario_dir),
            split=args.split,
        )
        return load_scenarios(cfg)[0]
    from gcpgp_opt.scenarios.suite import load_suite

    return list(load_suite(args.suite, args.num_scenarios, args.seed))


def _simulate(
    scenarios: Sequence[Any], iterations: int, overrides: dict[str, Any]
) -> tuple[list[dict[str, float]], int]:
    from gcpgp_opt.planners.registry import build_planner
    from gcpgp_opt.sim.history import SimulationMode
    from gcpgp_opt.sim.simulator import simulate

    reports: list[dict[str, float]] = []
    failures = 0
    for sc in scenarios:
        if iterations < sc.num_iterations:
            sc = sc.with_iterations(max(iterations, 2))
        planner = build_planner("gcpgp-opt", **overrides)
        hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE)
        failures += len(hist.failures) + int(hist.error is not None)
        reports.extend(hist.step_reports[1:])  # the first step builds the solvers and the route frame
    return reports, failures


def _print_table(reports: list[dict[str, float]], num_scenarios: int, failures: int) -> None:
    import numpy as np

    keys = sorted(set().union(*reports))
    stages = [k for k in keys if k.startswith("time_ms.") and k != "time_ms.total"]
    print(f"gcpgp-opt step timing, one thread: {num_scenarios} scenario(s), {len(reports)} steps, failures {failures}")
    print(f"{'stage':28s} {'median ms':>10s} {'p95 ms':>9s}")
    total = np.array([r.get("time_ms.total", np.nan) for r in reports])
    for k in stages:
        vals = np.array([r.get(k, np.nan) for r in reports])
        print(f"{k[8:]:28s} {np.nanmedian(vals):10.2f} {np.nanpercentile(vals, 95):9.2f}")
    print(f"{'WHOLE STEP':28s} {np.nanmedian(total):10.2f} {np.nanpercentile(total, 95):9.2f}")
    for prefix in ("fallback.", "violations."):
        counts = {
            k[len(prefix) :]: int(np.nansum([r.get(k, 0.0) for r in reports])) for k in keys if k.startswith(prefix)
        }
        print(prefix[:-1] + " steps: " + ", ".join(f"{k} {v}" for k, v in counts.items()))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark (see the module docstring); returns the exit status."""
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    args = _parser().parse_args(argv)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # torch is optional for the planner (only the predictor needs it)
        pass
    from gcpgp_opt.config import ConfigError
    from gcpgp_opt.opt.config import load_opt_config, parse_overrides

    try:  # a bad override is refused in one line before anything runs
        overrides = parse_overrides(args.set)
        load_opt_config(overrides=overrides)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    scenarios = _scenarios(args)
    if args.profile is None:
        reports, failures = _simulate(scenarios, args.iterations, overrides)
    else:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        reports, failures = prof.runcall(_simulate, scenarios, args.iterations, overrides)
        prof.dump_stats(str(args.profile))
        pstats.Stats(prof).sort_stats("cumulative").print_stats(args.profile_top)
    if not reports:
        print("no steps were simulated", file=sys.stderr)
        return 1
    _print_table(reports, len(scenarios), failures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
