"""Urban Driver network.

Network (:class:`UrbanDriverModel`, batched; no per-sample Python loop): Linear(8 -> d) point embedding
+ sinusoidal positional encoding over the point index; ``num_subgraph_layers`` PointNet layers (Linear(d -> d,
no bias) + LayerNorm + ReLU, masked max-pool over points, concatenation, Linear(2d -> d)); masked max-pool
-> one vector per polyline; L2-normalise x sqrt(d); a learnt type embedding (11 types) added to the keys;
one multi-head attention with the ego polyline as the only query over all valid polylines; MLP d -> h -> h
-> 48 (ReLU) -> 16 poses x (x, y, heading) at 0.5 s (8 s), x and y times a fixed ``xy_scale_m``. Only
polylines with a valid point are pushed through the subgraph, and ego/agents and map polylines are run
separately with the point axis trimmed to the last valid point, which changes nothing numerically (the
layers are point-wise except for the masked pools) but saves most of the padding work.

Parameter count P(d, h) = 13 d^2 + 33 d + d h + h^2 + 50 h + 48:

===================  =====  =====  ==========
preset               d      h      parameters
===================  =====  =====  ==========
urban-driver         256    1024   2,222,384   (the devkit's model)
urban-driver-520k    128    468      519,592
urban-driver-150k    64     256      150,128
===================  =====  =====  ==========
"""

from __future__ import annotations

import math

import torch
from torch import nn

from gcpgp_opt.predict.urban_driver.config import UrbanDriverConfig
from gcpgp_opt.predict.urban_driver.features import UrbanDriverBatch


