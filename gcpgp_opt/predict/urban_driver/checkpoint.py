"""Urban Driver checkpoints: weights, configs, feature version and provenance in one ``weights_only`` file."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from gcpgp_opt.predict.checkpoint import CheckpointError, CheckpointMeta, read_checkpoint_payload
from gcpgp_opt.predict.urban_driver.config import UrbanDriverConfig, UrbanDriverFeatureConfig
from gcpgp_opt.predict.urban_driver.model import UrbanDriverModel, build_model, count_parameters

CHECKPOINT_FORMAT = "gcpgp-opt-urban-driver-checkpoint-v1"


def save_checkpoint(
    path: str | os.PathLike[str],
    model: UrbanDriverModel,
    feature_config: UrbanDriverFeatureConfig,
    meta: CheckpointMeta,
    storage_dtype: str = "float32",
) -> Path:
    """Write weights + configs + feature version + provenance atomically (``weights_only`` loadable).

    ``storage_dtype`` ``float16`` halves the file; :func:`load_checkpoint` always gives a float32 model.
    """
    if storage_dtype not in ("float32", "float16"):
        raise ValueError("storage_dtype must be float32 or float16")
    if model.config.feature_dim != feature_config.feature_dim:
        raise CheckpointError("model and feature config disagree on feature_dim")
    dtype = torch.float16 if storage_dtype == "float16" else torch.float32
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    meta = dataclasses.replace(meta, num_parameters=count_parameters(model))
    payload = {
        "format": CHECKPOINT_FORMAT,
        "model_config": dataclasses.asdict(model.config),
        "feature_config": dataclasses.asdict(feature_config),
        "feature_version": feature_config.feature_version,
        "storage_dtype": storage_dtype,
        "state_dict": {k: v.detach().cpu().to(dtype).clone() for k, v in model.state_dict().items()},
        "meta": dataclasses.asdict(meta),
    }
    tmp = p.with_name(p.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, p)
    return p


@dataclass(frozen=True)
class LoadedUrbanDriver:
    """A loaded checkpoint: float32 model in eval mode, configs, provenance."""

    model: UrbanDriverModel
    model_config: UrbanDriverConfig
    feature_config: UrbanDriverFeatureConfig
    meta: CheckpointMeta


def _from_dict(cls: Any, d: Any, what: str, p: Path) -> Any:
    if not isinstance(d, dict):
        raise CheckpointError(f"{p}: checkpoint {what} config is missing")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise CheckpointError(f"{p}: checkpoint {what} config has unknown field(s) {', '.join(unknown)}")
    try:
        return cls(**d)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{p}: checkpoint {what} config is invalid: {exc}") from exc


def _diff(a: Any, b: Any) -> str:
    return ", ".join(f.name for f in dataclasses.fields(a) if getattr(a, f.name) != getattr(b, f.name))


def load_checkpoint(
    path: str | os.PathLike[str],
    expected_model_config: UrbanDriverConfig | None = None,
    expected_feature_config: UrbanDriverFeatureConfig | None = None,
) -> LoadedUrbanDriver:
    """Load an Urban Driver checkpoint.

    Raises:
        FileNotFoundError: no such file.
        CheckpointError: unreadable, another format, config mismatch with the expected configs, a feature
            version that differs from the current feature code, or weights that do not fit (one line).
    """
    p = Path(path)
    payload = read_checkpoint_payload(p, CHECKPOINT_FORMAT, "python -m gcpgp_opt.predict.urban_driver train")
    mcfg = _from_dict(UrbanDriverConfig, payload.get("model_config"), "model", p)
    fcfg = _from_dict(UrbanDriverFeatureConfig, payload.get("feature_config"), "feature", p)
    if expected_model_config is not None and mcfg != expected_model_config:
        raise CheckpointError(f"{p}: model config mismatch in {_diff(mcfg, expected_model_config)}")
    if expected_feature_config is not None and fcfg != expected_feature_config:
        raise CheckpointError(f"{p}: feature config mismatch in {_diff(fcfg, expected_feature_config)}")
    if payload.get("feature_version") != fcfg.feature_version:
        raise CheckpointError(
            f"{p}: trained with feature version {payload.get('feature_version')}, the feature code now gives "
            f"{fcfg.feature_version} (retrain)"
        )
    model = build_model(mcfg)
    try:
        state = {k: v.float() for k, v in payload["state_dict"].items()}
        model.load_state_dict(state)
    except (RuntimeError, KeyError, AttributeError) as exc:
        raise CheckpointError(f"{p}: weights do not fit the stored model config ({str(exc).splitlines()[0]})") from exc
    model.eval()
    known = {f.name for f in dataclasses.fields(CheckpointMeta)}
    meta = CheckpointMeta(**{k: v for k, v in (payload.get("meta") or {}).items() if k in known})
    return LoadedUrbanDriver(model=model, model_config=mcfg, feature_config=fcfg, meta=meta)
