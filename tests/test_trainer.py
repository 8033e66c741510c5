"""Trainer integration tests: tiny runs, bit-exact resume, errors, multi-robot, CLI."""

import csv
import json
import re

import pytest
import torch

from multiprox.config import ConfigError, load_config
from multiprox.mappo.checkpoint import CheckpointError, load_checkpoint, load_policy
from multiprox.mappo.policy import obs_to_torch
from multiprox.cli import main_train
from multiprox.mappo.trainer import train

TINY = {
    "seed": 3,
    "env.num_humans": 3,
    "env.time_limit": 20,
    "train.num_worlds": 2,
    "train.rollout_steps": 16,
    "train.chunk_len": 8,
    "train.total_steps": 2 * 16 * 4,  # 4 updates
    "train.lr": 1e-3,
    "train.checkpoint_every": 2,
    "train.log_every": 1,
    "train.tensorboard": False,
    "train.progress_bar": False,
    "train.torch_threads": 1,
    "policy.sizes": {"hidden_size": 16, "head_hidden": 16},
}


def tiny(**extra):
    return load_config(None, {**TINY, **extra})


def params(path):
    return load_checkpoint(path)["model"]


def assert_same_params(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), f"parameter {k} differs"


def csv_rows(run):
    with open(run / "progress.csv", newline="") as f:
        return list(csv.DictReader(f))


DETERMINISTIC_COLS = (
    "update",
    "env_steps",
    "robot_steps",
    "episodes",
    "mean_return",
    "success_rate",
    "loss",
    "policy_loss",
    "value_loss",
    "approx_kl",
)


@pytest.mark.parametrize(
    "extra",
    [
        {},
        {
            "policy.network": "multisoc",
            "env.num_robots": 2,
            "train.critic": "centralised",
            "train.value_norm": True,
            "train.anneal_lr": True,
        },
    ],
    ids=["attngraph", "multisoc-central-vnorm"],
)
def test_killed_and_resumed_run_is_bit_exact(tmp_path, extra):
    cfg = tiny(**extra)
    full = train(cfg, tmp_path / "full")
    assert full["completed"] and full["updates"] == 4
    # "kill" after 3 updates: the last checkpoint is at update 2, update 3 is lost and redone
    part = train(cfg, tmp_path / "killed", max_updates=3)
    assert not part["completed"]
    assert load_checkpoint(tmp_path / "killed" / "checkpoint.pt")["update"] == 2
    assert not (tmp_path / "killed" / "final.pt").exists()
    resumed = train(cfg, tmp_path / "killed", resume=True)
    assert resumed["completed"] and resumed["env_steps"] == full["env_steps"]
    assert_same_params(params(tmp_path / "full" / "final.pt"), params(tmp_path / "killed" / "final.pt"))
    # the log is continued without duplicate rows and with identical numbers
    a, b = csv_rows(tmp_path / "full"), csv_rows(tmp_path / "killed")
    assert [r["update"] for r in b] == ["1", "2", "3", "4"]
    for ra, rb in zip(a, b):
        assert {k: ra[k] for k in DETERMINISTIC_COLS} == {k: rb[k] for k in DETERMINISTIC_COLS}


def test_extending_total_steps_on_resume_matches_a_longer_run(tmp_path):
    cfg = tiny()
    train(cfg, tmp_path / "full")
    train(tiny(**{"train.total_steps": 2 * 16 * 2}), tmp_path / "short")
    train(cfg, tmp_path / "short", resume=True)
    assert_same_params(params(tmp_path / "full" / "final.pt"), params(tmp_path / "short" / "final.pt"))
    # resuming a finished run is a no-op
    s = train(cfg, tmp_path / "short", resume=True)
    assert s["completed"] and s["updates"] == 4


def test_run_folder_contents_and_checkpoint_loads_weights_only(tmp_path):
    run = tmp_path / "run"
    train(tiny(), run)
    for name in ("config.yaml", "progress.csv", "final.pt", "summary.json"):
        assert (run / name).is_file(), name
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):  # a finished run keeps no resume checkpoint
        assert not (run / name).exists(), name
    ck = torch.load(run / "final.pt", weights_only=True)
    for key in ("model", "optimizer", "rng", "env", "rollout", "config", "network", "update"):
        assert key in ck
    assert len(ck["rng"]["env"]) == 2
    rows = csv_rows(run)
    for col in (
        "success_rate",
        "collision_rate",
        "timeout_rate",
        "episode_length",
        "entropy",
        "clip_frac",
        "steps_per_s",
        "r_potential",
    ):
        assert col in rows[0], col
    assert load_config(run / "config.yaml").to_dict() == tiny().to_dict()