def sinusoidal_encoding(num_positions: int, dim: int) -> torch.Tensor:
    """(num_positions, dim) transformer sinusoidal encoding (sin on even, cos on odd channels)."""
    pos = torch.arange(num_positions, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    pe = torch.zeros(num_positions, dim)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


class SubGraphLayer(nn.Module):
    """PointNet layer: Linear(d, d, no bias) + LayerNorm + ReLU, masked max-pool, concat, Linear(2d, d)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(dim, dim, bias=False), nn.LayerNorm(dim), nn.ReLU())
        self.linear_remove = nn.Linear(2 * dim, dim)

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """x: (M, N, d), valid: (M, N) bool with >= 1 valid point per row -> (M, N, d)."""
        x = self.mlp(x)
        pooled = x.masked_fill(~valid[..., None], float("-inf")).amax(dim=1, keepdim=True)
        return self.linear_remove(torch.cat([x, pooled.expand_as(x)], dim=-1))


class LocalSubGraph(nn.Module):
    """Point embedding + positional encoding + PointNet layers + masked max-pool: (M, N, F) -> (M, d)."""

    pos_enc: torch.Tensor

    def __init__(self, cfg: UrbanDriverConfig, max_points: int = 64) -> None:
        super().__init__()
        self.embed = nn.Linear(cfg.feature_dim, cfg.embedding_dim)
        self.layers = nn.ModuleList(SubGraphLayer(cfg.embedding_dim) for _ in range(cfg.num_subgraph_layers))
        self.register_buffer("pos_enc", sinusoidal_encoding(max_points, cfg.embedding_dim), persistent=False)

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        n = x.shape[1]
        if n > self.pos_enc.shape[0]:
            raise ValueError(f"polylines have {n} points, the encoding supports {self.pos_enc.shape[0]}")
        h = self.embed(x) + self.pos_enc[:n]
        for layer in self.layers:
            h = layer(h, valid)
        return h.masked_fill(~valid[..., None], float("-inf")).amax(dim=1)


class UrbanDriverModel(nn.Module):
    """The Urban Driver open-loop network (module docstring); ``forward`` returns (B, 16, 3) x, y, heading."""

    out_scale: torch.Tensor

    def __init__(self, config: UrbanDriverConfig) -> None:
        super().__init__()
        self.config = config
        d, h = config.embedding_dim, config.mlp_hidden
        self.subgraph = LocalSubGraph(config)
        self.type_embedding = nn.Embedding(config.num_types, d)
        self.attention = nn.MultiheadAttention(d, config.num_heads, dropout=config.dropout, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(d, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, 3 * config.num_future_poses)
        )
        scale = torch.tensor([config.xy_scale_m, config.xy_scale_m, 1.0])
        self.register_buffer("out_scale", scale, persistent=False)

    def _encode(self, x: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, P, N, F), (B, P, N) -> (B, P, d) polyline embeddings (0 for empty ones), (B, P) validity."""
        b, p, n, f = x.shape
        d = self.config.embedding_dim
        poly_valid = valid.any(dim=-1)
        out = x.new_zeros(b * p, d)
        idx = torch.nonzero(poly_valid.reshape(-1), as_tuple=True)[0]
        if idx.numel():
            pv = valid.reshape(b * p, n)[idx]
            last = int(torch.nonzero(pv.any(dim=0), as_tuple=True)[0].max()) + 1  # trim trailing padding
            emb = self.subgraph(x.reshape(b * p, n, f)[idx, :last], pv[:, :last])
            out = out.index_copy(0, idx, emb)
        return out.reshape(b, p, d), poly_valid

    def forward(self, batch: UrbanDriverBatch) -> torch.Tensor:
        b = batch.batch_size
        cfg = self.config
        # ego + agents (few points) and map polylines (20 points) are encoded separately: same weights
        ego_ag = torch.cat([batch.ego[:, None], batch.agents], dim=1)
        ego_ag_valid = torch.cat([batch.ego_valid[:, None], batch.agents_valid], dim=1)
        e1, v1 = self._encode(ego_ag, ego_ag_valid)
        e2, v2 = self._encode(batch.map, batch.map_valid)
        emb = torch.cat([e1, e2], dim=1)
        poly_valid = torch.cat([v1, v2], dim=1)
        emb = nn.functional.normalize(emb, dim=-1) * math.sqrt(cfg.embedding_dim)
        keys = emb + self.type_embedding(batch.types)[None]
        att, _ = self.attention(emb[:, :1], keys, emb, key_padding_mask=~poly_valid, need_weights=False)
        out = self.head(att[:, 0]).reshape(b, cfg.num_future_poses, 3)
        return out * self.out_scale


def build_model(config: UrbanDriverConfig) -> UrbanDriverModel:
    """A model with PyTorch's default initialisation, built without advancing the global RNG (forked)."""
    with torch.random.fork_rng(devices=[]):
        return UrbanDriverModel(config)


def count_parameters(model: nn.Module) -> int:
    """Trainable parameters."""
    return int(sum(p.numel() for p in model.parameters() if p.requires_grad))


def init_model(config: UrbanDriverConfig, generator: torch.Generator) -> UrbanDriverModel:
    """A freshly initialised model whose weights depend only on ``generator`` (global RNG untouched).

    Linear / attention weights: PyTorch's default-style uniform(+-1/sqrt(fan_in)) (attention in-projection
    xavier-uniform), biases 0, LayerNorm 1/0, type embedding N(0, 1).
    """
    model = build_model(config)
    with torch.no_grad():
        for mod in model.modules():
            if isinstance(mod, nn.Linear):
                bound = 1.0 / math.sqrt(mod.in_features)
                mod.weight.uniform_(-bound, bound, generator=generator)
                if mod.bias is not None:
                    mod.bias.zero_()
            elif isinstance(mod, nn.LayerNorm):
                mod.weight.fill_(1.0)
                mod.bias.zero_()
            elif isinstance(mod, nn.Embedding):
                mod.weight.normal_(0.0, 1.0, generator=generator)
            elif isinstance(mod, nn.MultiheadAttention):
                w = mod.in_proj_weight
                bound = math.sqrt(6.0 / (w.shape[1] + w.shape[0] // 3))
                w.uniform_(-bound, bound, generator=generator)
                if mod.in_proj_bias is not None:
                    mod.in_proj_bias.zero_()
    return model
