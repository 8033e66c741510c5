"""Experiment grids that reuse another grid's runs as some of their rows: the reused runs must have
exactly the settings the grid states (training_settings: everything a policy is made with, the
seed and runtime keys aside), or the comparison would mix configurations."""

from pathlib import Path

import pytest

from multiprox.config import CONFIG_DIR, training_settings
from multiprox.experiments.grid import expand, load_experiment

EXP = Path(CONFIG_DIR) / "experiments"


def runs(name):
    return {r.name: r for r in expand(load_experiment(EXP / f"{name}.yaml"))}


def diff(a, b):
    x, y = training_settings(a.config), training_settings(b.config)
    return {k: (x.get(k), y.get(k)) for k in sorted(set(x) | set(y)) if x.get(k) != y.get(k)}


@pytest.mark.parametrize("reward", ["base", "proxemic"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_multisoc_single_is_potential_weight_pw2_but_for_the_network(reward, seed):
    ms = runs("multisoc_single")[f"cc15-multisoc_small-{reward}-s{seed}"]
    ag = runs("potential_weight")[f"cc15-attngraph_small-{reward}-pw2-s{seed}"]
    assert diff(ms, ag) == {"policy.network": ("multisoc", "attngraph")}
    assert ms.config.seed == ag.config.seed == seed


@pytest.mark.parametrize("reward", ["base", "proxemic"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_multi_robot_small_at_one_robot_is_multisoc_single(reward, seed):
    k3 = runs("multi_robot_small")[f"cc15-multisoc_small-k3-local-{reward}-s{seed}"]
    one = runs("multisoc_single")[f"cc15-multisoc_small-{reward}-s{seed}"]
    assert diff(k3, one) == {"env.num_robots": (3, 1)}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_proxemic_variants_state_and_base_rows_are_potential_weight_pw2(seed):
    pv = runs("proxemic_variants")
    pw = runs("potential_weight")
    for variant in ("pose", "shaping"):
        d = diff(
            pv[f"cc15-attngraph_small-proxemic_{variant}-s{seed}"],
            pw[f"cc15-attngraph_small-proxemic-pw2-s{seed}"],
        )
        assert d == {"reward.proxemic.difference": (variant, "state")}, d
