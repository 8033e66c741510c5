"""The three shells speak their APIs: PettingZoo's own API and seed tests, Gymnasium's checker,
SuperSuit's vector wrappers."""

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import multiprox.env  # noqa: F401  (registers multiprox/CrowdNav-v0)
from multiprox.env import parallel_env

CASES = [(sc, k, h) for sc in ("circle_crossing", "corridor") for (k, h) in ((1, 0), (1, 15), (3, 15))]


@pytest.mark.parametrize("scenario,k,h", CASES)
def test_parallel_api(scenario, k, h):
    env = parallel_env(scenario=scenario, num_robots=k, num_humans=h)
    parallel_api_test(env, num_cycles=120)


@pytest.mark.parametrize("scenario,k,h", CASES)
def test_parallel_seed(scenario, k, h):
    parallel_seed_test(lambda: parallel_env(scenario=scenario, num_robots=k, num_humans=h))


@pytest.mark.parametrize("scenario", ["circle_crossing", "corridor"])
def test_gymnasium_check_env(scenario):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("multiprox/CrowdNav-v0", scenario=scenario, num_humans=5)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert "reward_terms" in info and np.isfinite(r)


def test_gym_env_rejects_several_robots():
    from multiprox.env.gym_env import CrowdNavEnv

    with pytest.raises(ValueError, match="num_robots"):
        CrowdNavEnv(num_robots=2)


def test_supersuit_vec_env():
    import supersuit as ss

    env = parallel_env(num_robots=3, num_humans=5)
    # robots leave the episode when they finish; SuperSuit's Markov vector env needs a fixed
    # agent set, which black_death provides (finished robots get zero observations)
    venv = ss.pettingzoo_env_to_vec_env_v1(ss.black_death_v3(env))
    venv = ss.concat_vec_envs_v1(venv, 2, num_cpus=0, base_class="gymnasium")
    obs, info = venv.reset(seed=0)
    assert obs.shape == (6, env.observation_space("robot_0").shape[0])
    for _ in range(30):
        acts = np.stack([venv.action_space.sample() for _ in range(6)])
        obs, rew, term, trunc, infos = venv.step(acts)
        assert obs.shape[0] == 6 and rew.shape == (6,)
    venv.close()


def test_rgb_render():
    env = parallel_env(render_mode="rgb_array", scenario="corridor", num_robots=2, num_humans=6)
    env.reset(seed=1)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 1.0  # not a blank picture
