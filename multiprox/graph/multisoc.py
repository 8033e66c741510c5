"""MultiSoc: heterogeneous-graph policy (Wang et al., MultiSoc), plain torch.

Nodes, in this order: the ego robot, the other robots (R), the detected humans (H); L = 1 + R + H.
Node features (NODE_DIM = 16), all in the ego frame::

    [x, y, vx, vy, is_ego, is_robot, is_human, gx_r, gy_r, |g_r|, radius, v_pref, cos th, sin th,
     px, py]

humans have zero velocity (they are observed by position only); the last nine (the ego's goal,
body and pose block) are zero except on the ego node. A node exists when it is the ego or is
detected/visible (``robot_mask`` / ``human_mask``); edges only join existing nodes.

    node MLP (16 -> node_hidden -> node_embed)
    edge selector: K-head dot-product scores q_i . k_j over existing pairs j != i, Gumbel-softmax
        over j at temperature tau (annealed tau_start -> tau_end by set_progress; in eval mode no
        noise: plain softmax at the same tau), averaged over heads -> sparse soft adjacency A
    crowd coordinator: masked multi-head GAT (Velickovic et al.) whose attention is re-weighted by
        A plus self-loops: w_ij = A'_ij exp(e_ij) / sum_k A'_ik exp(e_ik), A' = A + I
    ego node output (gat_dim) -> GRU -> actor / critic heads

With one GAT layer only the ego's row of the graph affects the output, so only that row is
computed (identical result, L times less work).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import torch
from torch import nn
from torch.nn import functional as F

from .attention import masked_softmax
from .common import (
    EGO_COS,
    EGO_GXR,
    EGO_GYR,
    EGO_PX,
    EGO_PY,
    EGO_RADIUS,
    EGO_SIN,
    EGO_VPREF,
    EGO_VXR,
    EGO_VYR,
    ROBOT_DIM,
    RecurrentGraphPolicy,
    check_obs,
    masked_entities,
    mlp,
)

NODE_DIM = 16
TYPE_EGO, TYPE_ROBOT, TYPE_HUMAN = 4, 5, 6


def build_nodes(obs: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Observation dict -> node features ``(M, L, NODE_DIM)`` and node mask ``(M, L)`` bool."""
    ego = obs["ego"]
    m = ego.shape[0]
    dtype, device = ego.dtype, ego.device
    hmask = obs["human_mask"].to(torch.bool)
    humans = masked_entities(obs["humans"], hmask)
    if "robots" in obs:
        rmask = obs["robot_mask"].to(torch.bool)
        robots = masked_entities(obs["robots"], rmask)
    else:
        rmask = torch.zeros(m, 0, dtype=torch.bool, device=device)
        robots = torch.zeros(m, 0, ROBOT_DIM, dtype=dtype, device=device)
    r, h = robots.shape[1], humans.shape[1]

    g = ego[:, [EGO_GXR, EGO_GYR]]
    goal_block = torch.cat([g, torch.sqrt((g * g).sum(-1, keepdim=True)),
                            ego[:, [EGO_RADIUS, EGO_VPREF, EGO_COS, EGO_SIN, EGO_PX, EGO_PY]]], -1)
    zeros2 = torch.zeros(m, 2, dtype=dtype, device=device)
    onehot = torch.zeros(m, 3, dtype=dtype, device=device)
    onehot[:, 0] = 1.0
    ego_node = torch.cat([zeros2, ego[:, [EGO_VXR, EGO_VYR]], onehot, goal_block], -1)

    rest = NODE_DIM - 4 - 3
    rob_type = torch.zeros(m, r, 3, dtype=dtype, device=device)
    rob_type[..., 1] = 1.0
    rob_nodes = torch.cat([robots, rob_type,
                           torch.zeros(m, r, rest, dtype=dtype, device=device)], -1)
    hum_type = torch.zeros(m, h, 3, dtype=dtype, device=device)
    hum_type[..., 2] = 1.0
    hum_nodes = torch.cat([humans, torch.zeros(m, h, 2, dtype=dtype, device=device), hum_type,
                           torch.zeros(m, h, rest, dtype=dtype, device=device)], -1)
    nodes = torch.cat([ego_node.unsqueeze(1), rob_nodes, hum_nodes], 1)
    # Zero the type one-hot of absent nodes as well, so padding carries no information at all.
    mask = torch.cat([torch.ones(m, 1, dtype=torch.bool, device=device), rmask, hmask], 1)
    nodes = masked_entities(nodes, mask)
    return nodes, mask


