"""Unit tests of the PPO pieces that need no environment: GAE, buffer chunks, the update."""

import math

import numpy as np
import pytest
import torch

from multiprox.config import ConfigError, load_config
from multiprox.mappo.buffer import RolloutBuffer, compute_gae
from multiprox.mappo.policy import Policy, build_network
from multiprox.mappo.ppo import (
    ValueNormalizer,
    explained_variance,
    masked_mean,
    minibatch_loss,
    ppo_update,
    prepare_batch,
)


def _tn(rows):
    """Rows given per robot (N lists of T) -> (T, N) tensor."""
    return torch.tensor(rows, dtype=torch.float32).T.contiguous()


def test_gae_hand_computed_termination_truncation_and_masked_robots():
    g, lam = 0.5, 0.5
    # row 0: terminates at t=1 (+10), its world resets, new episode t=2..3 (bootstrap 2)
    # row 1: truncated at t=2 (time limit, V(final_obs)=6), new episode at t=3
    # row 2: terminates at t=0, then idle (finished robot, garbage values) until the end
    values = _tn([[1, 2, 3, 4], [1, 1, 1, 1], [5, 100, 100, 100]])
    rewards = _tn([[1, 10, 0, 1], [0, 0, 1, 2], [-10, 0, 0, 0]])
    final_values = _tn([[0, 0, 0, 0], [0, 0, 6, 0], [0, 0, 0, 0]])
    acting = _tn([[1, 1, 1, 1], [1, 1, 1, 1], [1, 0, 0, 0]]).bool()
    terminated = _tn([[0, 1, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0]]).bool()
    truncated = _tn([[0, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0]]).bool()
    next_value = torch.tensor([2.0, 2.0, 100.0])
    adv, ret = compute_gae(rewards, values, final_values, next_value, acting, terminated, truncated, g, lam)
    # by hand: delta_t = r + g*V_next - V, A_t = delta_t + g*lam*A_{t+1} within an episode
    expected = _tn(
        [
            [3.0, 8.0, -1.5, -2.0],  # 1+1-1 + .25*8 | 10-2 | 0+2-3 + .25*(-2) | 1+1-4
            [-0.4375, 0.25, 3.0, 2.0],  # -.5+.25*.25 | -.5+.25*3 | 1+3-1 | 2+1-1
            [-15.0, 0.0, 0.0, 0.0],
        ]
    )  # -10-5, then nothing for the finished robot
    torch.testing.assert_close(adv, expected)
    torch.testing.assert_close(ret, (expected + values) * acting.float())


def test_value_normalizer_running_moments():
    vn = ValueNormalizer()
    x = torch.randn(1000, dtype=torch.float64) * 3 + 2
    vn.update(x[:300])
    vn.update(x[300:])
    assert float(vn.mean) == pytest.approx(float(x.mean()), rel=1e-9)
    assert float(vn.var) == pytest.approx(float(x.var(unbiased=False)), rel=1e-9)
    y = torch.tensor([1.0, -4.0])
    torch.testing.assert_close(vn.denormalize(vn.normalize(y)), y)


def _random_obs(T, N, H=3, R=0, gen=None):
    gen = gen or torch.Generator().manual_seed(0)
    return {
        "ego": torch.randn(T, N, 12, generator=gen),
        "humans": torch.randn(T, N, H, 2, generator=gen) * 3,
        "human_mask": torch.rand(T, N, H, generator=gen) > 0.3,
        "robots": torch.randn(T, N, R, 4, generator=gen),
        "robot_mask": torch.rand(T, N, R, generator=gen) > 0.5,
    }


