"""Masked attention over padded node sets, in plain torch.

Conventions (used by every module in ``multiprox.graph``):

* batch first: node sets are ``(B, L, D)`` tensors padded to a common length ``L``;
* masks are boolean with ``True = valid`` (the opposite of ``torch.nn.MultiheadAttention``'s
  ``key_padding_mask``);
* a query row with no valid key gets an all-zero weight row, hence a zero output -- never NaN,
  and the gradients through such a row are finite (zero).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .segment_attention import segment_self_attention
from .segment_attention import usable as segment_usable

_CPU_SOFTMAX_MIN = 16  # shorter softmax axes are padded to this length on the CPU


def masked_softmax(scores: torch.Tensor, mask: torch.Tensor | None, dim: int = -1) -> torch.Tensor:
    """Softmax of ``scores`` along ``dim`` restricted to entries where ``mask`` is True.

    ``mask`` must broadcast to ``scores``. Masked entries get weight exactly 0; a slice with no
    valid entry gets all-zero weights (instead of the NaN that a ``-inf`` fill gives).
    """
    if mask is None:
        return torch.softmax(scores, dim=dim)
    mask = mask.to(torch.bool)
    # A finite fill keeps fully-masked rows NaN-free (they become uniform, then zeroed below);
    # in rows with a valid entry exp(fill - max) underflows to exactly 0.
    fill = torch.finfo(scores.dtype).min
    filled = scores.masked_fill(~mask, fill)
    n = scores.shape[dim]
    if scores.device.type == "cpu" and 1 < n < _CPU_SOFTMAX_MIN and dim in (-1, scores.dim() - 1):
        # torch's CPU softmax over a last axis shorter than its vector width takes a scalar path
        # (measured: 8 ms for 512 x 4 x 15 x 15 scores, against 0.5 ms with 16 columns): pad the
        # axis with the fill, which gets weight exactly 0, and drop the padding again
        padded = torch.nn.functional.pad(filled, (0, _CPU_SOFTMAX_MIN - n), value=fill)
        weights = torch.softmax(padded, dim=-1)[..., :n]
    else:
        weights = torch.softmax(filled, dim=dim)
    return weights * mask.to(weights.dtype)


def masked_attention(
    q: torch.Tensor,
    k: torch.Tensor,
    v: torch.Tensor,
    key_mask: torch.Tensor | None = None,
    *,
    scale: float | None = None,
    return_weights: bool = False,
):
    """Scaled dot-product attention with a key mask.

    Args:
        q: ``(..., Lq, d)`` queries.
        k: ``(..., Lk, d)`` keys.
        v: ``(..., Lk, dv)`` values.
        key_mask: ``(..., Lk)`` bool, True = valid key (broadcast over the batch dims), or a full
            ``(..., Lq, Lk)`` mask; None = all valid.
        scale: multiplier of the scores, default ``1 / sqrt(d)``.
        return_weights: also return the ``(..., Lq, Lk)`` weights.

    Returns:
        ``(..., Lq, dv)`` outputs (zeros for query rows without a valid key), and the weights if
        asked for.
    """
    if scale is None:
        scale = 1.0 / math.sqrt(q.shape[-1]) if q.shape[-1] > 0 else 1.0
    scores = torch.matmul(q, k.transpose(-2, -1)) * scale
    mask = None
    if key_mask is not None:
        mask = key_mask.to(torch.bool)
        if mask.dim() == scores.dim() - 1:  # (..., Lk): one mask row for all queries
            mask = mask.unsqueeze(-2)
    weights = masked_softmax(scores, mask, dim=-1)
    out = torch.matmul(weights, v)
    if return_weights:
        return out, weights
    return out


class MultiHeadAttention(nn.Module):
    """Multi-head attention over padded node sets with key masks (batch first).

    Same parameterisation as ``torch.nn.MultiheadAttention`` (separate q/k/v input projections
    and an output projection, all with bias), so weights can be copied across with
    :meth:`load_from_torch`, but with ``key_mask`` True = valid and zero (not NaN) output for
    query rows without a valid key.

    ``forward(query (B, Lq, E), key (B, Lk, kdim), value (B, Lk, vdim), key_mask (B, Lk))
    -> (B, Lq, E)``; with ``need_weights=True`` also the head-averaged ``(B, Lq, Lk)`` weights.
    """

    #: the packed training path runs on :mod:`multiprox.graph.segment_attention`'s kernels
    segment_kernels: bool = True

    def __init__(
        self,
        embed_dim: int,
        num_heads: int,
        kdim: int | None = None,
        vdim: int | None = None,
        bias: bool = True,
    ):
        super().__init__()
        if embed_dim % num_heads != 0:
            raise ValueError(f"embed_dim ({embed_dim}) must be divisible by num_heads ({num_heads})")
        self.embed_dim = embed_dim
        self.num_heads = num_heads
        self.head_dim = embed_dim // num_heads
        self.kdim = embed_dim if kdim is None else kdim
        self.vdim = embed_dim if vdim is None else vdim
        self.q_proj = nn.Linear(embed_dim, embed_dim, bias=bias)
        self.k_proj = nn.Linear(self.kdim, embed_dim, bias=bias)
        self.v_proj = nn.Linear(self.vdim, embed_dim, bias=bias)
        self.out_proj = nn.Linear(embed_dim, embed_dim, bias=bias)
        self._reset_parameters()

    def _reset_parameters(self) -> None:
        # As torch.nn.MultiheadAttention: xavier-uniform projections, zero biases.
        for lin in (self.q_proj, self.k_proj, self.v_proj):
            nn.init.xavier_uniform_(lin.weight)
            if lin.bias is not None:
                nn.init.zeros_(lin.bias)
        if self.out_proj.bias is not None:
            nn.init.zeros_(self.out_proj.bias)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        b, n, _ = x.shape
        return x.view(b, n, self.num_heads, self.head_dim).transpose(1, 2)  # (B, h, L, hd)

    def forward(
        self,
        query: torch.Tensor,
        key: torch.Tensor,
        value: torch.Tensor,
        key_mask: torch.Tensor | None = None,
        need_weights: bool = False,
    ):
        b, lq, _ = query.shape
        q = self._split(self.q_proj(query))
        k = self._split(self.k_proj(key))
        v = self._split(self.v_proj(value))
        mask = None if key_mask is None else key_mask.to(torch.bool)[:, None, :]  # (B, 1, Lk)
        out, w = masked_attention(q, k, v, mask, return_weights=True)  # (B, h, Lq, hd)
        out = out.transpose(1, 2).reshape(b, lq, self.embed_dim)
        out = self.out_proj(out)
        if need_weights:
            return out, w.mean(dim=1)
        return out

    def forward_packed(
        self, query: torch.Tensor, key: torch.Tensor, value: torch.Tensor, packing
    ) -> torch.Tensor:
        """Self-attention within each row of a packed set: ``query``, ``key``, ``value`` are flat
        ``(n, ·)`` entities of a :class:`multiprox.graph.common.Packing`; every entity attends to
        the entities of its own row. Returns the flat ``(n, E)`` outputs, equal (up to rounding)
        to :meth:`forward` on the padded layout with ``key_mask`` = the packing's mask."""
        flat = torch.cat([self.q_proj(query), self.k_proj(key), self.v_proj(value)], -1)  # (n, 3E)
        return self.forward_packed_qkv(flat, packing)

    def fused_qkv(self, pre_q: nn.Linear, pre_k: nn.Linear, pre_v: nn.Linear, x: torch.Tensor):
        """``cat([q_proj(pre_q(x)), k_proj(pre_k(x)), v_proj(pre_v(x))], -1)`` as one linear map:
        two stacked linears are one (``W2 (W1 x + b1) + b2``), so the per-entity work is one
        ``(n, D) x (D, 3E)`` product instead of six; gradients reach all twelve tensors."""
        ws, bs = [], []
        for pre, proj in ((pre_q, self.q_proj), (pre_k, self.k_proj), (pre_v, self.v_proj)):
            ws.append(proj.weight @ pre.weight)
            bs.append(proj.weight @ pre.bias + proj.bias)
        return torch.nn.functional.linear(x, torch.cat(ws, 0), torch.cat(bs, 0))

    def forward_packed_qkv(self, flat: torch.Tensor, packing) -> torch.Tensor:
        """:meth:`forward_packed` from the projected ``(n, 3E)`` queries, keys and values.

        The training path on the CPU (grad enabled, float32) runs the attention on the flat
        entities with :mod:`multiprox.graph.segment_attention`'s kernels (equal up to rounding);
        acting and evaluation run the padded computation below."""
        if self.segment_kernels and segment_usable(flat):
            return self.out_proj(segment_self_attention(flat, packing, self.num_heads))
        groups = packing.groups()
        if len(groups) == 1:
            return self.out_proj(self._attend_packed(flat, packing))
        # rows grouped by entity count, each padded to its own width (Packing.groups)
        out = flat.new_zeros(flat.shape[0], self.embed_dim)
        for sub, ents in groups:
            out = out.index_copy(0, ents, self._attend_packed(flat.index_select(0, ents), sub))
        return self.out_proj(out)

    def _attend_packed(self, flat: torch.Tensor, packing) -> torch.Tensor:
        """Flat ``(n, 3E)`` projected q/k/v -> flat ``(n, E)`` attention outputs (before out_proj)."""
        e = self.embed_dim
        qkv = packing.pad(flat)
        b, w, _ = qkv.shape
        # unbind, not indexing: the backward of three selects would fill three full-size zeros
        q, k, v = qkv.reshape(b, w, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4).unbind(0)
        out = masked_attention(q, k, v, packing.mask[:, None, :])
        return packing.unpad(out.transpose(1, 2).reshape(b, w, e))  # (n, E)

    @torch.no_grad()
    def load_from_torch(self, mha: nn.MultiheadAttention) -> MultiHeadAttention:
        """Copy the weights of a ``torch.nn.MultiheadAttention`` of the same sizes."""
        e = self.embed_dim
        if mha.embed_dim != e or mha.num_heads != self.num_heads:
            raise ValueError("size mismatch with the torch MultiheadAttention")
        if mha.in_proj_weight is not None:
            wq, wk, wv = mha.in_proj_weight.split(e, dim=0)
        else:
            wq, wk, wv = mha.q_proj_weight, mha.k_proj_weight, mha.v_proj_weight
        self.q_proj.weight.copy_(wq)
        self.k_proj.weight.copy_(wk)
        self.v_proj.weight.copy_(wv)
        if mha.in_proj_bias is not None:
            bq, bk, bv = mha.in_proj_bias.split(e, dim=0)
            self.q_proj.bias.copy_(bq)
            self.k_proj.bias.copy_(bk)
            self.v_proj.bias.copy_(bv)
        self.out_proj.weight.copy_(mha.out_proj.weight)
        if mha.out_proj.bias is not None:
            self.out_proj.bias.copy_(mha.out_proj.bias)
        return self


__all__ = ["MultiHeadAttention", "masked_attention", "masked_softmax"]
