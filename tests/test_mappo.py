"""Unit tests of the PPO pieces that need no environment: GAE, buffer chunks, the update."""

import numpy as np
import pytest
import torch

from multiprox.config import load_config
from multiprox.mappo.buffer import RolloutBuffer, compute_gae
from multiprox.mappo.policy import Policy, build_network
from multiprox.mappo.ppo import ValueNormalizer, minibatch_loss, ppo_update, prepare_batch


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
    adv, ret = compute_gae(rewards, values, final_values, next_value, acting, terminated,
                           truncated, g, lam)
    # by hand: delta_t = r + g*V_next - V, A_t = delta_t + g*lam*A_{t+1} within an episode
    expected = _tn([[3.0, 8.0, -1.5, -2.0],        # 1+1-1 + .25*8 | 10-2 | 0+2-3 + .25*(-2) | 1+1-4
                    [-0.4375, 0.25, 3.0, 2.0],     # -.5+.25*.25 | -.5+.25*3 | 1+3-1 | 2+1-1
                    [-15.0, 0.0, 0.0, 0.0]])       # -10-5, then nothing for the finished robot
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
    return {"ego": torch.randn(T, N, 12, generator=gen),
            "humans": torch.randn(T, N, H, 2, generator=gen) * 3,
            "human_mask": torch.rand(T, N, H, generator=gen) > 0.3,
            "robots": torch.randn(T, N, R, 4, generator=gen),
            "robot_mask": torch.rand(T, N, R, generator=gen) > 0.5}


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
        rew = (-(a ** 2).sum(-1) + torch.randn(N, generator=gen) * 0.1)
        acting = torch.ones(N, dtype=torch.bool)
        acting[0] = t < 10                      # robot 0 finished at t=9 and idles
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
    cfg = load_config(None, {"train.lr": 1e-3, "train.epochs": 4, "train.minibatches": 2,
                             "train.clip": 0.2, "train.entropy_coef": 0.0,
                             "train.chunk_len": 8, "train.rollout_steps": 16})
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
        lp, _, v = policy.evaluate_actions(data["obs"], data["hidden"], data["resets"],
                                           data["actions"])
    torch.testing.assert_close(lp, data["log_probs"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(v, data["values"], rtol=1e-4, atol=1e-4)


def test_centralised_critic_needs_state():
    cfg = load_config(None, {"train.critic": "centralised", "policy.network": "multisoc"})
    net = build_network(cfg, state_dim=20)
    assert net.critic_state_dim == 20
    pol = Policy(net)
    obs = {k: v[0] for k, v in _random_obs(1, 4, R=2).items()}
    a, lp, v, h = pol.act(obs, pol.initial_hidden(4), torch.ones(4, dtype=torch.bool),
                          torch.zeros(4, 20))
    assert a.shape == (4, 2) and v.shape == (4,) and lp.shape == (4,)
    # acting without a state works for evaluation (the actor never reads it)
    a2, *_ = pol.act(obs, pol.initial_hidden(4), torch.ones(4, dtype=torch.bool),
                     deterministic=True)
    assert torch.isfinite(a2).all()


def test_buffer_layout_dtypes_and_device():
    """Every field has the documented shape and dtype, and lives on the buffer's device (the
    meta device stands in for a GPU: a tensor that silently lands on the CPU shows up)."""
    spec = {"ego": ((5,), torch.float32), "human_mask": ((2,), torch.bool)}
    buf = RolloutBuffer(6, 3, spec, hidden_size=7, chunk_len=2, state_dim=1, device="meta")
    assert (buf.T, buf.N, buf.L, buf.num_chunks) == (6, 3, 2, 3)
    fields = {"obs.ego": buf.obs["ego"], "obs.human_mask": buf.obs["human_mask"], "state": buf.state,
              "actions": buf.actions, "hidden": buf.hidden, "next_value": buf.next_value,
              **{k: getattr(buf, k) for k in ("log_probs", "values", "values_raw", "rewards",
                                              "final_values", "acting", "resets", "terminated",
                                              "truncated", "advantages", "returns")}}
    shapes = {"obs.ego": (6, 3, 5), "obs.human_mask": (6, 3, 2), "state": (6, 3, 1),
              "actions": (6, 3, 2), "hidden": (3, 3, 7), "next_value": (3,)}
    bools = {"obs.human_mask", "acting", "resets", "terminated", "truncated"}
    for name, x in fields.items():
        assert x.device.type == "meta", name
        assert tuple(x.shape) == shapes.get(name, (6, 3)), name
        assert x.dtype == (torch.bool if name in bools else torch.float32), name
    assert RolloutBuffer(6, 3, spec, 7, 2).state is None          # no centralised critic
    with pytest.raises(ValueError, match="rollout length 6 must be a multiple of chunk_len 4"):
        RolloutBuffer(6, 3, spec, 7, 4)