def _filled_buffer(policy, T=16, N=6, L=8):
    torch.manual_seed(0)
    obs = _random_obs(T, N)
    spec = {k: (tuple(v.shape[2:]), v.dtype) for k, v in obs.items()}
    buf = RolloutBuffer(T, N, spec, policy.hidden_size, L)
    h = policy.initial_hidden(N)
    reset = torch.ones(N, dtype=torch.bool)
    gen = torch.Generator().manual_seed(1)
    for t in range(T):
        o = {k: v[t] for k, v in obs.items()}
        a, lp, v, h_new = policy.act(o, h, reset, None)
        buf.insert_policy_step(t, o, None, h, reset, a, lp, v, v)
        rew = -(a**2).sum(-1) + torch.randn(N, generator=gen) * 0.1
        acting = torch.ones(N, dtype=torch.bool)
        acting[0] = t < 10  # robot 0 finished at t=9 and idles
        term = torch.zeros(N, dtype=torch.bool)
        term[0] = t == 9
        trunc = torch.zeros(N, dtype=torch.bool)
        buf.insert_env_step(t, rew * acting, acting, term, trunc, torch.zeros(N))
        h, reset = h_new, torch.zeros(N, dtype=torch.bool)
    buf.compute_returns(policy.value({k: v[-1] for k, v in obs.items()}, h, reset), 0.99, 0.95)
    return buf


def _full_loss(policy, buf, tc, vn=None):
    data = prepare_batch(buf, vn, update_normalizer=False)
    with torch.no_grad():
        loss, stats = minibatch_loss(policy, data, tc)
    return float(loss), stats


@pytest.mark.parametrize("value_norm", [False, True])
def test_ppo_updates_reduce_loss_on_fixed_batch(value_norm):
    cfg = load_config(
        None,
        {
            "train.lr": 1e-3,
            "train.epochs": 4,
            "train.minibatches": 2,
            "train.clip": 0.2,
            "train.entropy_coef": 0.0,
            "train.chunk_len": 8,
            "train.rollout_steps": 16,
        },
    )
    torch.manual_seed(0)
    policy = Policy(build_network(cfg, 0))
    buf = _filled_buffer(policy)
    vn = ValueNormalizer() if value_norm else None
    if vn is not None:
        vn.update(buf.returns[buf.acting])
    before, _ = _full_loss(policy, buf, cfg.train, vn)
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.train.lr)
    for _ in range(3):
        stats = ppo_update(policy, opt, buf, cfg.train, vn)
    after, after_stats = _full_loss(policy, buf, cfg.train, vn)
    assert after < before - 1e-3
    for k in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac", "grad_norm"):
        assert np.isfinite(stats[k]), k
    assert stats["approx_kl"] >= 0.0


def test_inactive_steps_add_nothing_to_the_loss():
    cfg = load_config(None, {"train.chunk_len": 8, "train.rollout_steps": 16})
    torch.manual_seed(0)
    policy = Policy(build_network(cfg, 0))
    buf = _filled_buffer(policy)
    base, _ = _full_loss(policy, buf, cfg.train)
    # garbage in the idle steps of robot 0 (t >= 10) must not change anything
    buf.actions[10:, 0] = 1e6
    buf.log_probs[10:, 0] = -1e9
    buf.advantages[10:, 0] = 1e9
    buf.returns[10:, 0] = 1e9
    again, _ = _full_loss(policy, buf, cfg.train)
    assert again == pytest.approx(base, rel=1e-6, abs=1e-6)


