"""Faults and bad input (issue 12): resume and run folders, spawn capacity, bounded loops,
checkpoint checksums, huge actions, command-line errors, stale temporary files, value ranges."""

import csv
import math
import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from multiprox.config import ConfigError, EnvConfig, load_config
from multiprox.mappo.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from multiprox.cli import main_train
from multiprox.mappo.trainer import train

from test_trainer import TINY, tiny  # noqa: E402,F401  (one tiny training config for both files)


def updates_logged(run):
    with open(run / "progress.csv", newline="") as f:
        return [int(r["update"]) for r in csv.DictReader(f)]


def same_params(a, b):
    a, b = load_checkpoint(a)["model"], load_checkpoint(b)["model"]
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


# ----------------------------------------------------------------------------------------------
# 1. a rerun into a folder that holds run output; a resumed run that never reached a checkpoint
# ----------------------------------------------------------------------------------------------


def test_fresh_run_into_a_folder_with_run_output_is_refused_and_resume_restarts_it(tmp_path):
    cfg = tiny(**{"train.checkpoint_every": 10})  # no checkpoint before the end
    train(cfg, tmp_path / "full")
    run = tmp_path / "killed"
    part = train(cfg, run, max_updates=2)  # killed before its first checkpoint
    assert not part["completed"] and updates_logged(run) == [1, 2]
    assert not (run / "checkpoint.pt").exists()
    with pytest.raises(FileExistsError, match="already holds a run.*--resume"):
        train(cfg, run)
    assert updates_logged(run) == [1, 2]  # the refused run wrote nothing
    # a resume with another config is refused against the run's config.yaml, nothing touched
    with pytest.raises(ConfigError, match=r"config differs from its config\.yaml \(train\.lr\)"):
        train(tiny(**{"train.checkpoint_every": 10, "train.lr": 5e-4}), run, resume=True)
    assert updates_logged(run) == [1, 2]
    (run / "tb").mkdir()  # a TensorBoard folder is part of the discarded log
    (run / "tb" / "events").write_text("x")
    with pytest.warns(
        UserWarning, match=r"never reached a checkpoint.*\(its log progress\.csv, tb discarded\)"
    ):
        s = train(cfg, run, resume=True)
    assert not (run / "tb").exists()
    assert s["completed"] and updates_logged(run) == [1, 2, 3, 4]
    assert same_params(tmp_path / "full" / "final.pt", run / "final.pt")


