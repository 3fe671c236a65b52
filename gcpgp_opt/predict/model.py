"""PGP / GC-PGP in PyTorch: encoder, policy header, traversal sampler, traversal encoder, LVM decoder.

Re-implementation of Deo et al., "Multimodal Trajectory Prediction Conditioned on Lane-Graph Traversals"
(PGP, CoRL 2021) with the goal-conditioning of Hallgarten et al. (GC-PGP, ITSC 2023), following
``docs/reference/pgp_gcpgp.md`` (§2-§5, §9, §10). The composition is PGP's
``encoder -> aggregator (policy + traversals) -> decoder (LVM + clustering)``, with typed dataclasses
(:class:`~gcpgp_opt.predict.batch.PGPBatch` in, :class:`PGPOutput` out) instead of dicts.

Design decisions (all batched, no per-sample Python loop, no global device, no global RNG):

* **Agent-node attention uses a real boolean mask** from ``agent_node_valid`` (quirk Q1: the public PGP and
  GC-PGP code pass a float mask that is *added* to the logits, so every node attends to every agent with a
  +1 bonus for far/padded ones). We implement the paper's intent: a node attends only to agents within 10 m;
  a node with no nearby agent gets a zero attention output (its row is un-masked for the softmax and the
  result multiplied by 0, so no NaN appears).
* GRUs run on the padded sequences and the state is gathered at the last valid step (no packing, no syncs).
  Invalid steps are zeroed before the embedding; the ego history is run over all 6 steps (PGP quirk Q6)
  with invalid rows zeroed.
* The policy MLPs run densely on all ``(B, N, E)`` slots; missing edges get a large negative fill (-1e9)
  instead of -inf, so rows of padded nodes stay finite (Q3). The terminal slot (last column) is always
  allowed.
* Traversals are sampled with the inverse CDF (``cumsum`` + count) from an explicit :class:`torch.Generator`
  on an absorbing transition table over ``2N`` states (N nodes + N goal states).
* The traversal encoder folds the two linear maps (``key_emb`` then the MHA in-projection) into one affine map
  per node, so a traversal's keys are gathers of per-node keys plus per-position keys (the PE is linear); it
  attends over batch-wide *unique* traversals (``torch.unique(dim=0)``) and scatters back with the inverse.
* Clustering (k-means + Ward ranking) is batched torch (:mod:`gcpgp_opt.predict.clustering`); modes come out
  sorted by rank (index 0 = most probable).

Route conditioning (``route_conditioning``): ``none`` (PGP), ``hard`` (GC-PGP: trained without a mask,
hard mask at inference), ``hard-train`` (hard mask also in training), ``soft`` (learnable scalar beta added
to the scores of on-route slots, trained). The node-feature variant is ``none`` with an extra node feature
(``FeatureConfig.use_route_feature``). The forward pass can override the mode (e.g. PGP weights run with
``hard`` at inference = the ``gcpgp`` planner).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import torch
from torch import nn

from gcpgp_opt.predict.batch import EDGE_PROXIMAL, EDGE_SUCCESSOR, FUTURE_STEPS, HISTORY_STEPS, PGPBatch
from gcpgp_opt.predict.clustering import cluster_modes

RouteConditioning = Literal["none", "hard", "hard-train", "soft"]
ROUTE_CONDITIONING_MODES: tuple[str, ...] = ("none", "hard", "hard-train", "soft")
NEG_FILL = -1e9
"""Logit fill for disallowed edge slots (finite, so padded rows never produce NaN)."""

BASE_NODE_FEATURES = 7
"""x, y, heading, stop-line, crosswalk, carpark, boundary flags (``batch.py``)."""


def num_node_features(feature_config: Any) -> int:
    """Node feature count F for a ``FeatureConfig``: 7 (+1 red light) (+1 on-route flag)."""
    n = getattr(feature_config, "num_node_features", None)
    if isinstance(n, int):
        return n
    return BASE_NODE_FEATURES + int(bool(feature_config.use_red_light)) + int(bool(feature_config.use_route_feature))


@dataclass(frozen=True)
class PGPConfig:
    """Model hyper-parameters (defaults = GC-PGP's nuPlan config: 150,530 trainable parameters).

    Attributes:
        node_feat_size: F node features per pose (7 + red light = 8; +1 for the node-feature variant).
        target_feat_size: ego history features (x, y, v, a, yaw rate).
        agent_feat_size: surrounding-agent features (+ type flag).
        emb_size: per-step embedding before the GRUs.
        enc_size: GRU / node encoding size.
        num_gat_layers: residual graph-attention layers.
        pi_h1_size, pi_h2_size: policy MLP hidden sizes.
        horizon: traversal length in nodes.
        num_samples: K sampled traversals / trajectories per sample.
        agg_emb_size, agg_num_heads: traversal attention size / heads.
        lv_dim: latent variable size z.
        dec_hidden_size: LVM hidden size.
        op_len: output points (16 = 8 s at 2 Hz).
        num_modes: clusters / output modes.
        cluster_time_stride: k-means features = trajectory steps ``::stride``.
        kmeans_max_iter: Lloyd iterations cap.
        route_conditioning: variant (module docstring).
        soft_mask_init: initial beta of the ``soft`` variant.
    """

    node_feat_size: int = 8
    target_feat_size: int = 5
    agent_feat_size: int = 6
    emb_size: int = 16
    enc_size: int = 32
    num_gat_layers: int = 2
    pi_h1_size: int = 32
    pi_h2_size: int = 32
    horizon: int = 16
    num_samples: int = 1000
    agg_emb_size: int = 128
    agg_num_heads: int = 32
    lv_dim: int = 5
    dec_hidden_size: int = 128
    op_len: int = FUTURE_STEPS
    num_modes: int = 10
    cluster_time_stride: int = 3
    kmeans_max_iter: int = 100
    route_conditioning: str = "none"
    soft_mask_init: float = 1.0

    def __post_init__(self) -> None:
        positive = (
            "node_feat_size",
            "target_feat_size",
            "agent_feat_size",
            "emb_size",
            "enc_size",
            "pi_h1_size",
            "pi_h2_size",
            "horizon",
            "num_samples",
            "agg_emb_size",
            "agg_num_heads",
            "lv_dim",
            "dec_hidden_size",
            "op_len",
            "num_modes",
            "cluster_time_stride",
            "kmeans_max_iter",
        )
        for name in positive:
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"PGPConfig.{name} must be a positive integer, got {v!r}")
        if self.num_gat_layers < 0:
            raise ValueError("PGPConfig.num_gat_layers must be >= 0")
        if self.agg_emb_size % self.agg_num_heads:
            raise ValueError("PGPConfig.agg_emb_size must be divisible by agg_num_heads")
        if self.enc_size % 2:
            raise ValueError("PGPConfig.enc_size must be even (sinusoidal encoding)")
        if self.num_samples < self.num_modes:
            raise ValueError("PGPConfig.num_samples must be >= num_modes")
        if self.route_conditioning not in ROUTE_CONDITIONING_MODES:
            raise ValueError(
                f"PGPConfig.route_conditioning must be one of {ROUTE_CONDITIONING_MODES}, "
                f"got {self.route_conditioning!r}"
            )
        if self.op_len != FUTURE_STEPS:
            raise ValueError(f"PGPConfig.op_len must be {FUTURE_STEPS} (the feature contract)")

    @classmethod
    def for_features(cls, feature_config: Any, **overrides: Any) -> PGPConfig:
        """Defaults with ``node_feat_size`` taken from a ``FeatureConfig`` (plus any field overrides)."""
        return cls(**{"node_feat_size": num_node_features(feature_config), **overrides})


@dataclass(frozen=True)
class PGPOutput:
    """Model output for a batch of B samples.

    Attributes:
        modes: (B, M, T, 2) [m] clustered mode trajectories (ego frame), sorted by probability (0 = best).
        probs: (B, M) mode probabilities (rank based, sum to 1, non-increasing).
        log_pi: (B, N, E+1) log-probabilities of every node's outgoing slots (terminal last; disallowed
            slots about -1e9).
        traversals: (B, K, H) int64 sampled node sequences (index >= N = goal state ``n + N``).
        samples: (B, K, T, 2) [m] raw sampled trajectories, or None when not requested.
        labels: (B, K) int64 mode index of every sample.
    """

    modes: torch.Tensor
    probs: torch.Tensor
    log_pi: torch.Tensor
    traversals: torch.Tensor
    samples: torch.Tensor | None
    labels: torch.Tensor


def _mlp(sizes: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.LeakyReLU())
    return nn.Sequential(*layers)


def _last_valid_index(valid: torch.Tensor) -> torch.Tensor:
    """(...,) index of the last True along the last dim (0 when none)."""
    steps = torch.arange(valid.shape[-1], device=valid.device)
    return torch.where(valid, steps, torch.zeros_like(steps)).amax(dim=-1)


class SequenceEncoder(nn.Module):
    """Linear + LeakyReLU per step, GRU, state at the last valid step (zeros where nothing is valid)."""

    def __init__(self, in_size: int, emb_size: int, hidden_size: int) -> None:
        super().__init__()
        self.emb = nn.Linear(in_size, emb_size)
        self.act = nn.LeakyReLU()
        self.gru = nn.GRU(emb_size, hidden_size, batch_first=True)
        self.hidden_size = hidden_size

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """x: (..., T, F), valid: (..., T) bool -> (..., hidden)."""
        lead = x.shape[:-2]
        t, f = x.shape[-2:]
        flat = (x * valid.unsqueeze(-1)).reshape(-1, t, f)
        flat_valid = valid.reshape(-1, t)
        if flat.shape[0] == 0:
            return x.new_zeros(*lead, self.hidden_size)
        out, _ = self.gru(self.act(self.emb(flat)))  # (M, T, H)
        idx = _last_valid_index(flat_valid)
        h = out[torch.arange(out.shape[0], device=x.device), idx]
        h = h * flat_valid.any(dim=-1, keepdim=True)
        return h.reshape(*lead, self.hidden_size)


class MaskedAttention(nn.Module):
    """Query/key/value Linear layers followed by ``nn.MultiheadAttention`` with a boolean *valid* mask.

    Rows with no valid key return zeros (instead of NaN).
    """

    def __init__(self, q_size: int, kv_size: int, embed: int, heads: int) -> None:
        super().__init__()
        self.q = nn.Linear(q_size, embed)
        self.k = nn.Linear(kv_size, embed)
        self.v = nn.Linear(kv_size, embed)
        self.mha = nn.MultiheadAttention(embed, heads, batch_first=True)
        self.heads = heads
        self.embed = embed

    def forward(self, query: torch.Tensor, kv: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """query (B, L, Dq), kv (B, S, Dk), valid (B, L, S) bool -> (B, L, embed)."""
        b, length = query.shape[:2]
        if kv.shape[1] == 0:
            return query.new_zeros(b, length, self.embed)
        has_any = valid.any(dim=-1, keepdim=True)  # (B, L, 1)
        allowed = valid | ~has_any  # rows without any valid key attend to all, then get zeroed
        mask = (~allowed).repeat_interleave(self.heads, dim=0)  # True = not allowed
        out, _ = self.mha(self.q(query), self.k(kv), self.v(kv), attn_mask=mask, need_weights=False)
        return out * has_any


class PGPEncoder(nn.Module):
    """Ego, lane-node and agent GRUs, agent->node attention, residual GAT layers (§2)."""

    def __init__(self, cfg: PGPConfig) -> None:
        super().__init__()
        self.target = SequenceEncoder(cfg.target_feat_size, cfg.emb_size, cfg.enc_size)
        self.node = SequenceEncoder(cfg.node_feat_size, cfg.emb_size, cfg.enc_size)
        self.agent = SequenceEncoder(cfg.agent_feat_size, cfg.emb_size, cfg.enc_size)
        self.agent_node_att = MaskedAttention(cfg.enc_size, cfg.enc_size, cfg.enc_size, 1)
        self.mix = nn.Sequential(nn.Linear(2 * cfg.enc_size, cfg.enc_size), nn.LeakyReLU())
        self.gat = nn.ModuleList(
            [MaskedAttention(cfg.enc_size, cfg.enc_size, cfg.enc_size, 1) for _ in range(cfg.num_gat_layers)]
        )

    @staticmethod
    def adjacency(batch: PGPBatch) -> torch.Tensor:
        """(B, N, N) bool: self loops + successor/proximal edges, symmetrised."""
        b, n = batch.node_valid.shape
        s_next = batch.s_next[..., :-1]
        et = batch.edge_type[..., :-1]
        real = ((et == EDGE_SUCCESSOR) | (et == EDGE_PROXIMAL)) & (s_next >= 0) & (s_next < n)
        idx = s_next.clamp(0, n - 1)
        adj = torch.zeros(b, n, n, device=s_next.device)
        adj.scatter_add_(2, idx, real.to(adj.dtype))
        a = adj > 0
        a = a | a.transpose(1, 2) | torch.eye(n, dtype=torch.bool, device=a.device).unsqueeze(0)
        return a

    def forward(self, batch: PGPBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns h_agent (B, enc) and node encodings (B, N, enc) (zeros for padded nodes)."""
        h_agent = self.target(batch.target_history, batch.target_history_valid)
        node_enc = self.node(batch.node_feats, batch.node_pose_valid)
        node_enc = node_enc * batch.node_valid.unsqueeze(-1)
        agent_enc = self.agent(batch.agent_feats, batch.agent_valid)
        agent_ok = batch.agent_valid.any(dim=-1)  # (B, V)
        att_valid = batch.agent_node_valid & agent_ok.unsqueeze(1) & batch.node_valid.unsqueeze(-1)
        att = self.agent_node_att(node_enc, agent_enc, att_valid)
        h = self.mix(torch.cat([node_enc, att], dim=-1))
        adj = self.adjacency(batch)
        for layer in self.gat:
            h = h + layer(h, h, adj)
        return h_agent, h * batch.node_valid.unsqueeze(-1)


