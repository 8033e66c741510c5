"""The three shells speak their APIs: PettingZoo's own API and seed tests (both agent life-cycle
modes), the life-cycle contract checked step by step through many episode ends, Gymnasium's
checker. The client libraries themselves are exercised in tests/test_clients.py."""

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import multiprox.env  # noqa: F401  (registers multiprox/CrowdNav-v0)
from multiprox.env import parallel_env
from multiprox.env.parallel_env import EPISODE_KEYS
from multiprox.env.world import Outcome

# 4 robots among 15 humans, starts and goals within 2 m of the centre, a 24-step limit: with
# scripted_action, about a third of the episodes end in a step that mixes terminations and
# truncations, and some end before the limit (all robots done)
MIXED_ENDS = {
    "scenario": "circle_crossing",
    "num_robots": 4,
    "num_humans": 15,
    "time_limit": 24,
    "env.circle_crossing.robot_square": 2.0,
    "env.circle_crossing.min_start_goal": 1.0,
}

CASES = [(sc, k, h) for sc in ("circle_crossing", "corridor") for (k, h) in ((1, 0), (1, 15), (3, 15))]


@pytest.mark.parametrize("keep", [False, True])
@pytest.mark.parametrize("scenario,k,h", CASES)
def test_parallel_api(scenario, k, h, keep):
    env = parallel_env(scenario=scenario, num_robots=k, num_humans=h, keep_finished=keep)
    parallel_api_test(env, num_cycles=120)


@pytest.mark.parametrize("keep", [False, True])
@pytest.mark.parametrize("scenario,k,h", CASES)
def test_parallel_seed(scenario, k, h, keep):
    parallel_seed_test(
        lambda: parallel_env(scenario=scenario, num_robots=k, num_humans=h, keep_finished=keep)
    )


# every human model through the PettingZoo contract (ORCA: the cases above), with and without
# robots visible to the humans
MODEL_CASES = [
    (sc, model, vis)
    for sc in ("circle_crossing", "corridor")
    for model in ("social_force", "mixed")
    for vis in (False, True)
]


@pytest.mark.parametrize("scenario,model,visible", MODEL_CASES)
def test_parallel_api_every_human_model(scenario, model, visible):
    env = parallel_env(
        scenario=scenario,
        num_robots=3,
        num_humans=15,
        human_model=model,
        **{"env.robots.visible_to_humans": visible},
    )
    parallel_api_test(env, num_cycles=120)


@pytest.mark.parametrize("scenario,model,visible", MODEL_CASES)
def test_parallel_seed_every_human_model(scenario, model, visible):
    parallel_seed_test(
        lambda: parallel_env(
            scenario=scenario,
            num_robots=3,
            num_humans=15,
            human_model=model,
            **{"env.robots.visible_to_humans": visible},
        )
    )


def _is_scalar(v):
    return isinstance(v, (bool, int, float)) and not isinstance(v, np.generic)


def scripted_action(env, flat_obs, mode, steps_left, rng):
    """0: drive at the nearest detected human; 1: stand still; 2: reach the goal exactly in the
    time-limit step; 3: random."""
    if mode == 1:
        return np.zeros(2)
    o = env.unflatten(flat_obs)
    if mode == 0 and o["human_mask"].any():
        rel = o["humans"][o["human_mask"]]
        return 1.5 * rel[np.argmin(np.linalg.norm(rel, axis=-1))]
    if mode == 2:
        g = o["ego"][4:6].astype(np.float64)  # goal offset in the robot frame
        d = np.linalg.norm(g)
        # stay 0.1 m outside the goal radius until the last step, which ends inside it
        step = (d - o["ego"][10] - 0.1) / steps_left if steps_left > 1 else d
        return g / max(d, 1e-9) * max(step, 0.0) / env.cfg.env.dt
    return rng.uniform(-1.5, 1.5, 2)


