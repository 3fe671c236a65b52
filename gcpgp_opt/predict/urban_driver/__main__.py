"""Urban Driver command line: parameter counts of the presets and training.

Training entry point::

    python -m gcpgp_opt.predict.urban_driver train --preset urban-driver-150k --suite synthetic-diverse \\
        --num-scenarios 300 --seed 1000 --max-steps 600 --eval-every 100 --time-limit-s 470 \\
        --out checkpoints/urban-driver-150k [--suite-dir <frozen suite folder>]
    python -m gcpgp_opt.predict.urban_driver params      # parameter counts of the presets
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from gcpgp_opt.predict.checkpoint import CheckpointMeta
from gcpgp_opt.predict.urban_driver.config import PRESETS, UrbanDriverFeatureConfig
from gcpgp_opt.predict.urban_driver.model import build_model, count_parameters, init_model
from gcpgp_opt.predict.urban_driver.train import UrbanDriverTrainConfig, build_dataset, fit
from gcpgp_opt.provenance import git_commit
from gcpgp_opt.scenarios.scenario import Scenario


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m gcpgp_opt.predict.urban_driver", description="Urban Driver: parameter counts and training"
    )
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("params", help="print the parameter counts of the presets")
    tr = sub.add_parser("train", help="train a preset on a scenario suite")
    tr.add_argument("--preset", required=True, choices=sorted(PRESETS))
    tr.add_argument("--suite", default="synthetic-diverse")
    tr.add_argument(
        "--suite-dir",
        type=Path,
        default=None,
        help="load a frozen suite directory (manifest.json + scenario files) instead of --suite/--seed generation",
    )
    tr.add_argument("--num-scenarios", type=int, required=True, help="scenarios (train + val)")
    tr.add_argument("--seed", type=int, default=1000, help="data / split / training seed (not 0 = evaluation)")
    tr.add_argument("--every", type=int, default=10, help="sample every N-th iteration")
    tr.add_argument("--val-fraction", type=float, default=0.1)
    tr.add_argument("--max-steps", type=int, default=1000)
    tr.add_argument("--batch-size", type=int, default=32)
    tr.add_argument("--lr", type=float, default=1e-3)
    tr.add_argument("--weight-decay", type=float, default=0.01)
    tr.add_argument("--xy-loss", choices=("l1", "l2"), default="l2")
    tr.add_argument("--agent-dropout", type=float, default=0.1)
    tr.add_argument("--eval-every", type=int, default=250)
    tr.add_argument("--time-limit-s", type=float, default=None, help="safety stop of the training loop [s]")
    tr.add_argument("--threads", type=int, default=1)
    tr.add_argument("--storage-dtype", choices=("float32", "float16"), default="float32")
    tr.add_argument("--cache-dir", type=Path, default=Path("cache") / "urban-driver-features")
    tr.add_argument("--out", type=Path, required=True)
    return ap


def load_suite_dir(path: str | os.PathLike[str], num: int) -> tuple[list[Scenario], str]:
    """The first ``num`` scenarios of a suite directory (``manifest.json`` order) and its generator version.

    Unlike :func:`gcpgp_opt.scenarios.suite.load_suite` this never regenerates: it reads a frozen scenario
    set (e.g. the training data of committed checkpoints after the generator version moved on).

    Raises:
        ValueError: no manifest, fewer than ``num`` scenarios, or an unreadable scenario file.
    """
    from gcpgp_opt.scenarios.io import load_scenario

    d = Path(path)
    try:
        man = json.loads((d / "manifest.json").read_text())
        ids = list(man["scenario_ids"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{d}: not a suite directory (manifest.json missing or invalid)") from exc
    if len(ids) < num:
        raise ValueError(f"{d}: holds {len(ids)} scenarios, {num} requested")
    return [load_scenario(d / f"{sid}.npz") for sid in ids[:num]], str(man.get("generator_version", "unknown"))


def _train(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from gcpgp_opt.errors import UserError
    from gcpgp_opt.predict.dataset import split_scenarios
    from gcpgp_opt.scenarios.suite import load_suite

    if args.seed == 0:
        print("warning: seed 0 is the evaluation seed; training on it leaks the benchmark", file=sys.stderr)
    torch.set_num_threads(args.threads)
    try:
        tcfg = UrbanDriverTrainConfig(
            max_steps=args.max_steps,
            batch_size=args.batch_size,
            lr=args.lr,
            weight_decay=args.weight_decay,
            xy_loss=args.xy_loss,
            agent_dropout=args.agent_dropout,
            eval_every=args.eval_every,
            time_limit_s=args.time_limit_s,
            seed=args.seed,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    fcfg = UrbanDriverFeatureConfig()
    mcfg = PRESETS[args.preset]
    t0 = time.perf_counter()
    if args.suite_dir is not None:
        scenarios, data_version = load_suite_dir(args.suite_dir, args.num_scenarios)
        suite_name = f"{args.suite_dir.name} ({data_version})"
    else:
        scenarios = load_suite(args.suite, args.num_scenarios, args.seed)
        suite_name = args.suite
    tr_idx, va_idx = split_scenarios(len(scenarios), args.val_fraction, args.seed)
    train, tinfo = build_dataset([scenarios[i] for i in tr_idx], fcfg, args.every, args.cache_dir)
    val = build_dataset([scenarios[i] for i in va_idx], fcfg, args.every, args.cache_dir)[0] if va_idx else None
    print(
        f"{args.preset}: {len(scenarios)} scenarios ({len(tr_idx)} train / {len(va_idx)} val), "
        f"{train.batch_size} train / {val.batch_size if val is not None else 0} val samples "
        f"({len(tinfo.skipped)} skipped), data ready in {time.perf_counter() - t0:.1f} s"
    )
    model_gen = torch.Generator().manual_seed(args.seed)
    model = init_model(mcfg, model_gen)
    print(f"model: {count_parameters(model):,} trainable parameters ({mcfg})")
    meta = CheckpointMeta(
        variant=args.preset,
        data_seed=args.seed,
        suite=suite_name,
        num_scenarios=len(scenarios),
        command=shlex.join(["python", "-m", "gcpgp_opt.predict.urban_driver", *argv]),
        git_commit=git_commit(),
    )
    res = fit(model, fcfg, train, val, tcfg, args.out, meta, storage_dtype=args.storage_dtype)
    print(
        f"done: {res.steps} steps in {res.wall_s:.1f} s (total {time.perf_counter() - t0:.1f} s); best val ADE "
        f"{res.best_val_ade:.3f} m, FDE {res.best_val_fde:.3f} m -> {res.best_path}"
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    if args.command == "params":
        for name, cfg in PRESETS.items():
            n = count_parameters(build_model(cfg))
            print(f"{name}: {n:,} parameters (d={cfg.embedding_dim}, h={cfg.mlp_hidden}, heads={cfg.num_heads})")
        return 0
    try:
        return _train(args, argv)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
