"""The recipes of docs/integrations.md run as users copy them, for a few seconds of budget each,
crossing episode ends (examples/; the TorchRL and BenchMARL ones: tests/test_examples_torchrl.py)."""

import importlib.util
import math
from pathlib import Path

import numpy as np

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cleanrl_supersuit_ppo_runs_through_episode_ends():
    out = load("cleanrl_supersuit_ppo").main(
        ["--steps", "3000", "--worlds", "2", "--robots", "3", "--humans", "10", "--rollout", "128"]
    )
    # 2 worlds x 3 robots x 128 steps per update, 100-step episodes: several episode ends
    assert out["updates"] == 3 and out["robot_steps"] == 3 * 128 * 6
    assert out["episodes"] >= 3 * 3 and len(out["returns"]) == out["episodes"]
    assert set(out["outcomes"]) <= {1, 2, 3} and all(math.isfinite(r) for r in out["returns"])
    # the per-update curve: the robot episodes that ended in each update
    hist = out["history"]
    assert [h["robot_steps"] for h in hist] == [768, 1536, 2304]
    assert sum(h["episodes"] for h in hist) == out["episodes"] == hist[-1]["episodes_total"]
    assert all(0 <= h["success_rate"] <= 1 and 0 <= h["collision_rate"] <= 1 for h in hist if h["episodes"])


def test_cleanrl_recipe_masks_finished_robots_and_bootstraps_cuts():
    # the absorbing rows of finished robots are masked, and the time-limit rows bootstrap from the
    # final observation SuperSuit stores: both must exist in the recipe's data to matter
    import supersuit as ss

    from multiprox.env import parallel_env

    env = parallel_env(num_robots=3, num_humans=10, time_limit=30, keep_finished=True)
    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 1, num_cpus=0, base_class="gymnasium")
    venv.reset(seed=0)
    inactive_rows = cut_rows = 0
    for _ in range(300):
        obs, rew, term, trunc, infos = venv.step(np.stack([venv.action_space.sample() for _ in range(3)]))
        inactive_rows += sum(not i["active"] for i in infos)
        for i in np.flatnonzero(trunc & ~term):
            cut_rows += 1
            assert infos[i]["terminal_observation"].shape == obs[i].shape
            assert np.abs(infos[i]["terminal_observation"]).sum() > 0  # a real final observation
    assert inactive_rows > 0 and cut_rows > 0


def test_sb3_ppo_runs():
    out = load("sb3_ppo").main(["--steps", "512", "--envs", "2", "--humans", "3", "--eval-episodes", "3"])
    assert out["steps"] >= 512 and out["episodes"] == 3 and math.isfinite(out["mean_return"])
    # the training curve, one entry per rollout (2 envs x 256 steps: one rollout, 4+ episode ends)
    (h,) = out["history"]
    assert h["steps"] == 512 and h["episodes"] >= 4 and 0 <= h["success_rate"] <= 1
    assert math.isfinite(h["mean_return"])


def test_rllib_ppo_runs_through_episode_ends():
    out = load("rllib_ppo").main(
        ["--iterations", "5", "--steps", "300", "--batch", "300", "--robots", "3", "--humans", "10"]
        + ["--time-limit", "20"]
    )  # --steps 300: stops after the first iteration
    assert out["iteration"] == 1 and out["episodes"] >= 10 and out["env_steps"] >= 300
    assert math.isfinite(out["mean_return"])
    # per-robot episode stats from the RobotEpisodeStats callback
    (h,) = out["history"]
    assert h["robot_episodes"] >= 3 * 10 and 0 <= h["robot_success_rate"] <= 1
    assert 0 <= h["robot_collision_rate"] <= 1 and math.isfinite(h["robot_mean_return"])
