"""Several robots: what a collision hit (world level, hand cases), the per robot-episode split of
the collision rate and the minimum distance to the other robots (hand-computed), and the
multi-robot table of an evaluation."""

import math

import numpy as np
import pytest

from multiprox.config import load_config
from multiprox.contract import Hit
from multiprox.env.world import World
from multiprox.eval.metrics import aggregate
from multiprox.eval.runner import StraightPolicy, _min_robot_distance, multi_robot_markdown, run_suite
from multiprox.eval.tables import summarise_seeds
from test_world_events import place as place_agents


def world(**ov):
    w = World(load_config(None, {"env.num_humans": 0, "env.num_robots": 2, **ov}), 1)
    w.reset(seed=0)
    return w


def place(w, robot_pos, robot_goal, human_pos=None):
    """test_world_events' placement, humans standing on their goals."""
    place_agents(w, robot_pos, robot_goal, human_pos, human_pos)


def test_a_collision_names_what_was_hit_human_before_robot():
    # two robots 1 m apart drive into each other: both hit a robot
    w = world()
    place(w, [[[0.0, 0.0], [1.0, 0.0]]], [[[9.0, 0.0], [-9.0, 0.0]]])
    res = w.step(np.array([[[1.0, 0.0], [-1.0, 0.0]]]))
    assert res.hit[0].tolist() == [Hit.ROBOT, Hit.ROBOT]
    # a human standing 0.4 m ahead of robot 0 (which also meets robot 1): the human wins; robot 1
    # hits a robot; a robot that does not collide hits nothing
    w = world(**{"env.num_humans": 1})
    place(w, [[[0.0, 0.0], [1.0, 0.0]]], [[[9.0, 0.0], [-9.0, 0.0]]], human_pos=[[[0.45, -0.5]]])
    res = w.step(np.array([[[1.0, 0.0], [-1.0, 0.0]]]))
    assert res.hit[0, 0] == Hit.HUMAN and res.hit[0, 1] in (Hit.ROBOT, Hit.HUMAN)
    w = world()
    place(w, [[[0.0, 0.0], [0.0, 5.0]]], [[[9.0, 0.0], [9.0, 5.0]]])
    res = w.step(np.array([[[1.0, 0.0], [1.0, 0.0]]]))
    assert res.hit[0].tolist() == [Hit.NONE, Hit.NONE]


def test_a_corridor_wall_is_a_wall_hit():
    w = world(**{"env.scenario": "corridor", "env.num_robots": 2})
    half = w.cfg.env.corridor.width / 2
    place(w, [[[half - 0.35, 0.0], [-2.0, 0.0]]], [[[half - 0.35, 5.0], [-2.0, 5.0]]])
    res = w.step(np.array([[[1.0, 0.0], [0.0, 1.0]]]))  # robot 0 drives into the wall
    assert res.hit[0].tolist() == [Hit.WALL, Hit.NONE]


def test_min_robot_distance_by_hand():
    # robot 0 and 1 over 4 steps; robot 1 finished at step 1 (leaves), robot 2 stays
    xy = np.array(
        [
            [[0.0, 0.0], [2.0, 0.0], [0.0, 3.0]],
            [[0.5, 0.0], [1.5, 0.0], [0.0, 2.5]],
            [[1.0, 0.0], [1.5, 0.0], [0.0, 2.0]],  # robot 1 has left: its 0.5 m no longer counts
            [[1.0, 1.0], [1.5, 0.0], [1.0, 1.9]],
        ]
    )
    end = np.array([3, 1, 3])
    r = np.array([0.3, 0.2, 0.1])
    # to robot 1 over steps 0-1: centres 2.0, 1.0 -> surfaces 1.5, 0.5; to robot 2 over 0-3:
    # 3.0, sqrt(0.25 + 6.25), sqrt(1 + 4), 0.9 -> minus 0.4: 0.5 at the last step
    assert _min_robot_distance(xy, end, r, 0) == pytest.approx(0.5)
    assert _min_robot_distance(xy, end, r, 1) == pytest.approx(
        min(1.5, 0.5, 3.0 - 0.3, math.hypot(1.5, 2.5) - 0.3)
    )
    assert math.isnan(_min_robot_distance(xy[:, :1], end[:1], r[:1], 0))


def test_collision_split_sums_to_the_collision_rate_and_the_table_shows_it():
    small = {"env.circle_crossing.robot_square": 2.0, "env.circle_crossing.min_start_goal": 1.0}
    cfg = load_config(None, {"env.num_humans": 4, "env.num_robots": 3, "env.time_limit": 40, **small})
    out = run_suite(cfg, StraightPolicy(), episodes=30, seed=1, record=False)
    eps = out["episodes"]
    assert len(eps) == 90 and all("collided_with" in e and "MD_robot" in e for e in eps)
    a = out["aggregate"]
    assert a["CR_human"] + a["CR_robot"] + a["CR_wall"] == pytest.approx(a["CR"])
    assert a["CR_robot"] > 0.05  # straight robots in a small square meet
    for e in eps:
        assert (e["collided_with"] is None) == (e["outcome"] != "collision")
    succ = [e["MD_robot"] for e in eps if e["outcome"] == "success"]
    assert a["MD_robot"] == pytest.approx(np.mean(succ))
    row = summarise_seeds([a, a], method="straight", reward="base")
    md = multi_robot_markdown([row])
    assert "CR robot" in md and f"{a['CR_robot']:.2f}" in md
    # one robot: no multi-robot keys, no table
    one = run_suite(
        load_config(None, {"env.num_humans": 4}), StraightPolicy(), episodes=5, seed=1, record=False
    )
    assert "CR_robot" not in one["aggregate"] and "collided_with" not in one["episodes"][0]
    assert multi_robot_markdown([summarise_seeds([one["aggregate"]])]) == ""
    assert "CR_robot" not in aggregate(one["episodes"])