def test_cli_fresh_run_into_a_used_folder_names_resume(tmp_path, capsys):
    cfgfile = tmp_path / "c.yaml"
    cfgfile.write_text(yaml.safe_dump(tiny(**{"train.total_steps": 32}).to_dict()))
    run = tmp_path / "run"
    run.mkdir()
    (run / "progress.csv").write_text("update\n1\n")
    assert main_train([str(cfgfile), "--out", str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--resume" in err and "progress.csv" in err


def test_sweep_resumes_a_run_killed_before_its_first_checkpoint(tmp_path):
    from multiprox.experiments import sweep

    run = tmp_path / "r"
    run.mkdir()
    assert sweep.run_state(run) == "new"
    (run / "config.yaml").write_text("seed: 0\n")
    assert sweep.run_state(run) == "interrupted"


# ----------------------------------------------------------------------------------------------
# 2. spawn capacity: the bound is derived from the geometry; within it spawning never fails
# ----------------------------------------------------------------------------------------------


def spawn_violations(world):
    """Every broken spawn rule in every world of a freshly reset World (empty list: none)."""
    e = world.cfg.env
    s = world.state
    K, H = world.K, world.H
    bad = []
    for b in range(world.B):
        rs, rg = s.robot_pos[b], s.robot_goal[b]
        hs, hg, hr = s.human_pos[b], s.human_goal[b], s.human_radius[b]
        rr = np.full(K, e.robots.radius)
        gap = e.spawn_gap - 1e-9
        d = lambda p, q: np.linalg.norm(p[:, None] - q[None], axis=-1)  # noqa: E731
        off = ~np.eye(K, dtype=bool)
        need_rr = rr[:, None] + rr[None] + gap
        if (d(rs, rs) < need_rr)[off].any() or (d(rg, rg) < need_rr)[off].any():
            bad.append(f"world {b}: robots too close")
        need_rh = rr[:, None] + hr[None] + gap
        for p in (rs, rg):
            for q in (hs, hg):
                if (d(p, q) < need_rh).any():
                    bad.append(f"world {b}: robot and human too close")
        need_hh = hr[:, None] + hr[None] + gap
        offh = ~np.eye(H, dtype=bool)
        for p in (hs, hg):
            for q in (hs, hg):
                if (d(p, q) < need_hh)[offh].any():
                    bad.append(f"world {b}: humans too close")
        if e.scenario == "circle_crossing":
            c = e.circle_crossing
            if (np.abs(rs) > c.robot_square + 1e-9).any() or (np.abs(rg) > c.robot_square + 1e-9).any():
                bad.append(f"world {b}: robot outside its square")
            if (np.linalg.norm(rs - rg, axis=-1) < c.min_start_goal - 1e-9).any():
                bad.append(f"world {b}: robot start and goal too close")
            if not np.allclose(hg, -hs):
                bad.append(f"world {b}: human goal is not the antipode")
            off = np.abs(np.linalg.norm(hs, axis=-1) - c.circle_radius)
            if (off > c.position_noise * math.sqrt(2) + 1e-9).any():
                bad.append(f"world {b}: human off its spawn circle")
        else:
            c = e.corridor
            for p, r, top in ((rs, rr, False), (rg, rr, True), (hs, hr, True), (hg, hr, False)):
                y = p[:, 1] if top else -p[:, 1]
                if (
                    (np.abs(p[:, 0]) > c.width / 2 - r).any()
                    or (y < c.length / 2 - c.band - 1e-9).any()
                    or (y > c.length / 2 - r).any()
                ):
                    bad.append(f"world {b}: agent outside its band")
    return bad


def test_capacity_bounds_come_from_the_geometry():
    from multiprox.env.scenarios import max_humans

    # circle of radius 6 sqrt 2, spacing 0.3 + 0.3 + 0.25: 62 slots on the circle, two per human
    assert max_humans(EnvConfig()) == 31
    # corridor 8.5 x 5 m bands, margin 0.4 m: a 10 x 6 lattice at 0.85 m per band, one robot
    assert max_humans(EnvConfig(scenario="corridor")) == 59
    assert max_humans(EnvConfig(scenario="corridor", num_robots=3)) == 57
    with pytest.raises(ConfigError, match=r"env.num_humans = 35.*at most 31"):
        load_config(None, {"env.num_humans": 35})
    with pytest.raises(ConfigError, match=r"env.num_humans = 25.*at most 2\d"):
        load_config(
            None, {"env.num_humans": 25, "env.num_robots": 3, "env.humans.randomize_attributes": True}
        )
    with pytest.raises(ConfigError, match=r"env.num_robots"):
        load_config(None, {"env.num_robots": 400, "env.num_humans": 0})


EDGES = [(sc, k, rnd) for sc in ("circle_crossing", "corridor") for k in (1, 3) for rnd in (False, True)]


@pytest.mark.parametrize("scenario,k,randomize", EDGES)
def test_spawning_at_the_capacity_edge_never_fails(scenario, k, randomize):
    from multiprox.env.scenarios import max_humans
    from multiprox.env.world import World

    base = {"env.scenario": scenario, "env.num_robots": k, "env.humans.randomize_attributes": randomize}
    h = max_humans(load_config(None, {**base, "env.num_humans": 0}).env)
    cfg = load_config(None, {**base, "env.num_humans": h})
    with pytest.raises(ConfigError, match=f"at most {h}"):
        load_config(None, {**base, "env.num_humans": h + 1})
    w = World(cfg, 40)
    for seed in range(5):  # 200 spawns
        w.reset(seed)
        assert spawn_violations(w) == []


def test_issue_crowds_either_spawn_or_are_refused():
    """The crowds of the issue report: each is refused by validation or spawns 300 times."""
    from multiprox.env.world import World

    cases = [
        {"env.num_humans": 35},
        {"env.scenario": "corridor", "env.num_humans": 25, "env.num_robots": 3},
        {
            "env.scenario": "corridor",
            "env.num_humans": 15,
            "env.num_robots": 3,
            "env.humans.randomize_attributes": True,
        },
        {"env.num_humans": 25, "env.num_robots": 3, "env.humans.randomize_attributes": True},
    ]
    spawned = 0
    for ov in cases:
        try:
            cfg = load_config(None, ov)
        except ConfigError as e:
            assert "at most" in str(e)
            continue
        w = World(cfg, 50)
        for seed in range(6):
            w.reset(seed)
            assert spawn_violations(w) == []
        spawned += 1
    assert spawned == 2  # the two corridor crowds fit; the circle ones are over the bound


def test_a_failing_auto_reset_leaves_the_vector_env_unchanged_and_unusable(monkeypatch):
    from multiprox.env.vector_env import VectorEnv

    env = VectorEnv(3, None, **{"env.num_humans": 2, "env.time_limit": 1})
    env.reset(seed=0)
    w = env.world
    real = w.scenario.spawn
    calls = []

    def flaky(rng):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("spawn failed")
        return real(rng)

    before_state = w.state.copy()
    before_rng = [g.bit_generator.state for g in w.rngs]
    monkeypatch.setattr(w.scenario, "spawn", flaky)
    with pytest.raises(RuntimeError, match="spawn failed"):
        w.reset_worlds(np.arange(3))
    for f in before_state.__dataclass_fields__:
        assert np.array_equal(getattr(w.state, f), getattr(before_state, f)), f
    assert [g.bit_generator.state for g in w.rngs] == before_rng
    calls.clear()
    with pytest.raises(RuntimeError, match="spawn failed"):
        env.step(np.zeros((3, 1, 2)))  # every world ends (time_limit 1) and auto-resets
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((3, 1, 2)))
    monkeypatch.setattr(w.scenario, "spawn", real)
    env.reset(seed=1)
    env.step(np.zeros((3, 1, 2)))


# ----------------------------------------------------------------------------------------------
# 3. bounded rejection loops; geometric validation limits
# ----------------------------------------------------------------------------------------------


class _Alarm(Exception):
    pass


def _with_alarm(seconds, fn):
    def handler(signum, frame):
        raise _Alarm()

    old = signal.signal(signal.SIGALRM, handler)
    signal.alarm(seconds)
    try:
        return fn()
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def test_min_start_goal_limit_and_bounded_robot_sampling():
    from multiprox.env.scenarios import make_scenario

    with pytest.raises(ConfigError, match=r"env.circle_crossing.min_start_goal.*12"):
        load_config(None, {"env.circle_crossing.min_start_goal": 16.9})
    cfg = load_config(None, {"env.circle_crossing.min_start_goal": 12.0, "env.num_robots": 3})
    w = _with_alarm(20, lambda: __import__("multiprox.env.world", fromlist=["World"]).World(cfg, 50))
    _with_alarm(20, lambda: w.reset(0))
    assert spawn_violations(w) == []
    # a config built past validation: the sampler's loop is bounded (it ends with an error)
    sc = make_scenario(EnvConfig(circle_crossing=EnvConfig().circle_crossing.__class__(min_start_goal=16.9)))
    try:
        _with_alarm(20, lambda: sc.spawn(np.random.default_rng(0)))
    except _Alarm:
        pytest.fail("robot sampling did not return")
    except RuntimeError as e:
        assert "min_start_goal" in str(e)


# ----------------------------------------------------------------------------------------------
# 4. checksums and the previous checkpoint
# ----------------------------------------------------------------------------------------------


def test_flipped_bytes_in_a_weight_tensor_fail_the_checksum(tmp_path):
    w = torch.arange(4096, dtype=torch.float64)
    p = tmp_path / "checkpoint.pt"
    save_checkpoint(p, {"config": {}, "network": {"name": "x", "config": {}}, "model": {"w": w}})
    assert torch.equal(load_checkpoint(p)["model"]["w"], w)
    data = bytearray(p.read_bytes())
    at = data.find(w.numpy().tobytes()[8000:8064])
    assert at > 0
    data[at : at + 16] = bytes(x ^ 0xFF for x in data[at : at + 16])
    p.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"checksum.*checkpoint\.pt"):
        load_checkpoint(p)


