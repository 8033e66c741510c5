"""Evaluation suites end to end: reference policies, the fixed episode set, the eval command."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from multiprox.config import load_config
from multiprox.cli import main_eval
from multiprox.eval.runner import OrcaPolicy, StraightPolicy, crowd_label, model_label, run_suite


def test_straight_policy_in_an_empty_world_succeeds_on_the_straight_line():
    cfg = load_config(None, {"env.num_humans": 0})
    out = run_suite(cfg, StraightPolicy(), episodes=6, seed=3)
    agg = out["aggregate"]
    assert agg["SR"] == 1.0
    for ep, tr in zip(out["episodes"], out["trajectories"]):
        start, goal = tr["robot_xy"][0], tr["goal"]
        # a straight line, stopping inside the goal radius
        straight = np.linalg.norm(goal - start) - np.linalg.norm(goal - tr["robot_xy"][-1])
        assert ep["TL"] == pytest.approx(straight, abs=1e-9)
        assert np.linalg.norm(goal - tr["robot_xy"][-1]) < 0.3
        # return: the progress terms telescope to d_goal(0) - d_goal(T-1); the arrival step pays
        # the success reward instead of its progress
        progress = np.linalg.norm(goal - start) - np.linalg.norm(goal - tr["robot_xy"][-2])
        assert ep["return"] == pytest.approx(progress + 10.0, abs=1e-9)


def test_episode_set_is_fixed_and_prefix_consistent():
    cfg = load_config(None, {"env.num_humans": 5})
    a = run_suite(cfg, StraightPolicy(), episodes=8, seed=11)
    b = run_suite(cfg, StraightPolicy(), episodes=4, seed=11)
    for ea, eb in zip(a["trajectories"][:4], b["trajectories"]):
        np.testing.assert_array_equal(ea["robot_xy"], eb["robot_xy"])
        np.testing.assert_array_equal(ea["human_xy"], eb["human_xy"])
    c = run_suite(cfg, StraightPolicy(), episodes=4, seed=12)
    assert not np.array_equal(c["trajectories"][0]["human_xy"][0], b["trajectories"][0]["human_xy"][0])


def test_orca_robot_avoids_better_than_straight():
    cfg = load_config(None, {"env.num_humans": 10})
    s = run_suite(cfg, StraightPolicy(), episodes=40, seed=0, record=False)["aggregate"]
    o = run_suite(cfg, OrcaPolicy(), episodes=40, seed=0, record=False)["aggregate"]
    assert o["CR"] < s["CR"]


def test_multi_robot_suite_counts_robot_episodes():
    cfg = load_config(None, {"env.num_humans": 3, "env.num_robots": 3})
    out = run_suite(cfg, OrcaPolicy(), episodes=4, seed=0, record=False)
    assert len(out["episodes"]) == 12
    assert out["aggregate"]["n_episodes"] == 12


def test_multi_robot_recording_is_one_world_with_every_robot():
    """A recorded episode of K robots is one world: every robot's path (a finished robot stays
    where it ended), its own goal and outcome, the humans until the last robot finished."""
    cfg = load_config(None, {"env.num_humans": 4, "env.num_robots": 3})
    out = run_suite(cfg, StraightPolicy(), episodes=3, seed=5)
    assert len(out["trajectories"]) == 3 and len(out["episodes"]) == 9
    for b, tr in enumerate(out["trajectories"]):
        rows = [e for e in out["episodes"] if e["episode"] == b]
        names = [e["outcome"] for e in sorted(rows, key=lambda e: e["robot"])]
        assert tr["robot_outcomes"] == names
        assert tr["outcome"] == next((n for n in names if n != "success"), "success")
        xy = tr["robot_xy"]
        assert xy.shape[1:] == (3, 2) and tr["goal"].shape == (3, 2) and tr["robot_radius"].shape == (3,)
        assert tr["human_xy"].shape[0] == xy.shape[0] and tr["detected"].shape == (xy.shape[0], 4)
        for k, e in enumerate(sorted(rows, key=lambda e: e["robot"])):
            path = xy[:, k]
            steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
            assert np.sum(steps) == pytest.approx(e["TL"], abs=1e-9)  # its own path length
            moved = np.flatnonzero(steps > 0)
            assert (moved.max() + 1 if moved.size else 0) <= xy.shape[0] - 1
            if e["outcome"] == "success":
                assert np.linalg.norm(tr["goal"][k] - path[-1]) < 0.3  # stays at its goal
        assert xy.shape[0] - 1 == max(round(e["TT"] / tr["dt"]) for e in rows)


def test_eval_command_writes_tables(tmp_path, capsys):
    out = tmp_path / "ev"
    rc = main_eval(
        [
            "--policy",
            "straight",
            "--policy",
            "orca",
            "--episodes",
            "4",
            "--out",
            str(out),
            "--set",
            "env.num_humans=4",
        ]
    )
    assert rc == 0
    for f in ("results.json", "table.csv", "table.md", "table.tex"):
        assert (out / f).exists(), f
    res = json.loads((out / "results.json").read_text())
    assert {(r["scenario"], r["method"]) for r in res["runs"]} == {
        (sc, m) for sc in ("circle_crossing", "corridor") for m in ("straight", "orca")
    }
    for r in res["runs"]:
        assert r["collision_summary"]["n"] == r["aggregate"]["n_collision"] == len(r["collisions"])
    printed = capsys.readouterr().out
    assert "Corridor" in printed and "orca" in printed
    n_straight = sum(r["collision_summary"]["n"] for r in res["runs"] if r["method"] == "straight")
    assert n_straight > 0 and "Collisions (the last step" in printed
    assert "| straight (circle_crossing) |" in printed or "| straight (corridor) |" in printed
    # the paired table: per scenario, both models over the episodes both succeeded in
    assert sorted(g["scenario"] for g in res["common_success"]) == ["circle_crossing", "corridor"]
    assert {model_label(r) for r in res["runs"]} == {"straight", "orca"}
    for g in res["common_success"]:
        runs = {model_label(r): r for r in res["runs"] if r["scenario"] == g["scenario"]}
        assert set(g["models"]) == set(runs) and g["n_episodes"] == 4
        wins = [{e["episode"] for e in r["episodes"] if e["outcome"] == "success"} for r in runs.values()]
        assert [c[0] for c in g["common"]] == sorted(set.intersection(*wins)) and g["n_common"] == len(
            g["common"]
        )
        for name, m in g["models"].items():
            mds = [e["MD"] for e in runs[name]["episodes"] if e["episode"] in set.intersection(*wins)]
            assert m["n_MD"] == len(mds) and (not mds or m["MD"] == pytest.approx(np.mean(mds)))
        assert f"Over the {g['n_common']} of 4 episodes every model succeeded in ({g['scenario']};" in printed


def test_eval_of_a_trained_checkpoint(tmp_path):
    from multiprox.mappo.trainer import train

    cfg = load_config(
        None,
        {
            "env.num_humans": 2,
            "train.total_steps": 64,
            "train.num_worlds": 2,
            "train.rollout_steps": 16,
            "train.chunk_len": 8,
            "train.progress_bar": False,
            "train.tensorboard": False,
            "reward.social": "proxemic",
        },
    )
    run = tmp_path / "run"
    train(cfg, str(run))
    out = tmp_path / "ev"
    assert main_eval([str(run), "--episodes", "3", "--out", str(out), "--figures"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["runs"][0]["method"] == "attngraph" and res["runs"][0]["reward"] == "proxemic"
    from PIL import Image

    with Image.open(out / "trajectories_circle_crossing.png") as im:
        assert im.format == "PNG" and min(im.size) > 100
        assert np.asarray(im.convert("L")).std() > 1.0  # a picture, not a blank canvas
    with Image.open(out / "episode_circle_crossing.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames > 3  # an animation of the episode


def test_eval_of_a_trained_run_against_another_crowd(tmp_path, capsys):
    from multiprox.cli import main
    from multiprox.mappo.trainer import train

    cfg = load_config(
        None,
        {
            "env.num_humans": 2,
            "train.total_steps": 32,
            "train.num_worlds": 2,
            "train.rollout_steps": 16,
            "train.chunk_len": 8,
            "train.progress_bar": False,
            "train.tensorboard": False,
        },
    )
    run = tmp_path / "run"
    train(cfg, str(run))
    out = tmp_path / "ev_sf"
    assert (
        main_eval(
            [
                str(run),
                "--episodes",
                "2",
                "--out",
                str(out),
                "--set",
                "env.human_model=social_force",
                "--set",
                "env.robots.visible_to_humans=true",
            ]
        )
        == 0
    )
    res = json.loads((out / "results.json").read_text())
    r = res["runs"][0]
    assert r["trained_crowd"] == "orca, blind to robots"
    assert r["crowd"] == "social_force, sees robots"
    assert r["env_overrides"] == {"env.human_model": "social_force", "env.robots.visible_to_humans": True}
    assert res["crowds"] == ["social_force, sees robots"]
    assert res["rows"][0]["method"] == "attngraph [trained: orca, blind to robots]"
    printed = capsys.readouterr().out
    assert "crowd: social_force, sees robots" in printed and "[trained: orca, blind to robots]" in printed
    # its own crowd: a plain row
    out2 = tmp_path / "ev_orca"
    assert main_eval([str(run), "--episodes", "2", "--out", str(out2), "--set", "env.human_model=mixed"]) == 0
    res2 = json.loads((out2 / "results.json").read_text())
    assert res2["runs"][0]["crowd"] == "mixed 0.5 social_force, blind to robots"
    capsys.readouterr()
    # shape-changing and non-env keys: one-line errors
    for key, msg in (
        ("env.num_humans=4", "observation and action shapes"),
        ("env.num_robots=2", "observation and action shapes"),
        ("reward.social=proxemic", "takes env.* overrides"),
    ):
        assert main(["eval", str(run), "--episodes", "2", "--out", str(tmp_path / "x"), "--set", key]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and msg in err and key.split("=")[0] in err, err


def test_eval_missing_run_is_a_clear_error(tmp_path):
    from multiprox.mappo.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match=r"run folder or checkpoint not found: .*nope"):
        main_eval([str(tmp_path / "nope"), "--episodes", "2"])


def test_suite_ttc_uses_the_configured_horizon():
    from multiprox.config import ConfigError

    assert load_config(None).eval.ttc_horizon == 3.0
    with pytest.raises(ConfigError, match="eval.ttc_horizon"):
        load_config(None, {"eval.ttc_horizon": -1.0})
    runs = {}
    for h in (None, 3.0, 5.0):
        cfg = load_config(None, {"env.num_humans": 5, "eval.ttc_horizon": h})
        out = run_suite(cfg, OrcaPolicy(), episodes=10, seed=0, record=False)
        runs[h] = np.array([e["TTC"] for e in out["episodes"]], dtype=float)
    # without a horizon one near-parallel pass gives a TTC of tens of seconds
    assert np.nanmax(runs[None]) > 20.0
    for h in (3.0, 5.0):
        v = runs[h]
        assert np.all(v[np.isfinite(v)] <= h)
        # a capped value is the mean over fewer, smaller steps: never above the uncapped one
        both = np.isfinite(runs[h])
        assert np.all(np.isfinite(runs[None][both])) and np.all(runs[h][both] <= runs[None][both] + 1e-12)
    assert np.isfinite(runs[None]).sum() > np.isfinite(runs[5.0]).sum() > np.isfinite(runs[3.0]).sum()


def test_crowd_label_names_model_visibility_and_goal_changes():
    assert crowd_label(load_config(None)) == "orca, blind to robots"
    cfg = load_config(None, {"env.human_model": "mixed", "env.humans.social_force_fraction": 0.25,
                             "env.robots.visible_to_humans": True})  # fmt: skip
    assert crowd_label(cfg) == "mixed 0.25 social_force, sees robots"
    cfg = load_config(None, {"env.humans.random_goal_change.enabled": True,
                             "env.humans.random_goal_change.period": 2.5})  # fmt: skip
    assert crowd_label(cfg) == "orca, blind to robots, goal changes p0.5/2.5s"


def test_suite_collision_anatomy_matches_the_worlds_collisions():
    # the straight policy heads for its goal at full speed: every collision is with a human
    # (one robot, no walls), found along the world's last step, and the robot's recorded heading
    # is the direction to its goal
    from multiprox.eval.metrics import collision_anatomy

    cfg = load_config(None, {"env.num_humans": 15})
    out = run_suite(cfg, StraightPolicy(), episodes=30, seed=5)
    cols = out["collisions"]
    assert len(cols) == out["aggregate"]["n_collision"] >= 5
    by_ep = {e["episode"]: e for e in out["episodes"]}
    for c in cols:
        assert by_ep[c["episode"]]["outcome"] == "collision"
        assert c["human"] >= 0 and c["detected"] is True  # 360 degrees, 5 m
        tr = out["trajectories"][c["episode"]]
        start, goal = tr["robot_xy"][0], tr["goal"]
        th = np.arctan2(goal[1] - start[1], goal[0] - start[0])
        n = len(tr["robot_xy"])
        ref = collision_anatomy(
            tr["robot_xy"],
            tr["human_xy"],
            np.full(n, th),
            tr["detected"],
            dt=tr["dt"],
            human_radius=tr["human_radius"],
        )
        assert ref["human"] == c["human"]
        assert c["bearing"] == pytest.approx(ref["bearing"], abs=1e-6)
        assert abs(c["robot_closing"]) <= c["robot_speed"] + 1e-9 <= cfg.env.robots.v_pref + 2e-9
    assert {e["outcome"] for e in out["episodes"] if e["episode"] not in {c["episode"] for c in cols}} <= {
        "success",
        "timeout",
    }


def _res(
    reward, seed, outcomes_md, crowd="orca, blind to robots", learned=True, je=float("nan"), env="env-a"
):
    """A fabricated evaluate() result: per-episode outcome and MD, JE ``je``, TT 10 + episode."""
    nan = float("nan")
    eps = [
        {"episode": i, "robot": 0, "outcome": o, "MD": md, "TT": 10.0 + i, "TL": nan, "SC_0.25": nan,
         "SC_0.45": nan, "TTC": nan, "JE": je}
        for i, (o, md) in enumerate(outcomes_md)
    ]  # fmt: skip
    r = {"scenario": "circle_crossing", "method": "attngraph", "reward": reward,
         "run": f"runs/{reward}-s{seed}", "seed": seed, "crowd": crowd, "episodes": eps,
         "trained_crowd": crowd, "trained_scenario": "circle_crossing", "env_signature": env}  # fmt: skip
    if learned:
        r["learned"] = True
    return r


def test_paired_by_seed_pairs_each_run_with_the_reference_of_its_seed():
    from multiprox.eval.runner import PairingError, paired_by_seed, paired_markdown

    S, C = "success", "collision"
    results = [
        # seed 1 listed first: pairing goes by seed, not by order
        _res("proxemic", 1, [(S, 0.9), (S, 0.5), (C, 0.0)]),  # JE NaN: seed 1 has no JE pair
        _res("base", 0, [(S, 0.2), (S, 0.4), (C, 0.0)], je=3.0),
        _res("base", 1, [(S, 0.3), (C, 0.0), (S, 0.1)], je=5.0),
        _res("proxemic", 0, [(S, 0.6), (C, 0.0), (S, 0.8)], je=4.0),
        _res("proxemic", 2, [(S, 1.0), (S, 1.0), (S, 1.0)]),  # no base run of seed 2: left out
        _res("proxemic", 0, [(S, 5.0)] * 3, crowd="social_force, blind to robots"),  # no base on this crowd
        _res("-", 0, [(S, 7.0)] * 3, learned=False),  # a reference policy: never paired
        _res("base", 1, [(S, 7.0)] * 3, learned=False),  # not even when it carries the reward's name
        _res("proxemic", 1, [(S, 6.0)] * 3, env="env-b"),  # another environment (e.g. more humans)
        {**_res("proxemic", 1, [(S, 6.0)] * 3), "trained_crowd": "social_force, blind to robots"},
        {**_res("proxemic", 1, [(S, 6.0)] * 3), "trained_scenario": "corridor"},
    ]
    for i, r in enumerate(results[-3:]):
        r["run"] = f"runs/elsewhere{i}-s1"
    (g,) = paired_by_seed(results, "base")
    assert (g["reward"], g["against"], g["n_seeds"]) == ("proxemic", "base", 2)
    # seed 0: common {0} -> base 0.2, R_p 0.6 (delta 0.4); seed 1: common {0} -> 0.3, 0.9 (0.6)
    assert [p["seed"] for p in g["pairs"]] == [1, 0] and g["n_common"] == [1, 1]
    assert [p["reference_run"] for p in g["pairs"]] == ["runs/base-s1", "runs/base-s0"]
    md = g["summary"]["MD"]
    assert md["reference"] == pytest.approx(0.25) and md["model"] == pytest.approx(0.75)
    assert md["delta"] == pytest.approx(0.5) and md["delta_std"] == pytest.approx(0.1) and md["n_seeds"] == 2
    assert g["summary"]["TT"]["delta"] == pytest.approx(0.0)  # the same episode, the same TT
    je = g["summary"]["JE"]  # only seed 0 has both values: 3 -> 4
    assert (je["reference"], je["model"], je["delta"], je["delta_std"], je["n_seeds"]) == (
        3.0,
        4.0,
        1.0,
        0.0,
        1,
    )
    assert math.isnan(g["summary"]["TTC"]["delta"]) and g["summary"]["TTC"]["n_seeds"] == 0
    assert g["group"] == "proxemic"
    text = paired_markdown([g])
    assert "| circle_crossing | attngraph | proxemic | 2 | 1, 1 |" in text
    assert "0.25 → 0.75 (+0.50 ± 0.10)" in text
    # each seed's differences with bootstrap intervals over episodes, and the stated test
    b = g["pairs"][1]["bootstrap"]  # seed 0: SR 2/3 -> 2/3, MD on episode 0: 0.2 -> 0.6
    assert b["SR"]["delta"] == pytest.approx(0.0) and b["MD"]["delta"] == pytest.approx(0.4)
    assert (b["MD"]["lo"], b["MD"]["hi"], b["MD"]["n"]) == pytest.approx((0.4, 0.4, 1))
    assert "| proxemic | 0 | +0.00 [" in text and "| +0.40 [+0.40, +0.40]* |" in text
    assert "| proxemic | all | +0/2, -0/2 | +0/2, -0/2 | +2/2, -0/2 |" in text
    # two configurations of one reward (a lambda sweep's runs) stay two rows
    lam = [_res("proxemic", 0, [(S, 0.5)] * 3), _res("proxemic", 0, [(S, 0.9)] * 3)]
    lam[0]["run"], lam[1]["run"] = "sweep/runs/cc-proxemic-lam3-s0", "sweep/runs/cc-proxemic-lam15-s0"
    rows = paired_by_seed([results[1], *lam], "base")
    assert [(r["group"], r["summary"]["MD"]["model"]) for r in rows] == [
        ("cc-proxemic-lam3", 0.5),
        ("cc-proxemic-lam15", 0.9),
    ]
    with pytest.raises(PairingError, match="two 'base' runs with seed 0"):
        paired_by_seed([*results, {**_res("base", 0, [(S, 0.0)] * 3), "run": "other/base-x-s0"}], "base")
    with pytest.raises(PairingError, match="same configuration and seed .0. evaluated twice"):
        paired_by_seed([*results, {**results[3], "run": "runs/proxemic-s0/final.pt"}], "base")
    # a metric with fewer paired seeds than the row says so (JE: seed 0 only), the others not
    assert "3.00 → 4.00 (+1.00 ± 0.00) [1 seeds] |" in text and "0.25 → 0.75 (+0.50 ± 0.10) |" in text
    assert paired_by_seed(results, "distance") == [] and paired_by_seed(results, "-") == []


def _tiny_run(root, social, name=None, **overrides):
    from multiprox.mappo.trainer import train

    cfg = load_config(
        None,
        {"env.num_humans": 2, "train.total_steps": 32, "train.num_worlds": 2, "train.rollout_steps": 16,
         "train.chunk_len": 8, "train.progress_bar": False, "train.tensorboard": False,
         "reward.social": social, **overrides},
    )  # fmt: skip
    run = root / (name or social)
    train(cfg, str(run))
    return run


@pytest.fixture(scope="module")
def trained_proxemic_run(tmp_path_factory):
    return _tiny_run(tmp_path_factory.mktemp("paired"), "proxemic")


def test_run_names_of_folders_checkpoints_and_zoo_entries():
    from multiprox.eval.runner import run_name

    assert run_name("results/x/runs/cc-proxemic-s1/") == "cc-proxemic-s1"
    assert run_name("results/x/runs/cc-proxemic-s1/final.pt") == "cc-proxemic-s1"
    assert run_name("results/x/runs/cc-proxemic-s1/snapshots/update_000500.pt") == "cc-proxemic-s1"
    assert run_name("zoo:attngraph-small-rp-cc15-1e7") == "zoo:attngraph-small-rp-cc15-1e7"
    assert run_name(".") == Path.cwd().name


def test_eval_of_one_policy_in_two_robot_counts_keeps_them_apart(tmp_path, capsys):
    # the same scenario with 1 and 2 robots: different episode sets, never one common-success table
    cc2 = tmp_path / "cc2.yaml"
    cc2.write_text("env:\n  scenario: circle_crossing\n  num_robots: 2\n  num_humans: 3\n")
    cc1 = tmp_path / "cc1.yaml"
    cc1.write_text("env:\n  scenario: circle_crossing\n  num_robots: 1\n  num_humans: 3\n")
    out = tmp_path / "ev"
    argv = ["--policy", "straight", "--policy", "orca", "--config", str(cc1), "--config", str(cc2)]
    assert main_eval([*argv, "--episodes", "2", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert len(res["common_success"]) == 2  # straight vs orca, once per robot count
    assert sorted(g["n_episodes"] for g in res["common_success"]) == [2, 4]
    # and four rows, not two rows of two "seeds"
    rows = sorted((r["method"], r.get("variant"), r["n_seeds"]) for r in res["rows"])
    assert rows == [("orca", "num_robots=1", 1), ("orca", "num_robots=2", 1),
                    ("straight", "num_robots=1", 1), ("straight", "num_robots=2", 1)]  # fmt: skip


def test_eval_paired_against_base_end_to_end(tmp_path):
    # two shipped policies of the same training seed (0), trained well enough to succeed
    out = tmp_path / "ev"
    rp, base = "zoo:attngraph-small-rp-cc15-1e7", "zoo:attngraph-small-base-cc15-1e7"
    assert main_eval([rp, base, "--episodes", "12", "--out", str(out), "--paired-against", "base"]) == 0
    res = json.loads((out / "results.json").read_text())
    (g,) = res["paired"]
    assert (g["reward"], g["against"], g["n_seeds"]) == ("proxemic", "base", 1)
    runs = {r["reward"]: r for r in res["runs"]}
    wins = [
        {e["episode"] for e in runs[k]["episodes"] if e["outcome"] == "success"} for k in ("base", "proxemic")
    ]
    common = wins[0] & wins[1]
    assert g["n_common"] == [len(common)] and len(common) >= 3
    assert {r["checkpoint"] for r in res["runs"]} == {"final"}  # zoo entries are final weights
    for who, key in (("base", "reference"), ("proxemic", "model")):
        for m in ("TT", "MD"):
            vals = [e[m] for e in runs[who]["episodes"] if e["episode"] in common]
            assert g["pairs"][0][key][f"n_{m}"] == len(vals)
            assert g["summary"][m][key] == pytest.approx(np.mean(vals))
    assert g["summary"]["MD"]["delta"] == pytest.approx(
        g["summary"]["MD"]["model"] - g["summary"]["MD"]["reference"]
    )
    table = (out / "table.md").read_text()  # the file holds the printed extra tables too
    assert "Paired against base" in table and "every model succeeded in" in table


def test_eval_paired_against_refuses_a_missing_reference_before_evaluating(trained_proxemic_run, capsys):
    from multiprox.cli import main

    capsys.readouterr()
    assert main(["eval", str(trained_proxemic_run), "--paired-against", "base", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--paired-against: nothing to pair against 'base'" in err
    assert "learned rewards here: proxemic" in err
    assert not (trained_proxemic_run / "eval").exists()  # refused before any episode ran


def _ident(reward, seed, run, **settings):
    base = {"reward.potential_weight": 1.0, "reward.proxemic.lam": 15.0, "train.lr": 3e-4}
    return {"scenario": "circle_crossing", "method": "attngraph", "reward": reward, "seed": seed,
            "run": run, "crowd": "orca", "trained_crowd": "orca", "learned": True,
            "settings": {**base, **settings}}  # fmt: skip


def test_training_variants_name_what_differs_within_a_row():
    from multiprox.eval.runner import training_variants

    idents = [
        _ident("base", 0, "b0"),
        _ident("base", 1, "b1"),  # the same configuration, another seed: one row, no label
        _ident("proxemic", 0, "p3", **{"reward.proxemic.lam": 3.0}),
        _ident("proxemic", 0, "p15"),
        _ident("proxemic", 1, "p15s1"),
        {**_ident("proxemic", 0, "sf"), "crowd": "social_force"},  # another crowd: its own row
        {"scenario": "circle_crossing", "method": "orca", "reward": "-", "seed": 0, "run": "orca",
         "crowd": "orca"},  # a reference policy: no settings, no label
    ]  # fmt: skip
    assert training_variants(idents) == ["", "", "lam=3", "lam=15", "lam=15", "", ""]
    # two differing keys, one of them with an ambiguous last part: full dotted keys
    two = [
        _ident("proxemic", 0, "a", **{"train.lr": 1e-4, "reward.lr": 1.0}),
        _ident("proxemic", 0, "b", **{"reward.lr": 2.0}),
    ]
    assert training_variants(two) == ["reward.lr=1, train.lr=0.0001", "reward.lr=2, train.lr=0.0003"]
    # the finals and the snapshots of three seeds: two rows of three seeds, named by checkpoint
    snap = [{**_ident("base", k % 3, f"r{k % 3}"), "checkpoint": ("final", "update_000500")[k // 3]}
            for k in range(6)]  # fmt: skip
    assert training_variants(snap) == ["final"] * 3 + ["update_000500"] * 3
    # ... also beside a variant: lam=3, update_000500
    lam = [{**s, "settings": {**s["settings"], "reward.proxemic.lam": 3.0}} for s in snap[:1]]
    assert training_variants([*snap[3:4], *lam])[1] == "lam=3, final"
    # two runs of one configuration and one seed (trained twice): not two seeds
    twice = [_ident("base", 0, "a/r-s0"), _ident("base", 0, "b/r-s0"), _ident("base", 1, "a/r-s1")]
    assert training_variants(twice) == ["a/r-s0", "b/r-s0", ""]
    # values that "g" formatting would merge stay apart; equal dicts in another order are equal
    close = [
        _ident("base", 0, "x", **{"train.lr": 3e-4}),
        _ident("base", 0, "y", **{"train.lr": 3.0000001e-4}),
    ]
    assert training_variants(close) == ["lr=0.0003", "lr=0.00030000001"]
    order = [_ident("base", 0, "x", **{"policy.sizes": {"a": 1, "b": 2}}),
             _ident("base", 1, "y", **{"policy.sizes": {"b": 2, "a": 1}})]  # fmt: skip
    assert training_variants(order) == ["", ""]


def test_eval_keeps_configurations_apart_and_pairs_within_shared_settings(tmp_path, capsys):
    # a potential-weight sweep's two base runs and a lambda sweep's two R_p runs, all seed 0: once
    # pooled as seeds of one row each, and refused by --paired-against ("two base runs")
    root = tmp_path / "runs"
    runs = [
        _tiny_run(root, "base", "base-w1-s0"),
        _tiny_run(root, "base", "base-w2-s0", **{"reward.potential_weight": 2.0}),
        _tiny_run(root, "proxemic", "rp-w2-s0", **{"reward.potential_weight": 2.0}),
        _tiny_run(root, "proxemic", "rp-w2-lam3-s0", **{"reward.potential_weight": 2.0,
                                                        "reward.proxemic.lam": 3.0}),
    ]  # fmt: skip
    out = tmp_path / "ev"
    assert main_eval([*map(str, runs), "--episodes", "2", "--out", str(out), "--paired-against", "base"]) == 0
    res = json.loads((out / "results.json").read_text())
    rows = {(r["reward"], r.get("variant", "")): r["n_seeds"] for r in res["rows"]}
    assert rows == {("base", "potential_weight=1"): 1, ("base", "potential_weight=2"): 1,
                    ("proxemic", "lam=3"): 1, ("proxemic", "lam=15"): 1}  # fmt: skip
    assert all("settings" not in r for r in res["runs"])  # only the label is stored
    table = (out / "table.md").read_text()
    assert "| Base [potential_weight=1] |" in table and "| R_p [lam=3] |" in table
    # each R_p run is paired with the base run of its own potential weight
    assert sorted((g["group"], g["pairs"][0]["reference_run"]) for g in res["paired"]) == [
        ("rp-w2", str(runs[1])),
        ("rp-w2-lam3", str(runs[1])),
    ]
    # no base run of R_p's settings: the one-line error names what differs
    from multiprox.cli import main

    assert main(["eval", str(runs[2]), str(runs[0]), "--paired-against", "base", "--episodes", "1",
                 "--out", str(tmp_path / "none")]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "differ in reward.potential_weight" in err, err


def test_eval_of_runs_that_meet_different_crowds_names_the_crowd_in_each_row(tmp_path):
    # trained with (and so evaluated in) two crowds: the rows would otherwise read the same
    root = tmp_path / "runs"
    runs = [_tiny_run(root, "base", "orca-s0"),
            _tiny_run(root, "base", "sf-s0", **{"env.human_model": "social_force"})]  # fmt: skip
    out = tmp_path / "ev"
    assert main_eval([*map(str, runs), "--episodes", "2", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert sorted(r["method"] for r in res["rows"]) == [
        "attngraph [meets: orca, blind to robots]",
        "attngraph [meets: social_force, blind to robots]",
    ]
    assert all(not r.get("variant") for r in res["rows"])  # the crowd, not a variant, tells them apart


def test_eval_refuses_one_checkpoint_given_twice_before_evaluating(trained_proxemic_run, tmp_path, capsys):
    from multiprox.cli import main

    capsys.readouterr()
    out = tmp_path / "ev"
    run = str(trained_proxemic_run)
    assert main(["eval", run, f"{run}/final.pt", "--episodes", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "are the same checkpoint" in err and "give it once" in err
    assert not out.exists()


def test_training_settings_leave_out_what_a_run_does_not_use():
    from multiprox.config import training_settings

    base = load_config(None, {"reward.social": "base"})
    base_lam3 = load_config(None, {"reward.social": "base", "reward.proxemic.lam": 3.0})
    assert training_settings(base) == training_settings(base_lam3)  # base reads no R_p parameter
    rp, rp3 = (
        load_config(None, {"reward.social": "proxemic", "reward.proxemic.lam": v}) for v in (15.0, 3.0)
    )
    assert training_settings(rp)["reward.proxemic.lam"] == 15.0 and training_settings(
        rp
    ) != training_settings(rp3)
    assert training_settings(rp, shared=True) == training_settings(base, shared=True)
    cc = load_config(None, {"env.corridor.width": 5.0})
    assert training_settings(cc) == training_settings(load_config(None))  # circle crossing: no corridor
    assert "env.social_force.A" not in training_settings(cc)  # an ORCA crowd
    mixed = load_config(None, {"env.human_model": "mixed"})
    assert "env.social_force.A" in training_settings(mixed)
    assert "seed" not in training_settings(cc) and not any(
        k.startswith("eval.") for k in training_settings(cc)
    )