def sinusoidal_table(length: int, channels: int, inv_freq: torch.Tensor) -> torch.Tensor:
    """(length, channels) interleaved sin/cos positional encoding (``torch_encodings`` layout)."""
    pos = torch.arange(length, dtype=inv_freq.dtype, device=inv_freq.device)
    ang = pos[:, None] * inv_freq[None, :]  # (L, C/2)
    return torch.stack([ang.sin(), ang.cos()], dim=-1).reshape(length, channels)


class PGPPolicy(nn.Module):
    """Edge and terminal MLPs and the (route-conditioned) masked softmax over each node's slots (§3.1)."""

    def __init__(self, cfg: PGPConfig) -> None:
        super().__init__()
        e = cfg.enc_size
        self.edge_mlp = _mlp((3 * e + 2, cfg.pi_h1_size, cfg.pi_h2_size, 1))
        self.terminal_mlp = _mlp((2 * e, cfg.pi_h1_size, cfg.pi_h2_size, 1))
        self.soft_beta: nn.Parameter | None = (
            nn.Parameter(torch.tensor(float(cfg.soft_mask_init))) if cfg.route_conditioning == "soft" else None
        )

    def allowed_slots(self, batch: PGPBatch, hard: bool) -> torch.Tensor:
        """(B, N, E+1) bool slots that may be taken (terminal always)."""
        n = batch.num_nodes
        et = batch.edge_type
        s_next = batch.s_next
        allowed = (et != 0) & (s_next >= 0) & (s_next < 2 * n)
        allowed[..., :-1] &= (et[..., :-1] == EDGE_SUCCESSOR) | (et[..., :-1] == EDGE_PROXIMAL)
        if hard:
            allowed = allowed & batch.edge_on_route
        allowed[..., -1] = True
        return allowed

    def forward(
        self, batch: PGPBatch, h_agent: torch.Tensor, node_enc: torch.Tensor, mode: str
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns (log_pi (B, N, E+1), allowed (B, N, E+1) bool) for the effective mode."""
        b, n, e1 = batch.s_next.shape
        d = node_enc.shape[-1]
        s_next = batch.s_next[..., :-1].clamp(0, n - 1)
        src = node_enc.unsqueeze(2).expand(b, n, e1 - 1, d)
        dst = torch.gather(node_enc, 1, s_next.reshape(b, -1, 1).expand(-1, -1, d)).reshape(b, n, e1 - 1, d)
        et = batch.edge_type[..., :-1]
        onehot = torch.stack([et == EDGE_SUCCESSOR, et == EDGE_PROXIMAL], dim=-1).to(node_enc.dtype)
        ha = h_agent[:, None, None, :].expand(b, n, e1 - 1, h_agent.shape[-1])
        edge_scores = self.edge_mlp(torch.cat([ha, src, dst, onehot], dim=-1)).squeeze(-1)
        term = self.terminal_mlp(torch.cat([h_agent[:, None, :].expand(b, n, -1), node_enc], dim=-1))
        scores = torch.cat([edge_scores, term], dim=-1)  # (B, N, E+1)
        if mode == "soft":
            if self.soft_beta is None:
                raise ValueError("route_conditioning 'soft' needs a model trained with the soft mask (no beta)")
            scores = scores + self.soft_beta * batch.edge_on_route.to(scores.dtype)
        allowed = self.allowed_slots(batch, hard=mode == "hard")
        log_pi = torch.log_softmax(scores.masked_fill(~allowed, NEG_FILL), dim=-1)
        return log_pi, allowed


def _inverse_cdf(cdf: torch.Tensor, last_pos: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """Sample one index per row of a (..., C) cumulative table; zero-probability slots are never chosen."""
    u = torch.rand(cdf.shape[:-1], generator=generator, device=cdf.device, dtype=cdf.dtype) * cdf[..., -1]
    idx = (cdf <= u.unsqueeze(-1)).sum(dim=-1)
    return torch.minimum(idx, last_pos)


def _last_positive(probs: torch.Tensor) -> torch.Tensor:
    return _last_valid_index(probs > 0)


def sample_traversals(
    log_pi: torch.Tensor,
    allowed: torch.Tensor,
    s_next: torch.Tensor,
    init_node: torch.Tensor,
    num_samples: int,
    horizon: int,
    generator: torch.Generator | None,
) -> torch.Tensor:
    """Sample (B, K, H) node sequences from the policy (no gradient).

    The state space is the N nodes plus N absorbing goal states ``n + N``; a node's terminal slot (last
    column) leads to its goal state. Start nodes come from ``init_node`` (B, N); disallowed slots have
    probability exactly 0 and are never taken.
    """
    with torch.no_grad():
        b, n, e1 = log_pi.shape
        probs = log_pi.exp() * allowed
        goal_probs = torch.zeros(b, n, e1, dtype=probs.dtype, device=probs.device)
        goal_probs[..., -1] = 1.0
        table_p = torch.cat([probs, goal_probs], dim=1)  # (B, 2N, E+1)
        nodes = torch.arange(n, device=s_next.device)
        nxt = s_next.clamp(0, 2 * n - 1).clone()
        nxt[..., -1] = nodes + n
        goal_next = (nodes + n)[None, :, None].expand(b, n, e1)
        table_n = torch.cat([nxt, goal_next], dim=1)  # (B, 2N, E+1)
        cdf = table_p.cumsum(dim=-1)
        last = _last_positive(table_p)

        init = init_node.clamp(min=0)
        init = torch.where(init.sum(dim=1, keepdim=True) > 0, init, nodes.new_ones(1).to(init.dtype))
        init_cdf = init.cumsum(dim=-1).unsqueeze(1).expand(b, num_samples, n)
        init_last = _last_positive(init).unsqueeze(1).expand(b, num_samples)
        cur = _inverse_cdf(init_cdf, init_last, generator)  # (B, K)
        out = [cur]
        for _ in range(horizon - 1):
            g_cdf = torch.gather(cdf, 1, cur.unsqueeze(-1).expand(-1, -1, e1))
            g_last = torch.gather(last, 1, cur)
            slot = _inverse_cdf(g_cdf, g_last, generator)
            row_next = torch.gather(table_n, 1, cur.unsqueeze(-1).expand(-1, -1, e1))
            cur = torch.gather(row_next, 2, slot.unsqueeze(-1)).squeeze(-1)
            out.append(cur)
        return torch.stack(out, dim=-1)


class TraversalEncoder(nn.Module):
    """Selective aggregation: attention of the ego query over the nodes of each traversal (§3.3)."""

    def __init__(self, cfg: PGPConfig) -> None:
        super().__init__()
        e, a = cfg.enc_size, cfg.agg_emb_size
        self.query_emb = nn.Linear(e, a)
        self.key_emb = nn.Linear(e, a)
        self.val_emb = nn.Linear(e, a)
        self.mha = nn.MultiheadAttention(a, cfg.agg_num_heads, batch_first=True)
        self.register_buffer("inv_freq", 1.0 / (10000.0 ** (torch.arange(0, e, 2, dtype=torch.float32) / e)))
        self.heads = cfg.agg_num_heads
        self.horizon = cfg.horizon

    def _projections(self) -> tuple[torch.Tensor, ...]:
        a = self.mha.embed_dim
        w = self.mha.in_proj_weight
        bias = self.mha.in_proj_bias
        assert w is not None and bias is not None
        return w[:a], w[a : 2 * a], w[2 * a :], bias[:a], bias[a : 2 * a], bias[2 * a :]

    def forward(self, h_agent: torch.Tensor, node_enc: torch.Tensor, traversals: torch.Tensor) -> torch.Tensor:
        """h_agent (B, e), node_enc (B, N, e), traversals (B, K, H) -> (B, K, agg_emb_size)."""
        b, n, e = node_enc.shape
        _, k, h = traversals.shape
        wq, wk, wv, bq, bk, bv = self._projections()
        a = self.mha.embed_dim
        heads = self.heads
        # Composite affine maps: in_proj(emb(x)) = (W_in W_emb) x + (W_in b_emb + b_in).
        mk = wk @ self.key_emb.weight
        ck = wk @ self.key_emb.bias + bk
        mv = wv @ self.val_emb.weight
        cv = wv @ self.val_emb.bias + bv
        hd = a // heads
        scale = 1.0 / math.sqrt(hd)
        q = (self.query_emb(h_agent) @ wq.T + bq).reshape(b, heads, hd)  # (B, Z, hd)
        pe_inv = self.inv_freq
        assert isinstance(pe_inv, torch.Tensor)
        pe = sinusoidal_table(h, e, pe_inv)  # (H, e)
        enc2 = torch.cat([node_enc, node_enc.new_zeros(b, n, e)], dim=1)  # goal states -> zero vectors
        # The query depends only on the batch element, so a traversal's logits are gathers of per-node and
        # per-position logits: q.(k_node + k_pe) = q.k_node + q.k_pe (no per-traversal key tensor).
        node_k = (enc2 @ mk.T + ck).reshape(b, 2 * n, heads, hd)
        node_logit = torch.einsum("bnzd,bzd->bnz", node_k, q).reshape(b * 2 * n, heads) * scale
        pe_logit = torch.einsum("tzd,bzd->btz", (pe @ mk.T).reshape(h, heads, hd), q) * scale  # (B, H, Z)
        node_v = (enc2 @ mv.T + cv).reshape(b * 2 * n, a)
        pe_v = (pe @ mv.T).reshape(h, heads, hd)

        # Batch-wide unique traversals (exact and deterministic).
        bidx = torch.arange(b, device=traversals.device)[:, None, None].expand(b, k, 1)
        uniq, inverse = unique_rows(torch.cat([bidx, traversals], dim=-1).reshape(b * k, h + 1))
        ub = uniq[:, 0]
        useq = uniq[:, 1:]  # (U, H)
        u = useq.shape[0]
        flat = ub[:, None] * (2 * n) + useq  # (U, H) rows of the per-node tables
        valid = useq < n
        valid[:, 0] = True  # the first position is always a real node
        logits = node_logit[flat] + pe_logit[ub]  # (U, H, Z)
        logits = logits.masked_fill(~valid[:, :, None], float("-inf"))
        w_att = torch.softmax(logits, dim=1)  # over the H positions
        vals = node_v[flat].reshape(u, h, heads, hd)
        ctx = (w_att.unsqueeze(-1) * vals).sum(dim=1) + torch.einsum("utz,tzd->uzd", w_att, pe_v)
        out = self.mha.out_proj(ctx.reshape(u, a))  # (U, a)
        return out[inverse].reshape(b, k, a)


def unique_rows(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Unique rows of a (M, L) int64 tensor in lexicographic order, and the (M,) inverse index.

    Same result as ``torch.unique(x, dim=0, return_inverse=True)`` but via L stable argsorts (a radix-style
    lexsort), which is much faster on CPU.
    """
    m = x.shape[0]
    order = torch.arange(m, device=x.device)
    for col in range(x.shape[1] - 1, -1, -1):
        order = order[torch.sort(x[order, col], stable=True).indices]
    xs = x[order]
    new = torch.ones(m, dtype=torch.bool, device=x.device)
    if m > 1:
        new[1:] = (xs[1:] != xs[:-1]).any(dim=1)
    group = new.cumsum(0) - 1
    inverse = torch.empty_like(group)
    inverse[order] = group
    return xs[new], inverse


