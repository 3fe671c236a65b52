"""``gcpgp-opt tune``: Optuna search over the gcpgp-opt cost weights on a tuning seed; writes the best YAML.

    gcpgp-opt tune --seed 7 --num-scenarios 10 --trials 20 --out configs/gcpgp_opt.tuned.yaml

Objective (maximised): the mean closed-loop (non-reactive) nuPlan score over the scenarios, minus
``--tpi-weight`` x the mean temporal plan instability [m] of the same runs. Each trial samples the seven cost
weights and the selector hysteresis; everything else comes from ``--base`` (default ``configs/gcpgp_opt.yaml``).
The output is the base YAML with the sampled lines replaced, so its comments and units survive. Never tune on
the measurement seed (0): the command refuses it unless ``--allow-seed-0`` is given.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from gcpgp_opt.opt.config import DEFAULT_CONFIG_PATH

WEIGHT_RANGES = {
    "progress": (1.0, 10.0),
    "ttc": (1.0, 10.0),
    "comfort": (0.5, 5.0),
    "speed_limit": (1.0, 8.0),
    "route_deviation": (0.0, 3.0),
    "mode_probability": (0.0, 3.0),
    "consistency": (0.0, 4.0),
}
HYSTERESIS_RANGE = (0.0, 0.1)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--suite", default="synthetic-intersections")
    parser.add_argument("--seed", type=int, default=7, help="tuning seed (default 7; never the measurement seed 0)")
    parser.add_argument("--num-scenarios", type=int, default=10)
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--max-iterations", type=int, default=None, help="simulate at most N iterations per scenario")
    parser.add_argument("--tpi-weight", type=float, default=0.05, help="objective penalty per metre of TPI")
    parser.add_argument("--base", default=str(DEFAULT_CONFIG_PATH), help="YAML the trials start from")
    parser.add_argument("--out", required=True, help="where to write the best YAML")
    parser.add_argument("--sampler-seed", type=int, default=0, help="seed of Optuna's TPE sampler")
    parser.add_argument("--allow-seed-0", action="store_true", help="permit tuning on the measurement seed")


def write_yaml(base_text: str, params: dict[str, float]) -> str:
    """The base YAML text with the tuned values substituted (comments kept).

    Raises:
        ValueError: a tuned key is missing from the base text.
    """
    out = base_text
    for name, value in params.items():
        key = "hysteresis" if name == "hysteresis" else name
        indent = r"  " if name == "hysteresis" else r"    "
        pat = re.compile(rf"^({indent}{key}:\s*)([-+0-9.eE]+)", re.MULTILINE)
        out, n = pat.subn(rf"\g<1>{value:.4g}", out, count=1)
        if n != 1:
            raise ValueError(f"tune: key {key!r} not found in the base YAML")
    return out


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import optuna

    from gcpgp_opt.errors import UserError
    from gcpgp_opt.metrics.aggregate import score_closed_loop
    from gcpgp_opt.metrics.planning import temporal_plan_instability
    from gcpgp_opt.opt.config import load_opt_config
    from gcpgp_opt.opt.planner import GCPGPOptPlanner
    from gcpgp_opt.scenarios.suite import load_suite
    from gcpgp_opt.sim.history import SimulationMode
    from gcpgp_opt.sim.simulator import simulate

    if args.seed == 0 and not args.allow_seed_0:
        raise UserError("seed 0 is the measurement seed; tune on another seed (e.g. --seed 7)")
    if args.trials < 1 or args.num_scenarios < 1:
        raise UserError("--trials and --num-scenarios must be >= 1")
    base = Path(args.base)
    base_text = base.read_text()
    load_opt_config(base)  # fail early on a broken base
    scenarios = load_suite(args.suite, args.num_scenarios, args.seed)
    if args.max_iterations is not None:
        scenarios = [s.with_iterations(min(max(args.max_iterations, 2), s.num_iterations)) for s in scenarios]

    def objective(trial: optuna.Trial) -> float:
        params: dict[str, Any] = {
            f"cost.weights.{k}": trial.suggest_float(k, lo, hi) for k, (lo, hi) in WEIGHT_RANGES.items()
        }
        params["selector.hysteresis"] = trial.suggest_float("hysteresis", *HYSTERESIS_RANGE)
        cfg = load_opt_config(base, overrides=params)
        scores, tpis = [], []
        for sc in scenarios:
            hist = simulate(sc, GCPGPOptPlanner(cfg), SimulationMode.CLOSED_LOOP_NONREACTIVE)
            scores.append(score_closed_loop(hist).score)
            if len(hist.trajectories) > 1:
                tpis.append(temporal_plan_instability(hist.trajectories, sc.dt))
        tpi = float(np.nanmean(tpis)) if tpis else 0.0
        trial.set_user_attr("score", float(np.mean(scores)))
        trial.set_user_attr("tpi_m", tpi)
        return float(np.mean(scores)) - args.tpi_weight * tpi

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=args.sampler_seed))
    study.optimize(objective, n_trials=args.trials)
    best = study.best_trial
    text = write_yaml(base_text, {k: float(v) for k, v in best.params.items()})
    header = (
        f"# tuned by `gcpgp-opt tune` on {args.suite} seed {args.seed}, {len(scenarios)} scenarios, "
        f"{args.trials} trials: score {best.user_attrs['score']:.4f}, TPI {best.user_attrs['tpi_m']:.3f} m\n"
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(header + text)
    load_opt_config(out)  # the written file must load
    print(header.strip())
    print("best parameters: " + ", ".join(f"{k} {v:.4g}" for k, v in best.params.items()))
    print(f"written to {out}")
    return 0
