"""The TorchRL and BenchMARL recipes in examples/: each runs for a few seconds through many episode
ends, and the TorchRL MAPPO loss ignores the transitions of robots that had already finished.
The libraries are required: a missing one is an ImportError (a failure), not a skip."""

import importlib.util
import math
import sys
from pathlib import Path

import pytest
import torch
from test_env_api import MIXED_ENDS
from torchrl.envs import PettingZooWrapper

from multiprox.env import MultiproxTorchRLEnv, parallel_env

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load_example(name):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # importable by name: BenchMARL pickles the task class
    spec.loader.exec_module(module)
    return module


mappo = load_example("torchrl_mappo")


# ----------------------------------------------------------------------------------------------
# TorchRL MAPPO
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("env", ["batched", "pettingzoo"])
def test_torchrl_mappo_runs_through_episode_ends(capsys, env):
    # batched: 8 worlds x 75 steps; pettingzoo: one world x 600 steps
    worlds, steps = (8, 600) if env == "batched" else (1, 600)
    history = mappo.main(
        ["--env", env, "--worlds", str(worlds), "--steps", str(steps), "--frames-per-batch", "200"]
        + ["--minibatch", "100", "--epochs", "2", "--robots", "4", "--humans", "10"]
        + ["--time-limit", "24", "--hidden", "64", "--seed", "1"]
    )
    out = capsys.readouterr().out
    assert [h["frames"] for h in history] == [200, 400, 600]  # exactly the requested budget
    env_eps, robot_eps = sum(h["env_episodes"] for h in history), sum(h["episodes"] for h in history)
    assert env_eps >= 20  # 24-step episodes: many resets
    # every world episode is 4 robot episodes, each counted once at its robot's own end (the last
    # episode of each world may be unfinished)
    assert 4 * env_eps <= robot_eps <= 4 * (env_eps + worlds)
    assert all(h["collect_s"] > 0 and h["collect_cpu_s"] > 0 for h in history)
    for h in history:
        assert math.isfinite(h["mean_return"]) and 0.0 <= h["success_rate"] <= 1.0
        assert all(math.isfinite(h[k]) for k in ("loss_objective", "loss_critic", "loss_entropy"))
    lines = [ln for ln in out.splitlines() if ln.startswith("iter ")]
    assert len(lines) == 3 and "return" in lines[0] and "success" in lines[0]


def rollout_with_finished_robots(centralised_critic, env_kind="pettingzoo", frames=300):
    """A real batch (policy rollout, episodes mixing early finishes and time-limit cuts), the loss.
    ``env_kind="batched"``: 4 worlds of the batched env, a [4, frames // 4] batch."""
    if env_kind == "batched":
        env = MultiproxTorchRLEnv(4, seed=0, observation="flat", **MIXED_ENDS)
        frames //= 4
    else:
        env = PettingZooWrapper(parallel_env(**MIXED_ENDS), use_mask=True, done_on_any=False, seed=0)
    (group,) = env.group_map
    torch.manual_seed(0)
    policy, critic = mappo.make_policy_and_critic(
        env, group, hidden=32, centralised_critic=centralised_critic
    )
    loss = mappo.make_loss(policy, critic, group)
    with torch.no_grad():
        data = env.rollout(frames, policy, break_when_any_done=False)
    env.close()
    return data, loss, group


def masked_loss(data, loss, group, ignore_mask=False):
    d = data.clone()
    if ignore_mask:  # what an unmasked implementation computes
        d.set((group, "mask"), torch.ones_like(d.get((group, "mask"))))
    mappo.add_advantage(loss, d, group)
    torch.manual_seed(123)  # the TanhNormal entropy is a Monte-Carlo estimate: same draws each time
    total, _ = mappo.ppo_loss(loss, d, group)
    return total.detach(), d.get((group, "advantage"))


