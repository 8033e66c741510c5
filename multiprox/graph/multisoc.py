"""MultiSoc: heterogeneous-graph policy (Matignon et al., MultiSoc), plain torch.

Written from what the authors' public code (``laetitiamatignon/MultiCrowd-aamas``, the ``GHR``
network: ``GHR.py``, ``LC.py``, ``edge_selector.py``, ``gat.py``, ``gumbel_softmax.py``) does.

Nodes, in this order: the ego robot, the other robots (R), the detected humans (H); L = 1 + R + H.
Node features (NODE_DIM = 16), all in the ego frame::

    [x, y, vx, vy, is_ego, is_robot, is_human, gx_r, gy_r, |g_r|, radius, v_pref, cos th, sin th,
     px, py]

humans have zero velocity (they are observed by position only); the last nine (the ego's goal,
body and pose block) are zero except on the ego node. A node exists when it is the ego or is
detected/visible (``robot_mask`` / ``human_mask``). Edges join existing nodes; a node has no
self-edge except the robots (as in the authors' visibility matrix).

Two hops, so relations between humans reach the robot::

    hop 1, edge selector: node MLP (16 -> es_hidden -> es_embed, ReLU) -> K-head scaled
        dot-product self-attention over all existing node pairs -> outputs
        X1 = dense(concat heads) (es_out) for every node, and the attention probabilities P
        (M, K, L, L)
    edge sampling (ego row): per head, a categorical over the ego's allowed edges with logits
        edge_logit_scale * P, sampled by Gumbel-softmax at temperature tau (annealed
        tau_start -> tau_end by set_progress); the K samples are summed (S, 0..K per edge)
    hop 2, graph attention: hard mask S >= mask_threshold (0.1); node MLP (es_out -> gat_hidden ->
        gat_embed, ReLU) on X1, then multi-head attention (gat_heads) from the ego over the kept
        edges, dense -> ego context (gat_embed). The selected edges are a mask only (the authors'
        masked_fill at 0.1): no gradient flows through the sampling.
    robot path: ego features (12) -> robot MLP (robot_embed, ReLU) -> linear (gru_embed, ReLU),
        beside the context -> linear (gru_embed, ReLU); the two are concatenated into the GRU
        (hidden_size) -> actor / critic heads.

Gumbel noise. In train mode the edge sampling draws Gumbel noise (``gumbel_noise``). To keep the
PPO ratio exact at theta = theta_old, the noise can be passed in: :meth:`draw_extras` draws it
(``obs["gumbel"]``, (M, K, L)); :class:`multiprox.mappo.policy.Policy` stores it with the
observation, so the update re-uses the rollout's noise. In eval mode no noise is drawn (each head
takes the argmax-like softmax at tau): evaluation is deterministic.

Differences from the authors' code are listed in docs/networks.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import torch
from torch import nn
from torch.nn import functional as F

from .attention import masked_softmax
from .segment_attention import segment_graph_attention, segment_rows_attention
from .segment_attention import usable as segment_usable
from .common import (
    EGO_COS,
    EGO_DIM,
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
    Packing,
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
    goal_block = torch.cat(
        [
            g,
            torch.sqrt((g * g).sum(-1, keepdim=True)),
            ego[:, [EGO_RADIUS, EGO_VPREF, EGO_COS, EGO_SIN, EGO_PX, EGO_PY]],
        ],
        -1,
    )
    zeros2 = torch.zeros(m, 2, dtype=dtype, device=device)
    onehot = torch.zeros(m, 3, dtype=dtype, device=device)
    onehot[:, 0] = 1.0
    ego_node = torch.cat([zeros2, ego[:, [EGO_VXR, EGO_VYR]], onehot, goal_block], -1)

    rest = NODE_DIM - 4 - 3
    rob_type = torch.zeros(m, r, 3, dtype=dtype, device=device)
    rob_type[..., 1] = 1.0
    rob_nodes = torch.cat([robots, rob_type, torch.zeros(m, r, rest, dtype=dtype, device=device)], -1)
    hum_type = torch.zeros(m, h, 3, dtype=dtype, device=device)
    hum_type[..., 2] = 1.0
    hum_nodes = torch.cat(
        [
            humans,
            torch.zeros(m, h, 2, dtype=dtype, device=device),
            hum_type,
            torch.zeros(m, h, rest, dtype=dtype, device=device),
        ],
        -1,
    )
    nodes = torch.cat([ego_node.unsqueeze(1), rob_nodes, hum_nodes], 1)
    # Zero the type one-hot of absent nodes as well, so padding carries no information at all.
    mask = torch.cat([torch.ones(m, 1, dtype=torch.bool, device=device), rmask, hmask], 1)
    nodes = masked_entities(nodes, mask)
    return nodes, mask


def gumbel_like(x: torch.Tensor) -> torch.Tensor:
    """Standard Gumbel(0, 1) noise, as ``torch.nn.functional.gumbel_softmax`` draws it."""
    return -torch.empty_like(x).exponential_().log()


def _heads(x: torch.Tensor, num_heads: int) -> torch.Tensor:
    """(M, L, H*d) -> (M, H, L, d)."""
    m, n, _ = x.shape
    return x.view(m, n, num_heads, -1).transpose(1, 2)


class _AttentionBlock(nn.Module):
    """Node MLP (in -> hidden -> embed, ReLU) -> q, k, v (embed) -> heads -> dense (embed -> out):
    the layout of both of the authors' attention modules."""

    def __init__(self, in_dim: int, hidden: int, embed_dim: int, out_dim: int, num_heads: int, what: str):
        super().__init__()
        if embed_dim % num_heads != 0:
            raise ValueError(f"{what} ({embed_dim}) must be divisible by its number of heads ({num_heads})")
        self.num_heads = num_heads
        self.embed = mlp([in_dim, hidden, embed_dim])
        self.q = nn.Linear(embed_dim, embed_dim)
        self.k = nn.Linear(embed_dim, embed_dim)
        self.v = nn.Linear(embed_dim, embed_dim)
        self.dense = nn.Linear(embed_dim, out_dim)


