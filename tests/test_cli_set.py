"""One grammar for ``--set`` in every command: one or several ``KEY=VALUE`` after one flag, and
the flag repeatable. Each command's library call is replaced by a stand-in that records the
config it was given, so nothing trains or evaluates."""

from __future__ import annotations

import pytest

from multiprox.cli import main
from multiprox.config import CONFIG_DIR

# three overrides: two after one --set, one after a second --set
SET = ["--set", "env.num_humans=3", "env.time_limit=77", "--set", "seed=11"]


class Stop(Exception):
    """Raised by a stand-in once it has what the test needs."""


def _check(cfg):
    assert (cfg.env.num_humans, cfg.env.time_limit, cfg.seed) == (3, 77, 11)


def test_train(tmp_path, monkeypatch):
    import multiprox.mappo.trainer as trainer

    seen = []

    def fake_train(cfg, out, resume=False, max_updates=None):
        seen.append(cfg)
        return {"updates": 0}

    monkeypatch.setattr(trainer, "train", fake_train)
    cfg = str(CONFIG_DIR / "quickstart.yaml")
    assert main(["train", cfg, "--out", str(tmp_path / "r"), *SET]) == 0
    assert main(["train", cfg, *SET, "--out", str(tmp_path / "r2")]) == 0  # options after --set
    assert len(seen) == 2
    for c in seen:
        _check(c)


def test_eval_reads_every_item_after_set_as_an_override(tmp_path, monkeypatch, capsys):
    import multiprox.eval.runner as runner

    seen = []

    def fake_evaluate(models, *a, **k):
        seen.extend(models)
        return [], "table"

    monkeypatch.setattr(runner, "evaluate", fake_evaluate)
    args = ["eval", "--policy", "straight", "--config", "circle_crossing", "--out", str(tmp_path / "e")]
    assert main([*args, *SET]) == 0
    assert len(seen) == 1
    _check(seen[0][1])
    # the second item is an override (a bad key is named), not a run folder
    assert main([*args, "--set", "env.num_humans=3", "env.no_such_key=1"]) == 2
    err = capsys.readouterr().err
    assert "no_such_key" in err and "not found" not in err and len(err.strip().splitlines()) == 1


def test_sweep(tmp_path, monkeypatch):
    import multiprox.experiments.driver as driver

    seen = []

    def fake_dry_run(plan):
        seen.append(plan)
        return 0

    monkeypatch.setattr(driver, "dry_run", fake_dry_run)
    exp = str(CONFIG_DIR / "experiments" / "potential_weight.yaml")
    argv = ["sweep", exp, "--out", str(tmp_path / "s"), "--dry-run"]
    assert main([*argv, "--set", "train.lr=0.01", "train.log_every=5", "--set", "train.clip=0.1"]) == 0
    (plan,) = seen
    for r in plan.runs:
        t = r.config.train
        assert (t.lr, t.log_every, t.clip) == (0.01, 5, 0.1)


def test_snapshots(tmp_path, monkeypatch):
    import multiprox.eval.plots as plots
    import multiprox.experiments.snapshots as snapshots

    seen = []

    def fake_curves(runs, episodes, seed, metrics, device, progress, overrides):
        seen.append(overrides)
        return {}

    monkeypatch.setattr(snapshots, "snapshot_curves", fake_curves)
    monkeypatch.setattr(plots, "plot_snapshot_curves", lambda *a, **k: None)
    out = tmp_path / "snap.png"
    argv = ["snapshots", str(tmp_path), "--out", str(out), "--set", "env.human_model=mixed"]
    assert main([*argv, "eval.episodes=3", "--set", "env.sensing.fov_angle=3.0"]) == 0
    assert seen == [{"env.human_model": "mixed", "eval.episodes": 3, "env.sensing.fov_angle": 3.0}]
    assert '"overrides"' in out.with_suffix(".json").read_text()


def test_snapshots_refuses_shape_overrides(tmp_path, capsys):
    from multiprox.experiments.snapshots import evaluate_snapshots

    with pytest.raises(Exception, match="env.num_humans"):
        evaluate_snapshots(tmp_path, 2, 0, overrides={"env.num_humans": 3})


def test_quickstart(tmp_path, monkeypatch):
    import multiprox.experiments.quickstart as qs

    seen = []

    def fake_train(cfg, out, resume=False):
        seen.append(cfg)
        raise Stop

    monkeypatch.setattr(qs, "train", fake_train)
    monkeypatch.setattr(qs, "evaluate", lambda *a, **k: pytest.fail("evaluated"))
    with pytest.raises(Stop):
        main(["quickstart", "--out", str(tmp_path / "q"), *SET, "--steps", "64"])
    (cfg,) = seen
    _check(cfg)
    assert cfg.train.total_steps == 64


def test_render(tmp_path, monkeypatch):
    import multiprox.eval.scene as scene

    seen = []

    def fake_world(cfg, num_worlds=1):
        seen.append(cfg)
        raise Stop

    monkeypatch.setattr(scene, "World", fake_world)
    with pytest.raises(Stop):
        main(["render", *SET, "--out", str(tmp_path / "x.png")])
    _check(seen[0])


def test_the_usage_lists_every_command_once():
    from multiprox.cli import COMMANDS, _usage

    text = _usage()
    for name in COMMANDS:
        assert f"\n  {name} " in text
    assert "{" + ",".join(COMMANDS) + "}" in text
