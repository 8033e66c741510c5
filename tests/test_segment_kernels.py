"""The update's fast paths (multiprox/graph/segment_attention.py, multiprox/graph/gru.py) against
the reference computation they replace: same outputs and gradients up to float rounding; acting
and evaluation (no grad) untouched, bit for bit."""

import pytest
import torch

import multiprox.graph.attngraph as attngraph_mod
from multiprox.graph.attention import MultiHeadAttention
from multiprox.graph.attngraph import AttnGraph
from multiprox.graph.common import RecurrentGraphPolicy
from multiprox.graph.gru import gru_sequence
from multiprox.graph.multisoc import MultiSoc
from multiprox.graph.segment_attention import usable


def _obs(m=96, h=15, r=0, seed=0):
    g = torch.Generator().manual_seed(seed)
    counts = torch.randint(0, h + 1, (m,), generator=g)
    counts[:3] = torch.tensor([0, 1, h])  # an empty row, a single human, a full row
    mask = torch.arange(h) < counts[:, None]
    mask = mask[:, torch.randperm(h, generator=g)]
    obs = {
        "ego": torch.randn(m, 12, generator=g),
        "humans": torch.randn(m, h, 2, generator=g) * 3,
        "human_mask": mask,
    }
    if r:
        obs["robots"] = torch.randn(m, r, 4, generator=g)
        obs["robot_mask"] = torch.rand(m, r, generator=g) < 0.7
    return obs


def _set_fast(on: bool, monkeypatch):
    monkeypatch.setattr(MultiHeadAttention, "segment_kernels", on)
    monkeypatch.setattr(MultiSoc, "segment_kernels", on)
    monkeypatch.setattr(RecurrentGraphPolicy, "sequence_gru", on)
    monkeypatch.setattr(attngraph_mod, "segment_usable", usable if on else (lambda x: False))


def _grads(net, obs, resets, fast, monkeypatch):
    _set_fast(fast, monkeypatch)
    torch.manual_seed(1)
    net.zero_grad()
    t, n = resets.shape
    seq = {k: v.reshape(t, n, *v.shape[1:]) for k, v in obs.items()}
    mean, value, h = net.forward_sequence(seq, net.initial_hidden(n) + 0.1, resets)
    g = torch.Generator().manual_seed(2)
    loss = (mean * torch.randn(mean.shape, generator=g)).sum() + (
        value * torch.randn(value.shape, generator=g)
    ).sum()
    loss = loss + (h * torch.randn(h.shape, generator=g)).sum()
    loss.backward()
    return (
        mean.detach(),
        value.detach(),
        {k: p.grad.clone() for k, p in net.named_parameters() if p.grad is not None},
    )


@pytest.mark.parametrize("name", ["attngraph", "multisoc"])
def test_the_update_path_matches_the_reference_computation(name, monkeypatch):
    torch.manual_seed(0)
    net = AttnGraph("small") if name == "attngraph" else MultiSoc("small")
    net.train()
    with torch.no_grad():  # a trained-like network: the 0.01-gain mean head would hide errors
        net.mean_head.weight.normal_()
    t, n = 4, 24
    obs = _obs(t * n, r=2 if name == "multisoc" else 0)
    obs.update(net.draw_extras(obs))
    resets = torch.rand(t, n, generator=torch.Generator().manual_seed(3)) < 0.2
    ref = _grads(net, obs, resets, False, monkeypatch)
    fast = _grads(net, obs, resets, True, monkeypatch)
    assert torch.allclose(ref[0], fast[0], atol=1e-5) and torch.allclose(ref[1], fast[1], atol=1e-5)
    assert ref[2].keys() == fast[2].keys()
    for k in ref[2]:
        scale = max(float(ref[2][k].abs().max()), 1e-3)
        assert float((ref[2][k] - fast[2][k]).abs().max()) <= 1e-4 * scale, k


@pytest.mark.parametrize("name", ["attngraph", "multisoc"])
def test_acting_and_evaluation_are_untouched_bit_for_bit(name, monkeypatch):
    torch.manual_seed(0)
    net = AttnGraph("small") if name == "attngraph" else MultiSoc("small")
    obs = _obs(64, r=2 if name == "multisoc" else 0)
    outs = []
    for fast in (False, True):
        _set_fast(fast, monkeypatch)
        for mode in ("train", "eval"):
            getattr(net, mode)()
            torch.manual_seed(5)  # MultiSoc's Gumbel noise in train mode
            with torch.no_grad():
                outs.append(net(dict(obs), net.initial_hidden(64), torch.ones(64, dtype=torch.bool)))
    for a, b in zip(outs[:2], outs[2:]):
        for x, y in zip(a, b):
            assert torch.equal(x, y)


