"""Urban Driver loss and trajectory metrics.

Loss (:func:`imitation_loss`): masked mean of the squared (``l2``) or absolute (``l1``) x/y error plus the
absolute wrapped heading error (the devkit's ImitationObjective is MSE on xy + L1 on heading), optimised by
AdamW (weight decay) with a cosine learning-rate decay; agent dropout as augmentation (the devkit's
kinematic-history perturbation is not implemented).
"""

from __future__ import annotations

import torch

from gcpgp_opt.predict.urban_driver.features import UrbanDriverBatch


def imitation_loss(
    pred: torch.Tensor, batch: UrbanDriverBatch, xy_loss: str = "l2", heading_weight: float = 1.0
) -> dict[str, torch.Tensor]:
    """Masked trajectory imitation loss.

    ``loss = mean_valid(xy error) + heading_weight * mean_valid(|wrap(heading error)|)`` where the xy error
    is the squared (``l2``, the devkit's MSE) or absolute (``l1``) error, averaged over x and y.

    Returns ``loss``, ``xy`` and ``heading`` (scalars) and ``ade`` / ``fde`` [m] (batch means).
    """
    if xy_loss not in ("l1", "l2"):
        raise ValueError(f"xy_loss must be 'l1' or 'l2', got {xy_loss!r}")
    valid = batch.target_valid.to(pred.dtype)
    n = valid.sum().clamp_min(1.0)
    diff = pred[..., :2] - batch.target[..., :2]
    per = diff.pow(2) if xy_loss == "l2" else diff.abs()
    xy = (per.mean(-1) * valid).sum() / n
    dh = pred[..., 2] - batch.target[..., 2]
    dh = torch.atan2(torch.sin(dh), torch.cos(dh))
    heading = (dh.abs() * valid).sum() / n
    m = trajectory_metrics(pred.detach(), batch)
    return {"loss": xy + heading_weight * heading, "xy": xy, "heading": heading, "ade": m["ade"], "fde": m["fde"]}


def trajectory_metrics(pred: torch.Tensor, batch: UrbanDriverBatch) -> dict[str, torch.Tensor]:
    """Mean ADE / FDE [m] over samples with a valid target (FDE at the last valid pose)."""
    valid = batch.target_valid
    err = torch.linalg.norm(pred[..., :2] - batch.target[..., :2], dim=-1)
    cnt = valid.sum(-1)
    has = cnt > 0
    ade = (err * valid).sum(-1) / cnt.clamp_min(1)
    last = (valid.long() * torch.arange(valid.shape[1])).argmax(-1)
    fde = err.gather(1, last[:, None])[:, 0]
    k = has.sum().clamp_min(1)
    return {"ade": (ade * has).sum() / k, "fde": (fde * has).sum() / k, "count": has.sum().float()}
