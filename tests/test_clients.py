"""The environment under the multi-agent libraries users train with, unchanged, through many
episode ends with 4 robots, including episodes whose last step mixes terminations and
truncations (tests/test_env_api.py MIXED_ENDS). The libraries are the ``clients`` extra
(``pip install -e ".[dev,clients]"``, installed by .ci/run); a missing one is an error, not a skip.
"""

import numpy as np
import pytest
import torch
from test_env_api import MIXED_ENDS, scripted_action

from multiprox.env import parallel_env
from multiprox.env.parallel_env import MultiproxParallelEnv
from multiprox.env.world import Outcome


class CountingEnv(MultiproxParallelEnv):
    """Counts episode ends and last steps that mix terminations and truncations."""

    counts = {"episodes": 0, "mixed": 0, "steps": 0}

    def step(self, actions):
        out = super().step(actions)
        CountingEnv.counts["steps"] += 1
        if not self.agents:
            CountingEnv.counts["episodes"] += 1
            outcomes = {o["outcome"] for o in out[4].values()}
            if Outcome.TIMEOUT in outcomes and outcomes & {Outcome.SUCCESS, Outcome.COLLISION}:
                CountingEnv.counts["mixed"] += 1
        return out

    @classmethod
    def fresh(cls, **kw):
        cls.counts = {"episodes": 0, "mixed": 0, "steps": 0}
        from multiprox.env.vector_env import env_overrides

        return cls(None, **env_overrides(**kw))


# ----------------------------------------------------------------------------------------------
# SuperSuit / CleanRL recipe: Markov vector env over the fixed-agent mode, no black_death
# ----------------------------------------------------------------------------------------------


def test_supersuit_vector_env_matches_the_raw_env_through_episode_ends():
    import supersuit as ss

    kw = dict(MIXED_ENDS, keep_finished=True)
    raw = parallel_env(**kw)
    venv = ss.pettingzoo_env_to_vec_env_v1(parallel_env(**kw))
    K = raw.world.K
    obs_v, _ = venv.reset(seed=3)
    obs_r, _ = raw.reset(seed=3)
    rng = np.random.default_rng(0)
    limit = raw.cfg.env.time_limit
    episodes = mixed = 0
    mode = rng.integers(0, 4, K)
    for _ in range(600):
        np.testing.assert_array_equal(obs_v, np.stack([obs_r[a] for a in raw.possible_agents]))
        left = limit - int(raw.world.state.t[0])
        act = np.stack(
            [scripted_action(raw, obs_r[a], m, left, rng) for a, m in zip(raw.possible_agents, mode)]
        )
        act = act.astype(np.float32)
        obs_v, rew_v, term_v, trunc_v, info_v = venv.step(act)
        obs_r, rew_r, term_r, trunc_r, info_r = raw.step(dict(zip(raw.possible_agents, act)))
        agents = raw.possible_agents
        # SuperSuit stores rewards as float32
        np.testing.assert_array_equal(rew_v, np.float32([rew_r[a] for a in agents]))
        np.testing.assert_array_equal(term_v, [term_r[a] for a in agents])
        np.testing.assert_array_equal(trunc_v, [trunc_r[a] for a in agents])
        done = term_v | trunc_v
        assert done.all() or not done.any()  # one episode-level done for the fixed agent set
        expected = [info_r[a] for a in agents]
        if done.all():
            episodes += 1
            outs = {info_r[a]["outcome"] for a in agents}
            mixed += Outcome.TIMEOUT in outs and bool(outs & {Outcome.SUCCESS, Outcome.COLLISION})
            obs_r, reset_info = raw.reset()  # SuperSuit auto-resets without a seed: the generator goes on
            mode = rng.integers(0, 4, K)
            # SuperSuit merges the reset infos over the last step's: the episode summary survives
            expected = [{**info_r[a], **reset_info[a]} for a in agents]
            for a, i in zip(agents, info_v):
                assert i["episode_outcome"] == info_r[a]["episode_outcome"] != Outcome.NONE
        for i, e in zip(info_v, expected):
            i = {k: v for k, v in i.items() if k != "terminal_observation"}
            assert i == e
    assert episodes >= 20 and mixed >= 3, (episodes, mixed)