def test_gru_sequence_is_the_cell_loop_with_resets():
    torch.manual_seed(0)
    cell = torch.nn.GRUCell(8, 6)
    t, n = 5, 7
    x = torch.randn(t, n, 8, requires_grad=True)
    h0 = torch.randn(n, 6, requires_grad=True)
    resets = torch.rand(t, n) < 0.3
    g = torch.randn(t, n, 6)

    def loop():
        h, hs = h0, []
        for i in range(t):
            h = cell(x[i], torch.where(resets[i, :, None], torch.zeros(()), h))
            hs.append(h)
        return torch.stack(hs)

    res = []
    for f in (loop, lambda: gru_sequence(cell, x, h0, resets)):
        cell.zero_grad()
        x.grad = h0.grad = None
        out = f()
        (out * g).sum().backward()
        res.append([out.detach(), x.grad, h0.grad] + [p.grad for p in cell.parameters()])
    for a, b in zip(*res):
        assert torch.allclose(a, b, atol=1e-5, rtol=1e-5)
    # a stale non-finite hidden does not leak through a reset
    bad = h0.detach().clone()
    bad[0] = float("nan")
    r = torch.zeros(t, n, dtype=torch.bool)
    r[0, 0] = True
    with torch.enable_grad():
        out = gru_sequence(cell, x, bad, r)
    assert torch.isfinite(out[:, 0]).all()


def test_graph_attention_kernel_on_a_subset_of_queries_matches_padded_attention():
    """segment_graph_attention for some queries of each row (the self-edge rule, outputs and
    probabilities, both differentiated) against masked softmax attention on the padded rows."""
    from multiprox.graph.attention import masked_softmax
    from multiprox.graph.common import Packing
    from multiprox.graph.segment_attention import segment_graph_attention

    g = torch.Generator().manual_seed(0)
    m, w, heads, e = 9, 7, 2, 8
    counts = torch.tensor([1, 2, 7, 3, 0, 5, 4, 6, 1])
    mask = torch.arange(w) < counts[:, None]
    pk = Packing(mask)
    self_ok = torch.tensor([1, 2, 3, 1, 0, 2, 1, 4, 1])
    qkv = torch.randn(int(counts.sum()), 3 * e, generator=g, requires_grad=True)
    queries = torch.tensor([0, 2, 3, 5, 9, 11, 13, 14, int(counts.sum()) - 1])  # some of every kind
    out, probs = segment_graph_attention(qkv, pk, heads, self_ok, queries=queries)
    g_out, g_p = torch.randn(out.shape, generator=g), torch.randn(probs.shape, generator=g)
    (out * g_out).sum().add((probs * g_p).sum()).backward()
    fast = (out.detach(), probs.detach(), qkv.grad.clone())

    qkv.grad = None
    pad = pk.pad(qkv)  # (M, W, 3E)
    d = e // heads
    q, k, v = pad.reshape(m, pk.width, 3, heads, d).permute(2, 0, 3, 1, 4).unbind(0)  # (M, h, W, d)
    slot = torch.arange(pk.width)
    eye = torch.eye(pk.width, dtype=torch.bool)
    allowed = pk.mask[:, None, :] & (~eye | (slot < self_ok[:, None]).unsqueeze(2))  # (M, W, W)
    p = masked_softmax(q @ k.transpose(-2, -1) / d**0.5, allowed.unsqueeze(1))  # (M, h, W, W)
    o = (p @ v).transpose(1, 2).reshape(m * pk.width, e)
    rows, slots = pk.rows[queries], queries - pk.starts[pk.rows[queries]]
    ref_out = o[rows * pk.width + slots]
    ref_p = p[rows, :, slots]  # (nq, h, W)
    (ref_out * g_out).sum().add((ref_p * g_p).sum()).backward()
    assert torch.allclose(fast[0], ref_out, atol=1e-6) and torch.allclose(fast[1], ref_p, atol=1e-6)
    assert torch.allclose(fast[2], qkv.grad, atol=1e-5)
