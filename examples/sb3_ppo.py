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


def training_curve_callback():
    """An SB3 callback that keeps, per rollout, the outcomes and returns of the training episodes
    that ended in it (``info["episode_outcome"]``, ``info["episode_return"]`` at ``done``)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainingCurve(BaseCallback):
        def __init__(self):
            super().__init__()
            self.history: list[dict] = []
            self._outcomes: list[int] = []
            self._returns: list[float] = []

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                if done:
                    self._outcomes.append(int(info["episode_outcome"]))
                    self._returns.append(float(info["episode_return"]))
            return True

        def _on_rollout_end(self) -> None:
            out, n = self._outcomes, len(self._outcomes)
            self.history.append(
                {
                    "rollout": len(self.history) + 1,
                    "steps": int(self.num_timesteps),
                    "episodes": n,
                    "success_rate": float(np.mean(np.equal(out, 1))) if n else float("nan"),
                    "collision_rate": float(np.mean(np.equal(out, 2))) if n else float("nan"),
                    "mean_return": float(np.mean(self._returns)) if n else float("nan"),
                }
            )
            self._outcomes, self._returns = [], []

    return TrainingCurve()


def main(argv=None) -> dict:
    """Train, then evaluate; return the evaluation's stats, with ``history``: per rollout, the
    training episodes that ended in it."""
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
    curve = training_curve_callback()
    model.learn(total_timesteps=args.steps, callback=curve)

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
        "history": curve.history,
    }
    print(
        f"SB3 PPO, {stats['steps']} steps: success rate {stats['success_rate']:.2f}, "
        f"mean return {stats['mean_return']:.2f} over {stats['episodes']} evaluation episodes"
    )
    return stats


if __name__ == "__main__":
    main()