def _flip_weights(path):
    ck = torch.load(path, weights_only=True)
    t = next(v for v in ck["model"].values() if v.numel() >= 16)
    data = bytearray(path.read_bytes())
    at = data.find(t.numpy().tobytes()[:32])
    assert at > 0
    data[at : at + 16] = bytes(x ^ 0x5A for x in data[at : at + 16])
    path.write_bytes(bytes(data))


def test_corrupt_latest_checkpoint_falls_back_to_the_previous_one(tmp_path):
    cfg = tiny(**{"train.checkpoint_every": 1})
    train(cfg, tmp_path / "full")
    run = tmp_path / "run"
    train(cfg, run, max_updates=3)
    assert load_checkpoint(run / "checkpoint.pt")["update"] == 3
    assert load_checkpoint(run / "checkpoint.prev.pt")["update"] == 2
    _flip_weights(run / "checkpoint.pt")
    with pytest.warns(UserWarning, match=r"checkpoint\.pt.*checksum.*checkpoint\.prev\.pt.*update 2"):
        s = train(cfg, run, resume=True)
    assert s["completed"] and updates_logged(run) == [1, 2, 3, 4]
    assert same_params(tmp_path / "full" / "final.pt", run / "final.pt")


def test_both_checkpoints_corrupt_is_one_error_naming_both(tmp_path):
    cfg = tiny(**{"train.checkpoint_every": 1})
    run = tmp_path / "run"
    part = train(cfg, run, max_updates=3)
    assert part["completed"] is False
    _flip_weights(run / "checkpoint.pt")
    _flip_weights(run / "checkpoint.prev.pt")
    with pytest.raises(
        CheckpointError,
        match=r"checksum mismatch in \S*/checkpoint\.pt: .*; the previous checkpoint is no better: "
        r"checksum mismatch in \S*/checkpoint\.prev\.pt",
    ):
        train(cfg, run, resume=True)
    assert (run / "checkpoint.pt").is_file()  # nothing renamed or removed when both are bad


# ----------------------------------------------------------------------------------------------
# 5. huge finite actions
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "action,direction",
    [
        ([1e155, 0.0], [1.0, 0.0]),
        ([1e308, 1e308], [1.0, 1.0]),
        ([-3e200, 4e200], [-3.0, 4.0]),
        ([3.0, 4.0], [3.0, 4.0]),
    ],
)
def test_huge_finite_actions_are_clipped_to_v_pref(action, direction):
    from multiprox.env.world import World

    w = World(load_config(None, {"env.num_humans": 0}), 1)
    w.reset(0)
    s = w.state
    s.robot_theta[:] = 0.0
    s.robot_frame[:] = 0.0  # observation / action frame = world axes
    p0 = s.robot_pos.copy()
    w.step(np.array([[action]], dtype=np.float64))
    u = np.asarray(direction) / np.linalg.norm(direction)
    np.testing.assert_allclose(w.state.robot_pos[0, 0] - p0[0, 0], u * 1.0 * 0.25, rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------------------------
# 6. command-line errors: one line, exit code 2, no traceback
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("cli") / "run"
    train(tiny(**{"train.total_steps": 32}), run)
    return run


def _cli_error(argv, capsys):
    from multiprox.cli import main

    capsys.readouterr()
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_cli_eval_errors(tmp_path, trained_run, capsys):
    assert "--episodes" in _cli_error(["eval", str(trained_run), "--episodes", "0"], capsys)
    assert "--episodes" in _cli_error(["eval", str(trained_run), "--episodes", "-3"], capsys)
    assert "--seed" in _cli_error(["eval", str(trained_run), "--seed", "-1"], capsys)
    assert "not found" in _cli_error(["eval", str(tmp_path / "missing")], capsys)
    (tmp_path / "empty").mkdir()
    assert "no checkpoint" in _cli_error(["eval", str(tmp_path / "empty")], capsys)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "final.pt").write_bytes(b"\x00garbage" * 10)
    assert "final.pt" in _cli_error(["eval", str(bad)], capsys)


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cli_missing_cuda_is_said_as_such(trained_run, capsys):
    err = _cli_error(["eval", str(trained_run), "--device", "cuda", "--episodes", "1"], capsys)
    assert "CUDA" in err and "corrupt" not in err
    cfgfile = trained_run.parent / "cuda.yaml"
    cfgfile.write_text(yaml.safe_dump(tiny(**{"train.device": "cuda"}).to_dict()))
    err = _cli_error(["train", str(cfgfile), "--out", str(trained_run.parent / "cuda_run")], capsys)
    assert "CUDA" in err


def test_cli_train_errors(tmp_path, capsys):
    cfgfile = tmp_path / "c.yaml"
    cfgfile.write_text(yaml.safe_dump(tiny(**{"train.total_steps": 32}).to_dict()))
    assert "seed" in _cli_error(
        ["train", str(cfgfile), "--out", str(tmp_path / "a"), "--set", "seed=-1"], capsys
    )
    err = _cli_error(
        [
            "train",
            str(cfgfile),
            "--out",
            str(tmp_path / "b"),
            "--set",
            "env.dt=!!python/object/apply:os.system [echo hi]",
        ],
        capsys,
    )
    assert "env.dt" in err
    err = _cli_error(
        ["train", str(cfgfile), "--out", str(tmp_path / "c"), "--set", "policy.sizes={foo: 1}"], capsys
    )
    assert "policy.sizes" in err and "foo" in err
    run = tmp_path / "garbage"
    run.mkdir()
    (run / "config.yaml").write_text("env: {num_humans: [1, 2\nseed: ::: :\n")
    assert "config.yaml" in _cli_error(["train", "--resume", str(run)], capsys)
    (run / "config.yaml").write_bytes(b"\xff\xfe\x00garbage\x00")
    assert "config.yaml" in _cli_error(["train", "--resume", str(run)], capsys)


