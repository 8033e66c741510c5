"""Self-attention within each row of a packed entity set, as two numba kernels (CPU training path).

:meth:`multiprox.graph.attention.MultiHeadAttention.forward_packed_qkv` lays the present entities
of every row out in a padded ``(M, W, ...)`` block and runs batched matrix products on it: on the
CPU that is thousands of tiny matrices (``M x heads`` of ``W x head_dim``), where a batched product
costs about half a microsecond per matrix and the permuted copies, the padding and their
backward passes cost as much again. Here the attention runs directly on the flat ``(n, 3E)``
projected queries / keys / values (rows are contiguous segments: entity ``i`` of a row attends to
every entity of the same row), forward and backward, in one pass each:

    s_ij = scale * q_i . k_j            (per head, j in the row of i)
    p_ij = softmax_j(s_ij)              (max-shifted, as torch's softmax)
    o_i  = sum_j p_ij v_j

The result equals the padded computation up to float rounding (sums in another order), so it is
used where only that matters: the PPO update's forward and backward (``torch.is_grad_enabled()``
on a float32 CPU tensor). Acting and evaluation keep the padded torch computation bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from multiprox.jit import kernel, run, specialised


@kernel(fastmath=True, nogil=True)
def _seg_attn_forward(
    qkv, qidx, qrow, starts, counts, self_ok, heads, hd, scale, out, probs
):  # pragma: no cover
    # query r is entity qidx[r] of row qrow[m]; entities 0 .. self_ok[m]-1 of row m attend to
    # themselves, the others do not
    e = heads * hd
    w = probs.shape[2]
    sc = np.empty(w, dtype=np.float32)
    for r in range(qidx.shape[0]):
        i, m = qidx[r], qrow[r]
        s0, c = starts[m], counts[m]
        skip = i - s0 if i - s0 >= self_ok[m] else -1
        for h in range(heads):
            qo, ko, vo = h * hd, e + h * hd, 2 * e + h * hd
            mx = np.float32(-np.inf)
            for jj in range(c):
                if jj == skip:
                    continue
                j = s0 + jj
                acc = np.float32(0.0)
                for d in range(hd):
                    acc += qkv[i, qo + d] * qkv[j, ko + d]
                acc = acc * scale
                sc[jj] = acc
                if acc > mx:
                    mx = acc
            tot = np.float32(0.0)
            for jj in range(c):
                if jj == skip:
                    sc[jj] = 0.0
                    continue
                ex = np.exp(sc[jj] - mx)
                sc[jj] = ex
                tot += ex
            if tot > 0:
                tot = np.float32(1.0) / tot
            for d in range(hd):
                out[r, qo + d] = 0.0
            for jj in range(w):
                p = sc[jj] * tot if jj < c else np.float32(0.0)
                probs[r, h, jj] = p
                if jj < c:
                    j = s0 + jj
                    for d in range(hd):
                        out[r, qo + d] += p * qkv[j, vo + d]


#: the head layout :func:`_seg_attn_backward` is compiled for; set per copy by _backward_kernel
HEADS = HD = E = 0


def _seg_attn_backward(qkv, qidx, qrow, probs, dout, dprobs, starts, counts, scale, dqkv):  # pragma: no cover
    # Compiled per head layout (_backward_kernel): HEADS, HD and E = HEADS * HD are constants, so
    # every loop over a query's E features (all heads at once) is a fixed-length vector loop; a
    # head's value (p or ds) is spread over its HD features first.
    w = probs.shape[2]
    dp = np.empty((HEADS, w), dtype=np.float32)
    tmp = np.empty(E, dtype=np.float32)
    vec = np.empty(E, dtype=np.float32)
    dq = np.empty(E, dtype=np.float32)
    t = np.empty(HEADS, dtype=np.float32)
    with_dp = dprobs.shape[0] > 0
    for i in range(dqkv.shape[0]):
        for d in range(3 * E):
            dqkv[i, d] = 0.0
    for r in range(qidx.shape[0]):
        i, m = qidx[r], qrow[r]
        s0, c = starts[m], counts[m]
        for h in range(HEADS):
            t[h] = 0.0
        # dp_j = dout . v_j (per head), t = sum_j p_j dp_j; dv_j += p_j dout
        for jj in range(c):
            j = s0 + jj
            for d in range(E):
                tmp[d] = dout[r, d] * qkv[j, 2 * E + d]
            for h in range(HEADS):
                acc = np.float32(0.0)
                for d in range(HD):
                    acc += tmp[h * HD + d]
                if with_dp:
                    acc += dprobs[r, h, jj]
                dp[h, jj] = acc
                t[h] += probs[r, h, jj] * acc
                p = probs[r, h, jj]
                for d in range(HD):
                    vec[h * HD + d] = p
            for d in range(E):
                dqkv[j, 2 * E + d] += vec[d] * dout[r, d]
        # ds_j = p_j (dp_j - t) scale; dq_i = sum_j ds_j k_j, dk_j += ds_j q_i
        for d in range(E):
            dq[d] = 0.0
        for jj in range(c):
            j = s0 + jj
            for h in range(HEADS):
                s = probs[r, h, jj] * (dp[h, jj] - t[h]) * scale
                for d in range(HD):
                    vec[h * HD + d] = s
            for d in range(E):
                dq[d] += vec[d] * qkv[j, E + d]
                dqkv[j, E + d] += vec[d] * qkv[i, d]
        for d in range(E):
            dqkv[i, d] += dq[d]


_BACKWARD: dict[tuple[int, int], object] = {}


def _backward_kernel(heads: int, hd: int):
    """The backward kernel compiled for ``heads`` heads of ``hd`` features (built on first use)."""
    key = (int(heads), int(hd))
    if key not in _BACKWARD:
        consts = {"HEADS": key[0], "HD": key[1], "E": key[0] * key[1]}
        name = f"h{key[0]}x{key[1]}"
        _BACKWARD[key] = specialised(_seg_attn_backward, name, consts, fastmath=True, nogil=True)
    return _BACKWARD[key]


class _SegmentSelfAttention(torch.autograd.Function):
    @staticmethod
    def forward(ctx, qkv, qidx, qrow, starts, counts, self_ok, heads, width, scale, want_probs):
        three_e = qkv.shape[1]
        e = three_e // 3
        hd = e // heads
        sc = np.float32(scale)
        q = qkv.detach().contiguous()
        nq = qidx.shape[0]
        out = torch.empty(nq, e, dtype=qkv.dtype)
        probs = torch.empty(nq, heads, max(width, 1), dtype=qkv.dtype)
        st, ct, ok = starts.numpy(), counts.numpy(), self_ok.numpy()
        run(_seg_attn_forward, q.numpy(), qidx.numpy(), qrow.numpy(), st, ct, ok, heads, hd, sc, out.numpy(),
            probs.numpy())  # fmt: skip
        ctx.save_for_backward(q, qidx, qrow, probs, starts, counts)
        ctx.heads, ctx.hd, ctx.scale, ctx.want_probs = heads, hd, sc, want_probs
        if not want_probs:
            ctx.mark_non_differentiable(probs)
        return out, probs

    @staticmethod
    def backward(ctx, dout, dprobs):
        q, qidx, qrow, probs, starts, counts = ctx.saved_tensors
        dqkv = torch.empty_like(q)  # the kernel zeroes it
        g = torch.zeros(probs.shape[0], q.shape[1] // 3, dtype=q.dtype) if dout is None else dout.contiguous()
        if ctx.want_probs and dprobs is not None:
            dp = dprobs.contiguous()
        else:
            dp = torch.empty(0, 0, 0, dtype=q.dtype)
        run(_backward_kernel(ctx.heads, ctx.hd), q.numpy(), qidx.numpy(), qrow.numpy(), probs.numpy(),
            g.numpy(), dp.numpy(), starts.numpy(), counts.numpy(), ctx.scale, dqkv.numpy())  # fmt: skip
        return dqkv, None, None, None, None, None, None, None, None, None


def usable(x: torch.Tensor) -> bool:
    """Whether the kernels serve ``x``: the training path (grad enabled) of a float32 CPU tensor."""
    return torch.is_grad_enabled() and x.requires_grad and x.device.type == "cpu" and x.dtype == torch.float32


def _row_maps(packing):
    return packing.starts.to(torch.int64).contiguous(), packing.counts.to(torch.int64).contiguous()


def _scale(e: int, heads: int) -> float:
    return 1.0 / math.sqrt(e // heads) if e // heads > 0 else 1.0


def segment_self_attention(qkv: torch.Tensor, packing, heads: int) -> torch.Tensor:
    """Flat ``(n, 3E)`` projected queries / keys / values of a
    :class:`multiprox.graph.common.Packing` (entities in row order) -> flat ``(n, E)`` attention
    outputs within each row (before the output projection), with the backward pass."""
    starts, counts = _row_maps(packing)
    qidx = torch.arange(qkv.shape[0], dtype=torch.int64)
    qrow = packing.rows.to(torch.int64).contiguous()
    scale = _scale(qkv.shape[1] // 3, heads)
    return _SegmentSelfAttention.apply(
        qkv, qidx, qrow, starts, counts, counts, heads, packing.width, scale, False
    )[0]


def segment_graph_attention(
    qkv: torch.Tensor, packing, heads: int, self_ok: torch.Tensor, queries: torch.Tensor | None = None
):
    """As :func:`segment_self_attention` for the entities ``queries`` (flat indices, default all),
    but entity ``i`` of a row attends to itself only when ``i < self_ok[row]`` (MultiSoc's edge
    selector: self-edges for the ego and the robots, which lead every row). Returns the outputs
    ``(nq, E)`` and each query's attention probabilities ``(nq, heads, W)`` over its row's slots
    (zeros past the row's count), both differentiable."""
    starts, counts = _row_maps(packing)
    if queries is None:
        queries = torch.arange(qkv.shape[0], dtype=torch.int64)
    qidx = queries.to(torch.int64).contiguous()
    qrow = packing.rows.index_select(0, qidx).to(torch.int64).contiguous()
    ok = self_ok.to(torch.int64).contiguous()
    scale = _scale(qkv.shape[1] // 3, heads)
    return _SegmentSelfAttention.apply(qkv, qidx, qrow, starts, counts, ok, heads, packing.width, scale, True)


@kernel(fastmath=True, nogil=True)
def _seg_query_forward(query, keys, values, starts, counts, scale, out, weights):  # pragma: no cover
    da, dv = query.shape[1], values.shape[1]
    for m in range(starts.shape[0]):
        s0, c = starts[m], counts[m]
        for d in range(dv):
            out[m, d] = 0.0
        if c == 0:
            continue
        mx = np.float32(-np.inf)
        for i in range(s0, s0 + c):
            acc = np.float32(0.0)
            for d in range(da):
                acc += query[m, d] * keys[i, d]
            acc = acc * scale
            weights[i] = acc
            if acc > mx:
                mx = acc
        tot = np.float32(0.0)
        for i in range(s0, s0 + c):
            ex = np.exp(weights[i] - mx)
            weights[i] = ex
            tot += ex
        for i in range(s0, s0 + c):
            w = weights[i] / tot
            weights[i] = w
            for d in range(dv):
                out[m, d] += w * values[i, d]


@kernel(fastmath=True, nogil=True)
def _seg_query_backward(
    query, keys, values, weights, dout, starts, counts, scale, dq, dk, dvals
):  # pragma: no cover
    da, dv = query.shape[1], values.shape[1]
    for m in range(starts.shape[0]):
        s0, c = starts[m], counts[m]
        for d in range(da):
            dq[m, d] = 0.0
        t = np.float32(0.0)
        for i in range(s0, s0 + c):
            w = weights[i]
            acc = np.float32(0.0)
            for d in range(dv):
                g = dout[m, d]
                acc += g * values[i, d]
                dvals[i, d] = w * g
            dk[i, 0] = acc  # dw_i, kept here until t is known
            t += w * acc
        for i in range(s0, s0 + c):
            ds = weights[i] * (dk[i, 0] - t) * scale
            for d in range(da):
                dq[m, d] += ds * keys[i, d]
                dk[i, d] = ds * query[m, d]


class _SegmentQueryAttention(torch.autograd.Function):
    @staticmethod
    def forward(ctx, query, keys, values, starts, counts, scale):
        q, k, v = (t.detach().contiguous() for t in (query, keys, values))
        out = torch.empty(q.shape[0], v.shape[1], dtype=v.dtype)
        w = torch.empty(k.shape[0], dtype=v.dtype)
        sc = np.float32(scale)
        run(
            _seg_query_forward,
            q.numpy(),
            k.numpy(),
            v.numpy(),
            starts.numpy(),
            counts.numpy(),
            sc,
            out.numpy(),
            w.numpy(),
        )
        ctx.save_for_backward(q, k, v, w, starts, counts)
        ctx.scale = sc
        return out

    @staticmethod
    def backward(ctx, dout):
        q, k, v, w, starts, counts = ctx.saved_tensors
        dq, dk, dv = torch.empty_like(q), torch.empty_like(k), torch.empty_like(v)
        g = dout.contiguous()
        run(
            _seg_query_backward,
            q.numpy(),
            k.numpy(),
            v.numpy(),
            w.numpy(),
            g.numpy(),
            starts.numpy(),
            counts.numpy(),
            ctx.scale,
            dq.numpy(),
            dk.numpy(),
            dv.numpy(),
        )
        return dq, dk, dv, None, None, None


def segment_query_attention(
    query: torch.Tensor, keys: torch.Tensor, values: torch.Tensor, packing, scale: float
) -> torch.Tensor:
    """One query per row over the row's entities: ``query (M, d)``, flat ``keys (n, d)`` and
    ``values (n, dv)`` of a :class:`multiprox.graph.common.Packing` -> ``(M, dv)``, the softmax
    of ``scale * query . key`` over each row's segment (zeros for a row without entities)."""
    starts, counts = _row_maps(packing)
    return _SegmentQueryAttention.apply(query, keys, values, starts, counts, scale)


def segment_rows_attention(
    query: torch.Tensor,
    keys: torch.Tensor,
    values: torch.Tensor,
    starts: torch.Tensor,
    counts: torch.Tensor,
    scale: float,
) -> torch.Tensor:
    """:func:`segment_query_attention` with the segments given directly: query row ``r`` attends
    over ``keys[starts[r] : starts[r] + counts[r]]`` (segments may come in any order)."""
    st = starts.to(torch.int64).contiguous()
    ct = counts.to(torch.int64).contiguous()
    return _SegmentQueryAttention.apply(query, keys, values, st, ct, scale)


__all__ = [
    "segment_graph_attention",
    "segment_query_attention",
    "segment_rows_attention",
    "segment_self_attention",
    "usable",
]
