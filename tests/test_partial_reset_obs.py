"""A world's observation does not depend on other worlds: resetting some worlds of a VectorEnv
leaves what the other worlds' robots sensed in that step exactly as it was (robots that finished
in the step stay visible to the others until the next step, whether or not another world reset)."""

import numpy as np
import pytest

from multiprox.contract import EGO_GXR, EGO_GYR
from multiprox.env import VectorEnv


@pytest.mark.parametrize("humans", [0, 5])
def test_observations_of_worlds_that_did_not_reset_are_their_final_observations(humans):
    # robots head for their goals (with noise) in a small square: worlds end early and at
    # different steps, robots finish while other worlds reset
    small = {"env.circle_crossing.robot_square": 2.0, "env.circle_crossing.min_start_goal": 1.0}
    env = VectorEnv(6, None, num_robots=3, num_humans=humans, time_limit=30, **small)
    obs = env.reset(seed=3)
    rng = np.random.default_rng(0)
    partial = checked = 0
    for _ in range(300):
        g = obs["ego"][..., EGO_GXR : EGO_GYR + 1].astype(np.float64)
        a = g / np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), 1e-9) + rng.normal(0.0, 0.5, g.shape)
        obs, _, term, _, infos = env.step(a)
        done = infos["world_done"]
        if done.any() and not done.all():
            partial += 1
            others = ~done
            finished_now = (term & infos["acting"])[others].any()
            checked += int(finished_now)
            for k, v in obs.items():
                np.testing.assert_array_equal(v[others], infos["final_obs"][k][others], err_msg=k)
    assert partial > 20 and checked > 5  # the case happened: robots finished beside a reset
