"""CleanRL-style PPO (one file, parameter sharing) on SuperSuit's vector env over the multi-robot
PettingZoo env in its fixed-agent mode (``keep_finished=True``).

    python examples/cleanrl_supersuit_ppo.py --steps 300000 --robots 3 --humans 5

Run with supersuit 3.11.0, pettingzoo 1.28.0, gymnasium 1.4.0, torch 2.13.0 (CPU).

Each robot of each world is one row of SuperSuit's vector env (``pettingzoo_env_to_vec_env_v1``
+ ``concat_vec_envs_v1``); no ``black_death`` is needed, because with ``keep_finished=True`` the
agent set never changes and every robot is done in the step that ends the episode. Two details a
copy of CleanRL's continuous PPO would get wrong here, handled below:

* a robot that finished earlier sits in the zero (absorbing) observation with reward 0 until the
  episode ends: its rows are not real transitions, so they are masked out of the losses
  (``info["active"]`` of the previous step says which rows act);
* a robot cut by the time limit is truncated, not terminated: its return is bootstrapped with
  V(final observation) (``info["terminal_observation"]``, which SuperSuit adds), as SB3 does.

Episode statistics come from ``info["episode_outcome"]`` / ``info["episode_return"]``, which
survive SuperSuit's auto-reset (it merges the reset's infos over the last step's).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn
from torch.distributions import Normal


def layer(i, o, std=2.0**0.5):
    lin = nn.Linear(i, o)
    nn.init.orthogonal_(lin.weight, std)
    nn.init.zeros_(lin.bias)
    return lin


class Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 128):
        super().__init__()
        self.critic = nn.Sequential(
            layer(obs_dim, hidden), nn.Tanh(), layer(hidden, hidden), nn.Tanh(), layer(hidden, 1, 1.0)
        )
        self.actor = nn.Sequential(
            layer(obs_dim, hidden), nn.Tanh(), layer(hidden, hidden), nn.Tanh(), layer(hidden, act_dim, 0.01)
        )
        self.log_std = nn.Parameter(torch.full((act_dim,), -0.5))

    def value(self, x):
        return self.critic(x).squeeze(-1)

    def act(self, x, action=None):
        mean = self.actor(x)
        dist = Normal(mean, self.log_std.exp().expand_as(mean))
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(-1), dist.entropy().sum(-1), self.value(x)


def make_vec_env(args):
    import supersuit as ss

    from multiprox.env import parallel_env

    env = parallel_env(
        scenario=args.scenario,
        num_robots=args.robots,
        num_humans=args.humans,
        social=args.social,
        keep_finished=True,
    )
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(venv, args.worlds, num_cpus=0, base_class="gymnasium")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300_000, help="total robot steps (vector env rows x steps)")
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--humans", type=int, default=5)
    ap.add_argument("--worlds", type=int, default=8)
    ap.add_argument("--scenario", default="circle_crossing", choices=["circle_crossing", "corridor"])
    ap.add_argument("--social", default="base", help="reward.social: base | distance | velocity | proxemic")
    ap.add_argument("--rollout", type=int, default=128, help="steps per rollout")
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    gamma, lam, clip, epochs, minibatches = 0.99, 0.95, 0.2, 4, 4

    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    envs = make_vec_env(args)
    n = envs.num_envs  # worlds x robots rows
    obs_dim, act_dim = envs.observation_space.shape[0], envs.action_space.shape[0]
    high = torch.as_tensor(envs.action_space.high)
    agent = Agent(obs_dim, act_dim)
    opt = torch.optim.Adam(agent.parameters(), lr=args.lr, eps=1e-5)

    T = args.rollout
    obs_b = torch.zeros(T, n, obs_dim)
    act_b = torch.zeros(T, n, act_dim)
    logp_b, rew_b, stop_b, val_b, mask_b = (torch.zeros(T, n) for _ in range(5))

    next_obs = torch.as_tensor(envs.reset(seed=args.seed)[0], dtype=torch.float32)
    acting = torch.ones(n)  # rows whose robot acts in the next step
    outcomes, returns, history = [], [], []
    updates = max(1, args.steps // (T * n))
    t0 = time.time()
    for update in range(updates):
        for t in range(T):
            obs_b[t], mask_b[t] = next_obs, acting
            with torch.no_grad():
                action, logp, _, value = agent.act(next_obs)
            act_b[t], logp_b[t], val_b[t] = action, logp, value
            a = torch.clamp(action, -high, high).numpy()
            obs, rew, term, trunc, infos = envs.step(a)
            rew = torch.as_tensor(rew, dtype=torch.float32)
            # bootstrap robots cut by the time limit from their final observation
            cut = np.flatnonzero(trunc & ~term)
            if cut.size:
                final = torch.as_tensor(
                    np.stack([infos[i]["terminal_observation"] for i in cut]), dtype=torch.float32
                )
                with torch.no_grad():
                    rew[cut] += gamma * agent.value(final)
            rew_b[t] = rew
            next_obs = torch.as_tensor(obs, dtype=torch.float32)
            done = torch.as_tensor(term | trunc, dtype=torch.float32)
            acting_next = torch.as_tensor([float(i["active"]) for i in infos])  # True after a reset
            # the robot's episode stops here: the episode ended, or the robot finished (it then
            # waits in the absorbing state, whose value is 0, not the critic's guess)
            stop_b[t] = torch.maximum(done, acting * (1.0 - acting_next))
            acting = acting_next
            for i in np.flatnonzero(term | trunc):  # episode ends (SuperSuit auto-resets)
                outcomes.append(infos[i]["episode_outcome"])
                returns.append(infos[i]["episode_return"])

        # GAE over each robot's own episode; masked rows (absorbing state) carry nothing across
        with torch.no_grad():
            last_v = agent.value(next_obs)
            adv = torch.zeros(T, n)
            gae = torch.zeros(n)
            for t in reversed(range(T)):
                nonterminal = 1.0 - stop_b[t]
                v_next = last_v if t == T - 1 else val_b[t + 1]
                delta = rew_b[t] + gamma * v_next * nonterminal - val_b[t]
                gae = delta + gamma * lam * nonterminal * gae
                adv[t] = gae
            ret_b = adv + val_b

        m = mask_b.reshape(-1).bool()
        b_obs, b_act = obs_b.reshape(-1, obs_dim)[m], act_b.reshape(-1, act_dim)[m]
        b_logp, b_adv, b_ret = logp_b.reshape(-1)[m], adv.reshape(-1)[m], ret_b.reshape(-1)[m]
        idx = np.arange(len(b_obs))
        mb = max(1, len(idx) // minibatches)
        for _ in range(epochs):
            np.random.shuffle(idx)
            for s in range(0, len(idx), mb):
                j = idx[s : s + mb]
                _, logp, ent, v = agent.act(b_obs[j], b_act[j])
                ratio = (logp - b_logp[j]).exp()
                a_n = (b_adv[j] - b_adv[j].mean()) / (b_adv[j].std() + 1e-8) if len(j) > 1 else b_adv[j]
                pg = torch.max(-a_n * ratio, -a_n * ratio.clamp(1 - clip, 1 + clip)).mean()
                loss = pg + 0.5 * ((v - b_ret[j]) ** 2).mean() - 0.0 * ent.mean()
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
                opt.step()
        recent = slice(-200, None)
        sr = float(np.mean(np.equal(outcomes[recent], 1))) if outcomes else float("nan")
        mr = float(np.mean(returns[recent])) if returns else float("nan")
        # the robot episodes that ended in this update's rollout
        done_before = history[-1]["episodes_total"] if history else 0
        new_out, new_ret = outcomes[done_before:], returns[done_before:]
        history.append(
            {
                "update": update + 1,
                "robot_steps": (update + 1) * T * n,
                "episodes": len(new_out),
                "episodes_total": len(outcomes),
                "success_rate": float(np.mean(np.equal(new_out, 1))) if new_out else float("nan"),
                "collision_rate": float(np.mean(np.equal(new_out, 2))) if new_out else float("nan"),
                "mean_return": float(np.mean(new_ret)) if new_ret else float("nan"),
                "seconds": time.time() - t0,
            }
        )
        print(
            f"update {update + 1}/{updates}: {len(outcomes)} robot episodes, success rate {sr:.2f}, "
            f"mean return {mr:.2f} (last 200), {(update + 1) * T * n / (time.time() - t0):.0f} "
            "robot steps/s"
        )
    envs.close()
    return {
        "updates": updates,
        "robot_steps": updates * T * n,
        "episodes": len(outcomes),
        "outcomes": outcomes,
        "returns": returns,
        "history": history,
    }


if __name__ == "__main__":
    main()
