"""The batched TorchRL env (multiprox.env.torchrl_env): specs, step-by-step agreement with a
VectorEnv driven with the same seed and actions through many episode ends (rewards, masks, flags,
observations, state, per-world auto-reset), agreement with the PettingZoo shell's infos, partial
and forced resets, seeding, the fast reset path, and a collector round trip.
torchrl is required: a missing one is an ImportError (a failure), not a skip."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs

from multiprox.contract import EGO_DIM, EGO_GXR, EGO_GYR, OBS_KEYS, flat_obs_dim
from multiprox.env import MultiproxTorchRLEnv, VectorEnv, parallel_env
from multiprox.env.sensing import flatten_obs

G = "robots"
# short episodes with both kinds of end under noisy goal seeking (goal_seeking): every robot
# finished early (arrivals, collisions) and the time limit (robots cut by it)
CFG = {
    "num_robots": 3,
    "num_humans": 5,
    "time_limit": 10,
    "env.circle_crossing.robot_square": 2.0,
    "env.circle_crossing.min_start_goal": 1.0,
}


def np_(t):
    return t.detach().cpu().numpy()


def goal_seeking(td, g):
    """Towards the goal (observation frame) plus noise, for every robot (finished ones too)."""
    ego = td[G, "ego"]
    return ego[..., [EGO_GXR, EGO_GYR]] * 2 + 0.7 * torch.randn(ego.shape[:-1] + (2,), generator=g)


def keep(x, m):
    m = m.reshape(m.shape + (1,) * (x.ndim - m.ndim))
    return x & m if x.dtype == np.bool_ else x * m


@pytest.mark.parametrize("K,H", [(1, 0), (1, 5), (3, 0), (3, 5)])
def test_check_env_specs_and_layout(K, H):
    env = MultiproxTorchRLEnv(4, num_robots=K, num_humans=H, time_limit=6, seed=0)
    check_env_specs(env)
    assert env.batch_size == torch.Size([4]) and env.group_map == {G: [f"robot_{k}" for k in range(K)]}
    obs = env.full_observation_spec
    assert obs[G].shape == torch.Size([4, K])
    assert set(obs[G].keys()) == set(OBS_KEYS) | {"observation", "mask", "info"}
    assert obs[G, "ego"].shape == (4, K, EGO_DIM) and obs[G, "humans"].shape == (4, K, H, 2)
    assert obs[G, "robots"].shape == (4, K, K - 1, 4) and obs[G, "observation"].shape[-1] == flat_obs_dim(
        H, K - 1
    )
    assert obs["state"].shape == (4, env.venv.state_dim)
    assert set(obs[G, "info"].keys()) == set(parallel_env(num_robots=K, num_humans=H).info_keys())
    assert env.full_action_spec[G, "action"].shape == (4, K, 2)
    assert env.full_reward_spec[G, "reward"].shape == (4, K, 1)
    done = env.full_done_spec
    assert {k for k in done.keys() if k != G} == {"done", "terminated", "truncated"}
    assert all(done[k].shape == (4, 1) for k in ("done", "terminated", "truncated"))
    assert all(done[G, k].shape == (4, K, 1) for k in ("done", "terminated", "truncated"))
    # TorchRL resets on the root keys (the group keys are per robot)
    assert env._simple_done


@pytest.mark.parametrize("observation", ["dict", "flat"])
def test_check_env_specs_observation_modes(observation):
    env = MultiproxTorchRLEnv(3, num_robots=2, num_humans=3, time_limit=5, observation=observation, seed=1)
    check_env_specs(env)
    keys = set(env.full_observation_spec[G].keys()) - {"mask", "info"}
    assert keys == ({"observation"} if observation == "flat" else set(OBS_KEYS))


def test_matches_vector_env_step_by_step_through_episode_ends():
    """Drive the TorchRL env (step_and_maybe_reset) and a VectorEnv with the same seed and the same
    actions; every step: rewards of the same robots, masks, sticky per-robot flags, world flags,
    observations (zero for finished robots, real for robots cut by the limit), state, infos, and
    that each world that ended starts its new episode at the next step."""
    B, seed = 5, 3
    env = MultiproxTorchRLEnv(B, seed=seed, **CFG)
    ref = VectorEnv(B, **CFG)
    ref_obs = ref.reset(seed)
    K = ref.num_robots
    td = env.reset()
    for k in OBS_KEYS:
        np.testing.assert_array_equal(np_(td[G, k]), ref_obs[k])
    np.testing.assert_array_equal(np_(td[G, "mask"]), np.ones((B, K), bool))
    g = torch.Generator().manual_seed(0)
    term_ref, trunc_ref = np.zeros((B, K), bool), np.zeros((B, K), bool)
    ends = timeups = all_finished = cut = 0
    for _ in range(300):
        action = goal_seeking(td, g)  # often beyond v_pref: clipped by both
        td[G, "action"] = action
        out, td = env.step_and_maybe_reset(td)
        obs, rew, term, trunc, info = ref.step(np_(action))
        nxt, wd = out["next"], info["world_done"]
        term_ref |= term
        trunc_ref |= trunc
        active = info["active"] & ~wd[:, None]
        show = active | (trunc & ~term)
        np.testing.assert_array_equal(np_(nxt[G, "reward"])[..., 0], rew.astype(np.float32))
        np.testing.assert_array_equal(np_(nxt[G, "mask"]), active)
        np.testing.assert_array_equal(np_(nxt[G, "terminated"])[..., 0], term_ref)
        np.testing.assert_array_equal(np_(nxt[G, "truncated"])[..., 0], trunc_ref)
        np.testing.assert_array_equal(np_(nxt[G, "done"])[..., 0], term_ref | trunc_ref)
        np.testing.assert_array_equal(np_(nxt["done"])[:, 0], wd)
        np.testing.assert_array_equal(np_(nxt["truncated"])[:, 0], trunc.any(1))
        np.testing.assert_array_equal(np_(nxt["terminated"])[:, 0], wd & term_ref.all(1))
        final = {k: keep(info["final_obs"][k], show) for k in OBS_KEYS}
        for k in OBS_KEYS:
            np.testing.assert_array_equal(np_(nxt[G, k]), final[k])
        np.testing.assert_array_equal(np_(nxt[G, "observation"]), flatten_obs(final))
        np.testing.assert_array_equal(np_(nxt["state"]), info["final_state"])
        np.testing.assert_array_equal(np_(nxt[G, "info", "outcome"]), info["outcome"])
        for name, v in info["reward_terms"].items():
            np.testing.assert_array_equal(np_(nxt[G, "info", f"reward_{name}"]), v.astype(np.float32))
        # the observation the next action is taken from: the new episode's first one where a world
        # ended (all robots active, nothing done), the final one elsewhere
        np.testing.assert_array_equal(np_(td["done"])[:, 0], np.zeros(B, bool))
        np.testing.assert_array_equal(np_(td[G, "done"])[..., 0], (term_ref | trunc_ref) & ~wd[:, None])
        np.testing.assert_array_equal(np_(td[G, "mask"]), info["active"])
        for k in OBS_KEYS:
            np.testing.assert_array_equal(np_(td[G, k])[wd], obs[k][wd])
            np.testing.assert_array_equal(np_(td[G, k])[~wd], final[k][~wd])
        np.testing.assert_array_equal(np_(td["state"])[wd], info["state"][wd])
        assert (env.venv.world.state.t[wd] == 0).all()  # those worlds really restarted
        ends += int(wd.sum())
        timeups += int(trunc.any(1).sum())
        all_finished += int((wd & ~trunc.any(1)).sum())
        cut += int((trunc & ~term).sum())
        term_ref[wd] = trunc_ref[wd] = False
    assert ends >= 120 and timeups >= 30 and all_finished >= 20 and cut >= 30, (
        ends,
        timeups,
        all_finished,
        cut,
    )


def test_episode_infos_match_the_pettingzoo_shell():
    """B = 1 against parallel_env(keep_finished=True) with the same seed and actions: rewards,
    flat observations of active robots, and every info key (episode summaries included)."""
    env = MultiproxTorchRLEnv(1, seed=11, **CFG)
    pz = parallel_env(keep_finished=True, **CFG)
    pz_obs, _ = pz.reset(seed=11)
    td = env.reset()
    agents = pz.possible_agents
    np.testing.assert_array_equal(np_(td[G, "observation"])[0], np.stack([pz_obs[a] for a in agents]))
    g = torch.Generator().manual_seed(1)
    episodes = 0
    for _ in range(200):
        action = goal_seeking(td, g)
        td[G, "action"] = action
        out, td = env.step_and_maybe_reset(td)
        obs, rew, _, _, infos = pz.step({a: np_(action)[0, k] for k, a in enumerate(agents)})
        nxt = out["next"]
        np.testing.assert_allclose(np_(nxt[G, "reward"])[0, :, 0], [rew[a] for a in agents], rtol=1e-6)
        mask = np_(nxt[G, "mask"])[0]
        for k, a in enumerate(agents):
            if mask[k]:
                np.testing.assert_array_equal(np_(nxt[G, "observation"])[0, k], obs[a])
            for key, v in infos[a].items():
                np.testing.assert_allclose(np_(nxt[G, "info", key])[0, k], v, rtol=1e-6, err_msg=key)
        if not pz.agents:
            pz_obs, _ = pz.reset()  # continues the world's generator, as VectorEnv's auto-reset
            episodes += 1
            assert bool(nxt["done"][0])
            np.testing.assert_array_equal(np_(td[G, "observation"])[0], np.stack([pz_obs[a] for a in agents]))
        else:
            assert not bool(nxt["done"][0])
    assert episodes >= 20


def test_partial_and_forced_reset_and_stepping_an_ended_world_raises():
    B = 4
    env = MultiproxTorchRLEnv(B, seed=2, **CFG)
    td = env.reset()
    for _ in range(3):
        td[G, "action"] = torch.zeros(B, 3, 2)
        _, td = env.step_and_maybe_reset(td)
    t = env.venv.world.state.t.copy()
    assert (t > 0).all()
    # a "_reset" on a running world restarts it from its own generator; the others keep running
    before = td.clone()
    reset = torch.tensor([[False], [True], [False], [False]])
    td.set("_reset", reset)
    td = env.reset(td)
    assert "_reset" not in td.keys()
    t2 = env.venv.world.state.t
    assert t2[1] == 0 and (t2[[0, 2, 3]] == t[[0, 2, 3]]).all()
    np.testing.assert_array_equal(np_(td[G, "mask"])[1], np.ones(3, bool))
    assert not torch.equal(td[G, "ego"][1], before[G, "ego"][1])
    for b in (0, 2, 3):
        assert (td[b] == before[b]).all()
    # a world that ended must be reset before it is stepped again
    while True:
        td[G, "action"] = torch.zeros(B, 3, 2)
        out = env.step(td)
        if out["next", "done"].any():
            break
        td = out["next"].clone()
        td[G, "action"] = torch.zeros(B, 3, 2)
    with pytest.raises(RuntimeError, match="ended in the last step"):
        env.step(out["next"].clone().set((G, "action"), torch.zeros(B, 3, 2)))


def rollout(env, steps, seed):
    g = torch.Generator().manual_seed(seed)
    td = env.reset()
    out = []
    for _ in range(steps):
        td[G, "action"] = torch.rand(env.num_worlds, env.num_robots, 2, generator=g) * 2 - 1
        s, td = env.step_and_maybe_reset(td)
        out.append(s)
    return torch.stack(out, 1)


def test_seeding():
    a = rollout(MultiproxTorchRLEnv(3, seed=7, **CFG), 40, 0)
    b = rollout(MultiproxTorchRLEnv(3, seed=7, **CFG), 40, 0)
    c = rollout(MultiproxTorchRLEnv(3, seed=8, **CFG), 40, 0)
    assert (a == b).all()
    assert not torch.equal(a[G, "ego"], c[G, "ego"])
    # set_seed(s) then reset() = VectorEnv.reset(s)
    env = MultiproxTorchRLEnv(3, **CFG)
    env.set_seed(9)
    ref = VectorEnv(3, **CFG).reset(9)
    np.testing.assert_array_equal(np_(env.reset()[G, "ego"]), ref["ego"])


def test_fast_reset_is_torchrls_generic_reset():
    fast = rollout(MultiproxTorchRLEnv(6, seed=5, fast_reset=True, **CFG), 120, 3)
    generic = rollout(MultiproxTorchRLEnv(6, seed=5, fast_reset=False, **CFG), 120, 3)
    assert int(fast["next", "done"].sum()) >= 60
    assert set(fast.keys(True, True)) == set(generic.keys(True, True))
    for key in fast.keys(True, True):
        assert torch.equal(fast[key], generic[key]), key


def test_collector_round_trip():
    """Collector (SyncDataCollector) with a random policy: [B, T] batches whose transitions chain
    (the next step starts from "next", or from the new episode where a world ended), masks and
    rewards consistent, and every world restarted after its ends."""
    B, T = 4, 50
    env = MultiproxTorchRLEnv(B, seed=4, **CFG)
    collector = Collector(env, None, frames_per_batch=B * T, total_frames=2 * B * T)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    data = torch.cat(batches, dim=1)
    assert data.batch_size == torch.Size([B, 2 * T])
    mask, nmask = np_(data[G, "mask"]), np_(data["next", G, "mask"])
    done = np_(data["next", "done"])[..., 0]
    reward = np_(data["next", G, "reward"])[..., 0]
    assert (reward[~mask] == 0).all() and (reward[mask] != 0).any()
    assert not nmask[done].any()  # every robot of an ended world is finished
    assert mask[:, 0].all()
    for b in range(B):
        ends = np.flatnonzero(done[b])
        assert len(ends) >= 5
        for t in range(2 * T - 1):
            if done[b, t]:  # restarted: all robots active, nothing done, a new start
                assert mask[b, t + 1].all() and not np_(data[G, "done"])[b, t + 1].any()
                assert (
                    np_(data["collector", "traj_ids"])[b, t + 1] != np_(data["collector", "traj_ids"])[b, t]
                )
            else:  # the next step starts from this step's "next"
                for k in ("observation", "mask"):
                    np.testing.assert_array_equal(np_(data[G, k])[b, t + 1], np_(data["next", G, k])[b, t])
        # finished robots stay finished (mask False) until their world ends
        for t in range(2 * T - 1):
            if not done[b, t]:
                assert not (~nmask[b, t] & nmask[b, t + 1]).any()


def test_lazy_import_keeps_torchrl_optional():
    import subprocess
    import sys

    code = "import sys, multiprox.env; assert 'torchrl' not in sys.modules; multiprox.env.MultiproxTorchRLEnv"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_reset_without_tensordict_and_td_types():
    env = MultiproxTorchRLEnv(2, seed=0, **CFG)
    td = env.reset()
    assert isinstance(td, TensorDict) and td.batch_size == torch.Size([2])
    assert td[G].batch_size == torch.Size([2, 3]) and td[G, "info"].batch_size == torch.Size([2, 3])