def test_cli_errors_in_a_real_process(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    p = subprocess.run(
        [sys.executable, "-m", "multiprox", "eval", str(tmp_path / "nope")],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "nope" in p.stderr
    p = subprocess.run(
        [sys.executable, "-m", "multiprox", "--debug", "eval", str(tmp_path / "nope")],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert p.returncode != 0 and "Traceback" in p.stderr


# ----------------------------------------------------------------------------------------------
# 7. stale temporary files; ordinary file modes
# ----------------------------------------------------------------------------------------------


def test_stale_temporary_files_are_removed_on_start_and_resume(tmp_path):
    cfg = tiny()
    run = tmp_path / "run"
    run.mkdir()
    (run / ".checkpoint.pt.k1ll3d.tmp").write_bytes(b"half")
    train(cfg, run, max_updates=2)
    assert not (run / ".checkpoint.pt.k1ll3d.tmp").exists()
    (run / ".checkpoint.pt.abc123.tmp").write_bytes(b"half a checkpoint")
    (run / ".final.pt.xyz.tmp").write_bytes(b"half")
    (run / "notes.tmp").write_text("mine")  # not ours: kept
    train(cfg, run, resume=True)
    assert sorted(p.name for p in run.iterdir() if p.name.endswith(".tmp")) == ["notes.tmp"]


def test_atomic_writes_make_ordinary_files(tmp_path):
    from multiprox.utils import atomic_write_text

    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644


def test_every_output_writer_makes_ordinary_files(tmp_path):
    # tables, figures and animations go through the one atomic writer too: 0644, no litter
    from multiprox.eval import plots
    from multiprox.eval.tables import write_tables

    old = os.umask(0o022)
    try:
        write_tables(
            [{"scenario": "circle_crossing", "method": "attngraph", "reward": "base", "SR": 0.5}],
            str(tmp_path / "t"),
        )
        plots.plot_metric_vs_param([1, 2], {"a": [0.1, 0.2]}, str(tmp_path / "f.png"), "SR", "x")
    finally:
        os.umask(old)
    files = sorted(p for p in tmp_path.rglob("*") if p.is_file())
    assert {p.name for p in files} >= {"table.csv", "table.md", "table.tex", "f.png"}
    modes = {p.name: oct(p.stat().st_mode & 0o777) for p in files}
    assert set(modes.values()) == {"0o644"}, modes
    assert not [p for p in files if p.name.startswith(".")]


# ----------------------------------------------------------------------------------------------
# 8. values outside their physical range
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "override,key",
    [
        ({"env.scenario": "corridor", "env.corridor.width": 0.5}, "env.corridor.width"),
        ({"env.scenario": "corridor", "env.corridor.band": 0.2}, "env.corridor.band"),
        ({"reward.proxemic.zones": {"personal": ["a", 0.3, 0.3]}}, "reward.proxemic.zones.personal"),
        ({"reward.proxemic.zones": {"personal": [0.45, True, 0.3]}}, "reward.proxemic.zones.personal"),
        ({"env.dt": 5000.0}, "env.dt"),
        ({"env.time_limit": 100000}, "env.dt"),
        ({"seed": -1}, "seed"),
        ({"eval.seed": -5}, "eval.seed"),
        ({"reward.proxemic.resolution": 6.0}, "reward.proxemic.resolution"),
        ({"reward.proxemic.resolution": 1e-5}, "reward.proxemic.resolution"),
    ],
)
def test_values_outside_their_range_name_the_key(override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(None, override)


def test_num_worlds_must_be_a_positive_integer():
    from multiprox.env.vector_env import VectorEnv
    from multiprox.env.world import World

    for bad in (2.7, 2.0, True, "2"):
        with pytest.raises(TypeError, match="num_worlds"):
            VectorEnv(bad)
        with pytest.raises(TypeError, match="num_worlds"):
            World(load_config(), bad)
    with pytest.raises(ValueError, match="num_worlds"):
        VectorEnv(0)
    assert VectorEnv(np.int64(2)).num_worlds == 2


def test_duplicate_yaml_keys_are_rejected(tmp_path):
    p = tmp_path / "dup.yaml"
    p.write_text("env:\n  num_humans: 5\n  dt: 0.25\n  num_humans: 7\n")
    with pytest.raises(ConfigError, match=r"duplicate key 'env.num_humans'.*dup.yaml.*line 4"):
        load_config(p)


def test_dt_limit_keeps_observations_in_their_box():
    from multiprox.config import max_dt
    from multiprox.env.sensing import OBS_BOUND
    from multiprox.env.world import World

    ov = {"env.num_humans": 0, "env.num_robots": 3}
    limit = max_dt(load_config(None, ov).env)
    assert 4.0 < limit < 5.0  # (1000 / 2 - 9.2 m of scene) / (1 m/s * 100 steps)
    with pytest.raises(ConfigError, match="env.dt"):
        load_config(None, {**ov, "env.dt": limit * 1.01})
    cfg = load_config(None, {**ov, "env.dt": limit})
    w = World(cfg, 8)
    w.reset(0)
    biggest = 0.0
    for _ in range(cfg.env.time_limit):  # full speed straight on: as far as a robot can get
        w.step(np.tile([1.0, 0.0], (8, 3, 1)))
        obs = w.observations()
        for v in obs.values():
            if v.size:
                biggest = max(biggest, float(np.abs(v.astype(np.float64)).max()))
    assert biggest <= OBS_BOUND and biggest > 0.4 * OBS_BOUND


# ----------------------------------------------------------------------------------------------
# one process per run folder (FolderLock): a second trainer is refused before it touches a file
# ----------------------------------------------------------------------------------------------

HOLD_LOCK = (
    "import sys, time; from multiprox.utils import FolderLock; "
    "lock = FolderLock(sys.argv[1]); print('locked', flush=True); time.sleep(60)"
)


def _snapshot(d: Path) -> dict:
    return {p.name: p.read_bytes() for p in d.iterdir() if p.is_file() and p.name != ".multiprox.lock"}


def test_a_run_folder_in_use_refuses_a_second_trainer_and_frees_when_its_holder_dies(tmp_path):
    from multiprox.utils import FolderBusyError, FolderLock

    run = tmp_path / "run"
    train(tiny(), run, max_updates=3)  # killed after update 3 (checkpoint at 2)
    (run / ".checkpoint.pt.abcd1234.tmp").write_bytes(b"the holder's write in flight")
    before = _snapshot(run)
    assert {"checkpoint.pt", "progress.csv", "config.yaml", ".checkpoint.pt.abcd1234.tmp"} <= set(before)
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(run)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        for resume in (True, False):
            with pytest.raises(
                FolderBusyError, match=rf"{run} is in use by another process \(pid {holder.pid} on "
            ):
                train(tiny(), run, resume=resume)
        assert _snapshot(run) == before  # nothing written, nothing removed (not the temp file)
        assert main_train(["--resume", str(run)]) == 2
        with pytest.raises(FolderBusyError):
            FolderLock(run)
    finally:
        holder.kill()
        holder.wait()
    # the kernel dropped the dead holder's lock: the run resumes and completes
    summary = train(tiny(), run, resume=True)
    assert summary["completed"] and (run / "final.pt").is_file()
    with FolderLock(run) as lock:  # and the trainer released its own lock at the end
        assert lock.held
        with pytest.raises(FolderBusyError, match="is in use by another process"):
            FolderLock(run)  # a second lock in the same process is refused too
    assert not lock.held
    FolderLock(run).release()


def test_a_trainer_holds_its_folder_while_it_runs(tmp_path):
    from multiprox.mappo.trainer import Trainer
    from multiprox.utils import FolderBusyError

    run = tmp_path / "run"
    t = Trainer(tiny(), run)
    with pytest.raises(FolderBusyError):
        Trainer(tiny(), run, resume=True)
    t.run(max_updates=2)  # returns as a kill would: the lock is released
    t2 = Trainer(tiny(), run, resume=True)
    with pytest.raises(FolderBusyError):
        t.run()  # the first trainer may not take the folder back while the second holds it
    t2.run()
    assert (run / "final.pt").is_file()
    final = (run / "final.pt").read_bytes()
    with pytest.raises(
        FolderBusyError, match="was changed by another process since this trainer stopped at update 2"
    ):
        t.run()  # nor after the second one trained on: its older state would overwrite the run
    assert (run / "final.pt").read_bytes() == final
    t3 = Trainer(tiny(**{"train.total_steps": 2 * 16 * 6}), run, resume=True)
    t3.run(max_updates=1)
    t3.run()  # run() again on the same trainer, nobody else in between: it continues
    assert load_checkpoint(run / "final.pt")["update"] == 6


def test_a_file_system_without_locks_trains_unguarded_with_one_warning(tmp_path, monkeypatch):
    import errno
    import fcntl

    from multiprox import utils

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    monkeypatch.setattr(utils, "_UNLOCKABLE_WARNED", set())
    with pytest.warns(UserWarning, match=r"cannot lock .*\.multiprox\.lock \(OSError: No locks available\)"):
        train(tiny(), tmp_path / "run")
    assert (tmp_path / "run" / "final.pt").is_file()
    assert not utils.FolderLock(tmp_path / "run").held  # a no-op lock, warned about once only


# ==============================================================================================
# issue 26: faults and bad input, second round
# ==============================================================================================


def _wait_for(cond, timeout, step=0.2):
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(step)
    return False


def _rows(path):
    try:
        return max(0, len(Path(path).read_text().splitlines()) - 1)
    except OSError:
        return 0


def _subprocess_env():
    return {
        **os.environ,
        "PYTHONPATH": str(Path(__file__).resolve().parents[1]),
        "NUMBA_CACHE_DIR": os.environ.get(
            "NUMBA_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".numba_cache")
        ),
    }


LONG_TINY = {**TINY, "train.total_steps": 2 * 16 * 400, "train.checkpoint_every": 1000}


# case 2: social-force constants that overflow
@pytest.mark.parametrize(
    "override,key",
    [
        ({"env.social_force.B": 1e-6}, "env.social_force.B"),
        ({"env.social_force.A": 1e308, "env.social_force.B": 100.0}, "env.social_force.B"),
        ({"env.social_force.KI": 1e308}, "env.social_force.KI"),
        ({"env.social_force.wall_B": 1e-5, "env.scenario": "corridor"}, "env.social_force.wall_B"),
    ],
)
def test_social_force_constants_that_overflow_are_refused(override, key):
    for model in ("social_force", "mixed"):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.") + r" = .*(overflow|too large)"):
            load_config(None, {"env.human_model": model, **override})
    load_config(None, {"env.human_model": "orca", **override})  # an ORCA crowd does not use them


def test_social_force_constants_at_the_bound_stay_finite():
    from multiprox.env.world import World

    for ov in ({"env.social_force.B": 0.0018}, {"env.social_force.A": 4.8e148}):
        cfg = load_config(None, {"env.human_model": "social_force", "env.time_limit": 200, **ov})
        w = World(cfg, 4)
        w.reset(0)
        for _ in range(200):
            w.step(np.zeros((4, 1, 2)))
            assert np.isfinite(w.state.human_pos).all() and np.isfinite(w.state.human_vel).all()
    with pytest.raises(ConfigError, match="env.social_force.B"):
        load_config(None, {"env.human_model": "social_force", "env.social_force.B": 0.0017})


# case 3: SIGTERM to train and to a sweep
def test_sigterm_stops_train_after_a_checkpoint_and_the_run_resumes_exactly(tmp_path):
    cfgfile = tmp_path / "c.yaml"
    cfgfile.write_text(yaml.safe_dump(load_config(None, LONG_TINY).to_dict()))
    run = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "multiprox", "train", str(cfgfile), "--out", str(run)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_subprocess_env(),
    )
    try:
        assert _wait_for(lambda: _rows(run / "progress.csv") >= 2, 240), p.stderr.read() if p.poll() else ""
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=120)
    finally:
        p.kill()
    assert p.returncode == 128 + signal.SIGTERM, err
    assert len(err.strip().splitlines()) == 1 and "SIGTERM" in err and "--resume" in err, err
    done = updates_logged(run)
    ck = load_checkpoint(run / "checkpoint.pt")
    assert ck["update"] == done[-1] >= 2  # every update done was saved (checkpoint_every is 1000)
    n = done[-1] + 2
    cfg = load_config(None, {**LONG_TINY, "train.total_steps": 2 * 16 * n})
    train(cfg, tmp_path / "straight")
    train(cfg, run, resume=True)
    assert same_params(tmp_path / "straight" / "final.pt", run / "final.pt")


SWEEP_EXP = {
    "name": "sig",
    "base": {
        "seed": 3,
        "env": {"num_humans": 2, "time_limit": 20},
        "policy": {"sizes": {"hidden_size": 16, "head_hidden": 16}},
        "train": {
            "total_steps": 2 * 16 * 2000,
            "num_worlds": 2,
            "rollout_steps": 16,
            "chunk_len": 8,
            "checkpoint_every": 1000,
            "tensorboard": False,
            "progress_bar": False,
        },
    },
    "grid": {"train.lr": [1e-3, 2e-3]},
    "seeds": [0],
    "eval": {"episodes": 2, "seed": 7},
}


def _lock_holders(runs):
    out = []
    for d in runs:
        text = (d / ".multiprox.lock").read_text() if (d / ".multiprox.lock").is_file() else ""
        if text.strip():
            out.append(int(text.split()[0]))
    return out


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead too
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_sigterm_to_a_sweep_stops_its_workers_and_frees_their_runs(tmp_path):
    from multiprox.utils import FolderLock

    exp = tmp_path / "sig.yaml"
    exp.write_text(yaml.safe_dump({**SWEEP_EXP, "output": {"dir": str(tmp_path / "sweep")}}))
    runs_dir = tmp_path / "sweep" / "runs"
    cmd = [sys.executable, "-m", "multiprox", "sweep", str(exp), "--workers", "2"]
    runs = lambda: sorted(runs_dir.glob("*")) if runs_dir.is_dir() else []  # noqa: E731
    started = lambda: len(runs()) == 2 and all(_rows(d / "progress.csv") >= 1 for d in runs())  # noqa: E731

    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_subprocess_env()
    )
    try:
        assert _wait_for(started, 300)
        workers = _lock_holders(runs())
        assert len(workers) == 2 and p.pid not in workers
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=180)
    finally:
        p.kill()
    assert p.returncode == 128 + signal.SIGTERM, err
    assert "stopped by SIGTERM" in err and "Traceback" not in err, err
    assert _wait_for(lambda: not any(_alive(w) for w in workers), 30), "orphaned workers"
    for d in runs():
        FolderLock(d).release()  # no lock left held
        assert load_checkpoint(d / "checkpoint.pt")["update"] == updates_logged(d)[-1]

    # the sweep killed outright (SIGKILL): the kernel tells its workers, which stop as well
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_subprocess_env())
    try:
        before = {d: updates_logged(d)[-1] for d in runs()}
        assert _wait_for(lambda: all(_rows(d / "progress.csv") > before[d] for d in runs()), 300)
        workers = _lock_holders(runs())
        p.kill()
        p.wait(timeout=30)
    finally:
        p.kill()
    gone = _wait_for(lambda: not any(_alive(w) for w in workers), 120)
    assert gone, (
        "orphaned workers: "
        + "; ".join(
            f"{w}: {Path(f'/proc/{w}/stat').read_text().split()[2]} {Path(f'/proc/{w}/wchan').read_text()}"
            for w in workers
            if _alive(w)
        )
        + f"; rows {[updates_logged(d)[-1] for d in runs()]} vs {list(before.values())}"
    )
    for d in runs():
        FolderLock(d).release()


