"""Closed-loop gcpgp-opt on a couple of synthetic intersection scenarios, through the public Python API.

    python examples/closed_loop_gcpgp_opt.py [--num 2] [--seed 7] [--mode closed-loop-nonreactive]

Builds the planner by registry name, simulates each scenario, scores it with the nuPlan closed-loop score and
prints the score, its metrics and the planner's per-stage step timings and fallback counts.
"""

from __future__ import annotations

import argparse

import numpy as np

from gcpgp_opt.metrics.aggregate import score_closed_loop
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.scenarios.suite import load_suite
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num", type=int, default=2, help="number of scenarios")
    parser.add_argument("--seed", type=int, default=7, help="suite seed (7 = tuning seed)")
    parser.add_argument(
        "--mode",
        default=SimulationMode.CLOSED_LOOP_NONREACTIVE.value,
        choices=[SimulationMode.CLOSED_LOOP_NONREACTIVE.value, SimulationMode.CLOSED_LOOP_REACTIVE.value],
    )
    args = parser.parse_args()

    for scenario in load_suite("synthetic-intersections", args.num, args.seed):
        planner = build_planner("gcpgp-opt")
        history = simulate(scenario, planner, SimulationMode(args.mode))
        result = score_closed_loop(history)
        print(f"{scenario.scenario_id} ({scenario.scenario_type.value}): score {result.score:.3f}")
        print("  " + ", ".join(f"{k} {v:.2f}" for k, v in result.metrics.items()))
        reports = history.step_reports
        keys = sorted(set().union(*reports)) if reports else []
        timings = {
            k[8:]: float(np.median([r.get(k, np.nan) for r in reports])) for k in keys if k.startswith("time_ms.")
        }
        print("  median step timings [ms]: " + ", ".join(f"{k} {v:.2f}" for k, v in timings.items()))
        counts = {
            k: int(sum(r.get(k, 0.0) for r in reports)) for k in keys if k.startswith(("fallback.", "violations."))
        }
        print("  steps with fallbacks / violations: " + ", ".join(f"{k} {v}" for k, v in counts.items() if v))


if __name__ == "__main__":
    main()
