"""Per-step timing of the gcpgp-opt planner on one CPU thread: ``python benchmarks/opt_step_timing.py``.

Runs the planner closed loop (non-reactive) over a few ``synthetic-intersections`` scenarios (tuning seed 7
by default) and prints the median and p95 of the whole step (``time_ms.total`` of the step report, which is
the planner's own wall time) and of every stage, plus the fallback / violation counts. BLAS/OpenMP and torch
are pinned to one thread before anything numeric is imported. ``--toy`` times the hand-built two-lane road
of the tests (``tests/handbuilt.py::toy_scenario``) instead of the suite.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark (see the module docstring); returns the exit status."""
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    parser = argparse.ArgumentParser(prog="python benchmarks/opt_step_timing.py", description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="synthetic-intersections")
    parser.add_argument("--num-scenarios", type=int, default=3)
    parser.add_argument("--seed", type=int, default=7, help="suite seed (tuning seed by default)")
    parser.add_argument("--iterations", type=int, default=150, help="simulated iterations per scenario")
    parser.add_argument("--toy", action="store_true", help="use the hand-built toy scenario instead of the suite")
    args = parser.parse_args(argv)

    import numpy as np

    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # torch is optional for the planner (only the predictor needs it)
        pass
    from gcpgp_opt.planners.registry import build_planner
    from gcpgp_opt.sim.history import SimulationMode
    from gcpgp_opt.sim.simulator import simulate

    if args.toy:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from handbuilt import toy_scenario

        scenarios = [toy_scenario(num_iterations=min(args.iterations, 150))]
    else:
        from gcpgp_opt.scenarios.suite import load_suite

        scenarios = load_suite(args.suite, args.num_scenarios, args.seed)
    reports: list[dict[str, float]] = []
    failures = 0
    for sc in scenarios:
        if args.iterations < sc.num_iterations:
            sc = sc.with_iterations(max(args.iterations, 2))
        planner = build_planner("gcpgp-opt")
        hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE)
        failures += len(hist.failures) + int(hist.error is not None)
        reports.extend(hist.step_reports[1:])  # the first step builds the solvers and the route frame
    if not reports:
        print("no steps were simulated", file=sys.stderr)
        return 1
    keys = sorted(set().union(*reports))
    stages = [k for k in keys if k.startswith("time_ms.") and k != "time_ms.total"]
    print(f"gcpgp-opt step timing, one thread: {len(scenarios)} scenario(s), {len(reports)} steps, failures {failures}")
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