class EdgeSelector(_AttentionBlock):
    """Hop 1: K-head self-attention over the node graph; returns every node's output and the
    attention probabilities (the authors' ``edge_selector``)."""

    def __init__(self, in_dim: int, hidden: int, embed_dim: int, out_dim: int, num_heads: int):
        super().__init__(in_dim, hidden, embed_dim, out_dim, num_heads, "edge selector es_embed")

    def forward(self, nodes: torch.Tensor, edge_mask: torch.Tensor):
        """``nodes (M, L, in)``, ``edge_mask (M, L, L)`` -> outputs ``(M, L, out)``, probabilities
        ``(M, K, L, L)`` (rows without an allowed edge are all zero)."""
        e = self.embed(nodes)
        q, k, v = (_heads(f(e), self.num_heads) for f in (self.q, self.k, self.v))
        scores = torch.matmul(q, k.transpose(-2, -1)) / math.sqrt(q.shape[-1])
        p = masked_softmax(scores, edge_mask.unsqueeze(1), dim=-1)
        ctx = torch.matmul(p, v).transpose(1, 2).reshape(e.shape)
        return self.dense(ctx), p

    def forward_packed(self, nodes: torch.Tensor, edge_mask: torch.Tensor, packing: Packing):
        """:meth:`forward` on the present nodes only: ``nodes (n, in)`` flat (a
        :class:`Packing`), ``edge_mask (M, W, W)`` on the packed layout -> flat outputs
        ``(n, out)`` and the probabilities ``(M, K, W, W)``."""
        e = self.embed(nodes)
        qkv = packing.pad(torch.cat([self.q(e), self.k(e), self.v(e)], -1))  # (M, W, 3E)
        m, w, _ = qkv.shape
        q, k, v = qkv.reshape(m, w, 3, self.num_heads, -1).permute(2, 0, 3, 1, 4).unbind(0)
        scores = torch.matmul(q, k.transpose(-2, -1)) / math.sqrt(q.shape[-1])
        p = masked_softmax(scores, edge_mask.unsqueeze(1), dim=-1)
        ctx = torch.matmul(p, v).transpose(1, 2).reshape(m, w, -1)
        return self.dense(packing.unpad(ctx)), p

    def forward_segments(self, nodes: torch.Tensor, packing: Packing, self_ok: torch.Tensor):
        """:meth:`forward_packed` for the update (grad enabled, float32 on the CPU), for the ego's
        queries only: the attention on the flat nodes with
        :mod:`multiprox.graph.segment_attention`'s kernel (equal up to rounding), node ``i`` of a
        row attending to itself iff ``i < self_ok[row]``. Returns the projected ``qkv (n, 3E)``
        (for :meth:`segment_outputs` of the nodes hop 2 reads), the ego's attention outputs
        before the dense layer ``(M, E)`` and its probabilities ``(M, K, W)``, or None when the
        kernel does not serve this pass."""
        if not (torch.is_grad_enabled() and self.q.weight.requires_grad and segment_usable(self.q.weight)):
            return None  # decided before any work: acting runs forward_packed alone
        e = self.embed(nodes)
        qkv = torch.cat([self.q(e), self.k(e), self.v(e)], -1)  # (n, 3E)
        if not segment_usable(qkv):
            return None
        ctx0, p0 = segment_graph_attention(qkv, packing, self.num_heads, self_ok, queries=packing.starts)
        return qkv, ctx0, p0

    def segment_outputs(
        self, qkv: torch.Tensor, packing: Packing, self_ok: torch.Tensor, queries: torch.Tensor
    ):
        """The attention outputs before the dense layer ``(nq, E)`` of the nodes ``queries``
        (flat indices), from :meth:`forward_segments`' ``qkv``."""
        return segment_graph_attention(qkv, packing, self.num_heads, self_ok, queries=queries)[0]


