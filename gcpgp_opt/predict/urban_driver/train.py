"""Urban Driver training (fixed step budget, AdamW, cosine learning-rate decay, agent dropout) and its
datasets (feature samples of scenarios, cached on disk)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch

from gcpgp_opt.predict.checkpoint import CheckpointMeta
from gcpgp_opt.predict.features import FeatureError
from gcpgp_opt.predict.urban_driver.checkpoint import save_checkpoint
from gcpgp_opt.predict.urban_driver.config import UrbanDriverFeatureConfig
from gcpgp_opt.predict.urban_driver.features import (
    MapPolylineCache,
    UrbanDriverBatch,
    UrbanDriverFeatures,
    features_from_scenario,
)
from gcpgp_opt.predict.urban_driver.loss import imitation_loss, trajectory_metrics
from gcpgp_opt.predict.urban_driver.model import UrbanDriverModel
from gcpgp_opt.scenarios.scenario import Scenario


@dataclass(frozen=True)
class UrbanDriverTrainConfig:
    """Training hyper-parameters.

    Attributes:
        max_steps: optimiser steps (the fixed budget; epochs follow from the data size).
        batch_size: samples per step.
        lr: peak learning rate (cosine decay to ``lr * final_lr_fraction``).
        final_lr_fraction: end of the cosine decay.
        weight_decay: AdamW weight decay.
        grad_clip_norm: global gradient-norm clip.
        xy_loss: ``l2`` (devkit) or ``l1``.
        heading_weight: weight of the heading term.
        agent_dropout: probability of dropping each agent polyline (augmentation).
        eval_every: validate (and maybe checkpoint) every this many steps (and at the end).
        time_limit_s: [s] safety stop of the training loop (None: none); the reached step is recorded.
        seed: seed of the training generator (batch order, dropout).
    """

    max_steps: int = 1000
    batch_size: int = 32
    lr: float = 1e-3
    final_lr_fraction: float = 0.1
    weight_decay: float = 0.01
    grad_clip_norm: float = 5.0
    xy_loss: str = "l2"
    heading_weight: float = 1.0
    agent_dropout: float = 0.1
    eval_every: int = 250
    time_limit_s: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.max_steps < 1 or self.batch_size < 1 or self.eval_every < 1:
            raise ValueError("UrbanDriverTrainConfig: max_steps, batch_size and eval_every must be >= 1")
        if not (self.lr > 0 and 0 < self.final_lr_fraction <= 1 and self.weight_decay >= 0):
            raise ValueError("UrbanDriverTrainConfig: lr > 0, 0 < final_lr_fraction <= 1, weight_decay >= 0")
        if self.grad_clip_norm <= 0 or self.heading_weight < 0 or not 0 <= self.agent_dropout < 1:
            raise ValueError("UrbanDriverTrainConfig: grad_clip_norm > 0, heading_weight >= 0, 0 <= agent_dropout < 1")
        if self.xy_loss not in ("l1", "l2"):
            raise ValueError("UrbanDriverTrainConfig.xy_loss must be l1 or l2")
        if self.time_limit_s is not None and self.time_limit_s <= 0:
            raise ValueError("UrbanDriverTrainConfig.time_limit_s must be positive")


@dataclass(frozen=True)
class TrainLogRow:
    """One validation point of the training log."""

    step: int
    epoch: float
    lr: float
    train_loss: float
    train_ade: float
    val_ade: float
    val_fde: float
    wall_s: float
    samples_per_s: float


@dataclass(frozen=True)
class UrbanDriverTrainResult:
    """Result of :func:`fit`."""

    history: tuple[TrainLogRow, ...]
    steps: int
    best_val_ade: float
    best_val_fde: float
    best_path: Path
    wall_s: float


def _batch_tensors(data: UrbanDriverFeatures, idx: npt.NDArray[np.int64]) -> UrbanDriverBatch:
    return data.select(idx).to_torch()


def evaluate(model: UrbanDriverModel, data: UrbanDriverFeatures, batch_size: int = 64) -> dict[str, float]:
    """Mean ADE / FDE [m] over ``data`` (eval mode, no grad)."""
    was = model.training
    model.eval()
    sums = {"ade": 0.0, "fde": 0.0}
    count = 0.0
    try:
        with torch.no_grad():
            for i in range(0, data.batch_size, batch_size):
                b = _batch_tensors(data, np.arange(i, min(i + batch_size, data.batch_size)))
                m = trajectory_metrics(model(b), b)
                c = float(m["count"])
                sums["ade"] += float(m["ade"]) * c
                sums["fde"] += float(m["fde"]) * c
                count += c
    finally:
        model.train(was)
    return {k: v / count if count else float("nan") for k, v in sums.items()} | {"count": count}


def _drop_agents(batch: UrbanDriverBatch, p: float, gen: torch.Generator) -> UrbanDriverBatch:
    if p <= 0:
        return batch
    keep = torch.rand(batch.agents_valid.shape[:2], generator=gen) >= p
    valid = batch.agents_valid & keep[..., None]
    return dataclasses.replace(batch, agents=batch.agents * valid[..., None], agents_valid=valid)


def fit(
    model: UrbanDriverModel,
    feature_config: UrbanDriverFeatureConfig,
    train: UrbanDriverFeatures,
    val: UrbanDriverFeatures | None,
    cfg: UrbanDriverTrainConfig,
    out_dir: str | os.PathLike[str],
    meta: CheckpointMeta,
    storage_dtype: str = "float32",
    log: Callable[[str], None] = print,
) -> UrbanDriverTrainResult:
    """Train for ``cfg.max_steps`` steps; write ``model.pt`` (best val ADE, else last) and ``metrics.csv``.

    Batches are drawn epoch-wise from seeded permutations of ``train`` (one :class:`torch.Generator`, seeded
    from ``cfg.seed``, also drives agent dropout); global RNGs are never touched.
    """
    if train.batch_size == 0:
        raise ValueError("no training samples")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    best_path = out / "model.pt"
    gen = torch.Generator().manual_seed(cfg.seed)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.max_steps, eta_min=cfg.lr * cfg.final_lr_fraction)
    n = train.batch_size
    bs = min(cfg.batch_size, n)
    perm = torch.randperm(n, generator=gen).numpy()
    pos = 0
    history: list[TrainLogRow] = []
    best_ade, best_fde = math.inf, math.inf
    t_start = time.perf_counter()
    t_window, s_window = t_start, 0
    loss_sum, ade_sum, cnt = 0.0, 0.0, 0
    step = 0
    model.train()
    while step < cfg.max_steps:
        if pos + bs > n:
            perm = torch.randperm(n, generator=gen).numpy()
            pos = 0
        batch = _drop_agents(_batch_tensors(train, perm[pos : pos + bs]), cfg.agent_dropout, gen)
        pos += bs
        res = imitation_loss(model(batch), batch, cfg.xy_loss, cfg.heading_weight)
        if not torch.isfinite(res["loss"]):
            raise FloatingPointError(f"non-finite training loss at step {step + 1}")
        opt.zero_grad(set_to_none=True)
        res["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip_norm)
        opt.step()
        lr = float(opt.param_groups[0]["lr"])
        sched.step()
        step += 1
        loss_sum += float(res["loss"].detach())
        ade_sum += float(res["ade"])
        cnt += 1
        s_window += bs
        timed_out = cfg.time_limit_s is not None and time.perf_counter() - t_start > cfg.time_limit_s
        if step % cfg.eval_every == 0 or step == cfg.max_steps or timed_out:
            sps = s_window / max(time.perf_counter() - t_window, 1e-9)
            vm = evaluate(model, val) if val is not None and val.batch_size else {"ade": math.nan, "fde": math.nan}
            row = TrainLogRow(
                step=step,
                epoch=step * bs / n,
                lr=lr,
                train_loss=loss_sum / cnt,
                train_ade=ade_sum / cnt,
                val_ade=vm["ade"],
                val_fde=vm["fde"],
                wall_s=time.perf_counter() - t_start,
                samples_per_s=sps,
            )
            history.append(row)
            score = row.val_ade if math.isfinite(row.val_ade) else row.train_ade
            improved = score < best_ade
            if improved:
                best_ade, best_fde = score, row.val_fde
                metrics = {k: float(v) for k, v in dataclasses.asdict(row).items()}
                save_checkpoint(
                    best_path,
                    model,
                    feature_config,
                    dataclasses.replace(meta, epochs=int(math.ceil(row.epoch)), metrics=metrics),
                    storage_dtype=storage_dtype,
                )
            _write_log(out / "metrics.csv", history)
            log(
                f"step {step}/{cfg.max_steps} (epoch {row.epoch:.2f}) lr={lr:.2e} loss={row.train_loss:.3f} "
                f"train_ade={row.train_ade:.3f} val_ade={row.val_ade:.3f} val_fde={row.val_fde:.3f} "
                f"({row.wall_s:.0f} s, {sps:.1f} samples/s){' *' if improved else ''}"
            )
            loss_sum, ade_sum, cnt = 0.0, 0.0, 0
            t_window, s_window = time.perf_counter(), 0
        if timed_out:
            log(f"time limit {cfg.time_limit_s} s reached at step {step}")
            break
    return UrbanDriverTrainResult(
        history=tuple(history),
        steps=step,
        best_val_ade=best_ade,
        best_val_fde=best_fde,
        best_path=best_path,
        wall_s=time.perf_counter() - t_start,
    )


def _write_log(path: Path, rows: list[TrainLogRow]) -> None:
    keys = [f.name for f in dataclasses.fields(TrainLogRow)]
    tmp = path.with_name(path.name + ".tmp")
    lines = [",".join(keys)] + [",".join(f"{getattr(r, k):.6g}" for k in keys) for r in rows]
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


@dataclass(frozen=True)
class DatasetInfo:
    """Sizes of a built dataset: samples kept and (scenario id, iteration, reason) of the skipped ones."""

    num_samples: int
    skipped: tuple[tuple[str, int, str], ...] = field(default_factory=tuple)


def build_dataset(
    scenarios: Sequence[Scenario],
    config: UrbanDriverFeatureConfig,
    every: int = 10,
    cache_dir: str | os.PathLike[str] | None = None,
) -> tuple[UrbanDriverFeatures, DatasetInfo]:
    """Samples at iterations 0, every, 2*every ... of every scenario (one map cache per map).

    With ``cache_dir`` the result is stored as ``<cache_dir>/ud-<key>.npz`` (key: feature version, stride,
    scenario ids + content fingerprints) and reloaded when present. Samples raising
    :class:`UrbanDriverFeatureError` are skipped and reported.
    """
    from gcpgp_opt.predict.dataset import scenario_fingerprint

    if every < 1:
        raise ValueError("every must be >= 1")
    if not scenarios:
        raise ValueError("no scenarios")
    path: Path | None = None
    if cache_dir is not None:
        ids = sorted(f"{s.scenario_id}:{scenario_fingerprint(s)}" for s in scenarios)
        key = hashlib.sha1(json.dumps([config.feature_version, every, ids]).encode()).hexdigest()[:16]
        path = Path(cache_dir) / f"ud-{key}.npz"
        if path.is_file():
            try:
                data = UrbanDriverFeatures.load(path)
                info_path = path.with_suffix(".json")
                cached = json.loads(info_path.read_text()) if info_path.is_file() else []
                return data, DatasetInfo(data.batch_size, tuple((str(a), int(b), str(c)) for a, b, c in cached))
            except (OSError, ValueError, KeyError):
                pass  # stale or corrupt: rebuild
    parts: list[UrbanDriverFeatures] = []
    skipped: list[tuple[str, int, str]] = []
    caches: dict[int, MapPolylineCache] = {}
    for scen in scenarios:
        cache = caches.get(id(scen.map))
        if cache is None:
            caches.clear()
            cache = caches[id(scen.map)] = MapPolylineCache.build(scen.map, config.densify_step_m)
        for it in range(0, scen.num_iterations, every):
            try:
                parts.append(features_from_scenario(scen, it, config, cache))
            except FeatureError as exc:
                skipped.append((scen.scenario_id, it, str(exc)))
    if not parts:
        raise ValueError("every sample raised a feature error")
    data = UrbanDriverFeatures.concatenate(parts)
    if path is not None:
        data.save(path)
        path.with_suffix(".json").write_text(json.dumps(skipped))
    return data, DatasetInfo(data.batch_size, tuple(skipped))
