"""``gcpgp-opt train``: train a PGP / GC-PGP variant on a scenario suite.

::

    gcpgp-opt train --variant pgp --suite synthetic-diverse --num-scenarios 300 --seed 1000 --epochs 6 \\
        --out checkpoints/pgp [--batch-size 32 --lr 1e-3 --pretrain-epochs 0 --workers 1 --resume]
        [--commonroad-val ../shared/data/commonroad --commonroad-max-per-file 2]
        [--commonroad-train ../shared/data/commonroad ../shared/data/commonroad-highway]

Variants: ``pgp`` (no route information; also serves the ``gcpgp`` and ``filter-on-route`` planners),
``node-features`` (extra on-route node feature), ``soft-mask`` (learnable on-route score bonus),
``hard-mask-train`` (hard route mask in training too).

The scenarios (``load_suite(suite, num, seed)``) are split by scenario into train / validation
(``--val-fraction``, seeded); samples are every ``--every``-th iteration (features cached on disk under
``--cache-dir``; scenarios in the suite's default cache). Each epoch prints and logs (``<out>/metrics.csv``)
the training loss and the validation
minADE5 / minADE10 / MR5 / MR10 (2 m) / BC NLL; ``<out>/model.pt`` is the best epoch by validation minADE5,
``<out>/last.pt`` the resumable state (``--resume``). Model and optimiser defaults come from
``configs/pgp.yaml`` (``--config``); command-line values override them. Training data seeds should differ
from the evaluation seed 0.

``--commonroad-train`` adds recorded motion: every usable recorded ego of the **dev** files of those CommonRoad
files / folders (:func:`gcpgp_opt.scenarios.real_traffic.split_of`; eval files are never read), split by
scenario with the same ``--val-fraction`` and seed. Its train part joins the training set and its val part
the validation set (so the best epoch is chosen on both); the val part alone is also logged as
``val_commonroad_dev_*``. Recorded futures shorter than the 8 s horizon count over their valid steps.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import time
from pathlib import Path
from typing import Any

from gcpgp_opt import resources

VARIANTS: dict[str, tuple[str, bool]] = {
    # variant -> (model route_conditioning, FeatureConfig.use_route_feature)
    "pgp": ("none", False),
    "node-features": ("none", True),
    "soft-mask": ("soft", False),
    "hard-mask-train": ("hard-train", False),
}
DEFAULT_CONFIG = resources.config_path("pgp.yaml")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--variant", required=True, choices=sorted(VARIANTS), help="model variant")
    parser.add_argument("--suite", default="synthetic-diverse", help="scenario suite (default synthetic-diverse)")
    parser.add_argument("--num-scenarios", type=int, required=True, help="scenarios to load (train + val)")
    parser.add_argument("--seed", type=int, default=1000, help="data / split / training seed (default 1000)")
    parser.add_argument("--epochs", type=int, default=None, help="epochs (default: configs/pgp.yaml)")
    parser.add_argument("--out", type=Path, required=True, help="output folder, e.g. checkpoints/pgp")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="model/training YAML")
    parser.add_argument("--batch-size", type=int, default=None, help="samples per step (default 32)")
    parser.add_argument("--lr", type=float, default=None, help="initial learning rate (default 1e-3)")
    parser.add_argument("--pretrain-epochs", type=int, default=None, help="teacher-forced epochs first (0)")
    parser.add_argument("--train-num-samples", type=int, default=None, help="K during training (default 1000)")
    parser.add_argument("--workers", type=int, default=1, help="processes for suite loading / feature cache")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--every", type=int, default=10, help="sample every N-th iteration (default 10)")
    parser.add_argument("--val-fraction", type=float, default=0.1, help="share of scenarios for validation")
    parser.add_argument("--flip-prob", type=float, default=0.0, help="random mirror augmentation probability")
    parser.add_argument("--cache-dir", type=Path, default=Path("cache"), help="PGP feature cache (default cache/)")
    parser.add_argument("--commonroad-val", type=Path, default=None, help="CommonRoad folder for extra validation")
    parser.add_argument("--commonroad-max-per-file", type=int, default=2, help="CommonRoad egos per file (2)")
    parser.add_argument(
        "--commonroad-train",
        type=Path,
        nargs="+",
        default=None,
        metavar="PATH",
        help="add the recorded egos of these CommonRoad files / folders' dev split to training and validation",
    )
    parser.add_argument("--init-from", type=Path, default=None, help="warm-start from a checkpoint's weights")
    parser.add_argument("--resume", action="store_true", help="continue from <out>/last.pt")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def command_line(args: argparse.Namespace) -> str:
    """A canonical, copy-pasteable command for ``args`` (stored in the checkpoint)."""
    parts = ["gcpgp-opt", "train"]
    for action_name, value in sorted(vars(args).items()):
        if value is None or value is False or action_name in ("resume", "no_progress"):
            continue
        flag = "--" + action_name.replace("_", "-")
        if value is True:
            parts.append(flag)
        elif isinstance(value, list):
            parts.extend([flag, *map(str, value)])
        else:
            parts.extend([flag, str(value)])
    return shlex.join(parts)


def recorded_dev_scenarios(paths: list[Path], val_fraction: float, seed: int) -> tuple[list[Any], list[Any]]:
    """(train, val) scenarios of every usable recorded ego in the dev files of ``paths``.

    Raises:
        UserError: a missing path, or no dev ego at all.
    """
    from gcpgp_opt.errors import UserError
    from gcpgp_opt.predict.dataset import split_scenarios
    from gcpgp_opt.scenarios.commonroad import load_commonroad_scenarios

    for path in paths:
        if not path.exists():
            raise UserError(f"--commonroad-train {path}: no such file or directory")
    scenarios, report = load_commonroad_scenarios(paths, split="dev", seed=seed)
    if not scenarios:
        raise UserError(f"--commonroad-train {' '.join(map(str, paths))}: no usable recorded ego in a dev file")
    tr_idx, va_idx = split_scenarios(len(scenarios), val_fraction, seed)
    print(
        f"recorded traffic (dev files only): {len(report.files)} files, {len(scenarios)} egos "
        f"({len(tr_idx)} train / {len(va_idx)} val), {len(report.failed)} files unreadable"
    )
    return [scenarios[i] for i in tr_idx], [scenarios[i] for i in va_idx]


def _train_config(args: argparse.Namespace, base: Any) -> Any:
    """The file's training config with the command line's values over it."""
    from gcpgp_opt.errors import UserError

    overrides = {
        k: v
        for k, v in {
            "epochs": args.epochs,
            "batch_size": args.batch_size,
            "lr": args.lr,
            "pretrain_epochs": args.pretrain_epochs,
            "train_num_samples": args.train_num_samples,
            "seed": args.seed,
        }.items()
        if v is not None
    }
    try:
        return dataclasses.replace(base, **overrides)
    except ValueError as exc:
        raise UserError(str(exc)) from exc


def _extra_validation(
    args: argparse.Namespace, fcfg: Any, batch_size: int, real_va: list[Any], feat_cache: Path
) -> dict[str, Any]:
    """Named extra validation loaders: ``commonroad`` (``--commonroad-val``), ``commonroad_dev`` (the val part
    of ``--commonroad-train``)."""
    from gcpgp_opt.errors import UserError
    from gcpgp_opt.predict.dataset import PGPDataset, make_loader

    extra_val: dict[str, Any] = {}
    if args.commonroad_val is not None:
        from gcpgp_opt.scenarios.commonroad import load_commonroad_scenarios

        if not args.commonroad_val.exists():
            raise UserError(f"{args.commonroad_val}: no such directory")
        cr, _ = load_commonroad_scenarios(
            args.commonroad_val, max_per_file=args.commonroad_max_per_file, seed=args.seed
        )
        cr_ds = PGPDataset(cr, fcfg, every=args.every, cache_dir=feat_cache, workers=args.workers)
        print(f"commonroad validation: {len(cr)} scenarios, {len(cr_ds)} samples")
        if len(cr_ds):
            extra_val["commonroad"] = lambda: make_loader(cr_ds, batch_size, shuffle=False, seed=0)
    if real_va:
        dev_ds = PGPDataset(real_va, fcfg, every=args.every, cache_dir=feat_cache, workers=args.workers)
        extra_val["commonroad_dev"] = lambda: make_loader(dev_ds, batch_size, shuffle=False, seed=0)
    return extra_val


def run(args: argparse.Namespace) -> int:
    from gcpgp_opt.errors import UserError

    for name in ("num_scenarios", "workers", "threads", "every"):
        if getattr(args, name) < 1:
            raise UserError(f"--{name.replace('_', '-')} must be >= 1")
    import torch

    from gcpgp_opt.config import load_config
    from gcpgp_opt.predict.checkpoint import CheckpointMeta
    from gcpgp_opt.predict.dataset import PGPDataset, RandomFlip, make_loader, split_scenarios
    from gcpgp_opt.predict.features import FeatureConfig
    from gcpgp_opt.predict.model import PGPModel, count_parameters
    from gcpgp_opt.predict.train import PGPFileConfig, TrainData, fit, warm_start
    from gcpgp_opt.provenance import git_commit
    from gcpgp_opt.scenarios.suite import GENERATOR_VERSION, load_suite

    torch.set_num_threads(args.threads)
    file_cfg = load_config(PGPFileConfig, args.config)
    tcfg = _train_config(args, file_cfg.train)
    conditioning, route_feature = VARIANTS[args.variant]
    fcfg = FeatureConfig(use_route_feature=route_feature)
    mcfg = dataclasses.replace(file_cfg.model, route_conditioning=conditioning, node_feat_size=fcfg.num_node_features)

    t0 = time.perf_counter()
    scenarios = load_suite(
        args.suite,
        args.num_scenarios,
        args.seed,
        workers=args.workers,
        progress=not args.no_progress,
    )
    if len(scenarios) < 1:
        raise UserError(f"suite {args.suite!r} gave no scenarios")
    tr_idx, va_idx = split_scenarios(len(scenarios), args.val_fraction, args.seed)
    train_sc, val_sc = [scenarios[i] for i in tr_idx], [scenarios[i] for i in va_idx]
    real_tr: list[Any] = []
    real_va: list[Any] = []
    if args.commonroad_train:
        real_tr, real_va = recorded_dev_scenarios(args.commonroad_train, args.val_fraction, args.seed)
        train_sc, val_sc = train_sc + real_tr, val_sc + real_va
    flip = RandomFlip(p=args.flip_prob, seed=args.seed) if args.flip_prob > 0 else None
    feat_cache = args.cache_dir / "pgp-features"
    train_ds = PGPDataset(
        train_sc,
        fcfg,
        every=args.every,
        cache_dir=feat_cache,
        workers=args.workers,
        transform=flip,
    )
    val_ds = PGPDataset(val_sc, fcfg, every=args.every, cache_dir=feat_cache, workers=args.workers) if val_sc else None
    print(
        f"{args.variant}: {len(train_sc) + len(val_sc)} scenarios ({len(train_sc)} train / {len(val_sc)} val), "
        f"{len(train_ds)} train / {len(val_ds) if val_ds is not None else 0} val samples "
        f"({len(train_ds.skipped)} skipped), data ready in {time.perf_counter() - t0:.1f} s"
    )
    if len(train_ds) == 0:
        raise UserError("no training samples (every sample raised a feature error)")

    extra_val = _extra_validation(args, fcfg, tcfg.batch_size, real_va, feat_cache)

    def train_batches(epoch: int):  # type: ignore[no-untyped-def]
        train_ds.set_epoch(epoch)
        return make_loader(train_ds, tcfg.batch_size, shuffle=True, seed=args.seed * 1000 + epoch)

    val_fn = (lambda: make_loader(val_ds, tcfg.batch_size, shuffle=False, seed=0)) if val_ds is not None else None
    model = PGPModel(mcfg)
    if args.init_from is not None and not args.resume:
        from gcpgp_opt.predict.checkpoint import load_checkpoint

        src = load_checkpoint(args.init_from)
        inexact = warm_start(model, src.model)
        print(
            f"warm start from {args.init_from} ({src.meta.variant}, {src.meta.epochs} epochs); "
            f"not copied exactly: {', '.join(inexact) or 'none'}"
        )
    print(f"model: {count_parameters(model)} trainable parameters, route_conditioning={mcfg.route_conditioning}")
    meta = CheckpointMeta(
        variant=args.variant,
        data_seed=args.seed,
        suite=args.suite + ("+commonroad-dev" if real_tr or real_va else ""),
        suite_version=GENERATOR_VERSION,
        num_scenarios=len(scenarios) + len(real_tr) + len(real_va),
        command=command_line(args),
        git_commit=git_commit(),
    )
    res = fit(
        model,
        fcfg,
        TrainData(train_batches, val_fn, extra_val),
        tcfg,
        args.out,
        meta,
        resume=args.resume,
        progress=not args.no_progress,
    )
    print(
        f"done in {time.perf_counter() - t0:.1f} s: best val minADE5 {res.best_val_min_ade_5:.3f} m -> "
        f"{res.best_path} (log {Path(args.out) / 'metrics.csv'})"
    )
    return 0
