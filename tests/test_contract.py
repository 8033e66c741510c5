"""One source per contract: the env produces exactly the observation layout the networks read,
and every name list / constant that several modules use comes from multiprox.contract."""

import numpy as np
import torch

from multiprox import contract as C
from multiprox.config import load_config
from multiprox.env import VectorEnv, parallel_env
from multiprox.env.sensing import flatten_obs, unflatten_obs
from multiprox.graph import AttnGraph, MultiSoc
from multiprox.graph.common import check_obs
from multiprox.mappo.policy import obs_to_torch


def test_env_observation_fields_are_the_contracts():
    env = VectorEnv(3, None, num_robots=2, num_humans=6)
    obs = env.reset(seed=0)
    s = env.world.state
    assert tuple(obs) == C.OBS_KEYS
    assert obs["ego"].shape == (3, 2, C.EGO_DIM) and obs["humans"].shape == (3, 2, 6, C.HUMAN_DIM)
    assert obs["robots"].shape == (3, 2, 1, C.ROBOT_DIM)
    ego = obs["ego"].astype(np.float64)
    # field by field, by name: the env writes what the index says
    np.testing.assert_allclose(ego[..., [C.EGO_PX, C.EGO_PY]], s.robot_pos, atol=1e-5)
    np.testing.assert_allclose(ego[..., [C.EGO_GX, C.EGO_GY]], s.robot_goal, atol=1e-5)
    goal_dist = np.linalg.norm(s.robot_goal - s.robot_pos, axis=-1)
    np.testing.assert_allclose(
        np.linalg.norm(ego[..., [C.EGO_GXR, C.EGO_GYR]], axis=-1), goal_dist, rtol=1e-5
    )
    np.testing.assert_allclose(ego[..., C.EGO_COS] ** 2 + ego[..., C.EGO_SIN] ** 2, 1.0, atol=1e-6)
    np.testing.assert_allclose(ego[..., C.EGO_RADIUS], s.robot_radius, atol=1e-7)
    np.testing.assert_allclose(ego[..., C.EGO_VPREF], s.robot_vpref, atol=1e-7)
    # after a step the velocity fields hold the (observation-frame) velocity
    env.step(np.tile([0.6, 0.0], (3, 2, 1)))
    ego = env.world.observations()["ego"].astype(np.float64)
    np.testing.assert_allclose(
        np.linalg.norm(ego[..., [C.EGO_VXR, C.EGO_VYR]], axis=-1),
        np.linalg.norm(env.world.state.robot_vel, axis=-1),
        atol=1e-5,
    )


def test_networks_consume_what_the_env_produces():
    for k in (1, 3):
        env = VectorEnv(2, None, num_robots=k, num_humans=5)
        obs = obs_to_torch(env.reset(seed=1))
        check_obs(obs)  # the networks' own contract check
        for net in (AttnGraph("small"), MultiSoc("small")):
            mean, value, h = net(obs, net.initial_hidden(2 * k), torch.ones(2 * k))
            assert mean.shape == (2 * k, 2) and torch.isfinite(mean).all()
    # flat shells: the declared space is the flat layout, and it round-trips
    penv = parallel_env(num_robots=3, num_humans=4)
    flat, _ = penv.reset(seed=0)
    assert penv.observation_space("robot_0").shape == (C.flat_obs_dim(4, 2),)
    structured = penv.world.observations()
    back = unflatten_obs(flatten_obs(structured), 4, 2)
    for key in C.OBS_KEYS:
        np.testing.assert_array_equal(back[key], structured[key])
    np.testing.assert_array_equal(flat["robot_1"], flatten_obs(structured)[0, 1])


