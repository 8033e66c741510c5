"""AttnGraph: CrowdNav++'s attention-graph policy (Liu et al. 2023), positions-only humans.

    ego (12) --robot MLP--> r (robot_embed)
    humans: [x, y, |p|] --human MLP--> e_j (human_embed)
            --(q/k/v linear)--> masked multi-head self-attention among detected humans
            --linear+ReLU--> s_j (hh_out)
    robot-human attention: query W_q r, keys W_k s_j (rh_attn_dim), values s_j, masked
            -> c (hh_out; zeros when no human is detected)
    GRU input: [ReLU(W_r r) | ReLU(W_c c)] (2 * gru_in) -> GRU (hidden_size)
            -> actor MLP (tanh) -> mean (2);  [h | state] -> critic MLP (tanh) -> value

AttnGraph is a single-robot network: it ignores ``obs["robots"]`` (but runs with any R).
See docs/networks.md for sizes and the differences from the CrowdNav++ code.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import torch
from torch import nn
from torch.nn import functional as F

from .attention import MultiHeadAttention, masked_attention
from .segment_attention import segment_query_attention, segment_self_attention
from .segment_attention import usable as segment_usable
from .common import EGO_DIM, Packing, RecurrentGraphPolicy, check_obs, masked_entities, mlp

HUMAN_FEATURES = 3  # observation-frame x, y and distance


class AttnGraph(RecurrentGraphPolicy):
    name = "attngraph"
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        # CrowdNav++ (A) sizes: about 2.4 M parameters.
        "paper": {
            "robot_embed": 256,  # robot node MLP 12 -> 256
            "human_hidden": 128,  # human MLP 3 -> 128 -> 512
            "human_embed": 512,
            "hh_heads": 8,  # human-human self-attention over 512
            "qkv_pre_proj": True,  # (A)'s extra q/k/v linears in front of the attention
            "hh_out": 256,  # 512 -> 256 after the self-attention
            "rh_attn_dim": 64,  # robot-human dot attention dimension
            "gru_in": 64,  # robot / context projections in front of the GRU
            "hidden_size": 128,
            "head_hidden": 256,
            "head_layers": 2,
        },
        # CPU-sized network for fast training on a few cores.
        "small": {
            "robot_embed": 64,
            "human_hidden": 64,
            "human_embed": 64,
            "hh_heads": 4,
            "qkv_pre_proj": True,
            "hh_out": 64,
            "rh_attn_dim": 32,
            "gru_in": 32,
            "hidden_size": 64,
            "head_hidden": 64,
            "head_layers": 2,
        },
    }

    def _build_encoder(self, sizes: dict[str, Any]) -> int:
        e_r, e_h, d_out = int(sizes["robot_embed"]), int(sizes["human_embed"]), int(sizes["hh_out"])
        self.robot_mlp = mlp([EGO_DIM, e_r])
        self.human_mlp = mlp([HUMAN_FEATURES, int(sizes["human_hidden"]), e_h])
        if sizes["qkv_pre_proj"]:
            self.hh_q = nn.Linear(e_h, e_h)
            self.hh_k = nn.Linear(e_h, e_h)
            self.hh_v = nn.Linear(e_h, e_h)
        else:
            self.hh_q = self.hh_k = self.hh_v = None
        self.hh_attn = MultiHeadAttention(e_h, int(sizes["hh_heads"]))
        self.hh_out = mlp([e_h, d_out])
        d_att = int(sizes["rh_attn_dim"])
        self.rh_query = nn.Linear(e_r, d_att)
        self.rh_key = nn.Linear(d_out, d_att)
        self.rh_scale = 1.0 / math.sqrt(d_att)
        g = int(sizes["gru_in"])
        self.robot_to_gru = nn.Linear(e_r, g)
        self.context_to_gru = nn.Linear(d_out, g)
        return 2 * g

    def encode(self, obs: Mapping[str, torch.Tensor], return_weights: bool = False):
        check_obs(obs)
        if not self.pack_entities:
            return self._encode_padded(obs, return_weights)
        pk = Packing(obs["human_mask"])
        pos = pk.pack(obs["humans"])  # (n, 2)
        dist = torch.sqrt((pos * pos).sum(-1, keepdim=True))
        e = self.human_mlp(torch.cat([pos, dist], dim=-1))  # (n, e_h)
        if self.hh_q is not None and self.hh_attn.q_proj.bias is not None:
            qkv = self.hh_attn.fused_qkv(self.hh_q, self.hh_k, self.hh_v, e)  # (n, 3 e_h)
            if self.hh_attn.segment_kernels and segment_usable(qkv):
                # the update's path: the attention on the flat entities (segment_attention), and
                # out_proj -> hh_out's linear as one linear map (two stacked linears are one)
                a = segment_self_attention(qkv, pk, self.hh_attn.num_heads)
                lin, op = self.hh_out[0], self.hh_attn.out_proj
                s = F.relu(F.linear(a, lin.weight @ op.weight, lin.weight @ op.bias + lin.bias))
            else:
                s = self.hh_out(self.hh_attn.forward_packed_qkv(qkv, pk))  # (n, d_out)
        else:
            s = self.hh_out(self.hh_attn.forward_packed(e, e, e, pk))  # (n, d_out)
        r = self.robot_mlp(obs["ego"])  # (M, e_r)
        # robot-human attention (one query per row) as a softmax over each row's segment of the
        # flat entity list: no padded (M, W, ·) layout at all
        m = r.shape[0]
        query = self.rh_query(r)  # (M, d_att)
        if not return_weights and segment_usable(s):  # the update's path (segment_attention)
            ctx = segment_query_attention(query, self.rh_key(s), s, pk, self.rh_scale)
            return torch.cat([F.relu(self.robot_to_gru(r)), F.relu(self.context_to_gru(ctx))], dim=-1)
        rows = pk.rows  # (n,) the row of each entity
        scores = (query.index_select(0, rows) * self.rh_key(s)).sum(-1) * self.rh_scale  # (n,)
        # the row maximum only shifts the exponent (softmax is invariant to it): no gradient
        top = scores.new_full((m,), float("-inf")).scatter_reduce(
            0, rows, scores.detach(), "amax", include_self=True
        )
        ex = torch.exp(scores - top.index_select(0, rows))
        w = ex / ex.new_zeros(m).index_add(0, rows, ex).index_select(0, rows)  # (n,)
        ctx = s.new_zeros(m, s.shape[-1]).index_add(0, rows, w.unsqueeze(-1) * s)  # (M, d_out)
        x = torch.cat([F.relu(self.robot_to_gru(r)), F.relu(self.context_to_gru(ctx))], dim=-1)
        if return_weights:
            flat = w.new_zeros(m * pk.shape[1]).index_copy(0, pk.src, w)
            return x, flat.reshape(m, pk.shape[1])
        return x

    def _encode_padded(self, obs: Mapping[str, torch.Tensor], return_weights: bool = False):
        """:meth:`encode` on every padded human slot (``pack_entities = False``)."""
        ego = obs["ego"]
        hmask = obs["human_mask"].to(torch.bool)
        pos = masked_entities(obs["humans"], hmask)
        dist = torch.sqrt((pos * pos).sum(-1, keepdim=True))
        e = self.human_mlp(torch.cat([pos, dist], dim=-1))  # (M, H, e_h)
        if self.hh_q is not None:
            q, k, v = self.hh_q(e), self.hh_k(e), self.hh_v(e)
        else:
            q = k = v = e
        s = self.hh_out(self.hh_attn(q, k, v, key_mask=hmask))  # (M, H, d_out)
        r = self.robot_mlp(ego)  # (M, e_r)
        query = self.rh_query(r).unsqueeze(1)  # (M, 1, d_att)
        keys = self.rh_key(s)  # (M, H, d_att)
        ctx, w = masked_attention(
            query, keys, s, hmask, scale=self.rh_scale, return_weights=True
        )  # (M, 1, d_out)
        x = torch.cat([F.relu(self.robot_to_gru(r)), F.relu(self.context_to_gru(ctx.squeeze(1)))], dim=-1)
        if return_weights:
            return x, w.squeeze(1)
        return x

    @torch.no_grad()
    def attention_weights(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Robot-human attention weights ``(N, H)`` (0 for undetected humans), for plots."""
        return self.encode(obs, return_weights=True)[1]
