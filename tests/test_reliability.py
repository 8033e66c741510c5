"""Faults and bad input (issue 12): resume and run folders, spawn capacity, bounded loops,
checkpoint checksums, huge actions, command-line errors, stale temporary files, value ranges."""

import csv
import math
import os
import signal
import subprocess
import sys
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