# case 4: a YAML alias bomb; bounded excerpts of bad values
BOMB = (
    "policy:\n  sizes:\n    k: [&a0 [x, x, x, x, x, x, x, x, x], "
    + ", ".join(f"&a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9))
    + "]\n"
)


def test_a_yaml_alias_bomb_is_refused_quickly(tmp_path, capsys):
    p = tmp_path / "bomb.yaml"
    p.write_text(BOMB)
    assert len(BOMB) < 600
    import time

    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"bomb\.yaml: the YAML document expands to more than") as e:
        _with_alarm(20, lambda: load_config(p))
    assert time.perf_counter() - t0 < 5 and len(str(e.value)) < 300
    names = "abcdef"
    levels = ["&a [" + ",".join("x" * 9) + "]"]
    levels += [f"&{n} [" + ",".join([f"*{p}"] * 9) + "]" for p, n in zip(names, names[1:])]
    value = "{k: [" + ", ".join(levels) + "]}"  # 9^6 values from 300 characters
    assert len(value) < 320
    cfgfile = tmp_path / "c.yaml"
    cfgfile.write_text(yaml.safe_dump(tiny(**{"train.total_steps": 32}).to_dict()))
    err = _with_alarm(
        20,
        lambda: _cli_error(
            ["train", str(cfgfile), "--out", str(tmp_path / "r"), "--set", f"policy.sizes={value}"], capsys
        ),
    )
    assert "expands to more than" in err and len(err) < 400
    with pytest.raises(ConfigError, match="recursive"):
        load_config(None, ["policy.sizes={k: &a [*a]}"])


