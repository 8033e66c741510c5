"""The trainer learns, and its rollouts are what an independent replay says they should be:
episode starts (GRU resets) inside chunks, truncated robots bootstrapped from the state they
ended in, config switches that change the update. These guard defects that a run compared with
itself (resume tests) or a loss that decreases on its own batch cannot see."""

import csv
import tempfile

import numpy as np
import pytest
import torch

from multiprox.config import load_config
from multiprox.env import VectorEnv
from multiprox.mappo.checkpoint import load_checkpoint
from multiprox.mappo.policy import obs_to_torch
from multiprox.mappo.trainer import Trainer, train

# starts and goals within 2 m of the centre, no humans: a policy that heads for its goal succeeds
EASY = {
    "seed": 0,
    "env.num_humans": 0,
    "env.time_limit": 24,
    "env.circle_crossing.robot_square": 2.0,
    "env.circle_crossing.min_start_goal": 1.0,
    "train.num_worlds": 16,
    "train.rollout_steps": 32,
    "train.chunk_len": 8,
    "train.total_steps": 15_000,
    "train.lr": 1e-3,
    "train.epochs": 4,
    "train.minibatches": 2,
    "train.tensorboard": False,
    "train.progress_bar": False,
    "train.torch_threads": 1,
    "train.log_every": 1,
    "policy.sizes": {"hidden_size": 32, "head_hidden": 32},
}