def gumbel_like(x: torch.Tensor) -> torch.Tensor:
    """Standard Gumbel(0, 1) noise, as ``torch.nn.functional.gumbel_softmax`` draws it."""
    return -torch.empty_like(x).exponential_().log()


class EdgeSelector(nn.Module):
    """K-head attention scores over node pairs -> Gumbel-softmax sparse soft adjacency."""

    def __init__(self, embed_dim: int, out_dim: int, num_heads: int):
        super().__init__()
        if out_dim % num_heads != 0:
            raise ValueError(f"edge selector out_dim ({out_dim}) must be divisible by its "
                             f"number of heads ({num_heads})")
        self.num_heads, self.head_dim = num_heads, out_dim // num_heads
        self.q = nn.Linear(embed_dim, out_dim)
        self.k = nn.Linear(embed_dim, out_dim)

    def forward(self, e_rows: torch.Tensor, e: torch.Tensor, edge_mask: torch.Tensor,
                temperature: float | torch.Tensor, noise: bool) -> torch.Tensor:
        """``e_rows (M, Lr, E)`` query nodes, ``e (M, L, E)`` all nodes, ``edge_mask (M, Lr, L)``.

        Returns the adjacency ``(M, Lr, L)``: each row sums to 1 over its allowed edges (0 when
        it has none), the mean over heads of near-one-hot Gumbel-softmax samples.
        """
        m, lr, _ = e_rows.shape
        l = e.shape[1]
        q = self.q(e_rows).view(m, lr, self.num_heads, self.head_dim).transpose(1, 2)
        k = self.k(e).view(m, l, self.num_heads, self.head_dim).transpose(1, 2)
        scores = torch.matmul(q, k.transpose(-2, -1)) / math.sqrt(self.head_dim)  # (M, K, Lr, L)
        if noise:
            scores = scores + gumbel_like(scores)
        adj = masked_softmax(scores / temperature, edge_mask.unsqueeze(1), dim=-1)
        return adj.mean(dim=1)


class GraphAttentionLayer(nn.Module):
    """Masked multi-head GAT layer (Velickovic et al. 2018) re-weighted by a soft adjacency."""

    def __init__(self, in_dim: int, out_dim: int, num_heads: int, negative_slope: float = 0.2):
        super().__init__()
        if out_dim % num_heads != 0:
            raise ValueError(f"GAT out_dim ({out_dim}) must be divisible by "
                             f"gat_heads ({num_heads})")
        self.num_heads, self.head_dim = num_heads, out_dim // num_heads
        self.lin = nn.Linear(in_dim, out_dim, bias=False)
        self.att_src = nn.Parameter(torch.empty(num_heads, self.head_dim))
        self.att_dst = nn.Parameter(torch.empty(num_heads, self.head_dim))
        self.bias = nn.Parameter(torch.zeros(out_dim))
        self.negative_slope = negative_slope
        nn.init.xavier_uniform_(self.lin.weight)
        nn.init.xavier_uniform_(self.att_src)
        nn.init.xavier_uniform_(self.att_dst)

    def forward(self, x: torch.Tensor, rows: slice, adj: torch.Tensor,
                edge_mask: torch.Tensor) -> torch.Tensor:
        """``x (M, L, in)``; ``rows`` selects the query nodes (Lr of them); ``adj`` and
        ``edge_mask`` are ``(M, Lr, L)`` and must already contain the self-loops.

        Returns ``(M, Lr, out_dim)``.
        """
        m, l, _ = x.shape
        wh = self.lin(x).view(m, l, self.num_heads, self.head_dim)             # (M, L, G, d)
        a_src = (wh * self.att_src).sum(-1)                                      # (M, L, G)
        a_dst = (wh[:, rows] * self.att_dst).sum(-1)                             # (M, Lr, G)
        logits = F.leaky_relu(a_dst.unsqueeze(2) + a_src.unsqueeze(1), self.negative_slope)
        p = masked_softmax(logits, edge_mask.unsqueeze(-1), dim=2)               # (M, Lr, L, G)
        w = p * adj.unsqueeze(-1)
        w = w / w.sum(dim=2, keepdim=True).clamp_min(1e-12)
        out = torch.einsum("mrlg,mlgd->mrgd", w, wh)
        return out.reshape(m, out.shape[1], -1) + self.bias


