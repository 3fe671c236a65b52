"""``gcpgp-opt demo``: the closed-loop demo on the embedded synthetic suite.

Runs the benchmark command on a handful of ``synthetic-intersections`` scenarios with ``idm``, ``pdm-closed``,
``gcpgp`` (committed checkpoint) and ``gcpgp-opt``, prints the paper-style table and writes an animated GIF
of the first scenario per planner. Everything it does is the ``benchmark`` command with small defaults (its own
default folder ``runs/demo`` is replaced by the next demo; another ``--out`` needs ``--overwrite`` for that):

    gcpgp-opt benchmark --suite synthetic-intersections --num-scenarios 8 --seed 0 \
        --mode closed-loop-nonreactive --planners idm,pdm-closed,gcpgp,gcpgp-opt --render 1 --out runs/demo
"""

from __future__ import annotations

import argparse

DEFAULT_PLANNERS = "idm,pdm-closed,gcpgp,gcpgp-opt"
DEFAULT_OUT = "runs/demo"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--num-scenarios", type=int, default=8, help="number of scenarios (default 8)")
    parser.add_argument("--seed", type=int, default=0, help="suite seed (default 0)")
    parser.add_argument("--planners", default=DEFAULT_PLANNERS, help=f"comma-separated (default {DEFAULT_PLANNERS})")
    parser.add_argument(
        "--mode",
        default="closed-loop-nonreactive",
        choices=["open-loop", "closed-loop-nonreactive", "closed-loop-reactive"],
    )
    parser.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    parser.add_argument("--render", type=int, default=1, help="GIFs to write per planner (default 1)")
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT}: replaced)")
    parser.add_argument("--overwrite", action="store_true", help="replace a previous run in --out")


def run(args: argparse.Namespace) -> int:
    from gcpgp_opt.commands import benchmark

    argv = [
        "--suite",
        "synthetic-intersections",
        "--num-scenarios",
        str(args.num_scenarios),
        "--seed",
        str(args.seed),
        "--mode",
        args.mode,
        "--planners",
        args.planners,
        "--workers",
        str(args.workers),
        "--render",
        str(args.render),
        "--out",
        args.out,
    ]
    if args.overwrite or args.out == DEFAULT_OUT:
        argv.append("--overwrite")
    print("gcpgp-opt benchmark " + " ".join(argv))
    parser = argparse.ArgumentParser(prog="gcpgp-opt benchmark")
    benchmark.add_arguments(parser)
    return int(benchmark.run(parser.parse_args(argv)) or 0)