def perturb(data, group, where, with_obs):
    """Random junk in the per-robot data at ``where`` (T, n): actions, log-probs, rewards, flags, and
    (local critic only: a centralised critic legitimately reads every robot's observation) observations."""
    d = data.clone()
    g = torch.Generator().manual_seed(7)

    def junk(key, fn):
        x = d.get(key)
        w = where.reshape(where.shape + (1,) * (x.dim() - where.dim())).expand_as(x)
        d.set(key, torch.where(w, fn(x), x))

    junk((group, "action"), lambda x: torch.rand(x.shape, generator=g) * 2 - 1)
    junk((group, "log_prob"), lambda x: torch.randn(x.shape, generator=g) * 5)
    junk(("next", group, "reward"), lambda x: torch.randn(x.shape, generator=g) * 10)
    for flag in ("done", "terminated"):
        junk(("next", group, flag), lambda x: torch.rand(x.shape, generator=g) < 0.5)
    if with_obs:
        for key in ((group, "observation"), ("next", group, "observation")):
            junk(key, lambda x: torch.randn(x.shape, generator=g))
    return d


@pytest.mark.parametrize("env_kind", ["batched", "pettingzoo"])
@pytest.mark.parametrize("centralised_critic", [True, False])
def test_torchrl_mappo_loss_ignores_finished_robots(centralised_critic, env_kind):
    data, loss, group = rollout_with_finished_robots(centralised_critic, env_kind)
    mask = data.get((group, "mask"))
    assert int((~mask).sum()) >= 50 and int(data.get(("next", "done")).sum()) >= 3  # finished robots, resets
    base, adv = masked_loss(data, loss, group)
    assert torch.isfinite(base)
    # junk in the finished robots' transitions: neither the loss nor the normalised advantage changes
    junk = perturb(data, group, ~mask, with_obs=not centralised_critic)
    same, adv_junk = masked_loss(junk, loss, group)
    torch.testing.assert_close(same, base, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(adv_junk[mask], adv[mask], rtol=1e-5, atol=1e-6)
    # the check has teeth: an unmasked loss changes under the same junk, and so does the masked
    # loss under junk in transitions of robots that acted
    unmasked, _ = masked_loss(data, loss, group, ignore_mask=True)
    unmasked_junk, _ = masked_loss(junk, loss, group, ignore_mask=True)
    assert not torch.allclose(unmasked, unmasked_junk, rtol=1e-3)
    live_junk, _ = masked_loss(perturb(data, group, mask, with_obs=not centralised_critic), loss, group)
    assert not torch.allclose(live_junk, base, rtol=1e-3)


@pytest.mark.parametrize("env_kind", ["batched", "pettingzoo"])
def test_torchrl_mappo_gae_stops_at_each_robots_own_end(env_kind):
    """GAE reads the per-robot flags: a robot's advantage in its finishing step is its own TD error,
    whatever the (masked) steps after it hold."""
    data, loss, group = rollout_with_finished_robots(True, env_kind)
    d = data.clone()
    with torch.no_grad():
        loss.value_estimator(
            d, params=loss.critic_network_params, target_params=loss.target_critic_network_params
        )
    mask = d.get((group, "mask"))
    finish = mask & d.get(("next", group, "done")).squeeze(-1)
    early = finish & ~d.get(("next", "done")).squeeze(-1).unsqueeze(-1)  # finished before the episode ended
    assert int(early.sum()) >= 3
    gamma = float(loss.value_estimator.gamma)
    term = d.get(("next", group, "terminated")).float()
    td_error = (
        d.get(("next", group, "reward"))
        + gamma * (1 - term) * d.get(("next", group, "state_value"))
        - d.get((group, "state_value"))
    )
    torch.testing.assert_close(d.get((group, "advantage"))[finish], td_error[finish], rtol=1e-4, atol=1e-5)


# ----------------------------------------------------------------------------------------------
# BenchMARL custom task + MAPPO
# ----------------------------------------------------------------------------------------------

benchmarl_task = load_example("benchmarl_task")


def test_benchmarl_task_batched_env():
    """The default task env: one batched env of num_envs worlds, which BenchMARL uses as it is;
    finished robots stay done until their world's episode ends, and the root done is that end."""
    from torchrl.envs.utils import check_env_specs

    task = benchmarl_task.MultiproxTask.CIRCLE_CROSSING.get_task(
        config={k: v for k, v in MIXED_ENDS.items() if k != "scenario"}
    )
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=0, device="cpu")()
    assert isinstance(env, MultiproxTorchRLEnv) and env.batch_size == torch.Size([3])
    check_env_specs(env)
    (group,) = task.group_map(env)
    n = len(task.group_map(env)[group])
    assert list(task.observation_spec(env)[group].keys()) == ["observation"]
    assert "state" not in task.observation_spec(env).keys()
    assert set(task.info_spec(env)[group, "info"].keys()) == set(parallel_env(**MIXED_ENDS).info_keys())
    assert task.state_spec(env) is None and task.action_mask_spec(env) is None
    assert task.max_steps(env) == MIXED_ENDS["time_limit"]
    td = env.rollout(4 * task.max_steps(env), break_when_any_done=False)
    done = td.get(("next", group, "done")).squeeze(-1)  # (3, T, n)
    root = td.get(("next", "done")).squeeze(-1)  # (3, T)
    assert bool(done[root].all()) and int(root.sum()) >= 3 * 4
    assert not bool((done[:, :-1] & ~done[:, 1:] & ~root[:, :-1, None]).any())  # done until the world ends
    stats = benchmarl_task.robot_episode_stats(td)
    assert n * stats["env_episodes"] <= stats["episodes"] <= n * (stats["env_episodes"] + 3)
    env.close()


