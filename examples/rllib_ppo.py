"""RLlib (new API stack) PPO on the multi-robot PettingZoo env, one policy shared by all robots.

    python examples/rllib_ppo.py --iterations 50 --robots 3 --humans 15

Run with ray[rllib] 2.61.0, pettingzoo 1.28.0, torch 2.13.0 (CPU). RLlib's
``ParallelPettingZooEnv`` wraps the env unchanged, in its default (agent-removal) mode: a robot
that finishes leaves the episode, and the time-limit step truncates every robot still running
(robots that collide or arrive in that step are terminated and truncated), so RLlib's
``__all__`` flags end every episode exactly once.

Two of RLlib's PPO defaults are changed, as the other recipes set them: GAE lambda 0.95 (RLlib: 1.0)
and ``vf_clip_param`` 1e6 (RLlib: 10, which caps the squared value error at 10: with the +-10
arrival / collision rewards most of the critic's samples give no gradient). With RLlib's defaults
(``--lambda 1 --vf-clip 10``) the recipe reached a success rate of 0.13 where the other recipes
reached 0.8-0.9 (docs/integrations.md, benchmarks/recipes.py's ``rllib_ppo_rllib_defaults``).

``RobotEpisodeStats`` (an ``RLlibCallback``) logs every robot's episode outcome and return from its
last ``info`` (``episode_outcome``, ``episode_return``) as per-iteration sums, so each iteration
reports a per-robot success / collision rate beside RLlib's own (all-robot) episode return.
"""

from __future__ import annotations

import argparse
import math

from ray.rllib.callbacks.callbacks import RLlibCallback


class RobotEpisodeStats(RLlibCallback):
    """Per-iteration sums over the robot episodes that ended: count, successes, collisions, return."""

    def on_episode_end(self, *, episode, metrics_logger=None, **kwargs):
        for agent_episode in episode.agent_episodes.values():  # one per robot (each leaves when done)
            info = agent_episode.get_infos(-1)
            outcome = int(info["episode_outcome"])  # 1 success, 2 collision, 3 timeout
            metrics_logger.log_value("robot_episodes", 1, reduce="sum")
            metrics_logger.log_value("robot_successes", int(outcome == 1), reduce="sum")
            metrics_logger.log_value("robot_collisions", int(outcome == 2), reduce="sum")
            metrics_logger.log_value("robot_return_sum", float(info["episode_return"]), reduce="sum")


def main(argv=None) -> dict:
    """Train; return the last iteration's stats, with ``history``: every iteration's."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=50)
    ap.add_argument(
        "--steps",
        type=int,
        default=0,
        help="stop once this many env steps are sampled (0: --iterations only)",
    )
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--humans", type=int, default=15)
    ap.add_argument("--scenario", default="circle_crossing", choices=["circle_crossing", "corridor"])
    ap.add_argument("--social", default="base", help="reward.social: base | distance | velocity | proxemic")
    ap.add_argument("--time-limit", type=int, default=100, help="env.time_limit (steps)")
    ap.add_argument("--batch", type=int, default=4000, help="train batch size (agent steps)")
    ap.add_argument(
        "--lambda", dest="lambda_", type=float, default=0.95, help="GAE lambda (RLlib's default: 1.0)"
    )
    ap.add_argument(
        "--vf-clip",
        type=float,
        default=1e6,
        help="vf_clip_param, the cap on the squared value error (RLlib's default 10 is below this "
        "env's reward scale, +-10 at arrival / collision: the critic gets no gradient from most samples)",
    )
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
                lambda_=args.lambda_,
                vf_clip_param=args.vf_clip,
            )
            .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *a, **k: "shared")
            .callbacks(RobotEpisodeStats)
            .debugging(seed=args.seed)
        )
        algo = config.build_algo()
        stats, history = {}, []
        for it in range(args.iterations):
            res = algo.train()
            runners = res["env_runners"]
            n = int(runners.get("robot_episodes", 0))  # robot episodes that ended in this iteration
            stats = {
                "iteration": it + 1,
                "episodes": int(runners["num_episodes_lifetime"]),
                "mean_return": float(runners.get("episode_return_mean", float("nan"))),
                "env_steps": int(runners.get("num_env_steps_sampled_lifetime", 0)),
                "robot_episodes": n,
                "robot_success_rate": float(runners["robot_successes"]) / n if n else math.nan,
                "robot_collision_rate": float(runners["robot_collisions"]) / n if n else math.nan,
                "robot_mean_return": float(runners["robot_return_sum"]) / n if n else math.nan,
            }
            history.append(stats)
            print(
                f"iter {it + 1}: {stats['episodes']} episodes, {stats['env_steps']} env steps, "
                f"mean episode return (all robots) {stats['mean_return']:.2f}, "
                f"robot success rate {stats['robot_success_rate']:.2f} ({n} robot episodes)"
            )
            if args.steps and stats["env_steps"] >= args.steps:
                break
        algo.stop()
    finally:
        ray.shutdown()
    return {**stats, "history": history}


if __name__ == "__main__":
    main()