def test_errors_name_the_problem(tmp_path):
    cfg = tiny(**{"train.total_steps": 32})
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="train.device"):
            train(tiny(**{"train.device": "cuda"}), tmp_path / "gpu")
    with pytest.raises(CheckpointError, match="does not exist"):
        train(cfg, tmp_path / "nope", resume=True)
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match="no checkpoint.pt"):
        train(cfg, tmp_path / "empty", resume=True)

    run = tmp_path / "run"
    train(cfg, run)
    with pytest.raises(FileExistsError, match="already holds a run"):
        train(cfg, run)
    with pytest.raises(CheckpointError, match=r"final\.pt: architecture mismatch.*hidden_size"):
        train(
            tiny(**{"train.total_steps": 32, "policy.sizes": {"hidden_size": 8, "head_hidden": 16}}),
            run,
            resume=True,
        )
    with pytest.raises(CheckpointError, match="network mismatch"):
        train(tiny(**{"train.total_steps": 32, "policy.network": "multisoc"}), run, resume=True)
    with pytest.raises(ConfigError, match=r"env\.num_humans: run 3 vs now 4"):  # both values named
        train(tiny(**{"train.total_steps": 32, "env.num_humans": 4}), run, resume=True)

    data = (run / "final.pt").read_bytes()  # a finished run resumes from final.pt
    (run / "final.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        train(cfg, run, resume=True)
    (run / "final.pt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="final.pt"):
        load_policy(run / "final.pt")
    with pytest.raises(CheckpointError, match="not found"):
        load_policy(tmp_path / "missing.pt")


@pytest.mark.parametrize("network", ["attngraph", "multisoc"])
@pytest.mark.parametrize("critic", ["local", "centralised"])
def test_three_robot_run_and_load_policy(tmp_path, network, critic):
    cfg = tiny(
        **{
            "env.num_robots": 3,
            "policy.network": network,
            "train.critic": critic,
            "train.total_steps": 2 * 16,
            "train.value_norm": critic == "centralised",
        }
    )
    from multiprox.mappo.trainer import Trainer

    tr = Trainer(cfg, tmp_path / "run")
    s = tr.run()  # one update: its rollout is the buffer
    # robot_steps counts exactly the acting robot-steps (robots that finished early do not count)
    assert s["completed"] and s["env_steps"] == 2 * 16
    assert s["robot_steps"] == int(tr.buffer.acting.sum())
    policy, cfg2 = load_policy(tmp_path / "run")
    assert cfg2.env.num_robots == 3 and not policy.training
    from multiprox.env.vector_env import VectorEnv

    env = VectorEnv(2, cfg2)
    obs = obs_to_torch(env.reset(seed=1))
    h = policy.initial_hidden(6)
    a, lp, v, h = policy.act(obs, h, torch.ones(6, dtype=torch.bool), deterministic=True)
    assert a.shape == (6, 2) and torch.isfinite(a).all()
    env.step(a.reshape(2, 3, 2).numpy())


def test_cli_train_and_resume(tmp_path, capsys):
    import yaml

    cfgfile = tmp_path / "c.yaml"
    cfgfile.write_text(yaml.safe_dump(tiny(**{"train.total_steps": 32}).to_dict()))
    run = tmp_path / "runs" / "cli"
    assert main_train([str(cfgfile), "--out", str(run), "--set", "train.lr=2e-4", "seed=5"]) == 0
    cfg = load_config(run / "config.yaml")
    assert cfg.train.lr == 2e-4 and cfg.seed == 5
    assert main_train(["--resume", str(run), "--set", "train.total_steps=64"]) == 0
    assert load_checkpoint(run / "final.pt")["update"] == 2
    assert main_train(["--resume", str(tmp_path / "runs" / "none")]) == 2
    assert "no config.yaml" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# device path (one copy each way per step) and the thread plan
# ---------------------------------------------------------------------------------------------
def test_device_batch_round_trip():
    import numpy as np

    from multiprox.mappo.transfer import DeviceBatch

    rng = np.random.default_rng(0)
    arrays = {
        "a": rng.standard_normal((4, 3, 2)).astype(np.float32),
        "m": rng.random((4, 5)) < 0.5,
        "r": rng.standard_normal(4),
        "empty": np.zeros((4, 0, 2), dtype=np.float32),
    }
    to_dev = DeviceBatch("cpu")
    out = to_dev(arrays)
    assert out.keys() == arrays.keys()
    assert out["a"].dtype == torch.float32 and torch.equal(out["a"], torch.from_numpy(arrays["a"]))
    assert out["m"].dtype == torch.bool and torch.equal(out["m"], torch.from_numpy(arrays["m"]))
    assert torch.equal(out["r"], torch.as_tensor(arrays["r"], dtype=torch.float32))
    assert out["empty"].shape == (4, 0, 2)
    again = to_dev({"a": np.zeros((4, 3, 2), dtype=np.float32)})  # no aliasing between calls
    assert torch.equal(out["a"], torch.from_numpy(arrays["a"])) and not again["a"].any()


def test_rollout_sends_one_batch_per_step_and_stores_the_env_values(tmp_path, monkeypatch):
    from multiprox.mappo import transfer
    from multiprox.mappo.trainer import Trainer

    calls = []
    real = transfer.DeviceBatch.__call__
    monkeypatch.setattr(
        transfer.DeviceBatch,
        "__call__",
        lambda self, arrays: calls.append(sorted(arrays)) or real(self, arrays),
    )
    tr = Trainer(tiny(**{"env.num_robots": 2, "train.critic": "centralised"}), tmp_path / "r")
    seen = []
    step = tr.env.step

    def spy(a):
        out = step(a)
        seen.append((out[1].copy(), out[4]["acting"].copy(), out[3].copy(), out[2].copy()))
        return out

    tr.env.step = spy
    T = tr.tc.rollout_steps
    tr.collect_rollout()
    seen.clear()
    tr.collect_rollout()  # steps 16-31: the time limit 20
    assert len(calls) == 2 * (T + 1)  # the first observation + one per step
    assert sum("final/ego" in c for c in calls) >= 1  # with the final observation
    buf = tr.buffer
    for t, (rew, acting, trunc, term) in enumerate(seen):
        assert torch.equal(buf.terminated[t], torch.from_numpy(term.reshape(-1)))
        assert torch.equal(buf.rewards[t], torch.as_tensor(rew.reshape(-1), dtype=torch.float32))
        assert torch.equal(buf.acting[t], torch.from_numpy(acting.reshape(-1)))
        assert torch.equal(buf.truncated[t], torch.from_numpy(trunc.reshape(-1)))
    assert buf.truncated.any() and (buf.final_values[buf.truncated] != 0).all()
    assert buf.terminated.any() and not torch.equal(buf.terminated, buf.truncated)
    assert buf.state is not None and buf.state.abs().sum() > 0


def test_thread_plan(tmp_path, monkeypatch):
    import numba

    from multiprox.mappo import trainer as trainer_mod

    seen = {}
    real_update = trainer_mod.ppo_update

    def spy(*a, **k):
        seen["update"] = torch.get_num_threads()
        return real_update(*a, **k)

    monkeypatch.setattr(trainer_mod, "ppo_update", spy)
    monkeypatch.setenv("MULTIPROX_MAX_THREADS", "1")  # "all cores" capped to 1
    tr = trainer_mod.Trainer(tiny(**{"train.update_threads": 0, "train.numba_threads": 0}), tmp_path / "a")
    assert tr.update_threads == 1 and tr.numba_threads == 1 and numba.get_num_threads() == 1
    monkeypatch.delenv("MULTIPROX_MAX_THREADS")
    torch.set_num_threads(2)  # whatever the process had, the rollout runs with torch_threads (1)
    tr = trainer_mod.Trainer(tiny(**{"train.update_threads": 2}), tmp_path / "b")
    step = tr.env.step
    tr.env.step = lambda a: seen.setdefault("rollout", torch.get_num_threads()) and step(a)
    tr.run(max_updates=1)
    assert seen == {"rollout": 1, "update": 2} and torch.get_num_threads() == 1
    with pytest.raises(ConfigError, match="update_threads"):
        tiny(**{"train.update_threads": -2})
    with pytest.raises(ConfigError, match="numba_threads"):
        tiny(**{"train.numba_threads": -1})


def test_progress_log_values_and_value_normaliser_updates(tmp_path):
    # every log row: env_steps counts the updates, the three outcome rates partition the
    # episodes, lengths are in steps, a row without episodes logs NaN rates; action_std is the
    # policy's; with value_norm the normaliser has seen every acting robot-step's return
    run = tmp_path / "run"
    over = {"env.time_limit": 3, "env.num_humans": 15, "train.value_norm": True, "train.num_worlds": 4}
    train(tiny(**over, **{"train.total_steps": 4 * 16 * 4}), run)
    rows = csv_rows(run)
    per_update = 4 * 16
    assert [int(r["env_steps"]) for r in rows] == [per_update * (i + 1) for i in range(4)]
    mixed = 0
    for r in rows:
        n = int(r["episodes"])
        rates = [float(r[k]) for k in ("success_rate", "collision_rate", "timeout_rate")]
        assert n > 0 and sum(rates) == pytest.approx(1.0)
        assert all(abs(x * n - round(x * n)) < 1e-9 for x in rates)  # counts over n episodes
        # lengths in steps: a timeout lasts exactly the 3-step limit, any other episode >= 1
        assert 3 * rates[2] + (1 - rates[2]) - 1e-9 <= float(r["episode_length"]) <= 3
        mixed += n >= 2 and 0 < rates[1] < 1
    assert mixed > 0  # some row has several episodes and a collision rate strictly inside (0, 1)
    ck = load_checkpoint(run / "final.pt")
    std = float(ck["model"]["log_std"].exp().mean())
    assert float(rows[-1]["action_std"]) == pytest.approx(std, rel=1e-6)
    vn = ck["value_normalizer"]
    assert float(vn["count"]) == 4 * per_update  # 4 updates x 64 robot-steps, one robot, all acting
    assert float(vn["mean"]) != 0.0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["completed"] and summary["checkpoint"] == str(run / "final.pt")
    assert summary["env_steps"] == 4 * per_update and summary["updates"] == 4
    assert summary["time_s"] > 0 and summary["steps_per_s"] == pytest.approx(
        4 * per_update / summary["time_s"], rel=0.05
    )
    assert isinstance(summary["recent_mean_return"], float) and 0 <= summary["recent_success_rate"] <= 1
    # a log row before any episode ended: NaN rates and length, not 0 or an empty cell
    quiet = tmp_path / "quiet"
    train(tiny(**{"train.total_steps": 2 * 16}), quiet)  # 16 steps < the 20-step time limit
    (row,) = csv_rows(quiet)
    assert row["episodes"] == "0"
    for k in ("mean_return", "success_rate", "collision_rate", "timeout_rate", "episode_length"):
        assert row[k] == "nan", k


def test_tensorboard_scalars_tags_steps_and_resume_purge(tmp_path, monkeypatch):
    # a stand-in SummaryWriter (tensorboard itself is optional): every finite float column of
    # each log row is written as train/<column> at the row's env_steps; the integer counters
    # (update, env_steps, robot_steps, episodes) and NaN cells are not; a resumed run purges the
    # steps after its checkpoint
    import sys
    import types

    made = []

    class Writer:
        def __init__(self, logdir, purge_step=None):
            self.logdir, self.purge_step, self.scalars, self.closed = logdir, purge_step, [], False
            made.append(self)

        def add_scalar(self, tag, value, step):
            self.scalars.append((tag, value, step))

        def close(self):
            self.closed = True

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", types.SimpleNamespace(SummaryWriter=Writer))
    run = tmp_path / "run"
    train(tiny(**{"train.tensorboard": True}), run)
    (w,) = made
    assert w.logdir == str(run / "tb") and w.purge_step is None and w.closed
    rows = csv_rows(run)
    counters = ("update", "env_steps", "robot_steps", "episodes")
    expected = {
        (f"train/{k}", int(r["env_steps"])): float(v)
        for r in rows
        for k, v in r.items()
        if k not in counters and v != "nan"
    }
    got = {(t, s): v for t, v, s in w.scalars}
    assert len(got) == len(w.scalars) and got.keys() == expected.keys()
    for key, v in expected.items():
        assert got[key] == pytest.approx(v, rel=1e-6, abs=1e-12), key
    # resume after update 2 of 4 (kill there, then continue): the writer purges from that step on
    made.clear()
    part = tmp_path / "part"
    from multiprox.mappo.trainer import Trainer

    Trainer(tiny(**{"train.tensorboard": True}), part).run(max_updates=2)
    made.clear()
    train(tiny(**{"train.tensorboard": True}), part, resume=True)
    (w2,) = made
    assert w2.purge_step == 2 * 2 * 16 + 1


def test_lr_annealing_temperature_progress_and_log_every_by_hand(tmp_path, monkeypatch):
    # 4 updates of 32 env steps: update u trains with lr0 (1 - u/4) and MultiSoc's progress
    # u/4 (env steps before it / total); progress.csv gets every 2nd update and the last
    from multiprox.mappo import trainer as trainer_mod

    seen = []
    real = trainer_mod.Trainer.update_policy

    def spy(self):
        seen.append((self.optimizer.param_groups[0]["lr"], float(self.net.progress)))
        return real(self)

    monkeypatch.setattr(trainer_mod.Trainer, "update_policy", spy)
    cfg = tiny(**{"train.anneal_lr": True, "train.log_every": 3, "policy.network": "multisoc"})
    train(cfg, tmp_path / "run")
    lr0 = cfg.train.lr
    assert [lr for lr, _ in seen] == pytest.approx([lr0, 0.75 * lr0, 0.5 * lr0, 0.25 * lr0])
    assert [p for _, p in seen] == pytest.approx([0.0, 0.25, 0.5, 0.75])
    with open(tmp_path / "run" / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["update"]) for r in rows] == [3, 4]  # every 3rd update, and the last
    assert [float(r["lr"]) for r in rows] == pytest.approx([0.5 * lr0, 0.25 * lr0])


def test_progress_robot_steps_and_per_term_reward_means_match_the_rollout(tmp_path, monkeypatch):
    # one log row per update: r_<term> are the means over the rollout's acting robot-steps, so
    # the reward terms (all but proxemic_cost) sum to the mean reward the buffer holds
    from multiprox.mappo import trainer as trainer_mod

    means = []
    real = trainer_mod.Trainer.update_policy

    def spy(self):
        b = self.buffer
        acting = b.acting.to(torch.bool)
        means.append(float(b.rewards[acting].double().mean()))
        return real(self)

    monkeypatch.setattr(trainer_mod.Trainer, "update_policy", spy)
    train(tiny(**{"reward.social": "proxemic"}), tmp_path / "run")
    with open(tmp_path / "run" / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    terms = ("r_collision", "r_potential", "r_social", "r_success")
    assert set(terms) | {"r_proxemic_cost", "robot_steps"} <= set(rows[0])
    for row, m in zip(rows, means, strict=True):
        assert sum(float(row[t]) for t in terms) == pytest.approx(m, rel=1e-5, abs=1e-7)
        assert int(row["robot_steps"]) == int(row["env_steps"])  # one robot, always acting
    assert any(float(r["r_social"]) != 0.0 for r in rows) and all(
        float(r["r_proxemic_cost"]) >= 0 for r in rows
    )


def test_progress_episode_returns_and_lengths_match_the_rollout(tmp_path, monkeypatch):
    # mean_return / episode_length / episodes of each log row, recomputed from the buffer's own
    # rewards and episode ends (episodes run across updates: their sums carry over)
    from multiprox.mappo import trainer as trainer_mod

    expected = []
    run_ret, run_len = None, None
    real = trainer_mod.Trainer.update_policy

    def spy(self):
        nonlocal run_ret, run_len
        b = self.buffer
        if run_ret is None:
            run_ret, run_len = torch.zeros(b.N, dtype=torch.float64), torch.zeros(b.N)
        rets, lens = [], []
        for t in range(b.T):
            run_ret += b.rewards[t].double() * b.acting[t]
            run_len += b.acting[t].float()
            for n in torch.nonzero(b.terminated[t] | b.truncated[t]).flatten().tolist():
                rets.append(float(run_ret[n]))
                lens.append(float(run_len[n]))
                run_ret[n], run_len[n] = 0.0, 0.0
        expected.append((len(rets), rets, lens))
        return real(self)

    monkeypatch.setattr(trainer_mod.Trainer, "update_policy", spy)
    # time limit 3 s = 12 steps against 16-step rollouts: episodes straddle updates
    train(tiny(**{"env.time_limit": 3, "train.total_steps": 2 * 16 * 3}), tmp_path / "run")
    rows = csv_rows(tmp_path / "run")
    assert len(rows) == len(expected) == 3
    for row, (n, rets, lens) in zip(rows, expected, strict=True):
        assert n > 0 and int(row["episodes"]) == n
        assert float(row["mean_return"]) == pytest.approx(sum(rets) / n, rel=1e-5, abs=1e-6)
        assert float(row["episode_length"]) == pytest.approx(sum(lens) / n)
    assert len({round(float(r["mean_return"]), 6) for r in rows}) > 1


def test_progress_bar_shows_the_run_from_its_resume_point_and_only_when_asked(tmp_path, capfd):
    train(tiny(), tmp_path / "quiet")  # train.progress_bar False in TINY
    assert "step" not in capfd.readouterr().err
    cfg = tiny(**{"train.progress_bar": True})
    train(cfg, tmp_path / "run", max_updates=2)  # killed at 64 of 128 steps
    first = capfd.readouterr().err
    assert re.search(r"\b64(\.0)?/128\b", first) and not re.search(r"\b128(\.0)?/128\b", first)
    s = train(cfg, tmp_path / "run", resume=True)  # the bar starts at 64 and ends at 128
    second = capfd.readouterr().err
    states = re.findall(r"\| *([0-9.]+)/128 ", second)  # every drawn state of the bar
    assert float(states[0]) == 64 and float(states[-1]) == 128, states
    # the summary: the run's own counts
    assert (s["updates"], s["num_updates"], s["env_steps"], s["robot_steps"]) == (4, 4, 128, 128)
    assert s["checkpoint"] == str(tmp_path / "run" / "final.pt")


def test_a_run_resumed_by_a_newer_version_keeps_its_log_columns(tmp_path):
    # a progress.csv written before a column existed (here: without ppo_steps and lr) gets rows
    # in its own header's layout on resume, not misaligned ones
    run = tmp_path / "run"
    train(tiny(), run, max_updates=2)
    rows = csv_rows(run)
    old_cols = [c for c in rows[0] if c not in ("ppo_steps", "lr")]
    with open(run / "progress.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=old_cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    train(tiny(), run, resume=True)
    with open(run / "progress.csv", newline="") as f:
        raw = list(csv.reader(f))
    assert raw[0] == old_cols and all(len(r) == len(old_cols) for r in raw[1:])
    rows = csv_rows(run)
    assert [int(r["update"]) for r in rows] == [1, 2, 3, 4]
    assert all(float(r["action_std"]) > 0 and 0 <= float(r["clip_frac"]) <= 1 for r in rows)
    train(tiny(), tmp_path / "fresh")  # a new run logs every column
    fresh = csv_rows(tmp_path / "fresh")
    tc = tiny().train
    assert {"ppo_steps", "lr"} <= set(fresh[0])
    assert all(float(r["ppo_steps"]) == tc.epochs * tc.minibatches for r in fresh)


def test_snapshots_are_the_models_of_their_updates_and_survive_a_kill_exactly(tmp_path):
    cfg = tiny(**{"train.snapshot_every": 1})
    train(cfg, tmp_path / "full")
    snaps = sorted((tmp_path / "full" / "snapshots").iterdir())
    assert [p.name for p in snaps] == [f"update_{u:06d}.pt" for u in (1, 2, 3, 4)]
    for u, p in enumerate(snaps, 1):
        ck = load_checkpoint(p)
        assert ck["update"] == u and ck["env_steps"] == 32 * u
        assert {"optimizer", "rng", "env", "rollout"}.isdisjoint(ck) and {
            "config",
            "network",
            "model",
        } <= set(ck)
    assert_same_params(params(snaps[3]), params(tmp_path / "full" / "final.pt"))
    policy, got = load_policy(snaps[0])  # what `multiprox eval RUN/snapshots/update_000001.pt` reads
    assert got.train.snapshot_every == 1 and not policy.training
    # killed after update 3 (checkpoint at 2): snapshot 3 is dropped on resume and rewritten
    run = tmp_path / "run"
    train(cfg, run, max_updates=3)
    assert_same_params(params(snaps[1]), params(run / "checkpoint.pt"))  # update 2
    (run / "snapshots" / ".update_000004.pt.k1ll3d.tmp").write_bytes(b"a kill mid-write")
    train(cfg, run, resume=True)
    assert sorted(p.name for p in (run / "snapshots").iterdir()) == [p.name for p in snaps]
    for p in snaps:
        assert_same_params(params(p), params(run / "snapshots" / p.name))
    # a runtime key: a run resumed with snapshots turned on is the same run
    plain = tmp_path / "plain"
    train(tiny(), plain, max_updates=2)
    train(cfg, plain, resume=True)
    assert sorted(p.name for p in (plain / "snapshots").iterdir()) == ["update_000003.pt", "update_000004.pt"]
    assert_same_params(params(plain / "final.pt"), params(tmp_path / "full" / "final.pt"))
    with pytest.raises(ConfigError, match="train.snapshot_every"):
        tiny(**{"train.snapshot_every": -1})
