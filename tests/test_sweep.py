"""Experiment grids and the sweep runner (multiprox/experiments/).

Fast tests drive the sweep with a fake trainer and a fake evaluation (no simulation); the
integration tests train tiny real runs (local backend, and Ray when it is installed)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from multiprox.config import RUNTIME_KEYS, ConfigError
from multiprox.mappo.run_folder import config_differences
from multiprox.eval import cache as eval_cache
from multiprox.experiments import driver, sweep
from multiprox.experiments.grid import ExperimentError, expand, load_experiment
from multiprox.cli import main_sweep
from multiprox.utils import FolderLock

ROOT = Path(__file__).resolve().parents[1]
EXP = ROOT / "configs" / "experiments"

TINY_BASE = {
    "env": {"scenario": "circle_crossing", "num_humans": 2, "num_robots": 1, "time_limit": 20},
    "policy": {"network": "attngraph", "preset": "small"},
    "train": {
        "total_steps": 64,
        "num_worlds": 2,
        "rollout_steps": 16,
        "chunk_len": 8,
        "checkpoint_every": 1,
        "tensorboard": False,
        "progress_bar": False,
    },
}


def write_exp(tmp_path, **kw) -> Path:
    data = {
        "name": "tiny",
        "base": TINY_BASE,
        "grid": {"reward.social": ["base", "proxemic"]},
        "seeds": [0],
        "eval": {"episodes": 4, "seed": 7},
        "output": {"dir": str(tmp_path / "sweep")},
    }
    data.update(kw)
    p = tmp_path / "tiny.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


# ----------------------------------------------------------------------------------------------
# grids
# ----------------------------------------------------------------------------------------------


def test_table1_dry_run_lists_48_unique_runs(capsys, tmp_path):
    rc = main_sweep([str(EXP / "table1.yaml"), "--dry-run", "--out", str(tmp_path / "t1")])
    assert rc == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 48
    names = [ln.split()[0] for ln in lines]
    assert len(set(names)) == 48
    assert "circle_crossing-attngraph-proxemic-s0" in names
    assert "corridor-multisoc-velocity-s2" in names
    line = lines[names.index("corridor-multisoc-velocity-s2")]
    assert "policy.network=multisoc" in line and "seed=2" in line and "[new]" in line
    assert not (tmp_path / "t1").exists()  # a dry run writes nothing


def test_table1_runs_match_the_paper_configs():
    runs = expand(load_experiment(EXP / "table1.yaml"))
    assert {(r.config.env.scenario, r.config.policy.network, r.config.reward.social) for r in runs} == {
        (s, n, w)
        for s in ("circle_crossing", "corridor")
        for n in ("attngraph", "multisoc")
        for w in ("base", "distance", "velocity", "proxemic")
    }
    for r in runs:
        assert r.config.env.num_robots == 1  # the paper's runs: one robot, both networks
        assert r.config.seed == r.seed and r.name == f"{r.group}-s{r.seed}"
        assert r.config.train.lr == 5e-5 and r.config.policy.preset == "paper"  # from configs/paper
        assert Path(r.base).name == (
            f"{r.config.env.scenario}_{r.config.policy.network}_{r.config.reward.social}.yaml"
        )
    assert len({r.group for r in runs}) == 16
    assert [r.name for r in runs] == [r.name for r in expand(load_experiment(EXP / "table1.yaml"))]


def test_ablation_grids():
    crowd = expand(load_experiment(EXP / "crowd_size.yaml"))
    assert len(crowd) == 2 * 2 * 5 * 3
    assert sorted({r.config.env.num_humans for r in crowd}) == [5, 10, 15, 20, 25]
    assert {r.config.reward.social for r in crowd} == {"base", "proxemic"}
    assert "multisoc-proxemic-nh25-s2" in {r.name for r in crowd}

    lam = expand(load_experiment(EXP / "lambda.yaml"))
    assert len(lam) == 2 * 6 * 3
    assert sorted({r.config.reward.proxemic.lam for r in lam}) == [0, 5, 10, 15, 20, 30]
    assert {r.config.reward.social for r in lam} == {"proxemic"}
    assert "attngraph-proxemic-lam0-s1" in {r.name for r in lam}

    fov = expand(load_experiment(EXP / "fov.yaml"))
    assert len(fov) == 2 * 4 * 4 * 3
    assert {(r.config.env.sensing.fov_angle, r.config.env.sensing.fov_range) for r in fov} == {
        (a, d) for a in (90.0, 180.0, 270.0, 360.0) for d in (2.0, 3.0, 4.0, 5.0)
    }
    assert "multisoc-fov270-r4-s0" in {r.name for r in fov}

    iso = expand(load_experiment(EXP / "iso_aniso.yaml"))
    assert len(iso) == 12
    assert {r.config.env.scenario for r in iso} == {"circle_crossing"}
    assert {r.config.reward.social for r in iso} == {"proxemic", "proxemic_anisotropic"}
    for runs in (crowd, lam, fov, iso):
        assert len({r.name for r in runs}) == len(runs)
        for r in runs:
            assert r.config.env.num_robots == 1

    multi = expand(load_experiment(EXP / "multi_robot.yaml"))
    assert len(multi) == 4 * 2 * 3 and len({r.name for r in multi}) == 24
    assert sorted({r.config.env.num_robots for r in multi}) == [1, 2, 3, 5]
    assert {r.config.policy.network for r in multi} == {"multisoc"}
    assert {r.config.reward.social for r in multi} == {"base", "proxemic"}
    assert "multisoc-proxemic-k5-s2" in {r.name for r in multi}

    hm = expand(load_experiment(EXP / "human_models.yaml"))
    assert len(hm) == 2 * 2 * 3 and len({r.name for r in hm}) == 12
    assert {(r.config.env.human_model, r.config.reward.social) for r in hm} == {
        (m, s) for m in ("orca", "social_force") for s in ("base", "proxemic")
    }
    assert {(r.config.policy.network, r.config.policy.preset, r.config.env.num_robots) for r in hm} == {
        ("attngraph", "small", 1)
    }
    cpu = expand(load_experiment(EXP / "cpu_repro.yaml"))[0].config
    same = {**vars(cpu.train), "total_steps": 2_000_000}  # cpu_repro's settings at 2e6 steps
    assert all(vars(r.config.train) == same for r in hm)
    assert not any(r.config.env.robots.visible_to_humans for r in hm)
    assert "cc15-attngraph_small-social_force-proxemic-s2" in {r.name for r in hm}


def test_steps_and_set_apply_to_every_run():
    exp = load_experiment(EXP / "iso_aniso.yaml")
    runs = expand(exp, {"train.num_worlds": 4}, steps=1000)
    assert {(r.config.train.total_steps, r.config.train.num_worlds) for r in runs} == {(1000, 4)}
    with pytest.raises(ExperimentError, match="reward.social"):
        expand(exp, {"reward.social": "base"})  # a grid key
    with pytest.raises(ExperimentError, match="train.bogus"):
        expand(exp, {"train.bogus": 1})


@pytest.mark.parametrize(
    "change, key",
    [
        ({"grdi": {}}, "grdi"),
        ({"grid": {"env.num_humanz": [1, 2]}}, "env.num_humanz"),
        ({"grid": {"env.num_humans": [-1, 2]}}, "env.num_humans"),  # config validation, per run
        ({"grid": {"env.num_humans": []}}, "grid.env.num_humans"),
        ({"grid": {"net": {"policy.network": ["attngraph", "multisoc"], "env.num_robots": [1]}}}, "grid.net"),
        ({"grid": {"env": [1, 2]}}, "grid.env"),  # a section, not a value
        ({"grid": {"env.num_humans": [2, 2]}}, "grid.env.num_humans"),  # a value twice
        # a zip group may repeat a value of one key, but not a whole point
        ({"grid": {"r": {"reward.social": ["base", "base"], "reward.proxemic.lam": [3.0, 3.0]}}}, "grid.r"),
        ({"seeds": [0, 0]}, "seeds"),
        ({"seeds": ["a"]}, "seeds[0]"),
        ({"eval": {"episodes": 0}}, "eval.episodes"),
        ({"eval": {"epsiodes": 3}}, "eval.epsiodes"),
        ({"output": {"name": "{env.num_humans}"}}, "output.name"),
        ({"output": {"nmae": "x"}}, "output.nmae"),
        ({"figure": {"kind": "curves", "x": "env.num_humans"}}, "figure.x"),
        ({"figure": {"kind": "curves", "x": "reward.social"}}, "figure.x"),  # not numeric
        ({"figure": {"kind": "bars"}}, "figure.kind"),
        ({"figure": {"kind": "heatmaps", "rows": "reward.social"}}, "figure.cols"),
        ({"resources": {"num_gpu": 1}}, "resources.num_gpu"),
        ({"overrides": {"reward.social": "base"}}, "overrides.reward.social"),
        ({"base": "missing_{reward.social}.yaml"}, "base"),
        ({"base": {"env": {"num_humans": "many"}}}, "env.num_humans"),
    ],
)
def test_schema_errors_name_the_key(tmp_path, change, key):
    p = write_exp(tmp_path, **change)
    with pytest.raises(ConfigError) as e:
        expand(load_experiment(p))
    assert key in str(e.value)
    assert "tiny.yaml" in str(e.value)


def test_schema_error_exit_code(tmp_path, capsys):
    p = write_exp(tmp_path, grid={"env.num_humanz": [1]})
    assert main_sweep([str(p), "--dry-run"]) == 2
    assert "env.num_humanz" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------
# the sweep with a fake trainer (no simulation)
# ----------------------------------------------------------------------------------------------


class Fake:
    """Stands in for the trainer and the evaluation; records calls."""

    def __init__(self, fail: str | None = None, interrupt: str | None = None):
        self.train_calls, self.eval_calls = [], []
        self.fail, self.interrupt = fail, interrupt

    def train(self, cfg, out_dir, resume=False):
        from multiprox.config import save_config

        out = Path(out_dir)
        if out.is_dir():  # the trainer's contract: a folder in use by another process is refused
            FolderLock(out).release()
        self.train_calls.append((out.name, resume))
        if resume:  # the trainer's contract: a checkpoint, or the output of a run killed before one
            assert (out / "checkpoint.pt").is_file() or (out / "config.yaml").is_file()
        elif (out / "checkpoint.pt").exists() or (out / "config.yaml").exists():
            raise FileExistsError(out)
        out.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out / "config.yaml")
        if self.fail and self.fail in out.name:
            raise RuntimeError("boom in " + out.name)
        (out / "checkpoint.pt").write_bytes(b"ckpt")
        if self.interrupt and self.interrupt in out.name:
            raise KeyboardInterrupt  # never caught by the sweep: the process 'dies' here
        (out / "final.pt").write_bytes(b"final")
        return {"completed": True}

    def suite(self, cfg, policy, episodes, seed):
        self.eval_calls.append((cfg.reward.social, cfg.env.num_humans, episodes, seed))
        sr = 0.5 + 0.01 * cfg.env.num_humans + (0.1 if cfg.reward.social == "proxemic" else 0)
        agg = {
            "SR": sr,
            "CR": 1 - sr,
            "TO": 0.0,
            "TL": 10.0,
            "TT": 11.0,
            "MD": 0.3 + cfg.seed / 10,
            "SC_0.25": 1.0,
            "SC_0.45": 5.0,
            "SC_0.45_front": 50.0,
            "SC_0.45_back": 50.0,
            "TTC": float("nan"),
            "JE": 2.0,
            "n_episodes": episodes,
        }
        return {"aggregate": agg, "episodes": [{"outcome": "success"}] * episodes}


@pytest.fixture
def fake(monkeypatch):
    f = Fake()
    monkeypatch.setattr(sweep, "_trainer", lambda: f.train)
    monkeypatch.setattr(eval_cache, "_suite", f.suite)
    monkeypatch.setattr(eval_cache, "_policy_for", lambda run_dir, device: None)
    return f


def _manifest(d):
    return json.loads((d / "sweep.json").read_text())


def test_fake_sweep_outputs_and_rerun_skips_everything(tmp_path, fake, capsys):
    p = write_exp(tmp_path, seeds=[0, 1])
    out = tmp_path / "sweep"
    assert main_sweep([str(p)]) == 0
    assert sorted(fake.train_calls) == [
        ("base-s0", False),
        ("base-s1", False),
        ("proxemic-s0", False),
        ("proxemic-s1", False),
    ]
    assert len(fake.eval_calls) == 4 and all(c[2:] == (4, 7) for c in fake.eval_calls)
    man = _manifest(out)
    assert man["counts"] == {"done": 4}
    assert man["runs"]["base-s1"]["overrides"] == {"reward.social": "base", "seed": 1}
    res = json.loads((out / "results.json").read_text())
    assert [r["group"] for r in res["rows"]] == ["base", "proxemic"]
    assert res["rows"][0]["n_seeds"] == 2 and res["rows"][0]["MD"] == pytest.approx(0.35)
    assert res["rows"][0]["MD_std"] == pytest.approx(0.05)
    for f in ("table.md", "table.csv", "table.tex"):
        assert (out / f).is_file()
    assert (out / "runs" / "base-s0" / "eval" / "sweep-e4-s7.json").is_file()

    fake.train_calls.clear(), fake.eval_calls.clear()
    assert main_sweep([str(p)]) == 0
    assert fake.train_calls == [] and fake.eval_calls == []  # nothing redone
    assert "4 already done, 0 to run" in capsys.readouterr().out
    # another episode set: re-evaluated, not retrained
    assert main_sweep([str(p), "--episodes", "3"]) == 0
    assert fake.train_calls == [] and len(fake.eval_calls) == 4


def test_fake_failure_is_reported_and_the_sweep_goes_on(tmp_path, fake, capsys):
    p = write_exp(tmp_path)
    out = tmp_path / "sweep"
    fake.fail = "base"
    assert main_sweep([str(p)]) == 1
    err = capsys.readouterr().err
    assert "1 of 2 runs FAILED" in err and "base-s0: train: RuntimeError: boom in base-s0" in err
    man = _manifest(out)
    assert man["runs"]["base-s0"]["status"] == "failed"
    assert man["runs"]["base-s0"]["stage"] == "train"
    assert "boom" in (out / "runs" / "base-s0" / "error.txt").read_text()
    assert man["runs"]["proxemic-s0"]["status"] == "done"
    res = json.loads((out / "results.json").read_text())
    assert res["missing"] == ["base-s0"] and [r["group"] for r in res["rows"]] == ["proxemic"]

    fake.fail = None
    fake.train_calls.clear()
    assert main_sweep([str(p)]) == 0
    # only the failed run again; it wrote config.yaml before failing, so it is resumed (which
    # restarts a run that never reached a checkpoint)
    assert fake.train_calls == [("base-s0", True)]
    assert not (out / "runs" / "base-s0" / "error.txt").exists()


def test_fake_run_in_use_by_another_process_is_left_to_it(tmp_path, fake, capsys):
    # two sweep commands on one folder: a run the other one is training is skipped, untouched
    p = write_exp(tmp_path)
    out = tmp_path / "sweep"
    busy_dir = out / "runs" / "base-s0"
    busy_dir.mkdir(parents=True)
    with FolderLock(busy_dir):
        assert main_sweep([str(p)]) == 3  # not a failure, but not all done: its own exit code
        cap = capsys.readouterr()
        assert "base-s0: left to another process:" in cap.out and "is in use by another process" in cap.out
        assert "1 of 2 runs are being trained by another process (base-s0)" in cap.err
        assert "FAILED" not in cap.err
        man = _manifest(out)
        assert man["runs"]["base-s0"]["status"] == "busy" and man["runs"]["proxemic-s0"]["status"] == "done"
        assert sorted(f.name for f in busy_dir.iterdir()) == [".multiprox.lock"]  # no error.txt
        assert [r["group"] for r in json.loads((out / "results.json").read_text())["rows"]] == ["proxemic"]
    fake.train_calls.clear()
    assert main_sweep([str(p)]) == 0  # the other process is gone: the run is trained now
    assert fake.train_calls == [("base-s0", False)]
    assert _manifest(out)["counts"] == {"done": 2}


def test_manifests_of_two_sweep_processes_merge(tmp_path, monkeypatch):
    # two `multiprox sweep` commands on one folder, as the CLI drives its manifest: on_start marks
    # a run "running" before the worker meets the other process's lock and reports "busy"
    exp = load_experiment(write_exp(tmp_path, seeds=[0, 1]))
    runs = expand(exp)
    dirs = {r.name: tmp_path / "runs" / r.name for r in runs}
    path = tmp_path / "sweep.json"
    clock = iter(range(1000, 2000))
    monkeypatch.setattr(sweep.time, "time", lambda: float(next(clock)))

    def status():
        return {n: r["status"] for n, r in _manifest(tmp_path)["runs"].items()}

    # a process killed long ago left base-s1 "running"
    dead = sweep.Manifest(path, exp, runs, dirs, {})
    dead.update("base-s1", status="running")
    a = sweep.Manifest(path, exp, runs, dirs, {})
    b = sweep.Manifest(path, exp, runs, dirs, {})
    a.write()
    b.data["runs"]["base-s1"]["status"] = "not_selected"  # outside b's --only
    b.write()
    assert status()["base-s1"] == "running"  # an idle entry never replaces a non-idle one
    a.update("base-s0", status="running")
    b.update("base-s0", status="running")  # b's on_start ...
    b.update("base-s0", status="busy")  # ... then a's lock
    assert status()["base-s0"] == "busy"  # b replaced its own "running"
    a.write()
    assert status()["base-s0"] == "running"  # a's entry comes back with a's next write
    b.update("proxemic-s0", status="running")
    assert status()["base-s0"] == "running"  # b's later "busy" does not replace a's "running"
    a.update("proxemic-s0", status="running")
    a.update("proxemic-s0", status="busy")
    a.update("base-s0", status="failed", error="boom")
    assert status()["base-s0"] == "failed" and status()["proxemic-s0"] == "busy"
    b.update("proxemic-s0", status="done")
    b.update("base-s1", status="running")  # b is asked again and works on base-s1 now
    b.update("base-s1", status="done")
    a.write()
    assert status() == {
        "base-s0": "failed",
        "base-s1": "done",
        "proxemic-s0": "done",
        "proxemic-s1": "pending",
    }
    c = sweep.Manifest(path, exp, runs, dirs, {})  # a rerun trains base-s0 again
    c.update("base-s0", status="running")
    c.update("base-s0", status="done")
    a.write()  # a's older "failed" does not come back
    b.write()
    assert status() == {"base-s0": "done", "base-s1": "done", "proxemic-s0": "done", "proxemic-s1": "pending"}
    assert _manifest(tmp_path)["counts"] == {"done": 3, "pending": 1}
    assert "error" not in _manifest(tmp_path)["runs"]["base-s0"]
    assert not list(tmp_path.glob("*.tmp"))


def test_fake_interrupted_run_is_resumed(tmp_path, fake):
    p = write_exp(tmp_path)
    out = tmp_path / "sweep"
    fake.interrupt = "proxemic"
    with pytest.raises(KeyboardInterrupt):
        main_sweep([str(p)])
    assert _manifest(out)["runs"]["proxemic-s0"]["status"] == "running"
    done = out / "runs" / "base-s0"
    stamps = {f.name: f.stat().st_mtime_ns for f in done.rglob("*") if f.is_file()}
    fake.interrupt = None
    fake.train_calls.clear()
    assert main_sweep([str(p), "--only", "s0"]) == 0
    assert fake.train_calls == [("proxemic-s0", True)]
    assert {f.name: f.stat().st_mtime_ns for f in done.rglob("*") if f.is_file()} == stamps


def test_fake_changed_config_is_refused(tmp_path, fake, capsys):
    p = write_exp(tmp_path)
    assert main_sweep([str(p)]) == 0
    fake.train_calls.clear()
    assert main_sweep([str(p), "--set", "train.lr=0.01"]) == 1
    assert fake.train_calls == []
    assert "train.lr: 5e-05 -> 0.01" in capsys.readouterr().err
    assert not (tmp_path / "sweep" / "runs" / "base-s0" / "error.txt").exists()
    # runtime-only keys do not count as a different run
    assert main_sweep([str(p), "--set", "train.log_every=5"]) == 0
    # a --steps budget gets its own folder
    assert main_sweep([str(p), "--steps", "32", "--dry-run"]) == 0
    assert "sweep-steps32" in capsys.readouterr().err


def test_fake_shared_runs_folder(tmp_path, fake, monkeypatch):
    monkeypatch.chdir(tmp_path)
    a = write_exp(tmp_path, name="a", output={"dir": "A", "runs": "shared"})
    assert main_sweep([str(a)]) == 0
    b = tmp_path / "b.yaml"
    b.write_text(
        yaml.safe_dump(
            {
                "name": "b",
                "base": TINY_BASE,
                "seeds": [0],
                "grid": {"reward.social": ["proxemic", "velocity"]},
                "eval": {"episodes": 4, "seed": 7},
                "output": {"dir": "B", "runs": "shared"},
            }
        )
    )
    fake.train_calls.clear()
    assert main_sweep([str(b)]) == 0
    assert fake.train_calls == [("velocity-s0", False)]  # proxemic-s0 came from experiment a
    assert sorted(p.name for p in (tmp_path / "shared").iterdir()) == [
        "base-s0",
        "proxemic-s0",
        "velocity-s0",
    ]
    assert (tmp_path / "B" / "table.md").is_file() and not (tmp_path / "B" / "runs").exists()


def test_fake_only_filters_runs(tmp_path, fake, capsys):
    p = write_exp(tmp_path)
    assert main_sweep([str(p), "--only", "prox"]) == 0
    assert fake.train_calls == [("proxemic-s0", False)]
    assert _manifest(tmp_path / "sweep")["runs"]["base-s0"]["status"] == "not_selected"
    assert main_sweep([str(p), "--only", "nothing-matches"]) == 2


def test_fake_curves_and_heatmaps(tmp_path, fake):
    p = write_exp(
        tmp_path,
        grid={"reward.social": ["base", "proxemic"], "env.num_humans": [2, 4]},
        seeds=[0, 1],
        figure={
            "kind": "curves",
            "x": "env.num_humans",
            "series": "reward.social",
            "metrics": ["SR", "MD", "SC045"],
        },
    )
    assert main_sweep([str(p)]) == 0
    out = tmp_path / "sweep"
    assert (out / "figures" / "curves.png").stat().st_size > 1000
    res = json.loads((out / "results.json").read_text())
    fig = res["figures"]["figures/curves.png"]
    assert fig["x"] == [2, 4]
    assert fig["metrics"]["SR"]["R_p"]["mean"] == pytest.approx([0.62, 0.64])
    assert fig["metrics"]["MD"]["Base"]["std"] == pytest.approx([0.05, 0.05])
    assert {(r["reward"], r["variant"]) for r in res["rows"]} == {
        ("base", "num_humans=2"),
        ("base", "num_humans=4"),
        ("proxemic", "num_humans=2"),
        ("proxemic", "num_humans=4"),
    }

    p = write_exp(
        tmp_path,
        name="fovtiny",
        output={"dir": str(tmp_path / "fov")},
        grid={
            "network": {"policy.network": ["attngraph", "multisoc"], "env.num_robots": [1, 3]},
            "env.sensing.fov_angle": [90, 360],
            "env.sensing.fov_range": [2, 3, 4],
        },
        figure={
            "kind": "heatmaps",
            "rows": "env.sensing.fov_angle",
            "cols": "env.sensing.fov_range",
            "facet": "network",
        },
    )
    assert main_sweep([str(p)]) == 0
    res = json.loads((tmp_path / "fov" / "results.json").read_text())
    assert sorted(res["figures"]) == ["figures/heatmaps_attngraph.png", "figures/heatmaps_multisoc.png"]
    hm = res["figures"]["figures/heatmaps_multisoc.png"]
    assert len(hm["SR"]["mean"]) == 2 and len(hm["SR"]["mean"][0]) == 3
    assert (tmp_path / "fov" / "figures" / "heatmaps_attngraph.png").is_file()
    assert "multisoc-fov_angle360-fov_range4-s0" in {r["name"] for r in res["runs"]}
    assert {r["method"] for r in res["rows"]} == {"attngraph", "multisoc"}


def test_ray_missing_is_a_clear_error(tmp_path, fake, monkeypatch, capsys):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *a, **k):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    assert main_sweep([str(write_exp(tmp_path)), "--backend", "ray"]) == 2
    assert "multiprox[ray]" in capsys.readouterr().err


def test_ray_task_options():
    from multiprox.experiments.ray_backend import task_options

    t = {"name": "x", "config": {"train": {"device": "cuda"}}}
    assert task_options(t, {}, {"CPU": 8})["num_gpus"] == 1
    t["config"]["train"]["device"] = "auto"
    assert task_options(t, {}, {"CPU": 8, "GPU": 2})["num_gpus"] == 1
    assert task_options(t, {}, {"CPU": 8})["num_gpus"] == 0
    o = task_options(t, {"num_cpus": 4, "num_gpus": 0.5, "memory_gb": 2, "max_retries": 0}, {})
    assert (o["num_cpus"], o["num_gpus"], o["memory"], o["max_retries"]) == (4, 0.5, 2**31, 0)


# ----------------------------------------------------------------------------------------------
# integration: tiny real runs
# ----------------------------------------------------------------------------------------------


def _real_stack():
    import multiprox.eval.runner
    import multiprox.mappo.trainer  # noqa: F401  (an ImportError is a failure, not a skip)


def _files(d: Path) -> dict:
    return {str(f.relative_to(d)): f.stat().st_mtime_ns for f in d.rglob("*") if f.is_file()}


@pytest.mark.slow
def test_tiny_sweep_local_end_to_end_and_resume(tmp_path, monkeypatch):
    _real_stack()
    from multiprox.mappo import trainer

    p = write_exp(tmp_path, seeds=[0])
    out = tmp_path / "sweep"
    # first sweep: the proxemic run is 'killed' after one of its 2 updates (checkpoint.pt, no final)
    real_train = trainer.train

    def killed_train(cfg, out_dir, resume=False):
        if "proxemic" in str(out_dir):
            real_train(cfg, out_dir, resume=resume, max_updates=1)
            raise KeyboardInterrupt
        return real_train(cfg, out_dir, resume=resume)

    monkeypatch.setattr(sweep, "_trainer", lambda: killed_train)
    with pytest.raises(KeyboardInterrupt):
        main_sweep([str(p)])
    base, prox = out / "runs" / "base-s0", out / "runs" / "proxemic-s0"
    assert sweep.run_state(base) == "complete" and sweep.run_state(prox) == "interrupted"
    assert sweep.eval_cache_path(base, 4, 7).is_file()
    before = _files(base)

    calls = []

    def spy(cfg, out_dir, resume=False):
        calls.append((Path(out_dir).name, resume))
        return real_train(cfg, out_dir, resume=resume)

    monkeypatch.setattr(sweep, "_trainer", lambda: spy)
    assert main_sweep([str(p)]) == 0
    assert calls == [("proxemic-s0", True)]
    assert _files(base) == before  # the finished run was not touched
    assert sweep.run_state(prox) == "complete"
    res = json.loads((out / "results.json").read_text())
    assert [r["group"] for r in res["rows"]] == ["base", "proxemic"]
    assert all(r["n_episodes"] == 4 for r in res["rows"])
    cached = json.loads(sweep.eval_cache_path(base, 4, 7).read_text())
    outcomes = [e["outcome"] for e in cached["per_episode"]]
    assert len(outcomes) == 4
    assert res["rows"][0]["SR"] == pytest.approx(np.mean([o == "success" for o in outcomes]))
    assert [c["episode"] for c in cached["collisions"]] == [
        i for i, e in enumerate(cached["per_episode"]) if e["outcome"] == "collision"
    ]
    assert "Circle crossing" in (out / "table.md").read_text()

    calls.clear()
    after = _files(out / "runs")
    assert main_sweep([str(p)]) == 0  # everything cached: no training, no evaluation
    assert calls == [] and _files(out / "runs") == after

    # a fresh clone gives every file a new mtime: the caches match final.pt's bytes and still hold
    for f in (out / "runs").rglob("final.pt"):
        os.utime(f, ns=(1, 1))
    assert main_sweep([str(p)]) == 0
    assert calls == [] and sweep.cached_evaluation(base, 4, 7) is not None
    final = base / "final.pt"
    final.write_bytes(final.read_bytes()[:-1] + bytes([final.read_bytes()[-1] ^ 1]))
    assert sweep.cached_evaluation(base, 4, 7) is None  # other bytes: stale


@pytest.mark.slow
def test_tiny_sweep_ray(tmp_path):
    import ray  # noqa: F401  (the clients extra installs it; CI runs this test)

    _real_stack()
    p = write_exp(tmp_path, seeds=[0], resources={"num_cpus": 1})
    out = tmp_path / "sweep"
    assert main_sweep([str(p), "--backend", "ray", "--workers", "2"]) == 0
    man = _manifest(out)
    assert man["counts"] == {"done": 2} and man["backend"] == "ray"
    assert all(r["trained"] == "new" for r in man["runs"].values())
    res = json.loads((out / "results.json").read_text())
    assert len(res["rows"]) == 2
    for name in ("base-s0", "proxemic-s0"):
        assert (out / "runs" / name / "final.pt").is_file()


@pytest.mark.slow
def test_two_sweep_commands_share_one_folder(tmp_path):
    # two real `multiprox sweep` processes started together on one folder: every run is trained
    # exactly once (by one of them), the other leaves it (busy); the one that ends last tabulates
    # everything and exits 0, the other 0 or 3
    import subprocess
    import sys
    import time

    p = write_exp(
        tmp_path, seeds=[0, 1], base={**TINY_BASE, "train": {**TINY_BASE["train"], "total_steps": 256}}
    )
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "multiprox.cli", "sweep", str(p)]
    procs = []
    for _ in range(2):
        procs.append(
            subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        )
        time.sleep(0.2)
    outs, ends = [], []
    for pr in procs:
        outs.append(pr.communicate(timeout=600)[0])
        ends.append((time.monotonic(), pr.returncode))
    codes = [c for _, c in ends]
    assert set(codes) <= {0, 3}, outs
    assert 0 in codes, outs
    trained = [
        line.split("]")[1].split(":")[0].strip()
        for o in outs
        for line in o.splitlines()
        if ": trained new" in line
    ]
    assert sorted(trained) == ["base-s0", "base-s1", "proxemic-s0", "proxemic-s1"], outs  # once each
    out = tmp_path / "sweep"
    man = _manifest(out)
    assert man["counts"] == {"done": 4}, man["runs"]
    for name in trained:
        rows = (out / "runs" / name / "progress.csv").read_text().splitlines()[1:]
        assert [int(r.split(",")[0]) for r in rows] == list(range(1, 9))  # one writer: 8 updates, no repeats
    res = json.loads((out / "results.json").read_text())
    assert [r["n_seeds"] for r in res["rows"]] == [2, 2]


def test_one_override_parser_for_train_eval_and_sweep():
    # the same --set text means the same value in every command (3e-4 is a number everywhere)
    from multiprox.config import parse_overrides

    items = ["train.lr=3e-4", "env.num_humans=5", "reward.social=proxemic", "train.value_norm=true"]
    want = {"train.lr": 3e-4, "env.num_humans": 5, "reward.social": "proxemic", "train.value_norm": True}
    assert parse_overrides(items) == want
    assert driver.parse_set(items) == want
    with pytest.raises(ExperimentError, match="key=value"):
        driver.parse_set(["train.lr"])
    runs = expand(load_experiment(EXP / "iso_aniso.yaml"), driver.parse_set(["train.lr=3e-4"]))
    assert {r.config.train.lr for r in runs} == {3e-4}


def test_ray_backend_does_not_import_the_sweep():
    import ast

    from multiprox.experiments import ray_backend

    tree = ast.parse(Path(ray_backend.__file__).read_text())
    mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not any(m and m.startswith("multiprox.experiments") for m in mods), mods


def test_potential_weight_experiment_resolves():
    runs = expand(load_experiment(EXP / "potential_weight.yaml"))
    assert len(runs) == 2 * 2 * 3 and len({r.name for r in runs}) == 12
    assert {(r.config.reward.social, r.config.reward.potential_weight) for r in runs} == {
        (s, w) for s in ("base", "proxemic") for w in (1.0, 2.0)
    }
    assert {r.config.train.total_steps for r in runs} == {2_000_000}


def test_lambda_experiment_resolves_with_one_base_reference():
    runs = expand(load_experiment(EXP / "lambda_small.yaml"))
    assert len(runs) == 5 * 3 and len({r.name for r in runs}) == 15
    points = {(r.config.reward.social, r.config.reward.proxemic.lam) for r in runs}
    assert points == {("base", 15.0)} | {("proxemic", lam) for lam in (3.0, 7.5, 15.0, 30.0)}
    assert {r.config.train.total_steps for r in runs} == {2_000_000}
    assert len({r.group for r in runs}) == 5


def test_shared_runs_have_identical_configs():
    # human_models' ORCA runs and lambda_small's base / lambda-15 runs are the potential-weight
    # sweep's weight-1 runs (docs/results.md copies those folders in): their configs must agree
    pw_runs = expand(load_experiment(EXP / "potential_weight.yaml"))
    pw = {
        (r.config.reward.social, r.config.seed): r.config
        for r in pw_runs
        if r.config.reward.potential_weight == 1
    }
    hm = [r for r in expand(load_experiment(EXP / "human_models.yaml")) if r.config.env.human_model == "orca"]
    lam = [
        r for r in expand(load_experiment(EXP / "lambda_small.yaml")) if r.config.reward.proxemic.lam == 15.0
    ]
    assert len(hm) == 6 and len(lam) == 6
    for r in hm + lam:  # the same run: equal but for runtime keys (logging, threads, snapshots)
        other = pw[(r.config.reward.social, r.config.seed)]
        assert config_differences(r.config.to_dict(), other.to_dict(), ignore=RUNTIME_KEYS) == [], r.name


def test_paper_budget_reproduction_is_cpu_repro_at_1e7_steps_and_weight_2():
    repro = expand(load_experiment(EXP / "repro_1e7.yaml"))
    cpu = {r.name: r.config for r in expand(load_experiment(EXP / "cpu_repro.yaml"))}
    assert len(repro) == 4 * 3 and {r.name for r in repro} == set(cpu)
    for r in repro:
        d, ref = r.config.to_dict(), cpu[r.name].to_dict()
        assert d["train"].pop("total_steps") == 10_000_000 and ref["train"].pop("total_steps") == 1_000_000
        assert d["reward"].pop("potential_weight") == 2.0 and ref["reward"].pop("potential_weight") == 1.0
        assert d["train"].pop("snapshot_every") == 500 and ref["train"].pop("snapshot_every") == 0
        assert d == ref, r.name


def test_snapshot_curves_evaluate_every_snapshot_once_and_match_direct_evaluation(
    tmp_path, monkeypatch, capsys
):
    from multiprox.cli import main
    from multiprox.config import load_config
    from multiprox.eval.runner import LearnedPolicy, run_suite
    from multiprox.experiments.snapshots import snapshot_curves, snapshot_files
    from multiprox.mappo.trainer import train

    _real_stack()
    base = {"env.num_humans": 6, "env.time_limit": 20, "train.num_worlds": 2, "train.rollout_steps": 16}
    base.update({"train.chunk_len": 8, "train.total_steps": 160, "train.snapshot_every": 2})
    base.update(
        {"train.tensorboard": False, "train.progress_bar": False, "policy.sizes": {"hidden_size": 16}}
    )
    runs = []
    for seed in (0, 1):
        cfg = load_config(None, {**base, "seed": seed})
        runs.append(tmp_path / f"cc-base-s{seed}")
        train(cfg, runs[-1])  # 5 updates: snapshots at 2 and 4, final.pt at 5
    assert [u for u, _ in snapshot_files(runs[0])] == [2, 4, 5]
    assert (
        main(
            [
                "snapshots",
                *map(str, runs),
                "--episodes",
                "6",
                "--eval-seed",
                "7",
                "--out",
                str(tmp_path / "s.png"),
            ]
        )
        == 0
    )
    assert (tmp_path / "s.png").stat().st_size > 1000
    data = json.loads((tmp_path / "s.json").read_text())["groups"]
    assert list(data) == ["cc-base"] and data["cc-base"]["n_seeds"] == 2
    assert data["cc-base"]["env_steps"] == [64, 128, 160]
    # every point is the evaluation of that file, computed directly (per-episode returns, which
    # differ between the snapshots of a run, pin which file each cache and point belongs to)
    for i, run in enumerate(runs):
        returns = []
        for j, (_, path) in enumerate(snapshot_files(run)):
            direct = run_suite(
                load_config(run / "config.yaml"), LearnedPolicy(path), episodes=6, seed=7, record=False
            )
            cache = (
                sweep.eval_cache_path(run, 6, 7)
                if path.name == "final.pt"
                else run / "snapshots" / "eval" / f"{path.stem}-e6-s7.json"
            )
            cached = json.loads(cache.read_text())
            want = [e["return"] for e in direct["episodes"]]
            assert [e["return"] for e in cached["per_episode"]] == pytest.approx(want)
            returns.append(tuple(round(r, 9) for r in want))
            point = data["cc-base"]["runs"][run.name][j]
            assert point["file"] == str(path) and point["update"] == (2, 4, 5)[j]
            for m in ("SR", "CR", "TO", "MD", "SC_0.45"):  # NaN (no success) is stored as null
                got, want_m = point["aggregate"][m], direct["aggregate"][m]
                assert (got is None and np.isnan(want_m)) or got == pytest.approx(want_m), (run, j, m)
            assert data["cc-base"]["metrics"]["TO"]["per_seed"][i][j] == pytest.approx(
                direct["aggregate"]["TO"]
            )
        assert len(set(returns)) == 3  # three different policies
    sr = np.array(data["cc-base"]["metrics"]["SR"]["per_seed"])
    assert data["cc-base"]["metrics"]["SR"]["mean"] == pytest.approx(sr.mean(0).tolist())
    # a second call evaluates nothing (caches keyed by the files' bytes)
    monkeypatch.setattr(eval_cache, "_suite", lambda *a, **k: pytest.fail("re-evaluated a cached snapshot"))
    capsys.readouterr()
    again = snapshot_curves(runs, 6, 7, ("SR",))
    assert again["cc-base"]["metrics"]["SR"]["per_seed"] == data["cc-base"]["metrics"]["SR"]["per_seed"]
    with pytest.raises(FileNotFoundError, match="no snapshots"):
        snapshot_curves([tmp_path / "empty"], 3, 7)


def test_stability_experiment_is_repro_1e7_with_one_stabiliser_each():
    repro = {
        (r.config.reward.social, r.config.seed): r.config
        for r in expand(load_experiment(EXP / "repro_1e7.yaml"))
    }
    runs = expand(load_experiment(EXP / "stability_1e7.yaml"))
    assert len(runs) == 4
    seen = set()
    for r in runs:
        d, ref = r.config.to_dict(), repro[(r.config.reward.social, r.config.seed)].to_dict()
        knobs = (d["train"].pop("anneal_lr"), d["train"].pop("target_kl"))
        assert (ref["train"].pop("anneal_lr"), ref["train"].pop("target_kl")) == (False, None)
        assert knobs in {(True, None), (False, 0.02)}, r.name
        seen.add((r.config.reward.social, knobs))
        assert d == ref, r.name
    assert len(seen) == 4


def test_fake_curves_against_a_reference_band_over_a_key_inside_a_zip_group(tmp_path, fake):
    # the lambda-sweep layout: a zip group pairs the reward with its parameter, the base runs are
    # the reference band and the curve runs' parameter (here env.num_humans) is the x axis; the
    # base shares its parameter value with a curve point (as lambda 15 does) and stays out of it
    p = write_exp(
        tmp_path,
        grid={"reward": {"reward.social": ["base", "proxemic", "proxemic"], "env.num_humans": [2, 2, 6]}},
        seeds=[0, 1],
        output={"dir": str(tmp_path / "sweep"), "name": "{reward.social}-h{env.num_humans}"},
        figure={
            "kind": "curves",
            "x": "env.num_humans",
            "reference": {"reward.social": "base"},
            "metrics": ["SR", "MD"],
        },
    )
    assert main_sweep([str(p)]) == 0
    res = json.loads((tmp_path / "sweep" / "results.json").read_text())
    fig = res["figures"]["figures/curves.png"]
    assert fig["x"] == [2, 6]
    assert set(fig["metrics"]["SR"]) == {"R_p", "Base"}
    assert fig["metrics"]["SR"]["R_p"]["mean"] == pytest.approx([0.62, 0.66])
    assert fig["metrics"]["SR"]["Base"]["mean"] == pytest.approx([0.52, 0.52])  # flat
    assert fig["metrics"]["MD"]["Base"]["std"] == pytest.approx([0.05, 0.05])
    assert (tmp_path / "sweep" / "figures" / "curves.png").stat().st_size > 1000


def test_fake_table_rows_of_a_lambda_zip_are_named_by_their_lambda(tmp_path, fake):
    # the lambda_small layout: the zip names the reward and its lambda; the table once labelled
    # every lambda "proxemic" (the axis holds reward.social, an identity key)
    p = write_exp(
        tmp_path,
        grid={
            "reward": {
                "reward.social": ["base", "proxemic", "proxemic"],
                "reward.proxemic.lam": [15.0, 3.0, 15.0],
            }
        },
        output={"dir": str(tmp_path / "sweep"), "name": "{reward.social}-lam{reward.proxemic.lam}"},
    )
    assert main_sweep([str(p)]) == 0
    res = json.loads((tmp_path / "sweep" / "results.json").read_text())
    assert [(r["reward"], r.get("variant")) for r in res["rows"]] == [
        ("base", None),  # base reads no lambda: no label
        ("proxemic", "lam=3"),
        ("proxemic", "lam=15"),
    ]
    body = [
        line for line in (tmp_path / "sweep" / "table.md").read_text().splitlines() if line.startswith("| ")
    ]
    assert [line.split(" | ")[2] for line in body[1:]] == ["Base", "R_p [lam=3]", "R_p [lam=15]"]


@pytest.mark.parametrize(
    "figure, match",
    [
        ({"kind": "curves", "x": "env.num_humans", "reference": {"reward.nope": 1}}, "not a grid key"),
        (
            {"kind": "curves", "x": "env.num_humans", "reference": {"reward.social": "velocity"}},
            "no grid point",
        ),
        ({"kind": "curves", "x": "env.num_humans", "reference": ["base"]}, "must be a mapping"),
        ({"kind": "curves", "x": "env.num_humans"}, "figure.x"),  # an inner key needs a reference
    ],
)
def test_reference_band_errors_name_the_problem(tmp_path, figure, match):
    p = write_exp(
        tmp_path,
        grid={"reward": {"reward.social": ["base", "proxemic"], "env.num_humans": [4, 2]}},
        figure=figure,
    )
    with pytest.raises(ExperimentError, match=match):
        load_experiment(str(p))


def test_fake_outputs_include_runs_another_process_finished_meanwhile(tmp_path, fake, monkeypatch):
    # two sweep processes share a folder with different --only: the one that ends last tabulates
    # what the other finished after it started (here the second process runs inside the first's
    # training of base-s0)
    p = write_exp(tmp_path)

    def train(cfg, out_dir, resume=False):
        res = fake.train(cfg, out_dir, resume)
        if Path(out_dir).name == "base-s0":
            assert main_sweep([str(p), "--only", "prox"]) == 0
        return res

    monkeypatch.setattr(sweep, "_trainer", lambda: train)
    assert main_sweep([str(p), "--only", "base"]) == 0
    res = json.loads((tmp_path / "sweep" / "results.json").read_text())
    assert [r["group"] for r in res["rows"]] == ["base", "proxemic"]
    assert res["missing"] == []
    assert _manifest(tmp_path / "sweep")["runs"]["proxemic-s0"]["status"] == "done"