def test_name_lists_and_constants_have_one_source():
    from multiprox.config import DEFAULT_ZONES as cfg_zones
    from multiprox.config import SCENARIOS as cfg_scenarios
    from multiprox.config import SOCIAL_TERM_NAMES as cfg_terms
    from multiprox.env.scenarios import SCENARIO_CLASSES, make_scenario
    from multiprox.reward.proxemic import DEFAULT_ZONES as prox_zones
    from multiprox.reward.terms import SOCIAL_TERMS

    assert cfg_terms is C.SOCIAL_TERM_NAMES and sorted(SOCIAL_TERMS) == sorted(C.SOCIAL_TERM_NAMES)
    assert cfg_scenarios is C.SCENARIOS and tuple(SCENARIO_CLASSES) == C.SCENARIOS
    for name in C.SCENARIOS:
        make_scenario(load_config(None, {"env.scenario": name}).env)
    assert cfg_zones is C.DEFAULT_ZONES
    assert {z.name: (z.mu, z.sigma, z.amplitude) for z in prox_zones} == C.DEFAULT_ZONES
    assert load_config(None).reward.proxemic.zones == {k: list(v) for k, v in C.DEFAULT_ZONES.items()}
    assert load_config(None).env.robots.heading_speed_threshold == C.HEADING_SPEED_THRESHOLD
    assert [int(o) for o in C.Outcome] == [0, 1, 2, 3]
    assert C.OUTCOME_NAMES == {1: "success", 2: "collision", 3: "timeout"}


def test_contract_is_a_leaf():
    import ast
    import pathlib

    tree = ast.parse(pathlib.Path(C.__file__).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert not (node.module or "").startswith("multiprox")
        if isinstance(node, ast.Import):
            assert not any(a.name.startswith("multiprox") for a in node.names)


def test_commands_live_in_cli_and_library_modules_parse_no_arguments():
    import ast
    import pathlib

    import multiprox

    root = pathlib.Path(multiprox.__file__).parent
    for f in root.rglob("*.py"):
        if f.name in ("cli.py", "__main__.py"):
            continue
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                assert "argparse" not in {a.name for a in node.names}, f"{f} imports argparse"
            if isinstance(node, ast.ImportFrom):
                assert node.module != "argparse", f"{f} imports argparse"
                assert node.module != "multiprox.cli", f"{f} imports the command line"
            if isinstance(node, ast.FunctionDef):
                assert not node.name.startswith("main_"), f"{f}: {node.name} belongs in multiprox.cli"


def _functions(tree):
    import ast

    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def test_no_function_outside_the_numba_kernels_is_longer_than_100_lines():
    import ast
    import pathlib

    import multiprox

    root = pathlib.Path(multiprox.__file__).parent
    long = []
    for f in sorted(root.rglob("*.py")):
        for fn in _functions(ast.parse(f.read_text())):
            decorators = [ast.unparse(d) for d in fn.decorator_list]
            if any(d.startswith(("kernel(", "njit", "numba.njit")) for d in decorators):
                continue  # a numba kernel: one compiled unit (ORCA's computeNewVelocity is RVO2's)
            n = fn.end_lineno - fn.lineno + 1
            if n > 100:
                long.append(f"{f.relative_to(root)}:{fn.lineno} {fn.name} ({n} lines)")
    assert not long, "split these functions: " + ", ".join(long)


def test_the_command_line_and_the_trainer_stay_thin():
    """cli.py parses arguments and calls library functions; the Trainer trains (the run folder,
    the log and the checkpoints have modules of their own)."""
    import ast
    import pathlib

    import multiprox

    root = pathlib.Path(multiprox.__file__).parent
    cli_lines = len((root / "cli.py").read_text().splitlines())
    assert cli_lines <= 460, f"cli.py has {cli_lines} lines: move what is not argument parsing out"
    tree = ast.parse((root / "mappo" / "trainer.py").read_text())
    (trainer,) = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Trainer"]
    n = trainer.end_lineno - trainer.lineno + 1
    assert n <= 400, f"Trainer has {n} lines: move what is not training to run_folder, train_log, checkpoint"