def test_benchmarl_task_pettingzoo_env_is_a_fixed_agent_set_done_together():
    from torchrl.envs.utils import check_env_specs

    task = benchmarl_task.MultiproxTask.CIRCLE_CROSSING.get_task(
        config={k: v for k, v in MIXED_ENDS.items() if k != "scenario"} | {"env": "pettingzoo"}
    )
    env = task.get_env_fun(num_envs=1, continuous_actions=True, seed=0, device="cpu")()
    check_env_specs(env)
    (group,) = task.group_map(env)
    n = len(task.group_map(env)[group])
    assert list(task.observation_spec(env)[group].keys()) == ["observation"]
    assert set(task.info_spec(env)[group, "info"].keys()) == set(env._env.info_keys())
    assert task.state_spec(env) is None and task.action_mask_spec(env) is None
    assert task.max_steps(env) == MIXED_ENDS["time_limit"]
    for _ in range(4):  # whole episodes: every robot finishes once, all are done in the last step only
        td = env.rollout(task.max_steps(env) + 5, break_when_any_done=True)
        done = td.get(("next", group, "done")).squeeze(-1)
        assert bool(done[-1].all()) and not bool(done[:-1].any())
        assert len(td) <= task.max_steps(env)
        stats = benchmarl_task.robot_episode_stats(td)
        assert stats["episodes"] == n and stats["env_episodes"] == 1
    env.close()


@pytest.mark.parametrize("env", ["batched", "pettingzoo"])
def test_benchmarl_mappo_runs_through_episode_ends(tmp_path, monkeypatch, capsys, env):
    monkeypatch.chdir(tmp_path)  # nothing may land in the working directory
    out_dir = tmp_path / "given"
    out_dir.mkdir()
    result = benchmarl_task.main(
        [
            "--env",
            env,
            "--steps",
            "600",
            "--frames-per-batch",
            "200",
            "--envs",
            "2",
            "--minibatch",
            "100",
            "--epochs",
            "2",
            "--robots",
            "4",
            "--humans",
            "10",
            "--time-limit",
            "24",
            "--hidden",
            "64",
            "--seed",
            "1",
            "--save-folder",
            str(out_dir),
        ]
    )
    assert result["frames"] == 600 and result["iterations"] == 3
    history = result["history"]
    assert [h["frames"] for h in history] == [200, 400, 600]
    env_eps, robot_eps = sum(h["env_episodes"] for h in history), sum(h["episodes"] for h in history)
    assert env_eps >= 10  # two 24-step envs, 300 steps each
    assert 4 * env_eps <= robot_eps <= 4 * (env_eps + 2)  # 4 robots; 2 envs' last episodes may be unfinished
    for h in history:
        assert math.isfinite(h["mean_return"]) and 0.0 <= h["success_rate"] <= 1.0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("iter ")]
    assert len(lines) == 3 and "success" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["given"]
    (exp_dir,) = out_dir.iterdir()  # BenchMARL's experiment folder: its config, no checkpoints or logs
    assert [p.name for p in exp_dir.iterdir()] == ["config.pkl"]
