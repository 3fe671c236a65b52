"""Batched k-means (Lloyd, torch) and Ward-style cluster ranking (PGP's decoder-side clustering).

PGP clusters its K = 1000 sampled trajectories into 10 modes with scikit-learn ``KMeans`` (``init='random'``,
``n_init=1``), one batch element at a time, and ranks the clusters with a greedy Ward merge
(``pgp_gcpgp.md`` §4). Here both run on the whole batch at once:

* :func:`batched_kmeans`: Lloyd iterations on ``(B, S, D)`` points. Initial centroids are ``C`` distinct
  random samples per element drawn with an explicit :class:`torch.Generator`; each iteration is one
  squared-distance product (``cdist``'s own) / ``argmin`` / ``scatter_add``; an empty cluster is moved to the
  point farthest from its centroid; iteration stops when no label changes anywhere in the batch (or after
  ``max_iter``).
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

import numpy as np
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


def _cluster_means(x: torch.Tensor, labels: torch.Tensor, num_clusters: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, C, D) sums / counts and (B, C) counts of the points of every cluster."""
    b, _, d = x.shape
    sums = x.new_zeros(b, num_clusters, d).scatter_add_(1, labels.unsqueeze(-1).expand(-1, -1, d), x)
    counts = x.new_zeros(b, num_clusters).scatter_add_(1, labels, torch.ones_like(labels, dtype=x.dtype))
    return sums / counts.clamp(min=1.0).unsqueeze(-1), counts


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
    centroids = torch.gather(x, 1, perm.unsqueeze(-1).expand(-1, -1, x.shape[2]))
    labels = torch.full((b, s), -1, dtype=torch.int64, device=x.device)
    counts = x.new_zeros(b, num_clusters)
    # torch.cdist's matrix-product path (the one it takes for more than 25 points) computes the squared distance
    # as [-2 x, |x|^2, 1] . [c, 1, |c|^2]; the points' half of that product is built once here, and the square
    # root (monotonic) is taken only where a distance itself is needed: with more than 25 points, labels and
    # centroids are bit-identical to cdist + min.
    xn = x.pow(2).sum(dim=-1, keepdim=True)
    x_op = torch.cat([-2.0 * x, xn, torch.ones_like(xn)], dim=-1)  # (B, S, D + 2)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (the count is returned)
        cn = centroids.pow(2).sum(dim=-1, keepdim=True)
        sq = x_op.matmul(torch.cat([centroids, torch.ones_like(cn), cn], dim=-1).mT)  # (B, S, C) squared
        new_labels = sq.argmin(dim=2)
        if torch.equal(new_labels, labels):
            break
        labels = new_labels
        means, counts = _cluster_means(x, labels, num_clusters)
        empty = counts == 0
        if bool(empty.any()):
            # Move each empty cluster to one of the points farthest from their centroids (distinct points).
            min_d = sq.gather(2, labels.unsqueeze(-1)).squeeze(-1).clamp_min(1e-30).sqrt()
            far = min_d.topk(num_clusters, dim=1).indices  # (B, C)
            slot = (empty.long().cumsum(dim=1) - 1).clamp(min=0)
            cand = torch.gather(far, 1, slot)
            moved = torch.gather(x, 1, cand.unsqueeze(-1).expand(-1, -1, x.shape[2]))
            means = torch.where(empty.unsqueeze(-1), moved, means)
        centroids = means
    _, counts = _cluster_means(x, labels, num_clusters)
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