def train_log(overrides: dict):
    """Train a run of ``overrides`` in a temporary folder; its progress.csv rows, success rates
    and mean returns per update."""
    with tempfile.TemporaryDirectory() as d:
        train(load_config(None, overrides), d)
        with open(f"{d}/progress.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    return rows, [float(r["success_rate"]) for r in rows], [float(r["mean_return"]) for r in rows]


@pytest.mark.repro
def test_ppo_learns_to_reach_the_goal():
    # ~30 updates, ~10 s: success goes from ~0 to > 0.7 (a flipped advantage sign, a wrong
    # log-prob or a broken GAE keeps it near 0)
    _, sr, ret = train_log(EASY)
    assert np.mean(sr[:3]) < 0.2 and np.mean(sr[-3:]) > 0.7, sr
    assert np.mean(ret[-3:]) > np.mean(ret[:3]) + 5.0, ret


# three robots sharing one MultiSoc policy, no humans, starts and goals within 2 m of the centre:
# going straight collides robot with robot in a third of the episodes. The collision penalty is 0
# here (a collision still ends the robot's episode without its success reward): with -10, early
# random collisions teach standing still for the first 40+ updates, which is too slow for a test.
MULTI = {
    **EASY,
    "env.num_robots": 3,
    "reward.collision": 0.0,
    "policy.network": "multisoc",
    "policy.sizes": {
        "hidden_size": 32,
        "head_hidden": 32,
        "es_hidden": 32,
        "es_embed": 32,
        "es_out": 32,
        "gat_hidden": 32,
        "gat_embed": 32,
        "robot_embed": 32,
        "gru_embed": 16,
    },  # fmt: skip
}


@pytest.mark.repro
def test_multisoc_learns_with_three_robots():
    # 30 updates, 15k env steps (45k robot steps), ~25 s quiet: per robot-episode success goes
    # from ~0 to > 0.15 over the last 10 updates. Measured on a Zen 5 EPYC (numba znver5), seeds
    # 0-3, plain and with ATEN_CPU_CAPABILITY=default: 0.30-0.41 (last 10 updates; the last 3
    # alone swing 0.21-0.46, because one update's success is ~100 robot-episodes and the runs
    # diverge with the kernels' last bits; the Zen 3 machine that set the old last-3 > 0.25
    # measured 0.37 and 0.47), mean return of the last 10 updates 4.1-5.5 above the first 3.
    # Planted defects it catches: each robot trained on another robot's reward (SR 0.01),
    # each robot acting on another robot's ego features (0.01). Not caught at this budget (the
    # unit tests of tests/test_graph.py guard them): the graph context zeroed, the other robots'
    # nodes removed (also no difference after 40 updates), finished robots' steps counted in the
    # loss.
    rows, sr, ret = train_log(MULTI)
    # robot steps count acting robots only (a robot that finished waits for its world's reset)
    assert int(rows[-1]["robot_steps"]) > 1.5 * int(rows[-1]["env_steps"])
    assert np.mean(sr[:3]) < 0.1 and np.mean(sr[-10:]) > 0.15, sr
    assert np.mean(ret[-10:]) > np.mean(ret[:3]) + 1.5, ret


def _replay(tr: Trainer):
    """Step an independent VectorEnv with the rollout's actions; recompute resets, hidden
    states, values and the truncation bootstraps the rollout should have stored."""
    cfg, buf, net = tr.cfg, tr.buffer, tr.policy.net
    env = VectorEnv(cfg.train.num_worlds, cfg)
    obs = env.reset(seed=cfg.seed)
    B, K, N = env.num_worlds, env.num_robots, tr.N
    h = torch.zeros(N, net.hidden_size)
    reset = torch.ones(N, dtype=torch.bool)
    out = {"resets": [], "values": [], "final_values": [], "truncated": [], "obs_ego": []}
    with torch.no_grad():
        for t in range(buf.T):
            o = obs_to_torch(obs)
            out["obs_ego"].append(o["ego"])
            mean, value, h_out = net(o, h, reset)
            out["resets"].append(reset.clone())
            out["values"].append(value)
            a = buf.actions[t].reshape(B, K, 2).numpy().astype(np.float64)
            obs, rew, term, trunc, infos = env.step(a)
            trunc = torch.as_tensor(trunc.reshape(-1))
            # V(final observation), continuing the robot's own recurrence (no reset)
            fv = net(obs_to_torch(infos["final_obs"]), h_out, torch.zeros(N, dtype=torch.bool))[1]
            out["final_values"].append(torch.where(trunc, fv, torch.zeros(N)))
            out["truncated"].append(trunc)
            h, reset = h_out, torch.as_tensor(np.repeat(infos["world_done"], K))
    return {k: torch.stack(v) for k, v in out.items()}


def test_rollout_matches_an_independent_replay():
    # 10-step episodes in 32-step rollouts with 8-step chunks: episodes start inside chunks, and
    # every episode ends truncated (2 robots, no humans, standing around)
    cfg = load_config(
        None,
        {
            **EASY,
            "env.time_limit": 10,
            "env.num_robots": 2,
            "train.num_worlds": 3,
            "train.total_steps": 3 * 32,
        },
    )
    with tempfile.TemporaryDirectory() as d:
        tr = Trainer(cfg, d)
        tr.collect_rollout()
        rep = _replay(tr)
        buf = tr.buffer
        assert torch.equal(buf.obs["ego"], rep["obs_ego"])  # same episodes
        assert torch.equal(buf.resets, rep["resets"])  # GRU resets at episode starts
        starts = rep["resets"][1:].any(-1).nonzero().flatten() + 1
        assert any(int(t) % cfg.train.chunk_len != 0 for t in starts)  # inside a chunk
        torch.testing.assert_close(buf.values, rep["values"], atol=1e-6, rtol=1e-6)
        assert rep["truncated"].any()
        assert torch.equal(buf.truncated, rep["truncated"])
        torch.testing.assert_close(buf.final_values, rep["final_values"], atol=1e-6, rtol=1e-6)
        # the chunked re-evaluation of the update reproduces the rollout's log-probs
        data = buf.chunked()
        with torch.no_grad():
            lp, _, v = tr.policy.evaluate_actions(
                data["obs"], data["hidden"], data["resets"], data["actions"], data["state"]
            )
        torch.testing.assert_close(lp, data["log_probs"], atol=1e-5, rtol=1e-5)


def test_gru_state_is_zeroed_where_an_episode_starts():
    cfg = load_config(None, EASY)
    with tempfile.TemporaryDirectory() as d:
        net = Trainer(cfg, d).policy.net.eval()
    o = obs_to_torch(VectorEnv(4, cfg).reset(seed=0))
    h = torch.randn(4, net.hidden_size) * 3.0
    with torch.no_grad():
        after_reset = net(o, h, torch.ones(4, dtype=torch.bool))
        from_zero = net(o, torch.zeros_like(h), torch.zeros(4, dtype=torch.bool))
        carried = net(o, h, torch.zeros(4, dtype=torch.bool))
    for a, b in zip(after_reset, from_zero):
        assert torch.equal(a, b)
    assert not torch.allclose(carried[2], from_zero[2])


def test_clip_value_loss_changes_the_update():
    base = {**EASY, "train.total_steps": 16 * 32 * 2, "train.clip": 0.05}
    params = []
    for clip_v in (False, True):
        with tempfile.TemporaryDirectory() as d:
            train(load_config(None, {**base, "train.clip_value_loss": clip_v}), d)
            params.append(load_checkpoint(f"{d}/final.pt")["model"])
    a, b = params
    assert any(not torch.equal(a[k], b[k]) for k in a)