class EgoGraphAttention(_AttentionBlock):
    """Hop 2: multi-head attention from the ego node over the edges the sampler kept (the authors'
    ``GATLayer``, evaluated for the ego's row only, which is all the policy reads)."""

    def __init__(self, in_dim: int, hidden: int, embed_dim: int, num_heads: int):
        super().__init__(in_dim, hidden, embed_dim, embed_dim, num_heads, "gat_embed")

    def forward(self, x: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        """``x (M, L, in)`` node features (node 0 = ego), ``keep (M, L)`` bool -> ``(M, embed)``."""
        e = self.embed(x)
        q = _heads(self.q(e[:, :1]), self.num_heads)  # (M, G, 1, d)
        k, v = _heads(self.k(e), self.num_heads), _heads(self.v(e), self.num_heads)
        scores = torch.matmul(q, k.transpose(-2, -1)) / math.sqrt(q.shape[-1])  # (M, G, 1, L)
        p = masked_softmax(scores, keep[:, None, None, :], dim=-1)
        ctx = torch.matmul(p, v).transpose(1, 2).reshape(e.shape[0], -1)  # (M, embed)
        return self.dense(ctx)

    def forward_packed(self, x: torch.Tensor, keep: torch.Tensor, packing: Packing) -> torch.Tensor:
        """:meth:`forward` on the present nodes only: ``x (n, in)`` flat (a :class:`Packing`
        whose rows start with the ego), ``keep (M, W)`` on the packed layout -> ``(M, embed)``."""
        e = self.embed(x)
        q = _heads(self.q(e.index_select(0, packing.starts)).unsqueeze(1), self.num_heads)
        kv = packing.pad(torch.cat([self.k(e), self.v(e)], -1))  # (M, W, 2E)
        m, w, _ = kv.shape
        k, v = kv.reshape(m, w, 2, self.num_heads, -1).permute(2, 0, 3, 1, 4).unbind(0)
        scores = torch.matmul(q, k.transpose(-2, -1)) / math.sqrt(q.shape[-1])  # (M, G, 1, W)
        p = masked_softmax(scores, keep[:, None, None, :], dim=-1)
        ctx = torch.matmul(p, v).transpose(1, 2).reshape(m, -1)  # (M, embed)
        return self.dense(ctx)


class MultiSoc(RecurrentGraphPolicy):
    name = "multisoc"
    #: the update's hop 1 runs on :mod:`multiprox.graph.segment_attention`'s kernel (CPU, float32)
    segment_kernels: bool = True
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        # The authors' GHR sizes (arguments.py defaults): edge selector 512 wide with 4 heads and a
        # 256 output, graph attention 256 wide with 8 heads, robot path 256 -> 64, GRU 128,
        # heads 256 wide (their output_linear 128 -> 256 plus 2 tanh layers: here 3 tanh layers).
        "paper": {
            "es_hidden": 128,
            "es_embed": 512,
            "es_heads": 4,
            "es_out": 256,
            "gat_hidden": 128,
            "gat_embed": 256,
            "gat_heads": 8,
            "robot_embed": 256,
            "gru_embed": 64,
            "edge_logit_scale": 1.0,  # the authors' untrained nn.Linear(1, 1) on the probabilities
            "mask_threshold": 0.1,
            "tau_start": 0.05,  # Gumbel-softmax temperature at progress 0 ...
            "tau_end": 0.03,  # ... and at progress 1 (linear in between)
            "gumbel_noise": True,  # sample Gumbel noise in train mode
            "hidden_size": 128,
            "head_hidden": 256,
            "head_layers": 3,
        },
        # CPU-sized network with the same structure.
        "small": {
            "es_hidden": 64,
            "es_embed": 64,
            "es_heads": 4,
            "es_out": 64,
            "gat_hidden": 64,
            "gat_embed": 64,
            "gat_heads": 4,
            "robot_embed": 64,
            "gru_embed": 32,
            "edge_logit_scale": 1.0,
            "mask_threshold": 0.1,
            "tau_start": 0.05,
            "tau_end": 0.03,
            "gumbel_noise": True,
            "hidden_size": 64,
            "head_hidden": 64,
            "head_layers": 2,
        },
    }

    def _build_encoder(self, sizes: dict[str, Any]) -> int:
        es_out, gat_embed = int(sizes["es_out"]), int(sizes["gat_embed"])
        g = int(sizes["gru_embed"])
        self.edge_selector = EdgeSelector(
            NODE_DIM, int(sizes["es_hidden"]), int(sizes["es_embed"]), es_out, int(sizes["es_heads"])
        )
        self.gat = EgoGraphAttention(es_out, int(sizes["gat_hidden"]), gat_embed, int(sizes["gat_heads"]))
        self.robot_mlp = mlp([EGO_DIM, int(sizes["robot_embed"])])
        self.robot_to_gru = nn.Linear(int(sizes["robot_embed"]), g)
        self.context_to_gru = nn.Linear(gat_embed, g)
        self.tau_start, self.tau_end = float(sizes["tau_start"]), float(sizes["tau_end"])
        self.gumbel_noise = bool(sizes["gumbel_noise"])
        self.edge_logit_scale = float(sizes["edge_logit_scale"])
        self.mask_threshold = float(sizes["mask_threshold"])
        if not 0.0 < self.mask_threshold < 1.0:
            raise ValueError(f"mask_threshold must lie in (0, 1), got {self.mask_threshold}")
        self.register_buffer("progress", torch.zeros(()))
        return 2 * g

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

    # -- Gumbel noise as an explicit input ------------------------------------------------------
    def extra_obs_spec(self, num_humans: int, num_other_robots: int) -> dict:
        """Inputs the policy adds to an observation (``draw_extras``): shapes without the row axis."""
        if not self.gumbel_noise:
            return {}
        return {"gumbel": ((self.edge_selector.num_heads, 1 + num_other_robots + num_humans), torch.float32)}

    def draw_extras(self, obs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The Gumbel noise of one forward pass (train mode with ``gumbel_noise``), else {}."""
        if not (self.training and self.gumbel_noise):
            return {}
        ego = obs["ego"]
        nodes = self._robot_nodes(obs) + obs["human_mask"].shape[1]
        z = torch.empty(ego.shape[0], self.edge_selector.num_heads, nodes, dtype=ego.dtype, device=ego.device)
        return {"gumbel": gumbel_like(z)}

    # -- forward ---------------------------------------------------------------------------------
    def graph(self, obs: Mapping[str, torch.Tensor]):
        """Nodes ``(M, L, NODE_DIM)``, node mask ``(M, L)`` and the ego's sampled edge weights
        ``(M, L)`` (the sum over heads of the Gumbel-softmax samples, before the hard mask)."""
        with torch.no_grad():
            nodes, mask = build_nodes(obs)
            _, s = self._encode(nodes, mask, self._robot_nodes(obs), self._noise(obs))
        return nodes, mask, s

    def encode(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        check_obs(obs)
        nodes, mask = build_nodes(obs)
        ctx, _ = self._encode(nodes, mask, self._robot_nodes(obs), self._noise(obs))
        r = self.robot_mlp(obs["ego"])
        return torch.cat([F.relu(self.robot_to_gru(r)), F.relu(self.context_to_gru(ctx))], dim=-1)

    @staticmethod
    def _robot_nodes(obs: Mapping[str, torch.Tensor]) -> int:
        return 1 + (obs["robot_mask"].shape[1] if "robot_mask" in obs else 0)

    def _noise(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor | None:
        if "gumbel" in obs:
            return obs["gumbel"]
        return self.draw_extras(obs).get("gumbel")

    def _encode(self, nodes: torch.Tensor, mask: torch.Tensor, robot_nodes: int, noise: torch.Tensor | None):
        if self.pack_entities:
            pk = Packing(mask)
            split = pk.row_split()
            if split is None:
                return self._encode_packed(nodes, mask, robot_nodes, noise, pk)
            # rows grouped by node count, each group packed to its own width (Packing.row_split)
            ctx = s = None
            for rows in split:
                part_noise = None if noise is None else noise.index_select(0, rows)
                c, sg = self._encode_packed(nodes[rows], mask[rows], robot_nodes, part_noise)
                if ctx is None:
                    ctx = c.new_zeros(mask.shape[0], c.shape[1])
                    s = sg.new_zeros(mask.shape)
                ctx, s = ctx.index_copy(0, rows, c), s.index_copy(0, rows, sg)
            return ctx, s
        return self._encode_nodes(nodes, mask, robot_nodes, noise)

    def _sample_edges(self, p0: torch.Tensor, ego_ok: torch.Tensor, noise: torch.Tensor | None):
        """The ego row's summed Gumbel-softmax edge samples ``(M, L)`` from its hop-1
        probabilities ``p0 (M, K, L)`` over the allowed edges ``ego_ok (M, 1, L)``."""
        logits = torch.log(masked_softmax(self.edge_logit_scale * p0, ego_ok, dim=-1).clamp_min(1e-10))
        if noise is not None:
            logits = logits + noise
        samples = masked_softmax(logits / self._temperature(), ego_ok, dim=-1)  # (M, K, L)
        return samples.sum(dim=1)

    def _encode_packed(
        self,
        nodes: torch.Tensor,
        mask: torch.Tensor,
        robot_nodes: int,
        noise: torch.Tensor | None,
        pk: Packing | None = None,
    ):
        """:meth:`_encode_nodes` on the present nodes only (:class:`Packing`, ``pk`` if the
        caller already built it for ``mask``): the ego stays in slot 0, the present robots follow
        it, then the present humans."""
        pk = Packing(mask) if pk is None else pk
        w = pk.width
        robots_c = 1 + mask[:, 1:robot_nodes].sum(1)  # present robot nodes (with ego)
        slot = torch.arange(w, device=nodes.device)
        eye = torch.eye(w, dtype=torch.bool, device=nodes.device)
        self_ok = eye & (slot < robots_c.unsqueeze(1)).unsqueeze(2)  # (M, W, W)
        allowed = pk.mask.unsqueeze(2) & pk.mask.unsqueeze(1) & (~eye | self_ok)

        seg = self.segment_kernels and self.edge_selector.forward_segments(pk.pack(nodes), pk, robots_c)
        if seg:  # the update's path: the ego row's probabilities come straight out of the kernel
            qkv, ctx0, p0 = seg
        else:
            x1, p = self.edge_selector.forward_packed(pk.pack(nodes), allowed, pk)  # (n, E)
            p0 = p[:, :, 0]
        ego_ok = allowed[:, :1]  # (M, 1, W)
        if noise is not None:
            noise = pk.gather(noise.transpose(1, 2)).transpose(1, 2)  # (M, K, W)
        s = self._sample_edges(p0, ego_ok, noise)  # (M, W)
        keep = (s.detach() >= self.mask_threshold) & ego_ok[:, 0]
        if seg:
            return self._hop2_segments(qkv, ctx0, keep, pk, robots_c), pk.scatter(s)
        return self.gat.forward_packed(x1, keep, pk), pk.scatter(s)

    def _hop2_segments(
        self, qkv: torch.Tensor, ctx0: torch.Tensor, keep: torch.Tensor, pk: Packing, robots_c: torch.Tensor
    ) -> torch.Tensor:
        """Hop 2 on the update's path (:meth:`EgoGraphAttention.forward_packed` up to rounding).
        The ego reads only the nodes the sampler kept, so hop 1's outputs (its attention and dense
        layer), hop 2's node MLP and its keys / values are computed for the ego and the kept nodes
        alone (about a third of a row's nodes); the ego's attention over the kept nodes is one
        segment kernel call with the heads as rows. ``qkv``, ``ctx0``: hop 1's projections and
        the ego's attention outputs (:meth:`EdgeSelector.forward_segments`)."""
        gat, m = self.gat, keep.shape[0]
        others = keep.clone()
        others[:, 0] = False  # kept nodes other than the ego, whose outputs hop 1 has not made yet
        queries = others.reshape(-1).index_select(0, pk.dst).nonzero().squeeze(1)  # into pk's entities
        ctx_o = self.edge_selector.segment_outputs(qkv, pk, robots_c, queries)
        e = gat.embed(self.edge_selector.dense(torch.cat([ctx0, ctx_o], 0)))  # (M + n_o, E2)
        # e's row of every kept slot: the ego's is its row, the others follow in row-major order
        where = torch.zeros(keep.shape, dtype=torch.int64, device=keep.device)
        where[:, 0] = torch.arange(m, device=keep.device)
        where[others] = m + torch.arange(queries.shape[0], device=keep.device)
        ek = e.index_select(0, where[keep])  # the kept nodes, row by row
        heads = gat.num_heads
        d = e.shape[1] // heads
        nk = ek.shape[0]
        # heads as rows: row (g, m) is head g of row m; its segment the head-g slices of row m's keys
        kpk = Packing(keep)
        q = gat.q(e[:m]).reshape(m, heads, d).transpose(0, 1).reshape(heads * m, d)
        k = gat.k(ek).reshape(nk, heads, d).transpose(0, 1).reshape(heads * nk, d)
        v = gat.v(ek).reshape(nk, heads, d).transpose(0, 1).reshape(heads * nk, d)
        offs = torch.arange(heads, device=keep.device).unsqueeze(1) * nk
        starts = (offs + kpk.starts.unsqueeze(0)).reshape(-1)
        counts = kpk.counts.repeat(heads)
        ctx = segment_rows_attention(q, k, v, starts, counts, 1.0 / math.sqrt(d))  # (heads*M, d)
        return gat.dense(ctx.reshape(heads, m, d).transpose(0, 1).reshape(m, heads * d))

    def _encode_nodes(
        self, nodes: torch.Tensor, mask: torch.Tensor, robot_nodes: int, noise: torch.Tensor | None
    ):
        """Ego context ``(M, gat_embed)`` and the ego's summed edge samples ``(M, L)``."""
        n = nodes.shape[1]
        # allowed edges: between existing nodes; self-edges for the robot nodes only
        eye = torch.eye(n, dtype=torch.bool, device=nodes.device)
        self_ok = eye & (torch.arange(n, device=nodes.device) < robot_nodes)
        allowed = mask.unsqueeze(2) & mask.unsqueeze(1) & (~eye | self_ok)  # (M, L, L)

        # hop 1: every node attends to its neighbours
        x1, p = self.edge_selector(nodes, allowed)  # (M, L, E), (M, K, L, L)

        # edge sampling for the ego's row: Gumbel-softmax over the categorical softmax(c * P)
        ego_ok = allowed[:, :1]  # (M, 1, L)
        s = self._sample_edges(p[:, :, 0], ego_ok, noise)  # (M, L)

        # hop 2: the ego attends over the kept edges only (a hard mask, no gradient through it)
        keep = (s.detach() >= self.mask_threshold) & ego_ok[:, 0]
        return self.gat(x1, keep), s