def run_life_cycle(keep: bool, episodes: int, seed: int = 0, junk_for_finished=True, **kw):
    """Random-action episodes through the PettingZoo API, checking the agent life-cycle contract
    of docs/environment.md at every step. Returns counts of what was seen."""
    env = parallel_env(keep_finished=keep, **kw)
    K, limit = env.world.K, env.cfg.env.time_limit
    keys = env.info_keys()
    rng = np.random.default_rng(seed)
    seen = {"episodes": 0, "mixed_last_step": 0, "time_limit_ends": 0, "finished_early": 0}
    zero = np.zeros(env.observation_space("robot_0").shape, np.float32)
    last = {}
    for ep in range(episodes):
        obs, infos = env.reset(seed=seed + ep)
        assert env.agents == env.possible_agents and set(obs) == set(infos) == set(env.agents)
        for a in env.agents:  # the summary of each robot's previous episode is kept through reset
            assert [infos[a][k] for k in EPISODE_KEYS] == list(last.get(a, (Outcome.NONE, 0.0, 0)))
        ret = dict.fromkeys(env.agents, 0.0)
        length = dict.fromkeys(env.agents, 0)
        for a in env.agents:
            assert tuple(infos[a]) == keys and all(_is_scalar(v) for v in infos[a].values())
            assert infos[a]["active"] is True and infos[a]["outcome"] == Outcome.NONE
        finished: set[str] = set()
        # each robot drives at the nearest detected human, stands still, times its arrival for the
        # time-limit step or moves at random: episodes end early and at the limit, and last steps
        # mix terminations and truncations
        mode = dict(zip(env.possible_agents, rng.integers(0, 4, K)))
        for t in range(1, limit + 1):
            assert env.agents, "episode ended without every agent being done"
            live = [a for a in env.agents if a not in finished]
            actions = {a: scripted_action(env, obs[a], mode[a], limit + 1 - t, rng) for a in live}
            if junk_for_finished:  # a client that sends an action for every possible agent
                actions.update({a: np.array([np.nan, 1e9]) for a in env.possible_agents if a not in live})
            before = list(env.agents)
            obs, rew, term, trunc, info = env.step(actions)
            assert set(obs) == set(rew) == set(term) == set(trunc) == set(info) == set(before)
            for a in before:
                i = info[a]
                assert tuple(i) == keys and all(_is_scalar(v) for v in i.values())
                parts = sum(
                    v for n, v in i.items() if n.startswith("reward_") and n != "reward_proxemic_cost"
                )
                assert rew[a] == pytest.approx(parts, abs=1e-9)
                assert env.observation_space(a).contains(obs[a])
            ended = not env.agents
            newly = {a for a in before if a not in finished and info[a]["outcome"] != Outcome.NONE}
            for a in before:
                if a in finished:  # finished in an earlier step (keep_finished only)
                    assert keep and rew[a] == 0.0 and not info[a]["active"]
                    assert info[a]["outcome"] == Outcome.NONE and np.array_equal(obs[a], zero)
                    assert (term[a], trunc[a]) == ((True, t == limit) if ended else (False, False))
                    continue
                o = Outcome(info[a]["outcome"])
                assert info[a]["active"] == (a not in newly)
                ret[a] += rew[a]
                length[a] += 1
                if a in newly:
                    last[a] = (o, ret[a], length[a])
                    assert info[a]["episode_outcome"] == o and info[a]["episode_length"] == t
                    assert info[a]["episode_return"] == pytest.approx(ret[a], abs=1e-9)
                if t == limit:  # the time-limit step ends every robot that acted in it
                    assert o != Outcome.NONE and trunc[a]
                if keep and ended:  # robots cut by the time limit keep their real final observation
                    assert np.array_equal(obs[a], zero) == (o != Outcome.TIMEOUT)
                if not keep or ended:
                    assert term[a] == (o in (Outcome.SUCCESS, Outcome.COLLISION)) or (keep and ended)
                    assert trunc[a] == (t == limit)
                    assert (o == Outcome.TIMEOUT) == (trunc[a] and not term[a])
                else:
                    assert not term[a] and not trunc[a]
                    if a in newly:  # the finishing step: its reward, a zero observation
                        assert np.array_equal(obs[a], zero)
                        assert rew[a] != 0.0
            if keep:
                assert env.agents == ([] if ended else env.possible_agents)
            else:
                assert env.agents == [a for a in before if not (term[a] or trunc[a])]
            finished |= newly
            if ended:
                break
        assert not env.agents and finished == set(env.possible_agents)
        with pytest.raises(RuntimeError, match="finished episode"):
            env.step({})
        seen["episodes"] += 1
        last_outcomes = {Outcome(info[a]["outcome"]) for a in before if a in newly}
        if t == limit:
            seen["time_limit_ends"] += 1
            if last_outcomes & {Outcome.SUCCESS, Outcome.COLLISION} and Outcome.TIMEOUT in last_outcomes:
                seen["mixed_last_step"] += 1
        else:
            seen["finished_early"] += 1
    assert K == len(env.possible_agents)
    return seen


