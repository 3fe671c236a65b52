"""PGP checkpoints: weights + the configs and provenance needed to reproduce and safely reload them.

A checkpoint is one ``torch.save`` file (plain dicts, lists, numbers, strings and tensors, so it loads with
``weights_only=True``) holding:

* ``format``: :data:`CHECKPOINT_FORMAT`;
* ``model_config`` / ``feature_config``: the dataclass fields as dicts, and ``feature_version`` (the
  feature builder's :attr:`~gcpgp_opt.predict.features.FeatureConfig.feature_version`);
* ``state_dict``: model weights;
* ``meta``: :class:`CheckpointMeta` (variant, data seed, suite, scenario count, epochs, command line, git
  commit, metrics, parameter count);
* ``train_state`` (optional, resumable checkpoints only): optimizer, scheduler, next epoch, the training
  generator's state, best validation score and the per-epoch history.

:func:`load_checkpoint` rebuilds the model and raises :class:`CheckpointError` (one line) when the file is
not a checkpoint, when its stored configs do not match the expected ones, or when the feature version the
weights were trained with differs from the feature builder's current version.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from gcpgp_opt.predict.features import FeatureConfig
from gcpgp_opt.predict.model import PGPConfig, PGPModel, count_parameters, num_node_features

CHECKPOINT_FORMAT = "gcpgp-opt-pgp-checkpoint-v1"


class CheckpointError(ValueError):
    """A checkpoint is missing, malformed, or incompatible with the requested configuration."""


@dataclass(frozen=True)
class CheckpointMeta:
    """Provenance of a checkpoint.

    Attributes:
        variant: ``pgp`` | ``node-features`` | ``soft-mask`` | ``hard-mask-train``.
        data_seed: scenario-suite seed of the training data.
        suite: suite name.
        suite_version: scenario generator version of the suite (e.g. ``synth-1.3``; "" if unknown).
        num_scenarios: scenarios loaded (train + val).
        epochs: epochs trained when saved.
        command: the training command line.
        git_commit: ``git rev-parse HEAD`` at training time ("unknown" if unavailable).
        metrics: final/best validation metrics.
        num_parameters: trainable parameters.
    """

    variant: str = "pgp"
    data_seed: int = 0
    suite: str = ""
    suite_version: str = ""
    num_scenarios: int = 0
    epochs: int = 0
    command: str = ""
    git_commit: str = "unknown"
    metrics: dict[str, float] = field(default_factory=dict)
    num_parameters: int = 0


@dataclass(frozen=True)
class LoadedCheckpoint:
    """A loaded checkpoint: the model (eval mode), its configs and metadata, and the raw training state."""

    model: PGPModel
    model_config: PGPConfig
    feature_config: FeatureConfig
    meta: CheckpointMeta
    train_state: dict[str, Any] | None


def _feature_config_dict(cfg: FeatureConfig) -> dict[str, Any]:
    d = dataclasses.asdict(cfg)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def _feature_config_from_dict(d: dict[str, Any]) -> FeatureConfig:
    names = {f.name: f for f in dataclasses.fields(FeatureConfig)}
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise CheckpointError(f"checkpoint feature config has unknown field(s) {', '.join(unknown)}")
    kw: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    try:
        return FeatureConfig(**kw)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint feature config is invalid: {exc}") from exc


def _model_config_from_dict(d: dict[str, Any]) -> PGPConfig:
    names = {f.name for f in dataclasses.fields(PGPConfig)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise CheckpointError(f"checkpoint model config has unknown field(s) {', '.join(unknown)}")
    try:
        return PGPConfig(**d)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint model config is invalid: {exc}") from exc


def _diff(a: Any, b: Any) -> list[str]:
    return [f.name for f in dataclasses.fields(a) if getattr(a, f.name) != getattr(b, f.name)]


def save_checkpoint(
    path: str | os.PathLike[str],
    model: PGPModel,
    feature_config: FeatureConfig,
    meta: CheckpointMeta,
    train_state: dict[str, Any] | None = None,
) -> Path:
    """Write a checkpoint atomically (temp file + rename); returns the path."""
    if model.config.node_feat_size != num_node_features(feature_config):
        raise CheckpointError(
            f"model expects {model.config.node_feat_size} node features but the feature config gives "
            f"{num_node_features(feature_config)}"
        )
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    meta = dataclasses.replace(meta, num_parameters=count_parameters(model))
    payload = {
        "format": CHECKPOINT_FORMAT,
        "model_config": dataclasses.asdict(model.config),
        "feature_config": _feature_config_dict(feature_config),
        "feature_version": feature_config.feature_version,
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "meta": dataclasses.asdict(meta),
        "train_state": train_state,
    }
    tmp = p.with_name(p.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, p)
    return p


def read_checkpoint_payload(path: Path, checkpoint_format: str, train_hint: str) -> dict[str, Any]:
    """The raw payload dict of a checkpoint file of ``checkpoint_format`` (torch ``weights_only`` load).

    Raises:
        FileNotFoundError: no such file (the message names ``train_hint``, the command that makes one).
        CheckpointError: unreadable file or another format (one-line message naming the file).
    """
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found (train one with `{train_hint}`)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for corrupt files
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__})") from exc
    if not isinstance(payload, dict) or payload.get("format") != checkpoint_format:
        raise CheckpointError(f"{path}: not a {checkpoint_format} file")
    return payload


def load_checkpoint(
    path: str | os.PathLike[str],
    expected_model_config: PGPConfig | None = None,
    expected_feature_config: FeatureConfig | None = None,
    check_feature_version: bool = True,
) -> LoadedCheckpoint:
    """Load a checkpoint and rebuild its model (in eval mode).

    Args:
        path: checkpoint file.
        expected_model_config: if given, every field must match the stored model config.
        expected_feature_config: if given, every field must match the stored feature config.
        check_feature_version: require that the stored feature version equals the one the current feature
            builder computes for the stored feature config (i.e. the feature code did not change).

    Raises:
        FileNotFoundError: no such file.
        CheckpointError: unreadable or incompatible checkpoint (one-line message).
    """
    p = Path(path)
    payload = read_checkpoint_payload(p, CHECKPOINT_FORMAT, "gcpgp-opt train")
    mcfg = _model_config_from_dict(payload["model_config"])
    fcfg = _feature_config_from_dict(payload["feature_config"])
    if expected_model_config is not None and mcfg != expected_model_config:
        raise CheckpointError(f"{p}: model config mismatch in {', '.join(_diff(mcfg, expected_model_config))}")
    if expected_feature_config is not None and fcfg != expected_feature_config:
        raise CheckpointError(f"{p}: feature config mismatch in {', '.join(_diff(fcfg, expected_feature_config))}")
    stored_version = payload.get("feature_version")
    if check_feature_version and stored_version != fcfg.feature_version:
        raise CheckpointError(
            f"{p}: trained with feature version {stored_version}, the feature builder now gives "
            f"{fcfg.feature_version} (retrain)"
        )
    if mcfg.node_feat_size != num_node_features(fcfg):
        raise CheckpointError(f"{p}: model node_feat_size {mcfg.node_feat_size} != feature config's")
    model = PGPModel(mcfg)
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        raise CheckpointError(f"{p}: weights do not fit the stored model config ({str(exc).splitlines()[0]})") from exc
    model.eval()
    meta_d = payload.get("meta") or {}
    known = {f.name for f in dataclasses.fields(CheckpointMeta)}
    meta = CheckpointMeta(**{k: v for k, v in meta_d.items() if k in known})
    return LoadedCheckpoint(
        model=model, model_config=mcfg, feature_config=fcfg, meta=meta, train_state=payload.get("train_state")
    )
