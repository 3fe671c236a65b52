"""PGP training loop: AdamW + StepLR + grad clipping, optional teacher-forced pre-training, per-epoch
validation (minADE5/10, MR5/10 at 2 m, BC NLL), CSV log, best checkpoint by val minADE5, resumable.

Defaults follow PGP's current config (``pgp_gcpgp.md`` §6): AdamW (weight decay 0.01), lr 1e-3, StepLR every
10 epochs by 0.5, batch 32, global grad-norm clip 10, loss = minADE_10(cluster means) + 0.5 BC (summed; see
:mod:`gcpgp_opt.predict.losses`). ``pretrain_epochs`` > 0 first trains with the GT traversal
(``node_seq_gt``) as every one of the K traversals (GC-PGP's stage 1); validation always samples.

Randomness: one explicit :class:`torch.Generator` (seeded from ``TrainConfig.seed``) drives traversal
sampling, latent z and k-means during training, and its state is saved for ``--resume``; validation uses a
fresh generator with a fixed seed every epoch so epochs are comparable. Data order comes from the caller's
per-epoch loader factory. Global RNGs are never reseeded.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from gcpgp_opt.predict.batch import PGPBatch
from gcpgp_opt.predict.checkpoint import CheckpointMeta, load_checkpoint, save_checkpoint
from gcpgp_opt.predict.features import FeatureConfig
from gcpgp_opt.predict.losses import LossWeights, prediction_metrics, total_loss
from gcpgp_opt.predict.model import PGPConfig, PGPModel

VAL_SEED = 20_231_001
"""Seed of the validation generator (fixed so every epoch is scored on the same random draws)."""


@dataclass(frozen=True)
class TrainConfig:
    """Training hyper-parameters.

    Attributes:
        epochs: total epochs (including pre-training epochs).
        batch_size: samples per step.
        lr: initial learning rate.
        weight_decay: AdamW weight decay.
        lr_step_epochs / lr_gamma: StepLR period [epochs] and factor.
        grad_clip_norm: global gradient-norm clip.
        pretrain_epochs: first epochs with teacher-forced GT traversals.
        min_ade_weight / bc_weight / loss_aggregation: objective weights (see losses.LossWeights).
        train_num_samples: K during training (None = the model's ``num_samples``; 1000 by default).
        val_num_samples: K during validation (None = the model's).
        seed: seed of the training generator.
    """

    epochs: int = 10
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.01
    lr_step_epochs: int = 10
    lr_gamma: float = 0.5
    grad_clip_norm: float = 10.0
    pretrain_epochs: int = 0
    min_ade_weight: float = 1.0
    bc_weight: float = 0.5
    loss_aggregation: str = "sum"
    train_num_samples: int | None = None
    val_num_samples: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "lr_step_epochs"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError("TrainConfig.lr must be positive")
        if self.weight_decay < 0 or not 0 < self.lr_gamma <= 1 or self.grad_clip_norm <= 0:
            raise ValueError("TrainConfig: weight_decay >= 0, 0 < lr_gamma <= 1, grad_clip_norm > 0")
        if not 0 <= self.pretrain_epochs <= self.epochs:
            raise ValueError("TrainConfig.pretrain_epochs must be in [0, epochs]")
        LossWeights(self.min_ade_weight, self.bc_weight, self.loss_aggregation)
        for name in ("train_num_samples", "val_num_samples"):
            v = getattr(self, name)
            if v is not None and v < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1")

    @property
    def loss_weights(self) -> LossWeights:
        return LossWeights(self.min_ade_weight, self.bc_weight, self.loss_aggregation)


@dataclass(frozen=True)
class PGPFileConfig:
    """``configs/pgp.yaml``: model and training sections."""

    model: PGPConfig = field(default_factory=PGPConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


@dataclass(frozen=True)
class EpochRecord:
    """One epoch of the log (train means and validation means)."""

    epoch: int
    lr: float
    train: dict[str, float]
    val: dict[str, float]
    wall_s: float
    samples_per_s: float


@dataclass(frozen=True)
class TrainResult:
    """Result of :func:`fit`: the per-epoch history, best val minADE5 and the checkpoint paths."""

    history: tuple[EpochRecord, ...]
    best_val_min_ade_5: float
    best_path: Path
    last_path: Path


def evaluate(
    model: PGPModel,
    batches: Iterable[PGPBatch],
    num_samples: int | None = None,
    seed: int = VAL_SEED,
    route_conditioning: str | None = None,
) -> dict[str, float]:
    """Mean metrics over ``batches`` (eval mode, no grad): min_ade_5/10, miss_rate_5/10, min_fde_1, bc, count."""
    was_training = model.training
    model.eval()
    g = torch.Generator().manual_seed(seed)
    sums: dict[str, float] = {}
    counts: dict[str, int] = {}
    try:
        with torch.no_grad():
            for batch in batches:
                out = model(batch, generator=g, num_samples=num_samples, route_conditioning=route_conditioning)
                for k, v in prediction_metrics(out, batch).items():
                    ok = torch.isfinite(v)
                    sums[k] = sums.get(k, 0.0) + float(v[ok].sum())
                    counts[k] = counts.get(k, 0) + int(ok.sum())
    finally:
        model.train(was_training)
    res = {k: sums[k] / counts[k] if counts[k] else float("nan") for k in sums}
    res["count"] = float(max(counts.values(), default=0))
    return res


def warm_start(model: PGPModel, source: PGPModel) -> list[str]:
    """Copy ``source``'s weights into ``model`` where they fit; returns the names that were not copied exactly.

    Tensors of equal shape are copied. The node embedding ``encoder.node.emb.weight`` (16 x F) is copied
    into the first F columns when ``model`` has more node features (the extra columns - e.g. the on-route
    flag of the ``node-features`` variant - start at zero, so the warm-started model computes exactly the
    source's function until it learns to use them). Parameters the source lacks (the soft-mask beta) keep
    their initial values.
    """
    src = source.state_dict()
    dst = model.state_dict()
    skipped: list[str] = []
    with torch.no_grad():
        for name, t in dst.items():
            if name not in src:
                skipped.append(name)
                continue
            s = src[name]
            if s.shape == t.shape:
                t.copy_(s)
            elif name == "encoder.node.emb.weight" and s.shape[0] == t.shape[0] and s.shape[1] < t.shape[1]:
                t.zero_()
                t[:, : s.shape[1]] = s
                skipped.append(name)
            else:
                skipped.append(name)
    return skipped


def _write_csv(path: Path, history: list[EpochRecord]) -> None:
    rows = []
    for r in history:
        row: dict[str, Any] = {
            "epoch": r.epoch,
            "lr": r.lr,
            "wall_s": round(r.wall_s, 2),
            "samples_per_s": round(r.samples_per_s, 2),
        }
        row.update({f"train_{k}": v for k, v in r.train.items()})
        row.update({f"val_{k}": v for k, v in r.val.items()})
        rows.append(row)
    keys: list[str] = []
    for row in rows:
        keys.extend(k for k in row if k not in keys)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def _record_to_dict(r: EpochRecord) -> dict[str, Any]:
    return dataclasses.asdict(r)


def _record_from_dict(d: dict[str, Any]) -> EpochRecord:
    return EpochRecord(**d)


@dataclass(frozen=True)
class TrainData:
    """The batches :func:`fit` trains and validates on.

    Attributes:
        train: epoch index -> iterable of training batches (the caller shuffles per epoch).
        val: () -> validation batches (None: the training loss picks the best checkpoint).
        extra_val: name -> () -> batches of an additional validation set (logged as ``val_<name>_<metric>``).
    """

    train: Callable[[int], Iterable[PGPBatch]]
    val: Callable[[], Iterable[PGPBatch]] | None = None
    extra_val: Mapping[str, Callable[[], Iterable[PGPBatch]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not callable(self.train) or (self.val is not None and not callable(self.val)):
            raise TypeError("TrainData: train and val must be callables")
        if not all(callable(fn) for fn in self.extra_val.values()):
            raise TypeError("TrainData: every extra_val entry must be a callable")


@dataclass(frozen=True)
class _RunFiles:
    """The files :func:`fit` writes: ``model.pt`` (best), ``last.pt`` (resumable) and ``metrics.csv``."""

    best: Path
    last: Path
    csv: Path

    @classmethod
    def under(cls, out: Path) -> _RunFiles:
        out.mkdir(parents=True, exist_ok=True)
        return cls(out / "model.pt", out / "last.pt", out / "metrics.csv")


@dataclass(frozen=True)
class _Optimisation:
    """The optimiser, its schedule and the training generator (their state is saved for resuming)."""

    opt: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.StepLR
    gen: torch.Generator

    @classmethod
    def new(cls, model: PGPModel, cfg: TrainConfig) -> _Optimisation:
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        sched = torch.optim.lr_scheduler.StepLR(opt, step_size=cfg.lr_step_epochs, gamma=cfg.lr_gamma)
        return cls(opt, sched, torch.Generator().manual_seed(cfg.seed))

    def state(self) -> dict[str, Any]:
        return {
            "optimizer": self.opt.state_dict(),
            "scheduler": self.sched.state_dict(),
            "generator": self.gen.get_state(),
        }


def _resume(
    model: PGPModel, feature_config: FeatureConfig, last_path: Path, optim: _Optimisation
) -> tuple[int, float, list[EpochRecord]]:
    """Load ``last_path`` into ``model`` and ``optim``; returns the epochs done, the best score and the history."""
    ck = load_checkpoint(last_path, expected_model_config=model.config, expected_feature_config=feature_config)
    if ck.train_state is None:
        raise ValueError(f"{last_path}: has no training state to resume from")
    model.load_state_dict(ck.model.state_dict())
    ts = ck.train_state
    optim.opt.load_state_dict(ts["optimizer"])
    optim.sched.load_state_dict(ts["scheduler"])
    optim.gen.set_state(ts["generator"])
    return int(ts["epoch"]), float(ts["best"]), [_record_from_dict(d) for d in ts["history"]]


def _train_epoch(
    model: PGPModel, data: TrainData, optim: _Optimisation, cfg: TrainConfig, epoch: int, progress: bool
) -> tuple[dict[str, float], int]:
    """One pass over the epoch's training batches (teacher-forced during pre-training); returns the per-sample
    means of the loss terms and the number of samples."""
    model.train()
    teacher = epoch < cfg.pretrain_epochs
    sums = {"loss": 0.0, "min_ade": 0.0, "bc": 0.0}
    n_samples = 0
    n_batches = 0
    it: Iterable[PGPBatch] = data.train(epoch)
    if progress:
        from gcpgp_opt.progress import progress_bar

        desc = f"epoch {epoch + 1}/{cfg.epochs}{' (pre-train)' if teacher else ''}"
        it = progress_bar(it, desc=desc, leave=False)
    for batch in it:
        res = total_loss(
            model(batch, generator=optim.gen, num_samples=cfg.train_num_samples, teacher_forcing=teacher),
            batch,
            cfg.loss_weights,
        )
        if not torch.isfinite(res["loss"]):
            raise FloatingPointError(f"non-finite training loss at epoch {epoch + 1}")
        optim.opt.zero_grad(set_to_none=True)
        res["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip_norm)
        optim.opt.step()
        bs = batch.batch_size
        for k in sums:
            sums[k] += float(res[k].detach()) * bs
        n_samples += bs
        n_batches += 1
    if n_batches == 0:
        raise ValueError("the training loader produced no batches")
    return {k: v / n_samples for k, v in sums.items()}, n_samples


def _validate(model: PGPModel, data: TrainData, cfg: TrainConfig) -> dict[str, float]:
    """Validation metrics (empty without validation sets); extra sets' metrics are prefixed by their name."""
    val: dict[str, float] = {}
    if data.val is not None:
        val = evaluate(model, data.val(), num_samples=cfg.val_num_samples)
    for name, fn in data.extra_val.items():
        val.update({f"{name}_{k}": v for k, v in evaluate(model, fn(), num_samples=cfg.val_num_samples).items()})
    return val


def _save_epoch(
    files: _RunFiles,
    model: PGPModel,
    feature_config: FeatureConfig,
    meta: CheckpointMeta,
    optim: _Optimisation,
    best: float,
    improved: bool,
    history: list[EpochRecord],
) -> None:
    """Checkpoints after the last epoch of ``history`` (``model.pt`` only when it ``improved``) and the CSV log."""
    rec = history[-1]
    metrics = {
        "epoch": float(rec.epoch),
        **{f"train_{k}": v for k, v in rec.train.items()},
        **{f"val_{k}": v for k, v in rec.val.items()},
    }
    ep_meta = dataclasses.replace(meta, epochs=rec.epoch, metrics=metrics)
    if improved:
        save_checkpoint(files.best, model, feature_config, ep_meta)
    train_state = {
        **optim.state(),
        "epoch": rec.epoch,
        "best": best,
        "history": [_record_to_dict(r) for r in history],
    }
    save_checkpoint(files.last, model, feature_config, ep_meta, train_state=train_state)
    _write_csv(files.csv, history)


def _epoch_line(rec: EpochRecord, epochs: int, teacher: bool, improved: bool) -> str:
    """The log line of an epoch (``*``: a new best checkpoint)."""
    tr, val = rec.train, rec.val
    val_txt = " ".join(f"{k}={v:.3f}" for k, v in val.items() if k != "count" and not k.endswith("_count"))
    return (
        f"epoch {rec.epoch}/{epochs}{' [pre-train]' if teacher else ''} lr={rec.lr:.2e} "
        f"loss={tr['loss']:.3f} min_ade={tr['min_ade']:.3f} bc={tr['bc']:.3f} "
        f"{val_txt} ({rec.wall_s:.1f} s, {rec.samples_per_s:.1f} samples/s){' *' if improved else ''}"
    )


def fit(
    model: PGPModel,
    feature_config: FeatureConfig,
    data: TrainData,
    cfg: TrainConfig,
    out_dir: str | Path,
    meta: CheckpointMeta,
    resume: bool = False,
    log: Callable[[str], None] = print,
    progress: bool = False,
) -> TrainResult:
    """Train ``model`` and write ``model.pt`` (best by val minADE5), ``last.pt`` (resumable), ``metrics.csv``.

    Args:
        model: the model (its config decides the route-conditioning variant).
        feature_config: stored in the checkpoints.
        data: training batches per epoch and the validation sets.
        cfg: hyper-parameters.
        out_dir: output folder.
        meta: provenance stored in the checkpoints (epochs and metrics are filled in here).
        resume: continue from ``out_dir/last.pt``.
        log: line printer.
        progress: show a progress bar per epoch (plain lines off a terminal: :mod:`gcpgp_opt.progress`).
    """
    files = _RunFiles.under(Path(out_dir))
    optim = _Optimisation.new(model, cfg)
    start_epoch = 0
    best = math.inf
    history: list[EpochRecord] = []
    if resume:
        start_epoch, best, history = _resume(model, feature_config, files.last, optim)
        log(f"resumed from {files.last} at epoch {start_epoch}")
    for epoch in range(start_epoch, cfg.epochs):
        t0 = time.perf_counter()
        train_means, n_samples = _train_epoch(model, data, optim, cfg, epoch, progress)
        train_wall = time.perf_counter() - t0
        lr = float(optim.opt.param_groups[0]["lr"])
        optim.sched.step()
        val = _validate(model, data, cfg)
        rec = EpochRecord(
            epoch=epoch + 1,
            lr=lr,
            train=train_means,
            val=val,
            wall_s=time.perf_counter() - t0,
            samples_per_s=n_samples / max(train_wall, 1e-9),
        )
        history.append(rec)
        score = val.get("min_ade_5", train_means["min_ade"])
        improved = math.isfinite(score) and score < best
        if improved:
            best = score
        _save_epoch(files, model, feature_config, meta, optim, best, improved, history)
        log(_epoch_line(rec, cfg.epochs, epoch < cfg.pretrain_epochs, improved))
    if not files.best.exists():
        # every score was NaN (e.g. no valid future in val): keep the last weights as the result
        save_checkpoint(files.best, model, feature_config, dataclasses.replace(meta, epochs=cfg.epochs))
    return TrainResult(history=tuple(history), best_val_min_ade_5=best, best_path=files.best, last_path=files.last)
