"""The tensor contract between the PGP feature builder and the PGP model.

Frame: the ego rear-axle frame at the planning time (x forward, y left, heading 0 = ego heading) [m, rad].
Extent (GC-PGP on nuPlan): x in [-20, 80] m, y in [-50, 50] m.

One sample (:class:`PGPSample`, numpy, unpadded: its own node/edge/agent counts) is built per planning step;
:func:`gcpgp_opt.predict.features.collate` pads a list of samples **per batch** into a :class:`PGPBatch`
(torch), remapping terminal / goal indices ``n + N_sample`` to ``n + N_batch``.

Shapes (sample): N nodes, P = 20 poses per node, F node features, E non-terminal edge slots per node,
V agents, H = 6 history steps (5 past at 0.2 s + present), 16 future points (0.5 s .. 8 s).

Node features F = 7 (+1 red light) (+1 on-route flag for the ``node-features`` variant):
x, y, heading, stop-line flag, crosswalk flag, carpark flag, no-successor ("boundary") flag, [red-light],
[on-route]. Edge types: 0 none, 1 successor, 2 proximal, 3 terminal (always the last column).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

NUM_POSES_PER_NODE = 20
HISTORY_STEPS = 6
FUTURE_STEPS = 16
EDGE_NONE, EDGE_SUCCESSOR, EDGE_PROXIMAL, EDGE_TERMINAL = 0, 1, 2, 3


@dataclass(frozen=True)
class PGPSample:
    """One planning-step sample (numpy, unpadded).

    Attributes:
        target_history: (H, 5) ego history (x, y, v [m/s], a [m/s^2], yaw rate [rad/s]), oldest first,
            the last row is the present at the origin.
        target_history_valid: (H,) bool.
        node_feats: (N, P, F) float32.
        node_pose_valid: (N, P) bool.
        agent_feats: (V, H, 6) float32: x, y, v, a, yaw rate, type flag (0 vehicle, 1 VRU).
        agent_valid: (V, H) bool.
        agent_node_valid: (N, V) bool, True where the agent's current position is within 10 m of the node.
        s_next: (N, E+1) int64 destination node index; terminal column = n + N.
        edge_type: (N, E+1) int64.
        edge_on_route: (N, E+1) bool: destination node on route (terminal column True).
        node_on_route: (N,) bool.
        init_node: (N,) float32, PGP start distribution (sums to 1).
        init_node_on_route: (N,) float32, GC-PGP start distribution restricted to on-route nodes (sums to 1).
        node_lane_ids: N lane ids (for debugging and route filters; not collated into tensors).
        future_xy: (16, 2) float32 ground-truth future (training only; zeros at inference).
        future_valid: (16,) bool.
        evf_gt: (N, E+1) bool visited edges of the route-restricted GT traversal (training only).
        node_seq_gt: (16,) int64 GT node sequence, padded with the goal index last + N (training only).
    """

    target_history: np.ndarray
    target_history_valid: np.ndarray
    node_feats: np.ndarray
    node_pose_valid: np.ndarray
    agent_feats: np.ndarray
    agent_valid: np.ndarray
    agent_node_valid: np.ndarray
    s_next: np.ndarray
    edge_type: np.ndarray
    edge_on_route: np.ndarray
    node_on_route: np.ndarray
    init_node: np.ndarray
    init_node_on_route: np.ndarray
    node_lane_ids: tuple[str, ...]
    future_xy: np.ndarray
    future_valid: np.ndarray
    evf_gt: np.ndarray
    node_seq_gt: np.ndarray

    def __post_init__(self) -> None:
        n = self.node_feats.shape[0]
        v = self.agent_feats.shape[0]
        e1 = self.s_next.shape[1] if self.s_next.ndim == 2 else -1
        checks = {
            "target_history": (HISTORY_STEPS, 5),
            "target_history_valid": (HISTORY_STEPS,),
            "node_pose_valid": (n, NUM_POSES_PER_NODE),
            "agent_valid": (v, HISTORY_STEPS),
            "agent_node_valid": (n, v),
            "s_next": (n, e1),
            "edge_type": (n, e1),
            "edge_on_route": (n, e1),
            "node_on_route": (n,),
            "init_node": (n,),
            "init_node_on_route": (n,),
            "future_xy": (FUTURE_STEPS, 2),
            "future_valid": (FUTURE_STEPS,),
            "evf_gt": (n, e1),
            "node_seq_gt": (FUTURE_STEPS,),
        }
        for name, shape in checks.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"PGPSample.{name}: expected {shape}, got {getattr(self, name).shape}")
        if n < 1:
            raise ValueError("PGPSample needs at least one node")
        if self.node_feats.shape[1] != NUM_POSES_PER_NODE:
            raise ValueError("node_feats must be (N, 20, F)")
        if len(self.node_lane_ids) != n:
            raise ValueError("node_lane_ids must have one entry per node")
        for name in ("init_node", "init_node_on_route"):
            if not np.isclose(float(getattr(self, name).sum()), 1.0, atol=1e-4):
                raise ValueError(f"PGPSample.{name} must sum to 1")


@dataclass(frozen=True)
class PGPBatch:
    """A padded batch (torch). B samples, N = max nodes in the batch, E+1 = max edge slots, V = max agents.

    Attributes mirror :class:`PGPSample` with a leading batch dimension, plus ``node_valid`` (B, N) bool.
    Padded nodes have no valid poses, no edges except a self-terminal slot (so softmax rows stay finite),
    zero init probability. Padded agents are invalid at every step.
    """

    target_history: torch.Tensor  # (B, H, 5) float32
    target_history_valid: torch.Tensor  # (B, H) bool
    node_feats: torch.Tensor  # (B, N, P, F) float32
    node_pose_valid: torch.Tensor  # (B, N, P) bool
    node_valid: torch.Tensor  # (B, N) bool
    agent_feats: torch.Tensor  # (B, V, H, 6) float32
    agent_valid: torch.Tensor  # (B, V, H) bool
    agent_node_valid: torch.Tensor  # (B, N, V) bool
    s_next: torch.Tensor  # (B, N, E+1) int64
    edge_type: torch.Tensor  # (B, N, E+1) int64
    edge_on_route: torch.Tensor  # (B, N, E+1) bool
    node_on_route: torch.Tensor  # (B, N) bool
    init_node: torch.Tensor  # (B, N) float32
    init_node_on_route: torch.Tensor  # (B, N) float32
    future_xy: torch.Tensor  # (B, 16, 2) float32
    future_valid: torch.Tensor  # (B, 16) bool
    evf_gt: torch.Tensor  # (B, N, E+1) bool
    node_seq_gt: torch.Tensor  # (B, 16) int64

    @property
    def batch_size(self) -> int:
        return int(self.node_feats.shape[0])

    @property
    def num_nodes(self) -> int:
        return int(self.node_feats.shape[1])

    def to(self, device: torch.device | str) -> PGPBatch:
        return PGPBatch(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})
