"""RLlib (new API stack) PPO on the multi-robot PettingZoo env, one policy shared by all robots.

    python examples/rllib_ppo.py --iterations 50 --robots 3 --humans 15

Run with ray[rllib] 2.61.0, pettingzoo 1.28.0, torch 2.13.0 (CPU). RLlib's
``ParallelPettingZooEnv`` wraps the env unchanged, in its default (agent-removal) mode: a robot
that finishes leaves the episode, and the time-limit step truncates every robot still running
(robots that collide or arrive in that step are terminated and truncated), so RLlib's
``__all__`` flags end every episode exactly once.
"""

from __future__ import annotations

import argparse


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=50)
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--humans", type=int, default=15)
    ap.add_argument("--scenario", default="circle_crossing", choices=["circle_crossing", "corridor"])
    ap.add_argument("--social", default="base", help="reward.social: base | distance | velocity | proxemic")
    ap.add_argument("--time-limit", type=int, default=100, help="env.time_limit (steps)")
    ap.add_argument("--batch", type=int, default=4000, help="train batch size (agent steps)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    from multiprox.env import parallel_env

    env_kw = dict(
        scenario=args.scenario,
        num_robots=args.robots,
        num_humans=args.humans,
        social=args.social,
        time_limit=args.time_limit,
    )
    register_env("multiprox", lambda _: ParallelPettingZooEnv(parallel_env(**env_kw)))
    ray.init(num_cpus=1, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    try:
        config = (
            PPOConfig()
            .environment("multiprox")
            .framework("torch")
            .env_runners(num_env_runners=0, rollout_fragment_length=max(args.batch // 2, 50))
            .training(
                train_batch_size_per_learner=args.batch,
                minibatch_size=max(args.batch // 4, 32),
                num_epochs=4,
                lr=3e-4,
                gamma=0.99,
            )
            .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *a, **k: "shared")
            .debugging(seed=args.seed)
        )
        algo = config.build_algo()
        stats = {}
        for it in range(args.iterations):
            res = algo.train()
            runners = res["env_runners"]
            stats = {
                "iteration": it + 1,
                "episodes": int(runners["num_episodes_lifetime"]),
                "mean_return": float(runners.get("episode_return_mean", float("nan"))),
                "env_steps": int(runners.get("num_env_steps_sampled_lifetime", 0)),
            }
            print(
                f"iter {it + 1}: {stats['episodes']} episodes, {stats['env_steps']} env steps, "
                f"mean episode return (all robots) {stats['mean_return']:.2f}"
            )
        algo.stop()
    finally:
        ray.shutdown()
    return stats


if __name__ == "__main__":
    main()