def test_error_messages_show_a_bounded_excerpt_of_a_bad_value():
    for bad in ("x" * 100_000, list(range(100_000)), [[[[[[[[1]]]]]]]] * 1000):
        with pytest.raises(ConfigError) as e:
            load_config(None, {"train.lr": bad})
        assert len(str(e.value)) < 200 and str(e.value).startswith("train.lr")
    nested = "[" * 40 + "1" + "]" * 40  # 9^3 aliases below the limit still give a short message
    with pytest.raises(ConfigError) as e:
        load_config(None, ["policy.sizes={k: [&a [x,x,x], &b [*a,*a,*a], &c [*b,*b,*b], " + nested + "]}"])
    assert len(str(e.value)) < 250


# case 5: exponent numbers are numbers everywhere
def test_exponent_numbers_are_numbers_in_files_and_overrides(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("train: {lr: 3e-4, total_steps: 1e5}\nenv:\n  humans: {v_pref_range: [5e-1, 1.5E0]}\n")
    cfg = load_config(p)
    assert (
        cfg.train.lr == 3e-4 and cfg.train.total_steps == 100000 and cfg.env.humans.v_pref_range == (0.5, 1.5)
    )
    cfg = load_config(
        None,
        [
            "env.humans.v_pref_range=[5e-1,1.5]",
            "reward.proxemic.zones={personal: [0.45, 1e-1, 1]}",
            "train.lr=1e-3",
        ],
    )
    assert cfg.env.humans.v_pref_range == (0.5, 1.5) and cfg.reward.proxemic.zones["personal"] == [
        0.45,
        0.1,
        1,
    ]
    from multiprox.config import yaml_load

    assert yaml_load("a: '3e-4'\nb: e5\nc: 1e\n") == {
        "a": "3e-4",
        "b": "e5",
        "c": "1e",
    }  # quoted or not a number


# case 6: zero widths
@pytest.mark.parametrize(
    "net,key", [("attngraph", "hidden_size"), ("attngraph", "head_hidden"), ("attngraph", "hh_heads"),
                ("multisoc", "gat_embed"), ("attngraph", "head_layers")],
)  # fmt: skip
def test_zero_width_networks_are_refused(net, key):
    with pytest.raises(ConfigError, match=rf"policy\.sizes\.{key} must be an integer >= 1"):
        load_config(None, {"policy.network": net, "policy.sizes": {key: 0}})
    load_config(None, {"policy.network": net, "policy.sizes": {"log_std_init": 0}})  # a number, not a width


# case 8: evaluation in chunks; counts that cannot fit
def test_evaluation_runs_in_chunks_of_the_same_episodes(monkeypatch):
    import json

    from multiprox.env import world as world_mod
    from multiprox.eval import runner

    cfg = load_config(None, {"env.num_humans": 4, "env.time_limit": 30})
    whole = runner.run_suite(cfg, runner.OrcaPolicy(), episodes=23, seed=5, record=False)
    sizes = []
    real = world_mod.World

    class Counting(real):
        def __init__(self, cfg, n):
            sizes.append(n)
            super().__init__(cfg, n)

    monkeypatch.setattr(runner, "World", Counting)
    monkeypatch.setattr(runner, "EVAL_CHUNK", 5)
    chunked = runner.run_suite(cfg, runner.OrcaPolicy(), episodes=23, seed=5, record=False)
    assert sizes == [5, 5, 5, 5, 3]
    assert json.dumps(chunked["episodes"]) == json.dumps(whole["episodes"])
    assert json.dumps(chunked["collisions"]) == json.dumps(whole["collisions"])


def test_eval_refuses_an_episode_count_it_cannot_hold(capsys):
    err = _with_alarm(
        60, lambda: _cli_error(["eval", "--policy", "straight", "--episodes", "100000000"], capsys)
    )
    assert "--episodes 100000000" in err and "GiB" in err


# case 9: the lock does not follow symbolic links
def test_the_run_lock_does_not_follow_symlinks(tmp_path, capsys):
    from multiprox.utils import FolderLock, LockFileError

    cfgfile = tmp_path / "c.yaml"
    cfgfile.write_text(yaml.safe_dump(tiny(**{"train.total_steps": 32}).to_dict()))
    run = tmp_path / "runY"
    run.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (run / ".multiprox.lock").symlink_to(victim)
    err = _cli_error(["train", str(cfgfile), "--out", str(run)], capsys)
    assert "symbolic link" in err and ".multiprox.lock" in err
    assert victim.read_text() == "precious" and not (run / "config.yaml").exists()
    (run / ".multiprox.lock").unlink()
    os.mkfifo(run / ".multiprox.lock")
    with pytest.raises(LockFileError, match="not a regular file"):
        _with_alarm(10, lambda: FolderLock(run))


# case 10: a goal-change period that overflows
@pytest.mark.parametrize("period", [1e308, 1e9])
def test_a_huge_goal_change_period_is_refused(period):
    with pytest.raises(ConfigError, match=r"env\.humans\.random_goal_change\.period"):
        load_config(
            None,
            {"env.humans.random_goal_change.enabled": True, "env.humans.random_goal_change.period": period},
        )


# case 11: the newer commands' errors; a garbage line in progress.csv
def test_snapshots_and_curves_argument_errors(trained_run, capsys):
    assert "--eval-seed" in _cli_error(["snapshots", str(trained_run), "--eval-seed", "-1"], capsys)
    assert "NOPE" in _cli_error(["snapshots", str(trained_run), "--metric", "NOPE"], capsys)
    err = _cli_error(
        ["curves", str(trained_run), "--metric", "NOPE", "--out", str(trained_run.parent / "c.png")], capsys
    )
    assert "NOPE" in err and "progress.csv" in err


def test_a_garbage_line_in_progress_csv_does_not_block_resume(tmp_path):
    cfg = tiny()
    train(cfg, tmp_path / "full")
    run = tmp_path / "run"
    train(cfg, run, max_updates=3)  # checkpoint at 2, rows 1-3
    with open(run / "progress.csv", "a") as f:
        f.write("x,\n")
    with pytest.warns(UserWarning, match=r"progress\.csv: dropped 1 line.*line 5: 'x,'"):
        s = train(cfg, run, resume=True)
    assert s["completed"] and updates_logged(run) == [1, 2, 3, 4]
    assert same_params(tmp_path / "full" / "final.pt", run / "final.pt")


# case 12: no stray hard-link file after rotation
def test_rotation_onto_the_same_inode_leaves_no_link_file(tmp_path):
    rot = tmp_path / "rot"
    rot.mkdir()
    save_checkpoint(rot / "checkpoint.pt", {"a": 1})
    os.link(rot / "checkpoint.pt", rot / "checkpoint.prev.pt")  # a kill between rotation and write
    save_checkpoint(rot / "checkpoint.pt", {"a": 2}, keep_previous=True)
    assert sorted(p.name for p in rot.iterdir()) == ["checkpoint.prev.pt", "checkpoint.pt"]
    assert torch.load(rot / "checkpoint.prev.pt", weights_only=True)["a"] == 1
    assert torch.load(rot / "checkpoint.pt", weights_only=True)["a"] == 2


# case 13: a killed extension of a finished run
def test_a_killed_extension_does_not_look_complete(tmp_path):
    from multiprox.experiments.sweep import run_state
    from multiprox.mappo.checkpoint import resolve_checkpoint
    from multiprox.mappo.trainer import Trainer

    run = tmp_path / "run"
    train(tiny(), run)  # 4 updates, complete
    old_final = load_checkpoint(run / "final.pt")["model"]
    longer = tiny(**{"train.total_steps": 2 * 16 * 10})
    Trainer(longer, run, resume=True).run(max_updates=3)  # killed at update 7
    assert not (run / "final.pt").exists() and not (run / "summary.json").exists()
    assert run_state(run) == "interrupted" and resolve_checkpoint(run).name == "checkpoint.pt"
    kept = load_checkpoint(run / "snapshots" / "update_000004.pt")  # the finished run's final policy
    assert all(torch.equal(kept["model"][k], old_final[k]) for k in old_final)
    s = train(longer, run, resume=True)
    assert s["completed"] and load_checkpoint(run / "final.pt")["update"] == 10
    assert run_state(run) == "complete"


# case 14: lean history -- a finished run keeps final.pt, not its resume checkpoints
def test_a_finished_run_drops_its_resume_checkpoints_and_extends_exactly_from_final(tmp_path):
    from multiprox.experiments.sweep import run_state
    from multiprox.mappo.trainer import Trainer

    straight = train(tiny(**{"train.total_steps": 2 * 16 * 7}), tmp_path / "straight")
    run = tmp_path / "run"
    train(tiny(), run)  # 4 updates, checkpoints at 2 (and rotated): removed at the end
    assert not (run / "checkpoint.pt").exists() and not (run / "checkpoint.prev.pt").exists()
    assert {"final.pt", "summary.json", "progress.csv", "config.yaml"} <= {p.name for p in run.iterdir()}
    assert run_state(run) == "complete"
    longer = tiny(**{"train.total_steps": 2 * 16 * 7})
    # an extension killed at update 5, before its first checkpoint (at 6): final.pt's state was
    # copied to checkpoint.pt before final.pt moved to the snapshots, so nothing is lost
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # resumed from final.pt: no restart from update 0
        Trainer(longer, run, resume=True).run(max_updates=1)
    assert run_state(run) == "interrupted" and not (run / "final.pt").exists()
    assert load_checkpoint(run / "checkpoint.pt")["update"] == 4
    s = train(longer, run, resume=True)
    assert s["completed"] and s["updates"] == 7 == straight["updates"]
    assert not (run / "checkpoint.pt").exists() and not (run / "checkpoint.prev.pt").exists()
    a, b = (
        load_checkpoint(run / "final.pt")["model"],
        load_checkpoint(tmp_path / "straight" / "final.pt")["model"],
    )
    assert all(torch.equal(a[k], b[k]) for k in a)  # bit-exact: 4 + 3 updates = 7 straight
    assert updates_logged(run) == list(range(1, 8))  # the finished run's log kept and continued


# minor: complex actions; non-object JSON; a checkpoint config with an unknown key; disk full
def test_complex_actions_are_refused():
    from multiprox.env.parallel_env import check_action
    from multiprox.env.vector_env import VectorEnv
    from multiprox.eval.runner import run_suite

    env = VectorEnv(2, None, **{"env.num_humans": 1})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="complex"):
        env.step(np.full((2, 1, 2), 0.5 + 0.5j))
    with pytest.raises(ValueError, match="complex"):
        check_action("robot_0", [0.5 + 1j, 0.0])
    with pytest.raises(ValueError, match="complex"):
        run_suite(
            load_config(None, {"env.num_humans": 1}), lambda o, w, f: np.full((w.B, w.K, 2), 1j), episodes=1
        )


