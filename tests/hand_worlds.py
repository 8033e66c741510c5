"""One-robot, one-human worlds placed by hand: the shared setup of the world-level reward tests
(tests/test_world_rewards.py, tests/test_proxemic_variants.py)."""

import numpy as np

from multiprox.config import load_config
from multiprox.env.world import World


def world(B=1, **ov):
    """B reset worlds of one robot and one human, with the config overrides ``ov``."""
    w = World(load_config(None, {"env.num_humans": 1, "env.num_robots": 1, **ov}), B)
    w.reset(seed=0)
    return w


def place(w, robot_pos, robot_goal, human_pos, human_goal, theta):
    """Robot and human at rest at the given positions and goals (human radius 0.3 m, v_pref 1)."""
    s = w.state
    s.robot_pos[:] = np.asarray(robot_pos, float)
    s.robot_goal[:] = np.asarray(robot_goal, float)
    s.robot_vel[:] = 0.0
    s.human_pos[:] = np.asarray(human_pos, float)
    s.human_goal[:] = np.asarray(human_goal, float)
    s.human_vel[:] = 0.0
    s.human_radius[:] = 0.3
    s.human_vpref[:] = 1.0
    s.robot_theta[:] = theta
    w.refresh()
