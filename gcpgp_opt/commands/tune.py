"""``gcpgp-opt tune``: Optuna search over gcpgp-opt settings; writes a YAML overlay and says whether it is better.

    gcpgp-opt tune --scenario-dir ../shared/data/commonroad --split dev --num-scenarios 20 --seed 7 \\
        --num-synthetic 20 --objectives cls_nr,tpi --trials 60 --workers 2 --out runs/tune

The searched keys and ranges are data (``--space``, default ``configs/tune_space.yaml``). The study lives in
``--storage`` (default ``sqlite:///OUT/study.db``): run the same command again to resume a killed run (finished
trials are kept) or to add trials (a larger ``--trials``). At the end the picked config (``--pick``) and the base
run on validation scenarios the study never saw and are compared with the paired bootstrap CI. Everything is in
:mod:`gcpgp_opt.tuning` (Python API: ``tune(TuneConfig(...))``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gcpgp_opt.opt.config import DEFAULT_CONFIG_PATH


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gcpgp_opt.tuning.space import DEFAULT_SPACE_PATH
    from gcpgp_opt.tuning.study import OBJECTIVES, PRUNERS, SAMPLERS

    a = parser.add_argument
    a("--out", required=True, help="output folder (new, empty, or holding this study: then it resumes)")
    a("--trials", type=int, default=20, help="finished trials the study should hold (default 20)")
    a("--objectives", default="cls_nr", help=f"comma-separated, from {','.join(OBJECTIVES)} (default cls_nr)")
    a("--space", default=str(DEFAULT_SPACE_PATH), help="search-space YAML (default configs/tune_space.yaml)")
    a("--base", default=str(DEFAULT_CONFIG_PATH), help="config the trials start from and validation compares with")
    a("--scenario-dir", nargs="+", default=[], metavar="PATH", help="CommonRoad files / directories (dev part)")
    a("--split", default="dev", help="part of the recorded files to tune on: only dev is accepted")
    a("--num-scenarios", type=int, default=20, help="with --scenario-dir: dev egos to tune on (default 20)")
    a("--suite", default="synthetic-intersections", help="synthetic suite of --seed")
    a("--seed", type=int, default=None, help="synthetic tuning seed (default 7 without --scenario-dir; never 0)")
    a("--num-synthetic", type=int, default=10, help="synthetic tuning scenarios (default 10)")
    a("--validation", type=int, default=10, help="validation scenarios per data source (default 10; 0 = none)")
    a("--validation-seed", type=int, default=None, help="synthetic validation seed (default --seed + 1)")
    a("--max-iterations", type=int, default=None, help="simulate at most N iterations per scenario (>= 4)")
    a("--chunk-size", type=int, default=5, help="scenarios per intermediate value (pruning step, default 5)")
    a("--sampler", default="tpe", choices=SAMPLERS, help="tpe (multi-objective TPE with several), nsga2, random")
    a("--pruner", default="median", choices=PRUNERS, help="median (single objective only) or none")
    a("--sampler-seed", type=int, default=0)
    a("--storage", default=None, help="sqlite:///PATH (or another RDB URL) or a journal file path")
    a("--study-name", default="gcpgp-opt-tune")
    a("--workers", type=int, default=1, help="local worker processes sharing the study (default 1)")
    a(
        "--dask-scheduler",
        default=None,
        metavar="ADDRESS|local:N",
        help="run trials on a Dask cluster: the scheduler at ADDRESS, or local:N, a LocalCluster of N one-thread "
        "processes started here and closed at the end (local: --workers of them)",
    )
    a("--pick", default="first", help="first | knee | trial:N: which trial's config is written")
    a("--no-progress", action="store_true", help="no progress line")
    a("--no-plots", action="store_true", help="do not draw the pictures")
    a("--cache-dir", default=None, help="scenario cache directory of the suite loader")


def config_from_args(args: argparse.Namespace) -> object:
    """The :class:`gcpgp_opt.tuning.TuneConfig` of the command line."""
    from gcpgp_opt.tuning import TuneConfig

    return TuneConfig(
        out=Path(args.out),
        trials=args.trials,
        objectives=tuple(args.objectives.split(",")),
        space=Path(args.space),
        base=Path(args.base),
        scenario_dir=tuple(Path(p) for p in args.scenario_dir),
        split=args.split,
        num_real=args.num_scenarios,
        suite=args.suite,
        synthetic_seed=args.seed,
        num_synthetic=args.num_synthetic,
        validation=args.validation,
        validation_seed=args.validation_seed,
        max_iterations=args.max_iterations,
        chunk_size=args.chunk_size,
        sampler=args.sampler,
        pruner=args.pruner,
        sampler_seed=args.sampler_seed,
        storage=args.storage,
        study_name=args.study_name,
        workers=args.workers,
        dask_scheduler=args.dask_scheduler,
        pick=args.pick,
        progress=not args.no_progress,
        plots=not args.no_plots,
        cache_dir=Path(args.cache_dir) if args.cache_dir else None,
    )


def run(args: argparse.Namespace) -> int:
    from gcpgp_opt.tuning import TuneConfig, tune

    cfg = config_from_args(args)
    assert isinstance(cfg, TuneConfig)
    try:
        result = tune(cfg)
    except KeyboardInterrupt:
        print(
            f"gcpgp-opt tune: interrupted; finished trials are in {cfg.storage_url}: run the same command to resume",
            file=sys.stderr,
        )
        return 130
    values = ", ".join(f"{v:.4f}" for v in result.values)
    print(f"picked trial {result.trial} ({values}); overlay {result.overlay}")
    for line in result.validation["lines"]:
        print(f"  {line}")
    print(result.validation["sentence"])
    print(f"report: {result.out / 'report.md'}")
    return 0