def test_non_object_json_in_caches_and_sweep_json(tmp_path, trained_run):
    from multiprox.eval import cache as eval_cache
    from multiprox.experiments import sweep
    from multiprox.experiments.grid import expand, load_experiment

    cache = tmp_path / "cache.json"
    for text in ("null", "[]", "3"):
        cache.write_text(text)
        assert eval_cache.cached_checkpoint_evaluation(trained_run / "final.pt", cache, 4, 7) is None
    exp_file = tmp_path / "e.yaml"
    exp_file.write_text(yaml.safe_dump({**SWEEP_EXP, "output": {"dir": str(tmp_path / "sw")}}))
    exp = load_experiment(exp_file)
    runs = expand(exp)
    (tmp_path / "sw").mkdir()
    (tmp_path / "sw" / "sweep.json").write_text("null")
    m = sweep.Manifest(
        tmp_path / "sw" / "sweep.json", exp, runs, {r.name: tmp_path / r.name for r in runs}, {}
    )
    with pytest.raises(ConfigError, match=r"sweep\.json is not a sweep manifest \(it holds a JSON null"):
        m.write()


def test_a_checkpoint_config_with_an_unknown_key_names_the_file(tmp_path, trained_run):
    from multiprox.mappo.checkpoint import load_policy

    ck = load_checkpoint(trained_run / "final.pt")
    ck["config"]["train"]["bogus"] = 1
    p = tmp_path / "odd.pt"
    save_checkpoint(p, {k: v for k, v in ck.items() if k not in ("format", "version", "checksum")})
    with pytest.raises(
        ConfigError, match=r"odd\.pt: the checkpoint's config .*unknown config key 'train\.bogus'"
    ):
        load_policy(p)


def test_a_full_disk_error_names_the_file(tmp_path, monkeypatch):
    import errno

    from multiprox.utils import atomic_write_text

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match=r"No space left on device.*a\.txt") as e:
        atomic_write_text(tmp_path / "a.txt", "x")
    assert e.value.errno == errno.ENOSPC and not list(tmp_path.iterdir())
