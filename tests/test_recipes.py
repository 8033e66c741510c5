"""benchmarks/recipes.py: a tiny-budget run of two recipes writes strict JSON with a curve, a recipe
whose library is missing is a one-line skip, and the table / figure modes read the JSON."""

import importlib.util
import json
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load_recipes():
    spec = importlib.util.spec_from_file_location("bench_recipes", ROOT / "benchmarks" / "recipes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


recipes = load_recipes()


def strict_json(path):
    def no_nan(const):
        raise ValueError(f"non-standard JSON constant {const}")

    return json.loads(Path(path).read_text(), parse_constant=no_nan)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("recipes")
    # in this process (the subprocess route is what the real runs use); one iteration each
    rc = recipes.main(
        ["--task", "a", "--recipes", "cleanrl_ppo,multiprox_train", "--budget", "2048"]
        + ["--seeds", "3", "--in-process", "--out", str(out)]
    )
    assert rc == 0
    return out


def test_tiny_run_writes_strict_json_with_a_curve(tiny_run):
    data = strict_json(recipes.results_path(tiny_run, "a"))
    assert data["task"] == "a" and data["task_config"]["robots"] == 2 and data["skipped"] == []
    assert [r["recipe"] for r in data["runs"]] == ["cleanrl_ppo", "multiprox_train"]
    for r in data["runs"]:
        assert r["seed"] == 3 and r["robots"] == 2 and r["budget_env_steps"] == 1024
        assert r["curve"], r["recipe"]
        last = r["curve"][-1]
        assert r["env_steps"] == last["env_steps"] > 0 and r["robot_steps"] == 2 * r["env_steps"]
        for p in r["curve"]:
            assert set(p) >= {"env_steps", "robot_steps", "episodes", "success_rate", "collision_rate"}
            assert p["robot_steps"] == 2 * p["env_steps"]
            if p["episodes"]:
                assert 0 <= p["success_rate"] <= 1 and 0 <= p["collision_rate"] <= 1
                assert math.isfinite(p["mean_return"])
        assert r["wall_s"] > 0 and r["robot_steps_per_s"] > 0 and r["peak_rss_mib"] > 10
        assert len(r["loadavg_start"]) == 3 and r["final"]["iterations"] >= 1
        assert r["command"].startswith("python benchmarks/recipes.py --task a --recipes ")
    cleanrl = data["runs"][0]
    assert cleanrl["env_steps"] == 1024 and cleanrl["curve"][0]["episodes"] > 0  # 8 worlds x 2 robots x 128
    assert data["runs"][1]["curve"][0]["acting_robot_steps"] > 0


def test_a_rerun_replaces_its_entry_and_table_and_plot_read_the_json(tiny_run, capsys, tmp_path):
    path = recipes.results_path(tiny_run, "a")
    before = strict_json(path)
    run = dict(before["runs"][0], wall_s=1.0)
    recipes.record(path, "a", run=run)
    after = strict_json(path)
    assert len(after["runs"]) == 2 and after["runs"][0]["wall_s"] == 1.0
    assert recipes.main(["--table", "--out", str(tiny_run)]) == 0
    out = capsys.readouterr().out
    assert "| cleanrl_ppo | 3 | 1,024 / 2,048 |" in out and "| multiprox_train | 3 |" in out
    png = tmp_path / "recipes.png"
    assert recipes.main(["--plot", str(png), "--out", str(tiny_run)]) == 0
    assert png.stat().st_size > 10_000


def test_missing_library_is_a_one_line_skip(monkeypatch, capsys, tmp_path):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        recipes.importlib.util,
        "find_spec",
        lambda name, *a: None if name == "stable_baselines3" else real(name, *a),
    )
    assert recipes.main(["--task", "b", "--recipes", "sb3_ppo", "--out", str(tmp_path), "--in-process"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "skip sb3_ppo: stable_baselines3 not installed" and len(lines) == 2  # + "wrote ..."
    data = strict_json(recipes.results_path(tmp_path, "b"))
    assert data["runs"] == [] and data["skipped"] == [
        {"recipe": "sb3_ppo", "reason": "stable_baselines3 not installed"}
    ]


def test_final_stats_covers_the_last_iterations_with_enough_episodes():
    curve = [
        {"episodes": 100, "success_rate": 0.0, "collision_rate": 1.0, "mean_return": -10.0},
        {"episodes": 0, "success_rate": None, "collision_rate": None, "mean_return": None},
        {"episodes": 150, "success_rate": 0.6, "collision_rate": 0.2, "mean_return": 4.0},
        {"episodes": 50, "success_rate": 1.0, "collision_rate": 0.0, "mean_return": 10.0},
    ]
    f = recipes.final_stats(curve, last=200)
    assert f["episodes"] == 200 and f["iterations"] == 2
    assert f["success_rate"] == pytest.approx((150 * 0.6 + 50) / 200)
    f = recipes.final_stats(curve, last=1000)  # fewer ended: all of them
    assert f["episodes"] == 300 and f["iterations"] == 4
    assert math.isnan(recipes.final_stats([], last=10)["success_rate"])