@pytest.mark.parametrize("keep", [False, True])
def test_life_cycle_contract_through_many_episode_ends(keep):
    seen = run_life_cycle(keep, 30, **MIXED_ENDS)
    assert seen["episodes"] == 30 and seen["mixed_last_step"] >= 3 and seen["finished_early"] >= 1, seen
    seen = run_life_cycle(keep, 12, seed=100, scenario="corridor", num_robots=3, num_humans=20, time_limit=40)
    assert seen["episodes"] == 12 and seen["finished_early"] >= 1, seen


def test_life_cycle_proxemic_circle_crossing():
    seen = run_life_cycle(
        True,
        12,
        seed=5,
        scenario="circle_crossing",
        num_robots=3,
        num_humans=15,
        time_limit=15,
        social="proxemic",
        junk_for_finished=False,
    )
    assert seen["episodes"] == 12


def test_keep_finished_from_the_config_key():
    from multiprox.config import load_config

    env = parallel_env(load_config(None, {"env.keep_finished": True, "env.num_robots": 2}))
    assert env.keep_finished
    with pytest.raises(ValueError, match="env.keep_finished"):
        load_config(None, {"env.keep_finished": "yes"})


def test_bad_actions_for_live_robots_name_the_agent():
    for keep in (False, True):
        env = parallel_env(num_robots=2, num_humans=3, keep_finished=keep)
        env.reset(seed=0)
        with pytest.raises(ValueError, match="no action given for live agent"):
            env.step({"robot_0": np.zeros(2)})
        with pytest.raises(ValueError, match="unknown agent 'robot_7'"):
            env.step({"robot_0": np.zeros(2), "robot_1": np.zeros(2), "robot_7": np.zeros(2)})
        with pytest.raises(ValueError, match="action for robot_1 must have shape"):
            env.step({"robot_0": np.zeros(2), "robot_1": np.zeros(3)})
        with pytest.raises(ValueError, match="action for robot_1 must be 2 numbers"):
            env.step({"robot_0": np.zeros(2), "robot_1": "fast"})


@pytest.mark.parametrize("scenario", ["circle_crossing", "corridor"])
def test_gymnasium_check_env(scenario):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("multiprox/CrowdNav-v0", scenario=scenario, num_humans=5)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info0 = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert set(info) == set(info0) and "reward_potential" in info and np.isfinite(r)


@pytest.mark.parametrize("model", ["orca", "social_force", "mixed"])
def test_gymnasium_check_env_every_human_model(model):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(
        "multiprox/CrowdNav-v0",
        scenario="corridor",
        num_humans=5,
        human_model=model,
        **{"env.robots.visible_to_humans": True},
    )
    check_env(env.unwrapped, skip_render_check=True)
    assert env.unwrapped.world.cfg.env.human_model == model


def test_gym_env_rejects_several_robots():
    from multiprox.env.gym_env import CrowdNavEnv

    with pytest.raises(ValueError, match="num_robots"):
        CrowdNavEnv(num_robots=2)


def test_rgb_render():
    env = parallel_env(render_mode="rgb_array", scenario="corridor", num_robots=2, num_humans=6)
    env.reset(seed=1)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 1.0  # not a blank picture
