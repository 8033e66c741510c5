"""The one action check (multiprox.env.actions.check_actions) that VectorEnv, the PettingZoo /
Gymnasium shells and the evaluation runner use."""

import numpy as np
import pytest

from multiprox.config import load_config
from multiprox.env.actions import check_actions
from multiprox.env.parallel_env import parallel_env
from multiprox.env.vector_env import VectorEnv
from multiprox.eval.runner import run_suite


def test_check_actions_by_hand():
    active = np.array([[True, False]])
    a = check_actions([[[0.5, 1], [np.nan, np.inf]]], (1, 2, 2), active)
    assert a.dtype == np.float64 and a.tolist() == [[[0.5, 1.0], [0.0, 0.0]]]  # inactive: 0, unchecked
    with pytest.raises(ValueError, match=r"non-finite action for robot_1 in world 0: \[nan, 0.0\]"):
        check_actions([[[0.5, 1], [np.nan, 0]]], (1, 2, 2), np.array([[True, True]]))
    with pytest.raises(ValueError, match=r"must have shape \(1, 2, 2\), got \(2, 2\)"):
        check_actions(np.zeros((2, 2)), (1, 2, 2), active)
    with pytest.raises(ValueError, match="action for robot_0 must be real numbers, got a complex complex128"):
        check_actions([1j, 0], (2,), who="action for robot_0")
    with pytest.raises(ValueError, match="action for robot_0 must be 2 numbers"):
        check_actions(["a", "b"], (2,), who="action for robot_0")
    with pytest.raises(ValueError, match=r"non-finite action for robot_0: \[inf, 0.0\]"):
        check_actions([np.inf, 0], (2,), who="action for robot_0")
    # no shape: anything that broadcasts against the robots
    assert check_actions([0.1, 0.2], None, np.ones((2, 3), bool)).shape == (2, 3, 2)


def test_every_shell_and_the_runner_refuse_the_same_actions():
    env = VectorEnv(2, None, **{"env.num_humans": 1})
    env.reset(seed=0)
    pz = parallel_env(num_humans=1)
    pz.reset(seed=0)
    cfg = load_config(None, {"env.num_humans": 1})
    for bad, what in ((1j, "complex"), (np.nan, "non-finite action for robot_0")):
        with pytest.raises(ValueError, match=what):
            env.step(np.full((2, 1, 2), bad))
        with pytest.raises(ValueError, match=what):
            pz.step({"robot_0": np.full(2, bad)})
        with pytest.raises(ValueError, match=what):
            run_suite(cfg, lambda o, w, f, bad=bad: np.full((w.B, w.K, 2), bad), episodes=1)
