"""Random human goal changes (env.humans.random_goal_change, CrowdNav++'s random_goal_changing)."""

import numpy as np
import pytest
from pettingzoo.test import parallel_seed_test

from multiprox.config import ConfigError, load_config
from multiprox.env import parallel_env
from multiprox.env.world import World

ON = "env.humans.random_goal_change.enabled"


def goal_changes(scenario="circle_crossing", steps=160, **ov):
    """Run B worlds with the robot standing still; return, per step t (1-based), the humans whose
    goal changed although they had not reached it, and the humans who arrived."""
    cfg = load_config(None, {"env.scenario": scenario, "env.num_humans": 6, "env.time_limit": 1000, **ov})
    w = World(cfg, 4)
    w.reset(seed=1)
    s = w.state
    changed, arrived = {}, {}
    for t in range(1, steps + 1):
        before = s.human_goal.copy()
        w.step(np.zeros((4, 1, 2)))
        arr = np.linalg.norm(before - s.human_pos, axis=-1) < s.human_radius
        moved = np.any(s.human_goal != before, axis=-1)
        changed[t], arrived[t] = moved & ~arr, arr
        assert int(s.t[0]) == t  # no reset in the middle (time limit 1000)
    return w, changed, arrived


def test_off_by_default_goals_change_only_on_arrival():
    assert not load_config(None).env.humans.random_goal_change.enabled
    _, changed, arrived = goal_changes()
    assert not any(c.any() for c in changed.values())
    assert any(a.any() for a in arrived.values())  # the arrival resampling did run


def test_on_goals_change_mid_episode_every_period():
    w, changed, _ = goal_changes(**{ON: True})
    steps_with_change = sorted(t for t, c in changed.items() if c.any())
    # period 5 s = 20 steps of 0.25 s; with 24 humans and p = 0.5 every period has changes
    assert steps_with_change == [20, 40, 60, 80, 100, 120, 140, 160]
    n = np.array([changed[t].sum() for t in steps_with_change])
    assert 0.25 * 24 < n.mean() < 0.75 * 24  # about half of the 24 humans each time
    # the new goals lie on the spawn circle (radius 6 sqrt 2, noise 0.5 per axis)
    r = np.linalg.norm(w.state.human_goal, axis=-1)
    assert np.all(np.abs(r - 6 * np.sqrt(2)) <= 0.5 * np.sqrt(2) + 1e-9)


@pytest.mark.parametrize("p,expected", [(0.0, 0), (1.0, 24)])
def test_probability_bounds(p, expected):
    _, changed, arrived = goal_changes(
        steps=40,
        **{
            ON: True,
            "env.humans.random_goal_change.probability": p,
            "env.humans.random_goal_change.period": 2.5,
        },
    )
    for t in (10, 20, 30, 40):  # period 2.5 s = 10 steps; a human arriving then is resampled anyway
        assert (changed[t] | (arrived[t] & (p == 1.0))).sum() == expected
    assert all(not changed[t].any() for t in changed if t % 10)


def test_corridor_changes_keep_the_direction_of_walk():
    cfg = load_config(
        None,
        {
            "env.scenario": "corridor",
            "env.num_humans": 6,
            ON: True,
            "env.humans.random_goal_change.probability": 1.0,
        },
    )
    w = World(cfg, 2)
    w.reset(seed=0)
    for _ in range(19):
        w.step(np.zeros((2, 1, 2)))
    before = w.state.human_goal.copy()
    w.step(np.zeros((2, 1, 2)))
    after = w.state.human_goal
    assert np.all(np.any(after != before, axis=-1))
    assert np.all(np.sign(after[..., 1]) == np.sign(before[..., 1]))  # same band: no U-turn


def test_goal_change_config_validation():
    with pytest.raises(ConfigError, match="random_goal_change.probability"):
        load_config(None, {"env.humans.random_goal_change.probability": 1.5})
    with pytest.raises(ConfigError, match="random_goal_change.period"):
        load_config(None, {"env.humans.random_goal_change.period": 0.0})


def test_goal_changes_are_seeded():
    parallel_seed_test(lambda: parallel_env(num_robots=2, num_humans=6, **{ON: True}))
    a = goal_changes(steps=60, **{ON: True})[0].state.human_goal
    b = goal_changes(steps=60, **{ON: True})[0].state.human_goal
    np.testing.assert_array_equal(a, b)


def test_a_single_human_changes_goal_too():
    _, changed, _ = goal_changes(
        steps=40, **{ON: True, "env.num_humans": 1, "env.humans.random_goal_change.probability": 1.0}
    )
    assert [t for t, c in changed.items() if c.any()] == [20, 40]  # every period, p = 1
