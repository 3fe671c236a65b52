"""PGP losses and metrics (``pgp_gcpgp.md`` §3.4, §5, §10).

* :func:`min_ade_loss`: min over the M clustered modes of the mean L2 error over the valid future steps,
  averaged over the batch (PGP's ``min_ade_k`` with k = 10 on the *cluster means*, not the raw samples).
* :func:`bc_loss`: behaviour cloning over the visited edges ``evf_gt``: ``-(1/B) sum log pi`` over every
  visited slot (terminal edge included). Slots the current mask disallows (possible only with a hard mask
  when the ground truth leaves the route) cannot be learned and are left out instead of contributing ~1e9.
* :func:`total_loss`: ``w_ade * minADE + w_bc * BC`` (PGP: 1 and 0.5). ``aggregation="mean"`` divides by
  the number of objectives as nuPlan's ``aggregate_objectives`` does for GC-PGP; we default to ``"sum"``
  (PGP's formulation). Under Adam the factor 1/2 changes almost nothing (Adam is invariant to a constant
  loss scale up to epsilon; only the fixed grad-norm clip of 10 sees it).
* :func:`prediction_metrics`: minADE_k / MR_k (k = 5, 10; miss = max pointwise error of the best mode > 2 m,
  the nuScenes definition) on the probability-sorted modes, plus the BC NLL.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from gcpgp_opt.predict.batch import PGPBatch
from gcpgp_opt.predict.model import PGPOutput

MISS_THRESHOLD_M = 2.0
"""[m] miss-rate threshold on the max pointwise error."""


@dataclass(frozen=True)
class LossWeights:
    """Objective weights and aggregation (PGP: 1.0 minADE + 0.5 BC, summed)."""

    min_ade: float = 1.0
    bc: float = 0.5
    aggregation: str = "sum"

    def __post_init__(self) -> None:
        if self.min_ade < 0 or self.bc < 0:
            raise ValueError("loss weights must be >= 0")
        if self.aggregation not in ("sum", "mean"):
            raise ValueError(f"aggregation must be 'sum' or 'mean', got {self.aggregation!r}")


def mode_errors(modes: torch.Tensor, future: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """ADE and max pointwise error per mode.

    Args:
        modes: (B, M, T, 2) [m]; future: (B, T, 2) [m]; valid: (B, T) bool.

    Returns:
        ade (B, M) [m] (mean over valid steps) and max error (B, M) [m].
    """
    d = torch.linalg.vector_norm(modes - future.unsqueeze(1), dim=-1)  # (B, M, T)
    w = valid.unsqueeze(1).to(d.dtype)
    ade = (d * w).sum(-1) / w.sum(-1).clamp(min=1.0)
    mx = (d * w).amax(dim=-1)
    return ade, mx


def min_ade_loss(out: PGPOutput, batch: PGPBatch) -> torch.Tensor:
    """Scalar minADE over all modes, averaged over samples with at least one valid future step."""
    ade, _ = mode_errors(out.modes, batch.future_xy, batch.future_valid)
    has = batch.future_valid.any(dim=1)
    per = ade.min(dim=1).values
    return (per * has).sum() / has.sum().clamp(min=1)


def bc_loss(out: PGPOutput, batch: PGPBatch) -> torch.Tensor:
    """Scalar BC NLL: ``-(1/B) sum_{visited, allowed} log pi``."""
    usable = batch.evf_gt & (out.log_pi > 0.5 * -1e9)
    nll = -(out.log_pi * usable).sum()
    return nll / max(batch.batch_size, 1)


def total_loss(out: PGPOutput, batch: PGPBatch, weights: LossWeights = LossWeights()) -> dict[str, torch.Tensor]:
    """{'loss', 'min_ade', 'bc'} scalars (``loss`` carries the gradient)."""
    ade = min_ade_loss(out, batch)
    bc = bc_loss(out, batch)
    loss = weights.min_ade * ade + weights.bc * bc
    if weights.aggregation == "mean":
        loss = loss / 2.0
    return {"loss": loss, "min_ade": ade.detach(), "bc": bc.detach()}


def prediction_metrics(out: PGPOutput, batch: PGPBatch, ks: tuple[int, ...] = (5, 10)) -> dict[str, torch.Tensor]:
    """Per-sample metrics (B,) tensors: ``min_ade_k``, ``miss_rate_k`` (0/1), ``min_fde_1`` and ``bc``.

    Modes are sorted by probability, so top-k = the first k modes. Samples without a valid future step
    get NaN (callers average with ``nanmean``).
    """
    ade, mx = mode_errors(out.modes.detach(), batch.future_xy, batch.future_valid)
    has = batch.future_valid.any(dim=1)
    nan = torch.full_like(ade[:, 0], float("nan"))
    res: dict[str, torch.Tensor] = {}
    for k in ks:
        k_eff = min(k, ade.shape[1])
        res[f"min_ade_{k}"] = torch.where(has, ade[:, :k_eff].min(dim=1).values, nan)
        miss = (mx[:, :k_eff].min(dim=1).values > MISS_THRESHOLD_M).to(ade.dtype)
        res[f"miss_rate_{k}"] = torch.where(has, miss, nan)
    last = torch.where(batch.future_valid, torch.arange(batch.future_valid.shape[1], device=ade.device), 0).amax(dim=1)
    rows = torch.arange(ade.shape[0], device=ade.device)
    fde1 = torch.linalg.vector_norm(out.modes.detach()[rows, 0, last] - batch.future_xy[rows, last], dim=-1)
    res["min_fde_1"] = torch.where(has, fde1, nan)
    usable = batch.evf_gt & (out.log_pi > 0.5 * -1e9)
    res["bc"] = -(out.log_pi.detach() * usable).sum(dim=(1, 2))
    return res