class LVMDecoder(nn.Module):
    """Latent-variable decoder: [agg_enc, z] -> Linear -> LeakyReLU -> Linear -> (T, 2) per sample (§4)."""

    def __init__(self, cfg: PGPConfig) -> None:
        super().__init__()
        enc = cfg.agg_emb_size + cfg.enc_size
        self.lv_dim = cfg.lv_dim
        self.op_len = cfg.op_len
        self.hidden = nn.Linear(enc + cfg.lv_dim, cfg.dec_hidden_size)
        self.act = nn.LeakyReLU()
        self.out = nn.Linear(cfg.dec_hidden_size, 2 * cfg.op_len)

    def forward(self, agg_enc: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        b, k, _ = agg_enc.shape
        z = torch.randn(b, k, self.lv_dim, generator=generator, device=agg_enc.device, dtype=agg_enc.dtype)
        y = self.out(self.act(self.hidden(torch.cat([agg_enc, z], dim=-1))))
        return y.reshape(b, k, self.op_len, 2)


class PGPModel(nn.Module):
    """PGP / GC-PGP: ``encoder -> policy + traversal sampling + traversal encoder -> LVM + clustering``."""

    def __init__(self, cfg: PGPConfig) -> None:
        super().__init__()
        self.config = cfg
        self.encoder = PGPEncoder(cfg)
        self.policy = PGPPolicy(cfg)
        self.traversal_encoder = TraversalEncoder(cfg)
        self.decoder = LVMDecoder(cfg)

    def effective_mode(self, route_conditioning: str | None) -> str:
        """Mask actually applied now: 'none', 'hard' or 'soft' (``hard`` variant is unmasked in training)."""
        mode = self.config.route_conditioning if route_conditioning is None else route_conditioning
        if mode not in ROUTE_CONDITIONING_MODES:
            raise ValueError(f"route_conditioning must be one of {ROUTE_CONDITIONING_MODES}, got {mode!r}")
        if mode == "soft" and self.policy.soft_beta is None:
            raise ValueError("route_conditioning 'soft' needs a model trained with the soft mask (no beta)")
        if mode == "hard-train":
            return "hard"
        if mode == "hard":
            return "none" if self.training else "hard"
        return mode

    def forward(
        self,
        batch: PGPBatch,
        generator: torch.Generator | None = None,
        route_conditioning: str | None = None,
        num_samples: int | None = None,
        teacher_forcing: bool = False,
        return_samples: bool = False,
    ) -> PGPOutput:
        """Run the model.

        Args:
            batch: padded input batch.
            generator: RNG for traversal sampling, latent z and k-means init (``None``: torch's default
                generator, i.e. not reproducible; pass one for determinism).
            route_conditioning: override of ``config.route_conditioning`` (see :meth:`effective_mode`).
            num_samples: override K.
            teacher_forcing: use ``batch.node_seq_gt`` for all K traversals (pre-training).
            return_samples: keep the raw (B, K, T, 2) samples in the output.
        """
        cfg = self.config
        if batch.node_feats.shape[-1] != cfg.node_feat_size:
            raise ValueError(
                f"batch has {batch.node_feats.shape[-1]} node features, model expects {cfg.node_feat_size}"
            )
        if batch.target_history.shape[1] != HISTORY_STEPS:
            raise ValueError(f"batch history must have {HISTORY_STEPS} steps")
        k = cfg.num_samples if num_samples is None else int(num_samples)
        if k < cfg.num_modes:
            raise ValueError(f"num_samples ({k}) must be >= num_modes ({cfg.num_modes})")
        mode = self.effective_mode(route_conditioning)
        h_agent, node_enc = self.encoder(batch)
        log_pi, allowed = self.policy(batch, h_agent, node_enc, mode)
        if teacher_forcing:
            n = batch.num_nodes
            seq = batch.node_seq_gt[:, : cfg.horizon].clamp(0, 2 * n - 1)
            if seq.shape[1] < cfg.horizon:
                seq = torch.cat([seq, seq[:, -1:].expand(-1, cfg.horizon - seq.shape[1])], dim=1)
            traversals = seq.unsqueeze(1).expand(-1, k, -1)
        else:
            init = batch.init_node_on_route if mode == "hard" else batch.init_node
            init = init * batch.node_valid
            init = torch.where(init.sum(dim=1, keepdim=True) > 0, init, batch.init_node * batch.node_valid)
            traversals = sample_traversals(log_pi, allowed, batch.s_next, init, k, cfg.horizon, generator)
        att = self.traversal_encoder(h_agent, node_enc, traversals)
        agg_enc = torch.cat([att, h_agent.unsqueeze(1).expand(-1, k, -1)], dim=-1)
        samples = self.decoder(agg_enc, generator)
        clustered = cluster_modes(
            samples,
            cfg.num_modes,
            generator=generator,
            time_stride=cfg.cluster_time_stride,
            max_iter=cfg.kmeans_max_iter,
        )
        return PGPOutput(
            modes=clustered.modes,
            probs=clustered.probs,
            log_pi=log_pi,
            traversals=traversals,
            samples=samples if return_samples else None,
            labels=clustered.labels,
        )


def count_parameters(model: nn.Module) -> int:
    """Trainable parameter count."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