def test_chunks_restart_from_stored_hidden_and_match_rollout_values():
    """Re-evaluating the chunked rollout reproduces the rollout's log-probs and values."""
    cfg = load_config(None, {"train.chunk_len": 4, "train.rollout_steps": 16})
    torch.manual_seed(0)
    policy = Policy(build_network(cfg, 0))
    buf = _filled_buffer(policy, T=16, N=5, L=4)
    data = buf.chunked()
    with torch.no_grad():
        lp, _, v = policy.evaluate_actions(data["obs"], data["hidden"], data["resets"], data["actions"])
    torch.testing.assert_close(lp, data["log_probs"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(v, data["values"], rtol=1e-4, atol=1e-4)


def test_centralised_critic_needs_state():
    cfg = load_config(None, {"train.critic": "centralised", "policy.network": "multisoc"})
    net = build_network(cfg, state_dim=20)
    assert net.critic_state_dim == 20
    pol = Policy(net)
    obs = {k: v[0] for k, v in _random_obs(1, 4, R=2).items()}
    a, lp, v, h = pol.act(obs, pol.initial_hidden(4), torch.ones(4, dtype=torch.bool), torch.zeros(4, 20))
    assert a.shape == (4, 2) and v.shape == (4,) and lp.shape == (4,)
    # acting without a state works for evaluation (the actor never reads it)
    a2, *_ = pol.act(obs, pol.initial_hidden(4), torch.ones(4, dtype=torch.bool), deterministic=True)
    assert torch.isfinite(a2).all()


def test_buffer_layout_dtypes_and_device():
    """Every field has the documented shape and dtype, and lives on the buffer's device (the
    meta device stands in for a GPU: a tensor that silently lands on the CPU shows up)."""
    spec = {"ego": ((5,), torch.float32), "human_mask": ((2,), torch.bool)}
    buf = RolloutBuffer(6, 3, spec, hidden_size=7, chunk_len=2, state_dim=1, device="meta")
    assert (buf.T, buf.N, buf.L, buf.num_chunks) == (6, 3, 2, 3)
    fields = {
        "obs.ego": buf.obs["ego"],
        "obs.human_mask": buf.obs["human_mask"],
        "state": buf.state,
        "actions": buf.actions,
        "hidden": buf.hidden,
        "next_value": buf.next_value,
        **{
            k: getattr(buf, k)
            for k in (
                "log_probs",
                "values",
                "values_raw",
                "rewards",
                "final_values",
                "acting",
                "resets",
                "terminated",
                "truncated",
                "advantages",
                "returns",
            )
        },
    }
    shapes = {
        "obs.ego": (6, 3, 5),
        "obs.human_mask": (6, 3, 2),
        "state": (6, 3, 1),
        "actions": (6, 3, 2),
        "hidden": (3, 3, 7),
        "next_value": (3,),
    }
    bools = {"obs.human_mask", "acting", "resets", "terminated", "truncated"}
    for name, x in fields.items():
        assert x.device.type == "meta", name
        assert tuple(x.shape) == shapes.get(name, (6, 3)), name
        assert x.dtype == (torch.bool if name in bools else torch.float32), name
    assert RolloutBuffer(6, 3, spec, 7, 2).state is None  # no centralised critic
    with pytest.raises(ValueError, match="rollout length 6 must be a multiple of chunk_len 4"):
        RolloutBuffer(6, 3, spec, 7, 4)


def test_masked_mean_hand_values():
    x = torch.tensor([[1.0, 2.0], [4.0, 8.0]])
    assert float(masked_mean(x, torch.tensor([[False, True], [False, False]]))) == 2.0  # one entry
    assert float(masked_mean(x, torch.tensor([[True, False], [True, True]]))) == pytest.approx(13 / 3)
    assert float(masked_mean(x, torch.zeros(2, 2, dtype=torch.bool))) == 0.0  # none


def test_value_normalizer_small_scales_dtypes_and_floor():
    vn = ValueNormalizer()
    x = torch.linspace(-0.1, 0.1, 101, dtype=torch.float64) + 3.0  # std ~0.058 < 1
    vn.update(x)
    assert float(vn.std) == pytest.approx(float(x.std(unbiased=False)), rel=1e-9)
    y = torch.tensor([3.0, 3.1], dtype=torch.float32)
    z = vn.normalize(y)
    assert z.dtype == torch.float32 and vn.denormalize(z).dtype == torch.float32
    for s in (torch.tensor(3.0), torch.tensor(3.0, dtype=torch.float64)):  # 0-d inputs too
        assert vn.normalize(s).dtype == s.dtype and vn.denormalize(s).dtype == s.dtype
    torch.testing.assert_close(z, ((y.double() - x.mean()) / x.std(unbiased=False)).float())
    # buffers are float64 and saved with the model
    sd = vn.state_dict()
    assert set(sd) == {"mean", "var", "count"} and all(v.dtype == torch.float64 for v in sd.values())
    assert float(sd["count"]) == 101.0
    const = ValueNormalizer()
    const.update(torch.full((10,), 2.0))
    assert float(const.std) == pytest.approx(math.sqrt(1e-5))  # variance floor eps


def _ev_buffer(returns, values, acting):
    buf = RolloutBuffer(len(returns), 1, {}, 1, 1)
    buf.returns = torch.tensor(returns).reshape(-1, 1)
    buf.values = torch.tensor(values).reshape(-1, 1)
    buf.acting = torch.tensor(acting).reshape(-1, 1)
    return buf


def test_explained_variance_hand_values():
    # R = [1, 2, 3, 4], V = [1, 2, 2, 5] (acting), an idle entry with garbage
    buf = _ev_buffer([1.0, 2.0, 3.0, 4.0, 100.0], [1.0, 2.0, 2.0, 5.0, -50.0], [True] * 4 + [False])
    # Var(R) = 1.25, R - V = [0, 0, 1, -1]: Var = 0.5 -> 1 - 0.4
    assert explained_variance(buf) == pytest.approx(0.6)
    # small returns (Var(R) = 0.0625 < 1) and exactly two acting entries still give a value
    assert explained_variance(_ev_buffer([0.5, 1.0], [0.5, 0.5], [True, True])) == pytest.approx(0.0)
    assert math.isnan(explained_variance(_ev_buffer([1.0, 2.0], [0.0, 0.0], [True, False])))
    assert math.isnan(explained_variance(_ev_buffer([2.0, 2.0, 2.0], [1.0, 3.0, 2.0], [True] * 3)))


def test_ppo_update_steps_cover_every_chunk_and_stats_are_step_means(monkeypatch):
    import multiprox.mappo.ppo as ppo_mod

    cfg = load_config(
        None, {"train.epochs": 2, "train.minibatches": 3, "train.chunk_len": 4, "train.rollout_steps": 8}
    )
    torch.manual_seed(0)
    policy = Policy(build_network(cfg, 0))
    buf = _filled_buffer(policy, T=8, N=6, L=4)  # 2 chunks x 6 rows = 12 columns
    seen, stats_log, norms = [], [], []
    real_select, real_loss = ppo_mod.select_chunks, ppo_mod.minibatch_loss
    real_clip = torch.nn.utils.clip_grad_norm_

    def select(data, idx):
        seen.append(idx.tolist())
        return real_select(data, idx)

    def loss_fn(*a, **k):
        loss, stats = real_loss(*a, **k)
        stats_log.append({k: float(v) for k, v in stats.items()})
        return loss, stats

    def clip(*a, **k):
        norms.append(float(real_clip(*a, **k)))
        return torch.tensor(norms[-1])

    monkeypatch.setattr(ppo_mod, "select_chunks", select)
    monkeypatch.setattr(ppo_mod, "minibatch_loss", loss_fn)
    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", clip)
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    out = ppo_update(policy, opt, buf, cfg.train)
    assert [len(s) for s in seen] == [4, 4, 4] * 2  # epochs x minibatches of 4 columns
    for e in range(2):
        assert sorted(sum(seen[3 * e : 3 * e + 3], [])) == list(range(12))  # each epoch: every chunk once
    for k in ("loss", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac"):
        assert out[k] == pytest.approx(np.mean([s[k] for s in stats_log]), rel=1e-6), k
    assert out["grad_norm"] == pytest.approx(np.mean(norms), rel=1e-6)
    assert out["explained_variance"] == pytest.approx(explained_variance(buf))
    # a single gradient step: the stats are that step's
    one = load_config(
        None, {"train.epochs": 1, "train.minibatches": 1, "train.chunk_len": 4, "train.rollout_steps": 8}
    ).train
    out = ppo_update(policy, opt, buf, one)
    assert len(stats_log) == 7 and out["loss"] == pytest.approx(stats_log[-1]["loss"], rel=1e-6)


def test_ppo_update_clips_the_value_loss_only_when_asked():
    cfg = load_config(
        None,
        {
            "train.chunk_len": 8,
            "train.rollout_steps": 16,
            "train.clip": 0.01,
            "train.epochs": 1,
            "train.minibatches": 1,
        },
    )
    params = []
    for kw in ({}, {"clip_value_loss": False}, {"clip_value_loss": True}):
        torch.manual_seed(0)
        policy = Policy(build_network(cfg, 0))
        buf = _filled_buffer(policy)
        buf.values_raw += 0.5  # old values far from the new ones
        torch.manual_seed(1)
        ppo_update(policy, torch.optim.SGD(policy.parameters(), lr=0.1), buf, cfg.train, **kw)
        params.append(torch.cat([p.detach().flatten() for p in policy.parameters()]))
    assert torch.equal(params[0], params[1])  # default: no value clipping
    assert not torch.equal(params[1], params[2])


class _FixedPolicy:
    """evaluate_actions returns given log-probs, entropies and values (a loss by hand)."""

    def __init__(self, logp, ent, v):
        self.out = (logp, ent, v)

    def evaluate_actions(self, obs, hidden, resets, actions, state=None):
        return self.out


@pytest.mark.parametrize("clip_value_loss", [False, True])
def test_minibatch_loss_hand_computed(clip_value_loss):
    from types import SimpleNamespace

    # three acting entries and an inactive one with garbage everywhere
    ratio = torch.tensor([[1.5, 0.5, 1.1, 7.0]])
    mb = {
        "acting": torch.tensor([[True, True, True, False]]),
        "obs": {},
        "hidden": None,
        "resets": None,
        "actions": None,
        "state": None,
        "log_probs": torch.tensor([[0.3, -0.2, 0.1, -1e9]]),
        "advantages": torch.tensor([[1.0, -1.0, 2.0, 5.0]]),
        "targets": torch.tensor([[1.5, 1.0, 0.0, -9.0]]),
        "values_raw": torch.tensor([[0.5, 2.5, 1.0, 0.0]]),
    }
    new_logp = mb["log_probs"] + ratio.log()
    policy = _FixedPolicy(
        new_logp, torch.tensor([[0.3, 0.6, 0.9, 100.0]]), torch.tensor([[1.0, 2.0, 0.0, 9.0]])
    )
    tc = SimpleNamespace(clip=0.2, entropy_coef=0.1, value_coef=0.5)
    loss, st = minibatch_loss(policy, mb, tc, clip_value_loss)
    # ratios 1.5 (A > 0: clipped to 1.2), 0.5 (A < 0: clipped to 0.8), 1.1 (inside)
    pg = np.mean([-1.2, 0.8, -2.2])
    if clip_value_loss:  # V_old + clip(V - V_old, +-0.2) = [0.7, 2.3, 0.8]; max of the errors
        v_loss = 0.5 * np.mean([max(0.25, 0.64), max(1.0, 1.69), max(0.0, 0.64)])
    else:
        v_loss = 0.5 * np.mean([0.25, 1.0, 0.0])
    r = np.array([1.5, 0.5, 1.1])
    assert set(st) == {"loss", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac"}
    assert float(st["policy_loss"]) == pytest.approx(pg, rel=1e-6)
    assert float(st["value_loss"]) == pytest.approx(v_loss, rel=1e-6)
    assert float(st["entropy"]) == pytest.approx(0.6, rel=1e-6)
    assert float(loss) == pytest.approx(pg - 0.1 * 0.6 + 0.5 * v_loss, rel=1e-6)
    assert float(st["loss"]) == float(loss)
    assert float(st["approx_kl"]) == pytest.approx(np.mean((r - 1) - np.log(r)), rel=1e-5)
    assert float(st["clip_frac"]) == pytest.approx(2 / 3)


def test_prepare_batch_normalises_advantages_over_acting_entries():
    buf = RolloutBuffer(2, 2, {}, 1, 1)
    buf.acting[:] = torch.tensor([[True, True], [True, False]])
    buf.advantages = torch.tensor([[1.0, 2.0], [6.0, 1e6]])
    buf.returns = torch.tensor([[1.0, 2.0], [3.0, 1e6]])
    data = prepare_batch(buf)
    a = torch.tensor([1.0, 2.0, 6.0])
    expect = (a - a.mean()) / (a.var(unbiased=False).sqrt() + 1e-8)
    # chunked layout with L = 1: column c*N + n is step c of row n
    torch.testing.assert_close(data["advantages"][0], torch.tensor([expect[0], expect[1], expect[2], 0.0]))
    torch.testing.assert_close(data["targets"], data["returns"])
    vn = ValueNormalizer()
    data = prepare_batch(buf, vn)  # updates the normaliser by default
    assert float(vn.count) == 3.0 and float(vn.mean) == pytest.approx(2.0)
    torch.testing.assert_close(data["targets"], vn.normalize(data["returns"]))
    prepare_batch(buf, vn, update_normalizer=False)
    assert float(vn.count) == 3.0


def test_target_kl_stops_the_update_before_the_step_that_would_exceed_it(monkeypatch):
    import multiprox.mappo.ppo as ppo_mod

    base = {
        "train.epochs": 3,
        "train.minibatches": 3,
        "train.chunk_len": 4,
        "train.rollout_steps": 8,
        "train.lr": 1e-2,
    }
    kls, steps = [], []
    real_loss = ppo_mod.minibatch_loss

    def loss_fn(*a, **k):
        loss, stats = real_loss(*a, **k)
        kls.append(float(stats["approx_kl"]))
        return loss, stats

    monkeypatch.setattr(ppo_mod, "minibatch_loss", loss_fn)

    def run(target):
        torch.manual_seed(0)
        policy = Policy(build_network(load_config(None, base), 0))
        buf = _filled_buffer(policy, T=8, N=6, L=4)
        opt = torch.optim.Adam(policy.parameters(), lr=1e-2)
        real_step = opt.step
        monkeypatch.setattr(opt, "step", lambda *a, **k: (steps.append(1), real_step(*a, **k))[1])
        kls.clear(), steps.clear()
        tc = load_config(None, {**base, "train.target_kl": target}).train
        return ppo_update(policy, opt, buf, tc)

    full = run(None)
    assert full["ppo_steps"] == 9 and len(steps) == 9 and len(kls) == 9
    all_kls = list(kls)
    assert all_kls[0] == pytest.approx(0.0, abs=1e-12) and max(all_kls[1:]) > 0
    # up to its stop, an early-stopped update takes the same steps as the full one, so the full
    # run's KLs predict where each target stops: at the first minibatch (after the first) whose
    # KL exceeds 1.5 x target, evaluated but not stepped
    factor_matters = False
    for i in range(1, 9):
        target = all_kls[i] / 1.2
        expected = next((j for j in range(1, 9) if all_kls[j] > 1.5 * target), 9)
        factor_matters |= any(target < all_kls[j] <= 1.5 * target for j in range(1, expected))
        out = run(target)
        assert out["ppo_steps"] == len(steps) == expected, (i, target)
        assert kls == pytest.approx(all_kls[: min(expected + 1, 9)], rel=1e-9, abs=1e-15)
    assert factor_matters  # some target had a KL above it but within 1.5 x: it did not stop there
    # a tiny target: only the first step (its KL is 0: the policy has not moved yet)
    out = run(1e-12)
    assert out["ppo_steps"] == 1 and len(steps) == 1 and len(kls) == 2
    with pytest.raises(ConfigError, match="train.target_kl"):
        load_config(None, {"train.target_kl": 0.0})
