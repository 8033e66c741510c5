"""Stable-Baselines3 PPO on the single-robot Gymnasium env ``multiprox/CrowdNav-v0``.

    python examples/sb3_ppo.py --steps 200000 --humans 5

Run with stable-baselines3 2.9.2, gymnasium 1.4.0, torch 2.13.0 (CPU). The env follows
Gymnasium's API unchanged (terminated / truncated, flat Box observation), so SB3's own
``make_vec_env`` and ``Monitor`` work as they are; ``info["episode_outcome"]`` gives the outcome
of the last finished episode (1 success, 2 collision, 3 timeout) for logging a success rate.
"""

from __future__ import annotations

import argparse

import numpy as np


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200_000, help="total env steps")
    ap.add_argument("--humans", type=int, default=5)
    ap.add_argument("--scenario", default="circle_crossing", choices=["circle_crossing", "corridor"])
    ap.add_argument("--social", default="base", help="reward.social: base | distance | velocity | proxemic")
    ap.add_argument("--envs", type=int, default=4)
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    import multiprox.env  # noqa: F401  (registers multiprox/CrowdNav-v0)

    venv = make_vec_env(
        lambda: gym.make(
            "multiprox/CrowdNav-v0", scenario=args.scenario, num_humans=args.humans, social=args.social
        ),
        n_envs=args.envs,
        seed=args.seed,
    )
    n_steps = max(16, min(512, args.steps // args.envs))
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=n_steps,
        batch_size=min(64, n_steps * args.envs),
        seed=args.seed,
        verbose=0,
        device="cpu",
    )
    model.learn(total_timesteps=args.steps)

    # evaluate the trained policy on seeded episodes
    env = gym.make(
        "multiprox/CrowdNav-v0", scenario=args.scenario, num_humans=args.humans, social=args.social
    )
    outcomes, returns = [], []
    for ep in range(args.eval_episodes):
        obs, info = env.reset(seed=10_000 + ep)
        done, ret = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, info = env.step(action)
            ret += r
            done = term or trunc
        outcomes.append(info["episode_outcome"])
        returns.append(ret)
    stats = {
        "steps": int(model.num_timesteps),
        "success_rate": float(np.mean(np.equal(outcomes, 1))),
        "mean_return": float(np.mean(returns)),
        "episodes": len(outcomes),
    }
    print(
        f"SB3 PPO, {stats['steps']} steps: success rate {stats['success_rate']:.2f}, "
        f"mean return {stats['mean_return']:.2f} over {stats['episodes']} evaluation episodes"
    )
    return stats


if __name__ == "__main__":
    main()
