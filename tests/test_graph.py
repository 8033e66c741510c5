"""Tests of multiprox.graph: masked attention, AttnGraph, MultiSoc."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from multiprox.graph import (
    NETWORKS,
    AttnGraph,
    MultiHeadAttention,
    MultiSoc,
    build_nodes,
    make_network,
    masked_attention,
    masked_softmax,
)

NETS = [AttnGraph, MultiSoc]


def make_obs(n=6, h=5, r=2, p_detect=0.7, seed=0, lead=()):
    """Random observation following the env contract (masked entries are 0)."""
    g = torch.Generator().manual_seed(seed)
    shape = tuple(lead) + (n,)
    hmask = torch.rand(*shape, h, generator=g) < p_detect
    rmask = torch.rand(*shape, r, generator=g) < p_detect
    humans = (torch.rand(*shape, h, 2, generator=g) * 10 - 5) * hmask.unsqueeze(-1)
    robots = (torch.rand(*shape, r, 4, generator=g) * 6 - 3) * rmask.unsqueeze(-1)
    ego = torch.randn(*shape, 12, generator=g)
    return {"ego": ego, "humans": humans, "human_mask": hmask, "robots": robots, "robot_mask": rmask}


def step(net, obs, h=None, reset=None, state=None):
    n = obs["ego"].shape[0]
    h = net.initial_hidden(n) if h is None else h
    reset = torch.zeros(n) if reset is None else reset
    return net(obs, h, reset, state=state)


# ---------------------------------------------------------------------------------------------
# attention
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kdim,vdim", [(None, None), (6, 10)])
def test_mha_matches_torch(kdim, vdim):
    torch.manual_seed(0)
    e, heads, b, lq, lk = 16, 4, 5, 3, 7
    ref = nn.MultiheadAttention(e, heads, kdim=kdim, vdim=vdim, batch_first=True)
    with torch.no_grad():  # non-zero biases so they are tested too
        ref.in_proj_bias.normal_()
        ref.out_proj.bias.normal_()
    ours = MultiHeadAttention(e, heads, kdim=kdim, vdim=vdim).load_from_torch(ref)
    q = torch.randn(b, lq, e)
    k = torch.randn(b, lk, kdim or e)
    v = torch.randn(b, lk, vdim or e)
    mask = torch.rand(b, lk) < 0.6
    mask[0] = True
    mask[1] = False  # fully masked row: torch gives NaN, we give zeros
    mask[2, :] = False
    mask[2, 3] = True  # single valid key
    out, w = ours(q, k, v, key_mask=mask, need_weights=True)
    ref_out, ref_w = ref(q, k, v, key_padding_mask=~mask, need_weights=True)
    valid = mask.any(-1)
    assert torch.allclose(out[valid], ref_out[valid], atol=1e-5)
    assert torch.allclose(w[valid], ref_w[valid], atol=1e-5)
    assert torch.equal(out[1], ours.out_proj.bias.expand(lq, e))  # zero context -> out bias
    # no mask at all
    assert torch.allclose(ours(q, k, v), ref(q, k, v)[0], atol=1e-5)


def test_masked_attention_hand_cases():
    torch.manual_seed(1)
    q = torch.randn(2, 3, 4)
    k = torch.randn(2, 5, 4)
    v = torch.randn(2, 5, 6)
    # single valid key -> its value, whatever the scores
    mask = torch.zeros(2, 5, dtype=torch.bool)
    mask[0, 2] = True
    mask[1, 4] = True
    out = masked_attention(q, k, v, mask)
    assert torch.allclose(out[0], v[0, 2].expand(3, 6))
    assert torch.allclose(out[1], v[1, 4].expand(3, 6))
    # uniform scores (zero queries) -> mean of the valid values
    mask = torch.tensor([[True, False, True, True, False], [True] * 5])
    out = masked_attention(torch.zeros_like(q), k, v, mask)
    assert torch.allclose(out[0], v[0, [0, 2, 3]].mean(0).expand(3, 6), atol=1e-6)
    assert torch.allclose(out[1], v[1].mean(0).expand(3, 6), atol=1e-6)
    # explicit 2-key case: weights softmax([s1, s2])
    q1 = torch.tensor([[[1.0, 0.0]]])
    k1 = torch.tensor([[[2.0, 0.0], [0.0, 1.0]]])
    v1 = torch.tensor([[[1.0], [3.0]]])
    s = torch.tensor([2.0, 0.0]) / math.sqrt(2)
    w = torch.softmax(s, 0)
    assert torch.allclose(masked_attention(q1, k1, v1), (w[0] * 1 + w[1] * 3).view(1, 1, 1))


def test_single_key_mha_is_value_projection():
    torch.manual_seed(2)
    mha = MultiHeadAttention(8, 2, kdim=3, vdim=5)
    q, k, v = torch.randn(4, 2, 8), torch.randn(4, 6, 3), torch.randn(4, 6, 5)
    mask = torch.zeros(4, 6, dtype=torch.bool)
    mask[torch.arange(4), torch.tensor([0, 5, 2, 2])] = True
    out = mha(q, k, v, mask)
    expect = mha.out_proj(mha.v_proj(v[torch.arange(4), torch.tensor([0, 5, 2, 2])]))
    assert torch.allclose(out, expect.unsqueeze(1).expand(4, 2, 8), atol=1e-6)


def test_fully_masked_rows_zero_and_finite_grads():
    q = torch.randn(3, 2, 4, requires_grad=True)
    k = torch.randn(3, 5, 4, requires_grad=True)
    v = torch.randn(3, 5, 4, requires_grad=True)
    mask = torch.zeros(3, 5, dtype=torch.bool)
    mask[2, 1:3] = True
    out = masked_attention(q, k, v, mask)
    assert torch.equal(out[:2], torch.zeros(2, 2, 4))
    out.sum().backward()
    for t in (q, k, v):
        assert torch.isfinite(t.grad).all()
    assert torch.equal(q.grad[:2], torch.zeros(2, 2, 4))
    # zero keys at all
    out = masked_attention(q, k[:, :0], v[:, :0], mask[:, :0])
    assert out.shape == (3, 2, 4) and torch.equal(out, torch.zeros(3, 2, 4))
    # module, fully masked
    mha = MultiHeadAttention(4, 2)
    x = torch.randn(2, 3, 4, requires_grad=True)
    y = mha(x, x, x, torch.zeros(2, 3, dtype=torch.bool))
    y.sum().backward()
    assert torch.isfinite(y).all() and torch.isfinite(x.grad).all()
    assert all(torch.isfinite(p.grad).all() for p in mha.parameters())
    w = masked_softmax(torch.randn(2, 3), torch.zeros(2, 3, dtype=torch.bool))
    assert torch.equal(w, torch.zeros(2, 3))


# ---------------------------------------------------------------------------------------------
# networks: interface
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", NETS)
def test_shapes_and_interface(cls):
    torch.manual_seed(0)
    net = cls("small")
    obs = make_obs(n=7)
    h0 = net.initial_hidden(7)
    assert h0.shape == (7, net.hidden_size) and torch.equal(h0, torch.zeros_like(h0))
    mean, value, h = step(net, obs)
    assert mean.shape == (7, 2) and value.shape == (7,) and h.shape == (7, net.hidden_size)
    assert isinstance(net.log_std, nn.Parameter) and net.log_std.shape == (2,)
    assert torch.allclose(net.log_std, torch.full((2,), -0.5))
    d = net.distribution(mean)
    assert d.sample().shape == (7, 2)
    # rebuild from config
    twin = make_network(cls.name, **net.config())
    twin.load_state_dict(net.state_dict())
    net.eval(), twin.eval()
    m1, v1, _ = step(net, obs)
    m2, v2, _ = step(twin, obs)
    assert torch.equal(m1, m2) and torch.equal(v1, v2)
    assert NETWORKS[cls.name] is cls
    with pytest.raises(TypeError, match="no_such_size"):
        cls("small", no_such_size=3)
    with pytest.raises(ValueError, match="preset"):
        cls("huge")


@pytest.mark.parametrize("cls", NETS)
def test_forward_sequence_equals_steps(cls):
    torch.manual_seed(0)
    net = cls("small", critic_state_dim=5).eval()
    t, n = 9, 6
    obs_seq = make_obs(n=n, h=8, r=3, seed=3, lead=(t,))
    state_seq = torch.randn(t, n, 5)
    resets = torch.rand(t, n) < 0.25
    h0 = torch.randn(n, net.hidden_size)
    means, values, h_last = net.forward_sequence(obs_seq, h0, resets, state_seq=state_seq)
    assert means.shape == (t, n, 2) and values.shape == (t, n) and h_last.shape == h0.shape
    h = h0
    for i in range(t):
        m, v, h = net({k: x[i] for k, x in obs_seq.items()}, h, resets[i], state=state_seq[i])
        assert torch.allclose(m, means[i], atol=1e-6, rtol=0)
        assert torch.allclose(v, values[i], atol=1e-6, rtol=0)
    assert torch.allclose(h, h_last, atol=1e-6, rtol=0)


def test_forward_sequence_equals_steps_multisoc_train_without_noise():
    torch.manual_seed(0)
    net = MultiSoc("small", gumbel_noise=False).train()
    obs_seq = make_obs(n=4, h=6, r=2, seed=4, lead=(5,))
    resets = torch.zeros(5, 4)
    means, _, _h_last = net.forward_sequence(obs_seq, net.initial_hidden(4), resets)
    h = net.initial_hidden(4)
    for i in range(5):
        m, _, h = net({k: x[i] for k, x in obs_seq.items()}, h, resets[i])
        assert torch.allclose(m, means[i], atol=1e-6, rtol=0)


@pytest.mark.parametrize("cls", NETS)
def test_reset_zeroes_hidden(cls):
    torch.manual_seed(0)
    net = cls("small").eval()
    obs = make_obs(n=4)
    h = torch.randn(4, net.hidden_size)
    h[1] = float("nan")  # even a broken hidden state must not leak through a reset
    reset = torch.tensor([1.0, 1.0, 0.0, 0.0])
    m, _v, h1 = net(obs, h, reset)
    m0, _v0, h0 = net(obs, net.initial_hidden(4), torch.zeros(4))
    assert torch.equal(m[:2], m0[:2]) and torch.equal(h1[:2], h0[:2])
    assert not torch.allclose(h1[2:], h0[2:])
    m_b, _, _ = net(obs, h, reset.bool())
    assert torch.equal(m_b, m)


@pytest.mark.parametrize("cls", NETS)
@pytest.mark.parametrize("h,r", [(0, 0), (0, 3), (5, 0), (30, 4), (1, 1)])
def test_any_number_of_humans_and_robots(cls, h, r):
    torch.manual_seed(0)
    net = cls("small")
    obs = make_obs(n=5, h=h, r=r, seed=h + 10 * r)
    mean, value, _hid = step(net, obs)
    assert torch.isfinite(mean).all() and torch.isfinite(value).all()
    (mean.sum() + value.sum()).backward()
    assert all(p.grad is None or torch.isfinite(p.grad).all() for p in net.parameters())


@pytest.mark.parametrize("cls", NETS)
def test_no_detected_human_equals_no_human(cls):
    torch.manual_seed(0)
    net = cls("small").eval()
    obs = make_obs(n=3, h=6, r=2)
    obs["human_mask"][:] = False
    obs["humans"].zero_()
    empty = dict(obs, humans=obs["humans"][:, :0], human_mask=obs["human_mask"][:, :0])
    m1, v1, _ = step(net, obs)
    m2, v2, _ = step(net, empty)
    assert torch.allclose(m1, m2, atol=1e-6) and torch.allclose(v1, v2, atol=1e-6)


def test_attngraph_ignores_robots():
    torch.manual_seed(0)
    net = AttnGraph("small").eval()
    obs = make_obs(n=4, h=5, r=3)
    m1, _, _ = step(net, obs)
    no_robots = {k: obs[k] for k in ("ego", "humans", "human_mask")}
    m2, _, _ = step(net, no_robots)
    assert torch.equal(m1, m2)


def _permute(obs, key, mask_key, perm):
    return dict(obs, **{key: obs[key][:, perm], mask_key: obs[mask_key][:, perm]})


@pytest.mark.parametrize("cls", NETS)
def test_permutation_invariance(cls):
    torch.manual_seed(0)
    net = cls("small").eval()
    obs = make_obs(n=5, h=9, r=4, seed=7)
    m0, v0, h0 = step(net, obs)
    perm = torch.randperm(9)
    m1, v1, h1 = step(net, _permute(obs, "humans", "human_mask", perm))
    assert torch.allclose(m0, m1, atol=1e-5) and torch.allclose(v0, v1, atol=1e-5)
    assert torch.allclose(h0, h1, atol=1e-5)
    m2, _, _ = step(net, _permute(obs, "robots", "robot_mask", torch.randperm(4)))
    assert torch.allclose(m0, m2, atol=1e-5)


@pytest.mark.parametrize("cls", NETS)
def test_masked_entities_have_no_influence(cls):
    torch.manual_seed(0)
    net = cls("small").eval()
    obs = make_obs(n=6, h=8, r=3, seed=5)
    m0, v0, h0 = step(net, obs)
    noisy = {k: v.clone() for k, v in obs.items()}
    hm, rm = obs["human_mask"], obs["robot_mask"]
    noisy["humans"][~hm] = torch.randn(int((~hm).sum()), 2) * 5
    noisy["robots"][~rm] = torch.randn(int((~rm).sum()), 4) * 5
    i, j = (~hm).nonzero()[0]
    noisy["humans"][i, j] = float("nan")  # even garbage in a padded slot must not leak
    assert torch.isnan(noisy["humans"]).any()
    m1, v1, h1 = step(net, noisy)
    assert torch.equal(m0, m1) and torch.equal(v0, v1) and torch.equal(h0, h1)
    # whereas a detected human does matter
    moved = {k: v.clone() for k, v in obs.items()}
    idx = hm.nonzero()[0]
    moved["humans"][idx[0], idx[1]] += 1.0
    m2, _, _ = step(net, moved)
    assert not torch.allclose(m0[idx[0]], m2[idx[0]])


def test_multisoc_uses_other_robots():
    torch.manual_seed(0)
    net = MultiSoc("small").eval()
    obs = make_obs(n=4, h=3, r=2, p_detect=1.0)
    m0, _, _ = step(net, obs)
    moved = dict(obs, robots=obs["robots"] + 1.0)
    m1, _, _ = step(net, moved)
    assert not torch.allclose(m0, m1)


@pytest.mark.parametrize("cls", NETS)
def test_critic_state(cls):
    torch.manual_seed(0)
    net = cls("small", critic_state_dim=7).eval()
    obs = make_obs(n=4)
    s = torch.randn(4, 7)
    m1, v1, _ = step(net, obs, state=s)
    m2, v2, _ = step(net, obs, state=s + 1.0)
    assert torch.equal(m1, m2)  # the actor never sees the global state
    assert not torch.allclose(v1, v2)
    assert net.config()["critic_state_dim"] == 7
    with pytest.raises(ValueError, match="critic_state_dim"):
        step(net, obs)
    with pytest.raises(ValueError, match="critic_state_dim"):
        step(net, obs, state=s[:, :3])
    local = cls("small").eval()  # a local critic ignores a global state
    assert torch.equal(step(local, obs, state=s)[1], step(local, obs)[1])


@pytest.mark.parametrize("cls", NETS)
def test_gradients_reach_every_parameter(cls):
    torch.manual_seed(0)
    net = cls("small").train()
    obs = make_obs(n=8, h=6, r=3, p_detect=0.9)
    mean, value, _ = step(net, obs, h=torch.randn(8, net.hidden_size))
    logp = net.distribution(mean).log_prob(torch.zeros_like(mean)).sum()
    (logp + value.sum()).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


# ---------------------------------------------------------------------------------------------
# MultiSoc specifics
# ---------------------------------------------------------------------------------------------
def test_multisoc_nodes_layout():
    obs = make_obs(n=2, h=3, r=2, p_detect=1.0)
    obs["human_mask"][0, 1] = False
    nodes, mask = build_nodes(obs)
    assert nodes.shape == (2, 6, 16) and mask.shape == (2, 6)
    assert mask[:, 0].all() and not mask[0, 4]
    assert torch.equal(nodes[:, 0, 4:7], torch.tensor([[1.0, 0, 0]] * 2))
    assert torch.equal(nodes[:, 1:3, 4:7], torch.tensor([0, 1.0, 0]).expand(2, 2, 3))
    assert torch.equal(nodes[1, 3:, 4:7], torch.tensor([0, 0, 1.0]).expand(3, 3))
    assert torch.equal(nodes[0, 4], torch.zeros(16))  # undetected human
    assert torch.equal(nodes[:, 1:3, :4], obs["robots"])
    assert torch.equal(nodes[1, 3:, :2], obs["humans"][1])
    assert torch.equal(nodes[:, 3:, 2:4], torch.zeros(2, 3, 2))  # humans: no velocity
    assert torch.equal(nodes[:, 0, 2:4], obs["ego"][:, 6:8])
    assert torch.allclose(nodes[:, 0, 9], obs["ego"][:, 4:6].norm(dim=-1))
    assert torch.equal(nodes[:, 1:, 7:], torch.zeros(2, 5, 9))  # goal block: ego only


def test_multisoc_eval_determinism_and_temperature():
    torch.manual_seed(0)
    net = MultiSoc("small")
    obs = make_obs(n=6, h=10, r=3, p_detect=1.0)
    net.eval()
    a, _, _ = step(net, obs)
    b, _, _ = step(net, obs)
    assert torch.equal(a, b)
    net.train()
    c, _, _ = step(net, obs)
    d, _, _ = step(net, obs)
    assert not torch.allclose(c, d)  # Gumbel noise in train mode
    assert net.temperature == pytest.approx(0.05)
    net.set_progress(0.5)
    assert net.temperature == pytest.approx(0.04)
    net.set_progress(2.0)
    assert net.temperature == pytest.approx(0.03)
    # the annealing state travels with the checkpoint
    twin = MultiSoc(**net.config())
    twin.load_state_dict(net.state_dict())
    assert twin.temperature == pytest.approx(0.03)
    AttnGraph("small").set_progress(0.7)  # no-op, must exist


def test_multisoc_edge_samples_are_masked_and_sum_to_the_heads():
    torch.manual_seed(0)
    net = MultiSoc("small").eval()
    obs = make_obs(n=5, h=12, r=3, p_detect=0.6, seed=2)
    _nodes, mask, s = net.graph(obs)
    k = net.edge_selector.num_heads
    assert s.shape == (5, 16)
    assert torch.equal(s[~mask], torch.zeros(int((~mask).sum())))  # no edge to absent nodes
    # each head's sample sums to 1 over the ego's allowed edges (its own self-edge included)
    assert torch.allclose(s.sum(-1), torch.full((5,), float(k)), atol=1e-5)
    # with Gumbel noise each head samples (nearly) one edge at tau = 0.05: k edges carry it all
    net.train()
    _, _, s = net.graph(obs)
    top = s.sort(-1, descending=True).values[:, :k].sum(-1)
    assert (top > 0.85 * k).all() and top.mean() > 0.9 * k


def test_multisoc_two_hops_reach_human_human_relations():
    # hop 2 restricted to one human A: moving human B, which only A's hop-1 aggregation (and the
    # ego's own) sees, must still change the robot's output; a one-hop network would not see it
    torch.manual_seed(0)
    net = MultiSoc("small").eval()
    net.pack_entities = False  # the hooks below act on the padded path (the packed one equals it)
    obs = make_obs(n=1, h=2, r=0, p_detect=1.0, seed=3)
    keep = torch.tensor([[False, True, False]])  # ego, A, B: A only
    hook = net.gat.register_forward_pre_hook(lambda mod, args: (args[0], keep))
    try:
        x0 = net.encode(obs)
        moved = {k: v.clone() for k, v in obs.items()}
        moved["humans"][0, 1] += torch.tensor([3.0, -2.0])  # B moves
        x1 = net.encode(moved)
        # (a one-hop network gives exactly 0 here: hop 2 reads A's node only)
        assert (x0 - x1).abs().max() > 1e-5
        # and what hop 2 reads is A's hop-1 output alone: the ego's own hop-1 row is not used
        calls = []
        h2 = net.edge_selector.register_forward_hook(lambda mod, a, out: calls.append(out[0]))
        net.encode(obs)
        h2.remove()
        (hop1,) = calls
        ctx = net.gat(hop1, keep)
        ego_changed = hop1.clone()
        ego_changed[0, 0] += 3.0
        assert torch.allclose(ctx, net.gat(ego_changed, keep), atol=1e-6)
    finally:
        hook.remove()


@pytest.mark.parametrize("pack", [False, True])
def test_multisoc_hard_mask_drops_weak_edges(pack):
    torch.manual_seed(0)
    net = MultiSoc("small").train()
    net.pack_entities = pack
    obs = make_obs(n=8, h=10, r=2, p_detect=0.8, seed=4)
    noise = {"gumbel": net.draw_extras(obs)["gumbel"]}
    seen = []
    if pack:  # keep is on the packed layout there: map it back to the node slots
        packed, pruned = net.gat.forward_packed, net._hop2_segments  # acting's path, the update's
        net.gat.forward_packed = lambda x, keep, pk: (seen.append(pk.scatter(keep)), packed(x, keep, pk))[1]
        net._hop2_segments = lambda q, c, keep, pk, r: (
            seen.append(pk.scatter(keep)),
            pruned(q, c, keep, pk, r),
        )[1]
        step(net, {**obs, **noise})
        del net.gat.forward_packed, net._hop2_segments
    else:
        hook = net.gat.register_forward_pre_hook(lambda mod, args: seen.append(args[1]))
        step(net, {**obs, **noise})
        hook.remove()
    _, mask, s = net.graph({**obs, **noise})
    (keep,) = seen
    assert torch.equal(keep, (s >= 0.1) & mask)
    assert (keep.sum(-1) <= net.edge_selector.num_heads + 2).all()  # a few edges, not all


def test_multisoc_noise_is_an_input_so_the_update_can_reuse_it():
    torch.manual_seed(0)
    net = MultiSoc("small").train()
    obs = make_obs(n=6, h=8, r=2, p_detect=0.8)
    extras = net.draw_extras(obs)
    assert extras["gumbel"].shape == (6, 4, 1 + 2 + 8)
    assert net.extra_obs_spec(8, 2) == {"gumbel": ((4, 11), torch.float32)}
    a, _, _ = step(net, {**obs, **extras})
    b, _, _ = step(net, {**obs, **extras})
    c, _, _ = step(net, obs)  # fresh noise
    assert torch.equal(a, b) and not torch.allclose(a, c)
    assert MultiSoc("small", gumbel_noise=False).extra_obs_spec(8, 2) == {}
    assert MultiSoc("small").eval().draw_extras(obs) == {}


def test_policy_stores_the_noise_and_the_ratio_is_one_at_theta_old():
    from multiprox.mappo.policy import Policy

    torch.manual_seed(0)
    policy = Policy(MultiSoc("small")).train()
    with torch.no_grad():  # a trained-like actor (the 0.01-gain init hides the noise's effect)
        policy.net.mean_head.weight.normal_()
    obs = make_obs(n=6, h=8, r=2, p_detect=0.8)
    h0 = policy.initial_hidden(6)
    reset = torch.ones(6, dtype=torch.bool)
    obs_t = dict(obs)
    action, logp, _, _ = policy.act(obs_t, h0, reset)
    assert "gumbel" in obs_t  # stored with the observation
    seq = {k: v.unsqueeze(0) for k, v in obs_t.items()}
    new_logp, _, _ = policy.evaluate_actions(seq, h0, reset.unsqueeze(0), action.unsqueeze(0))
    assert torch.allclose(new_logp[0], logp, atol=1e-6)
    fresh = {k: v.unsqueeze(0) for k, v in obs.items()}  # without it: noisy ratio
    other, _, _ = policy.evaluate_actions(fresh, h0, reset.unsqueeze(0), action.unsqueeze(0))
    assert (other[0] - logp).abs().max() > 1e-5


# ---------------------------------------------------------------------------------------------
# parameter counts
# ---------------------------------------------------------------------------------------------
def test_parameter_counts(capsys):
    counts = {}
    for cls in NETS:
        for preset in ("small", "paper"):
            net = cls(preset)
            counts[(cls.name, preset)] = net.num_parameters()
            mean, _value, h = step(net, make_obs(n=2, h=4, r=2))
            assert h.shape == (2, net.hidden_size) and torch.isfinite(mean).all()
    with capsys.disabled():
        print("\nparameter counts:", counts)
    assert 2.2e6 < counts[("attngraph", "paper")] < 2.7e6  # (A): about 2.5 M
    assert counts[("attngraph", "small")] < 150_000
    assert counts[("multisoc", "small")] < 150_000
    # the authors' GHR network uses 1,747,591 parameters (its unused heads left out): within 15%
    assert abs(counts[("multisoc", "paper")] / 1_747_591 - 1) < 0.15


# ---------------------------------------------------------------------------------------------
# packed encoders (per-entity layers on the present entities only)
# ---------------------------------------------------------------------------------------------
def test_packing_layout_and_round_trip():
    from multiprox.graph.common import Packing

    mask = torch.tensor([[True, False, True, False], [False, False, False, False], [True, True, True, True]])
    x = torch.arange(12.0).reshape(3, 4, 1) + 1
    pk = Packing(mask)
    assert pk.width == 4 and pk.counts.tolist() == [2, 0, 4] and pk.starts.tolist() == [0, 2, 2]
    assert pk.pack(x).squeeze(1).tolist() == [1.0, 3.0, 9.0, 10.0, 11.0, 12.0]
    assert pk.gather(x).squeeze(-1).tolist() == [[1, 3, 0, 0], [0, 0, 0, 0], [9, 10, 11, 12]]
    assert pk.mask.tolist() == [[True, True, False, False], [False] * 4, [True] * 4]
    assert torch.equal(pk.scatter(pk.gather(x)), x * mask.unsqueeze(-1))
    assert torch.equal(pk.unpad(pk.pad(pk.pack(x))), pk.pack(x))
    narrow = Packing(mask[:2])  # the width is the batch's largest count
    assert narrow.width == 2 and narrow.gather(x[:2]).shape == (2, 2, 1)
    empty = Packing(torch.zeros(3, 5, dtype=torch.bool))
    assert empty.width == 0 and empty.gather(torch.ones(3, 5, 2)).shape == (3, 0, 2)
    assert torch.equal(empty.scatter(empty.gather(torch.ones(3, 5, 2))), torch.zeros(3, 5, 2))


@pytest.mark.parametrize(
    "counts, split",
    [
        ([0] * 10 + [15], True),
        ([2, 3, 1, 2, 15, 2, 3, 0, 14, 2], True),
        ([4, 4, 4, 3], False),
        ([15] * 3, False),
    ],
)
def test_packing_groups_and_grouped_attention_equal_the_padded_one(counts, split, monkeypatch):
    from multiprox.graph.attention import MultiHeadAttention
    from multiprox.graph.common import Packing

    g = torch.Generator().manual_seed(3)
    mask = torch.zeros(len(counts), 15, dtype=torch.bool)
    for i, c in enumerate(counts):  # the present slots anywhere in the row
        mask[i, torch.randperm(15, generator=g)[:c]] = True
    pk = Packing(mask)
    assert pk.groups() == [(pk, None)]  # below min_group_work: one group
    monkeypatch.setattr(Packing, "min_group_work", 0)
    groups = pk.groups()
    rows_x_width2 = sum(sub.shape[0] * sub.width**2 for sub, _ in groups)
    if len(groups) == 2:  # a real saving, a partition of the rows and of the entities, order kept
        assert rows_x_width2 <= 0.7 * pk.shape[0] * pk.width**2
        (narrow, e0), (wide, e1) = groups
        assert narrow.width < wide.width == pk.width
        assert sorted(torch.cat([e0, e1]).tolist()) == list(range(int(mask.sum())))
        assert (e0.diff() > 0).all() and (e1.diff() > 0).all()
        assert narrow.shape[0] + wide.shape[0] == len(counts)
    else:
        assert groups == [(pk, None)]
    assert (len(groups) == 2) == split
    torch.manual_seed(0)
    mha = MultiHeadAttention(16, 4)
    x = torch.randn(len(counts), 15, 16, requires_grad=True)
    ref = mha(x, x, x, key_mask=mask)[mask]
    got = mha.forward_packed(pk.pack(x), pk.pack(x), pk.pack(x), pk)
    assert got.shape == ref.shape and torch.allclose(got, ref, atol=1e-6)
    (gx,) = torch.autograd.grad((got * torch.arange(got.numel()).reshape(got.shape)).sum(), x)
    (rx,) = torch.autograd.grad((ref * torch.arange(ref.numel()).reshape(ref.shape)).sum(), x)
    assert torch.allclose(gx, rx, atol=1e-4)


def _packed_vs_padded(net, obs, state=None):
    """Outputs and parameter gradients of both encoder paths on the same inputs."""
    out = {}
    n = obs["ego"].shape[0]
    h = torch.randn(n, net.hidden_size, generator=torch.Generator().manual_seed(5))
    for pack in (False, True):
        net.pack_entities = pack
        net.zero_grad()
        mean, value, h1 = net(obs, h, torch.zeros(n), state=state)
        (mean.square().sum() + value.square().sum() + h1.sum()).backward()
        grads = {k: p.grad.clone() for k, p in net.named_parameters() if p.grad is not None}
        out[pack] = (mean, value, h1, grads)
    net.pack_entities = True
    return out[False], out[True]


@pytest.mark.parametrize("cls", NETS)
@pytest.mark.parametrize("preset", ["small", "paper"])
@pytest.mark.parametrize("r", [0, 3])
def test_packed_encoder_equals_padded(cls, preset, r, monkeypatch):
    from multiprox.graph.common import Packing

    monkeypatch.setattr(Packing, "min_group_work", 0)  # group rows even in this small batch
    torch.manual_seed(0)
    net = cls(preset, critic_state_dim=4).train()
    obs = make_obs(n=24, h=15, r=max(r, 1), p_detect=0.3, seed=7)
    if r == 0:
        del obs["robots"], obs["robot_mask"]
    else:
        obs["robot_mask"][3] = True
    obs["human_mask"][0] = False  # nobody detected
    obs["human_mask"][1] = True  # everybody detected
    obs["humans"][2][~obs["human_mask"][2]] = float("nan")  # padding may hold anything
    obs.update(net.draw_extras(obs))
    assert len(Packing(obs["human_mask"]).groups()) == 2  # the grouped attention is exercised
    if cls is MultiSoc:  # and MultiSoc's encoder on row groups
        from multiprox.graph.multisoc import build_nodes

        assert Packing(build_nodes(obs)[1]).row_split() is not None
    state = torch.randn(24, 4)
    (m0, v0, h0, g0), (m1, v1, h1, g1) = _packed_vs_padded(net, obs, state)
    assert torch.isfinite(m1).all() and torch.isfinite(v1).all()
    for a, b in ((m0, m1), (v0, v1), (h0, h1)):
        assert torch.allclose(a, b, atol=1e-5, rtol=0)
        assert (a - b).abs().max() < 1e-5
    assert g0.keys() == g1.keys() == {k for k, _ in net.named_parameters()} - {"log_std"}
    for k in g0:
        scale = max(1.0, g0[k].abs().max().item())
        assert (g0[k] - g1[k]).abs().max() <= 1e-4 * scale, k
    # the packed path really differs from a broken one: a human that is dropped changes the output
    obs2 = {k: v.clone() for k, v in obs.items()}
    obs2["human_mask"][1, 0] = False
    x2, x3 = net.encode(obs2), net.encode(obs)
    assert (x2[1] - x3[1]).abs().max() > 1e-6 and torch.allclose(x2[2:], x3[2:], atol=1e-6)


@pytest.mark.parametrize("cls", NETS)
def test_packed_encoder_with_nobody_detected_in_the_batch(cls):
    torch.manual_seed(0)
    net = cls("small").eval()
    obs = make_obs(n=5, h=6, r=2, p_detect=0.0)
    obs["robot_mask"][:] = False
    (m0, v0, h0, _), (m1, v1, h1, _) = _packed_vs_padded(net, obs)
    assert torch.allclose(m0, m1, atol=1e-6) and torch.allclose(v0, v1, atol=1e-6)


def test_packed_attention_weights_and_multisoc_graph_match_padded():
    torch.manual_seed(0)
    obs = make_obs(n=16, h=15, r=2, p_detect=0.4, seed=2)
    net = AttnGraph("small")
    w1 = net.attention_weights(obs)
    net.pack_entities = False
    w0 = net.attention_weights(obs)
    assert w1.shape == (16, 15) and torch.allclose(w0, w1, atol=1e-6)
    assert torch.equal(w1 > 0, obs["human_mask"])
    ms = MultiSoc("small").train()
    obs.update(ms.draw_extras(obs))
    n1, k1, s1 = ms.graph(obs)
    ms.pack_entities = False
    n0, k0, s0 = ms.graph(obs)
    assert torch.equal(n0, n1) and torch.equal(k0, k1)
    assert s1.shape == (16, 18) and torch.allclose(s0, s1, atol=1e-5)
    assert torch.equal(s1[~k1], torch.zeros_like(s1[~k1]))


@pytest.mark.parametrize("n", [2, 5, 15, 16, 23])
def test_masked_softmax_short_axis_padding(n):
    # short axes are padded on the CPU (torch's scalar path is 10x slower): same weights
    torch.manual_seed(n)
    scores = torch.randn(7, 3, n, dtype=torch.float64) * 20
    mask = torch.rand(7, 3, n) < 0.6
    mask[0] = False
    w = masked_softmax(scores, mask)
    ref = torch.softmax(scores.masked_fill(~mask, float("-inf")), -1).nan_to_num(0.0)
    assert w.shape == scores.shape and torch.allclose(w, ref, atol=1e-12, rtol=0)
    assert torch.equal(w[~mask], torch.zeros_like(w[~mask])) and torch.equal(w[0], torch.zeros(3, n))
    assert torch.allclose(
        masked_softmax(scores, mask, dim=1).sum(1)[mask.any(1)], torch.ones(()).double(), atol=1e-12
    )