class MultiSoc(RecurrentGraphPolicy):
    name = "multisoc"
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        # MultiSoc (M) sizes.
        "paper": {
            "node_hidden": 128,     # node MLP 16 -> 128 -> 512 ((M): 14 -> 128 -> 512)
            "node_embed": 512,
            "es_heads": 4,          # edge selector heads K
            "es_dim": 256,          # edge selector q/k width
            "gat_heads": 8,
            "gat_dim": 256,
            "gat_layers": 1,
            "tau_start": 0.05,      # Gumbel-softmax temperature at progress 0 ...
            "tau_end": 0.03,        # ... and at progress 1 (linear in between)
            "gumbel_noise": True,   # sample Gumbel noise in train mode
            "hidden_size": 128,
            "head_hidden": 256,
            "head_layers": 2,
        },
        "small": {
            "node_hidden": 64,
            "node_embed": 64,
            "es_heads": 4,
            "es_dim": 64,
            "gat_heads": 4,
            "gat_dim": 64,
            "gat_layers": 1,
            "tau_start": 0.05,
            "tau_end": 0.03,
            "gumbel_noise": True,
            "hidden_size": 64,
            "head_hidden": 64,
            "head_layers": 2,
        },
    }

    def _build_encoder(self, sizes: dict[str, Any]) -> int:
        emb, gat_dim = int(sizes["node_embed"]), int(sizes["gat_dim"])
        self.gat_layers = int(sizes["gat_layers"])
        if self.gat_layers < 1:
            raise ValueError("gat_layers must be >= 1")
        self.node_mlp = mlp([NODE_DIM, int(sizes["node_hidden"]), emb])
        self.edge_selector = EdgeSelector(emb, int(sizes["es_dim"]), int(sizes["es_heads"]))
        self.gat = nn.ModuleList(
            GraphAttentionLayer(emb if i == 0 else gat_dim, gat_dim, int(sizes["gat_heads"]))
            for i in range(self.gat_layers))
        self.tau_start, self.tau_end = float(sizes["tau_start"]), float(sizes["tau_end"])
        self.gumbel_noise = bool(sizes["gumbel_noise"])
        self.register_buffer("progress", torch.zeros(()))
        return gat_dim

    @property
    def temperature(self) -> float:
        """Current Gumbel-softmax temperature."""
        return float(self._temperature())

    def _temperature(self) -> torch.Tensor:
        # a tensor, so that the forward pass never synchronises with an accelerator
        return self.tau_start + (self.tau_end - self.tau_start) * self.progress

    def set_progress(self, frac: float) -> None:
        """Anneal the Gumbel temperature linearly from tau_start (0) to tau_end (1)."""
        self.progress.fill_(min(max(float(frac), 0.0), 1.0))

    def graph(self, obs: Mapping[str, torch.Tensor]):
        """Nodes ``(M, L, NODE_DIM)``, node mask ``(M, L)`` and the ego's adjacency row
        ``(M, L)`` (the edge selector's output, before self-loops) -- for inspection and plots."""
        with torch.no_grad():
            nodes, mask = build_nodes(obs)
            _, adj = self._encode_nodes(nodes, mask)
        return nodes, mask, adj[:, 0]

    def encode(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        check_obs(obs)
        nodes, mask = build_nodes(obs)
        out, _ = self._encode_nodes(nodes, mask)
        return out[:, 0]

    def _encode_nodes(self, nodes: torch.Tensor, mask: torch.Tensor):
        _m, l, _ = nodes.shape
        e = self.node_mlp(nodes)                                                 # (M, L, E)
        # Only the ego's row matters for a single layer; deeper stacks need the full graph.
        rows = slice(0, l) if self.gat_layers > 1 else slice(0, 1)
        lr = rows.stop - rows.start
        eye = torch.zeros(lr, l, dtype=torch.bool, device=nodes.device)
        eye[torch.arange(lr), torch.arange(lr)] = True
        pair = mask[:, rows].unsqueeze(2) & mask.unsqueeze(1)                    # (M, Lr, L)
        noise = self.training and self.gumbel_noise
        adj = self.edge_selector(e[:, rows], e, pair & ~eye, self._temperature(), noise)
        adj_loops = adj + eye.to(adj.dtype)
        x = e
        for i, layer in enumerate(self.gat):
            last = i == self.gat_layers - 1
            rows_i = slice(0, 1) if last else slice(0, l)
            x = F.elu(layer(x, rows_i, adj_loops[:, rows_i], pair[:, rows_i]))
        return x, adj