def test_supersuit_concat_vec_env_with_gymnasium_base():
    import supersuit as ss

    env = parallel_env(**MIXED_ENDS, keep_finished=True)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, 2, num_cpus=0, base_class="gymnasium")
    obs, info = venv.reset(seed=0)
    assert obs.shape == (8, env.observation_space("robot_0").shape[0])
    ends = 0
    for _ in range(200):
        obs, rew, term, trunc, infos = venv.step(np.stack([venv.action_space.sample() for _ in range(8)]))
        done = (term | trunc).reshape(2, 4)
        assert (done.all(axis=1) | ~done.any(axis=1)).all()
        ends += int(done.all(axis=1).sum())
    assert ends >= 12
    venv.close()


# ----------------------------------------------------------------------------------------------
# TorchRL: PettingZooWrapper with per-agent dones (done_on_any=False)
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("keep", [False, True])
def test_torchrl_wrapper_rollout_through_episode_ends(keep):
    from torchrl.envs import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    torch.manual_seed(0)  # TorchRL's random policy draws from torch's generator
    base = CountingEnv.fresh(**MIXED_ENDS, keep_finished=keep)
    env = PettingZooWrapper(base, use_mask=True, done_on_any=False, return_state=True, seed=0)
    check_env_specs(env)
    (group,) = env.group_map  # one group of 4 robots
    info_keys = set(env.observation_spec[group]["info"].keys())
    assert info_keys == set(base.info_keys())  # TorchRL keeps every info key
    CountingEnv.counts.update(episodes=0, mixed=0)
    td = env.rollout(700, break_when_any_done=False)
    nxt = td["next"]
    done = nxt[group, "done"].squeeze(-1)  # (T, 4)
    root_done = nxt["done"].squeeze(-1)  # (T,)
    outcome = nxt[group, "info", "outcome"]
    mask = td[group, "mask"]  # robots acting in the step
    assert CountingEnv.counts["episodes"] >= 20 and CountingEnv.counts["mixed"] >= 3, CountingEnv.counts
    assert int(root_done.sum()) == CountingEnv.counts["episodes"]
    # the episode ends exactly when every robot is done; infos reach the tensordict
    assert torch.equal(root_done, done.all(-1))
    acting_outcome = outcome[mask] != 0
    assert torch.equal(acting_outcome, done[mask]) if not keep else bool(acting_outcome.any())
    if keep:
        assert bool(mask.all())  # fixed agent set: every robot is in every step
        assert torch.equal(done.any(-1), done.all(-1))


# ----------------------------------------------------------------------------------------------
# RLlib: new API stack PPO, one shared policy
# ----------------------------------------------------------------------------------------------


def test_rllib_ppo_through_mixed_episode_ends():
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    CountingEnv.fresh()
    register_env("multiprox_mixed", lambda _: ParallelPettingZooEnv(CountingEnv.fresh(**MIXED_ENDS)))
    ray.init(num_cpus=1, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    try:
        config = (
            PPOConfig()
            .environment("multiprox_mixed")
            .framework("torch")
            .env_runners(num_env_runners=0, rollout_fragment_length=525)
            .training(train_batch_size_per_learner=1050, minibatch_size=350, num_epochs=1)
            .multi_agent(policies={"shared"}, policy_mapping_fn=lambda aid, *a, **k: "shared")
            .debugging(seed=0)
        )
        algo = config.build_algo()
        CountingEnv.counts.update(episodes=0, mixed=0)
        result = algo.train()
        algo.stop()
    finally:
        ray.shutdown()
    # RLlib's own sampling is not bit-reproducible across installs: 2-5 mixed ends were seen in
    # these ~44 episodes; at least one is required (each would have crashed RLlib before)
    assert CountingEnv.counts["episodes"] >= 20 and CountingEnv.counts["mixed"] >= 1, CountingEnv.counts
    assert result["env_runners"]["num_episodes_lifetime"] >= 20
