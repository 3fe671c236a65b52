"""Batched k-means (Lloyd) and Ward-style cluster ranking (PGP's decoder-side clustering).

PGP clusters its K = 1000 sampled trajectories into 10 modes with scikit-learn ``KMeans`` (``init='random'``,
``n_init=1``), one batch element at a time, and ranks the clusters with a greedy Ward merge
(``pgp_gcpgp.md`` §4). Here both run on the whole batch at once:

* :func:`batched_kmeans`: Lloyd iterations on ``(B, S, D)`` points (numpy). Initial centroids are ``C``
  distinct random samples per element drawn with an explicit :class:`torch.Generator`; each iteration is one
  squared-distance product / ``argmin`` / one-hot sum; an empty cluster is moved to the point farthest from
  its centroid; iteration stops when no label changes anywhere in the batch (or after ``max_iter``).
* :func:`ward_ranks`: ``C - 1`` batched merge steps (numpy) on ``(B, C, C)`` distance matrices with PGP's
  (non-squared) Ward distance ``n1 n2 / (n1 + n2) * ||c1 - c2||``: the smaller cluster of the closest pair
  gets the current (worst remaining) rank (ties: the lower index, as the reference ``c1 if n1 <= n2``), and
  is merged into the other (count-weighted centroid). The last survivor gets rank 1.
* :func:`rank_probabilities`: ``p = (1/rank) / sum(1/rank)``.
* :func:`cluster_modes`: the three above plus differentiable mode means of the full-resolution samples.

Everything is deterministic for a given generator state; no global RNG is touched.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import torch


@dataclass(frozen=True)
class KMeansResult:
    """Result of :func:`batched_kmeans`.

    Attributes:
        labels: (B, S) int64 cluster index of every point.
        centroids: (B, C, D) cluster centres (the mean of their members; relocated if empty).
        counts: (B, C) float32 members per cluster.
        iterations: Lloyd iterations run.
    """

    labels: torch.Tensor
    centroids: torch.Tensor
    counts: torch.Tensor
    iterations: int


def _lloyd(
    x: npt.NDArray[Any], centroids: npt.NDArray[Any], max_iter: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[Any], npt.NDArray[Any], int]:
    """Lloyd iterations in numpy on (B, S, D) points from (B, C, D) initial centroids: ((B, S) labels, (B, C, D)
    centroids, (B, C) counts, iterations). The points are few and low-dimensional, so a torch operator's dispatch
    would cost more than its arithmetic: each iteration is one matrix product for the squared distances
    ([-2 x, |x|^2, 1] . [c, 1, |c|^2]), an argmin and one product of the one-hot labels for the sums."""
    b, s, _ = x.shape
    nc = centroids.shape[1]
    x_op = np.concatenate([-2.0 * x, (x * x).sum(axis=-1, keepdims=True), np.ones((b, s, 1), x.dtype)], axis=-1)
    ones = np.ones((b, nc, 1), x.dtype)
    clusters = np.arange(nc)
    labels = np.full((b, s), -1, dtype=np.int64)
    counts = np.zeros((b, nc), x.dtype)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (the count is returned)
        c_op = np.concatenate([centroids, ones, (centroids * centroids).sum(axis=-1, keepdims=True)], axis=-1)
        sq = np.matmul(x_op, c_op.transpose(0, 2, 1))  # (B, S, C) squared distances
        new_labels = sq.argmin(axis=2)
        if np.array_equal(new_labels, labels):
            break
        labels = new_labels
        onehot = (labels[..., None] == clusters).astype(x.dtype)  # (B, S, C)
        counts = onehot.sum(axis=1)
        means = np.matmul(onehot.transpose(0, 2, 1), x) / np.maximum(counts, 1.0)[..., None]
        empty = counts == 0
        if empty.any():
            # Move each empty cluster to one of the points farthest from their centroids (distinct points).
            min_d = np.sqrt(np.maximum(np.take_along_axis(sq, labels[..., None], 2)[..., 0], 1e-30))
            far = np.argsort(-min_d, axis=1, kind="stable")[:, :nc]  # (B, C)
            slot = np.maximum(np.cumsum(empty, axis=1) - 1, 0)
            moved = np.take_along_axis(x, np.take_along_axis(far, slot, 1)[..., None], 1)
            means = np.where(empty[..., None], moved, means)
        centroids = means
    return labels, centroids, counts, it


def batched_kmeans(
    x: torch.Tensor,
    num_clusters: int,
    generator: torch.Generator | None = None,
    max_iter: int = 100,
) -> KMeansResult:
    """Lloyd k-means on every batch element at once.

    Args:
        x: (B, S, D) points (detached inside; labels are treated as constants).
        num_clusters: C, 1 <= C <= S.
        generator: torch generator for the initial centroids (a fresh one seeded 0 when None).
        max_iter: maximum Lloyd iterations (>= 1).

    Returns:
        :class:`KMeansResult`.
    """
    if x.ndim != 3:
        raise ValueError(f"batched_kmeans expects (B, S, D) points, got shape {tuple(x.shape)}")
    b, s, _ = x.shape
    if not 1 <= num_clusters <= s:
        raise ValueError(f"num_clusters must be in [1, {s}] (number of samples), got {num_clusters}")
    if max_iter < 1:
        raise ValueError("max_iter must be >= 1")
    if generator is None:
        generator = torch.Generator(device=x.device).manual_seed(0)
    x = x.detach()
    # C distinct random samples per element (sklearn init='random').
    perm = torch.rand(b, s, generator=generator, device=x.device).argsort(dim=1)[:, :num_clusters]
    points = x.cpu().numpy()
    init = np.take_along_axis(points, perm.cpu().numpy()[..., None], 1)
    labels_np, centroids_np, counts_np, it = _lloyd(points, init, max_iter)
    labels = torch.from_numpy(labels_np).to(x.device)
    centroids = torch.from_numpy(centroids_np).to(device=x.device, dtype=x.dtype)
    counts = torch.from_numpy(counts_np).to(device=x.device, dtype=x.dtype)
    return KMeansResult(labels=labels, centroids=centroids, counts=counts, iterations=it)


def ward_ranks(centroids: torch.Tensor, counts: torch.Tensor) -> torch.Tensor:
    """PGP's greedy Ward ranking of C clusters, batched.

    Ranks are not differentiable, so the C - 1 merge steps run in numpy (float64) on a copy: the (B, C, C)
    matrices are tiny and a torch operator's dispatch costs more than its arithmetic here.

    Args:
        centroids: (B, C, D) cluster centres.
        counts: (B, C) cluster sizes (>= 0; empty clusters merge first at distance 0).

    Returns:
        (B, C) int64 ranks, a permutation of 1..C per row (1 = best), on the device of ``centroids``.
    """
    cen = centroids.detach().cpu().double().numpy().copy()
    cnt = counts.detach().cpu().double().numpy().copy()
    b, c, _ = cen.shape
    alive = np.ones((b, c), dtype=bool)
    ranks = np.ones((b, c), dtype=np.int64)
    rows = np.arange(b)
    eye = np.eye(c, dtype=bool)
    for rank in range(c, 1, -1):
        diff = cen[:, :, None, :] - cen[:, None, :, :]
        d = np.sqrt((diff * diff).sum(axis=-1))
        n1 = cnt[:, :, None]
        n2 = cnt[:, None, :]
        w = d * n1 * n2 / np.maximum(n1 + n2, 1e-12)
        w[eye[None] | ~alive[:, :, None] | ~alive[:, None, :]] = np.inf
        flat = w.reshape(b, c * c).argmin(axis=1)
        i, j = flat // c, flat % c
        take_i = cnt[rows, i] <= cnt[rows, j]
        loser = np.where(take_i, i, j)
        keeper = np.where(take_i, j, i)
        ranks[rows, loser] = rank
        nl, nk = cnt[rows, loser], cnt[rows, keeper]
        tot = np.maximum(nl + nk, 1e-12)
        cen[rows, keeper] = (nk[:, None] * cen[rows, keeper] + nl[:, None] * cen[rows, loser]) / tot[:, None]
        cnt[rows, keeper] = nl + nk
        alive[rows, loser] = False
    return torch.from_numpy(ranks).to(centroids.device)


def rank_probabilities(ranks: torch.Tensor) -> torch.Tensor:
    """(B, C) probabilities ``(1/rank) / sum(1/rank)`` from (B, C) ranks."""
    inv = 1.0 / ranks.to(torch.float32)
    return inv / inv.sum(dim=1, keepdim=True)


@dataclass(frozen=True)
class ClusteredModes:
    """Output of :func:`cluster_modes`, modes sorted by rank (index 0 = rank 1 = most probable).

    Attributes:
        modes: (B, C, T, 2) [m] mean trajectory of every cluster (differentiable w.r.t. the samples).
        probs: (B, C) rank-based probabilities, non-increasing along C.
        labels: (B, S) int64 sorted-mode index of every sample.
        counts: (B, C) float32 members per mode.
    """

    modes: torch.Tensor
    probs: torch.Tensor
    labels: torch.Tensor
    counts: torch.Tensor


def cluster_modes(
    samples: torch.Tensor,
    num_clusters: int,
    generator: torch.Generator | None = None,
    time_stride: int = 3,
    max_iter: int = 100,
) -> ClusteredModes:
    """Cluster (B, S, T, 2) sampled trajectories into C modes (PGP ``cluster_traj``, batched).

    k-means runs on the time-subsampled trajectories ``samples[:, :, ::time_stride]`` (16 steps, stride 3 ->
    steps 0, 3, ..., 15 -> 12-d); modes are the means of the members' full trajectories; an empty cluster
    (only possible with fewer than C distinct samples) gets the mean of all samples.
    """
    if samples.ndim != 4:
        raise ValueError(f"cluster_modes expects (B, S, T, 2) samples, got shape {tuple(samples.shape)}")
    b, s, t, f = samples.shape
    feats = samples[:, :, ::time_stride].reshape(b, s, -1)
    km = batched_kmeans(feats, num_clusters, generator=generator, max_iter=max_iter)
    ranks = ward_ranks(km.centroids, km.counts)
    order = ranks.argsort(dim=1)  # sorted position -> original cluster
    inv = order.argsort(dim=1)  # original cluster -> sorted position
    labels = torch.gather(inv, 1, km.labels)
    flat = samples.reshape(b, s, t * f)
    sums = flat.new_zeros(b, num_clusters, t * f).scatter_add(1, labels.unsqueeze(-1).expand(-1, -1, t * f), flat)
    counts = torch.gather(km.counts, 1, order).to(samples.dtype)
    means = sums / counts.clamp(min=1.0).unsqueeze(-1)
    means = torch.where((counts > 0).unsqueeze(-1), means, flat.mean(dim=1, keepdim=True))
    sorted_ranks = torch.gather(ranks, 1, order)
    return ClusteredModes(
        modes=means.reshape(b, num_clusters, t, f),
        probs=rank_probabilities(sorted_ranks).to(samples.dtype),
        labels=labels,
        counts=counts,
    )
