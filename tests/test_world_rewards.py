"""World-level cases computed by hand: each social term through the world (frames, the terminal
step, the carry after an auto-reset), human goal changes inside an episode, and a true tunnelling
crossing. Each guards a defect that unit tests of the pieces cannot see."""

import math

import numpy as np
import pytest
from hand_worlds import place, world

from multiprox.config import load_config
from multiprox.env import VectorEnv
from multiprox.env.world import OUTCOME_COLLISION, OUTCOME_SUCCESS, World
from multiprox.reward.proxemic import proxemic_cost
from multiprox.env.world import proxemic_params


# a robot facing world +y (theta = pi/2) stands still at the origin; a human 1.2 m ahead walks
# straight at it (goal far behind the robot, ORCA blind to robots: velocity (0, -1) exactly).
# After the step the human is at (0, 0.95): robot frame position (0.95, 0), velocity (-1, 0).
AHEAD = dict(
    robot_pos=[[0.0, 0.0]],
    robot_goal=[[5.0, 0.0]],
    human_pos=[[0.0, 1.2]],
    human_goal=[[0.0, -10.0]],
    theta=math.pi / 2,
)


def test_velocity_term_sees_human_velocity_in_the_robot_frame():
    w = world(**{"reward.social": "velocity"})
    place(w, **AHEAD)
    res = w.step(np.zeros((1, 1, 2)))
    np.testing.assert_allclose(w.state.human_vel[0, 0], [0.0, -1.0], atol=1e-12)
    # closing speed (v_r - v_h) . u = (0 - (-1, 0)) . (1, 0) = 1; surface distance 0.95 - 0.6
    d = 0.95 - 0.6
    expected = -0.5 * 1.0 * (1.0 - d / 1.2)
    assert res.reward_terms["social"][0, 0] == pytest.approx(expected, abs=1e-12)
    # (with the human velocity left in world axes the closing speed would be 0)
    assert res.reward[0, 0] == pytest.approx(expected + 0.0, abs=1e-12)  # no progress: potential 0


def test_distance_term_hand_case():
    w = world(**{"reward.social": "distance"})
    place(w, **AHEAD)
    res = w.step(np.zeros((1, 1, 2)))
    d = 0.95 - 0.6  # surface distance after the step, > d_disc = 0.25: no penalty yet
    assert res.reward_terms["social"][0, 0] == 0.0
    res = w.step(np.zeros((1, 1, 2)))  # 0.70 - 0.6 = 0.10 < 0.25
    d = 0.70 - 0.6
    assert res.reward_terms["social"][0, 0] == pytest.approx(2.5 * (d - 0.25), abs=1e-12)


def test_anisotropic_proxemic_term_uses_robot_frame_velocities():
    # the anisotropic field stretches in front of a moving human; in the robot frame this human
    # walks towards the robot (-x), so the robot sits in its stretched front
    w = world(**{"reward.social": "proxemic_anisotropic"})
    place(w, **AHEAD)
    c_before = w.state.social_carry[0, 0]
    res = w.step(np.zeros((1, 1, 2)))
    p = proxemic_params(w.cfg)
    c_robot_frame = proxemic_cost(
        np.array([[[0.95, 0.0]]]),
        np.array([[True]]),
        p,
        human_vel=np.array([[[-1.0, 0.0]]]),
        anisotropic=True,
    )[0]
    c_world_axes = proxemic_cost(
        np.array([[[0.95, 0.0]]]),
        np.array([[True]]),
        p,
        human_vel=np.array([[[0.0, -1.0]]]),
        anisotropic=True,
    )[0]
    assert abs(c_robot_frame - c_world_axes) > 1e-3  # the case tells the two apart
    assert res.reward_terms["proxemic_cost"][0, 0] == pytest.approx(c_robot_frame, abs=1e-6)
    assert res.reward_terms["social"][0, 0] == pytest.approx(-15.0 * (c_robot_frame - c_before), abs=1e-5)


@pytest.mark.parametrize("social", ["distance", "velocity", "proxemic"])
def test_no_social_term_on_terminal_steps(social):
    # the robot arrives at its goal right next to a human: the step pays +10 and nothing else
    w = world(**{"reward.social": social})
    place(
        w,
        robot_pos=[[0.0, 0.0]],
        robot_goal=[[0.25, 0.0]],
        human_pos=[[0.25, 0.75]],
        human_goal=[[0.25, 0.75]],
        theta=0.0,
    )
    res = w.step(np.array([[[1.0, 0.0]]]))
    assert res.outcome[0, 0] == OUTCOME_SUCCESS
    assert res.reward_terms["social"][0, 0] == 0.0 and res.reward[0, 0] == 10.0
    # and a collision pays -10 and nothing else
    w = world(**{"reward.social": social})
    place(
        w,
        robot_pos=[[0.0, 0.0]],
        robot_goal=[[5.0, 0.0]],
        human_pos=[[0.7, 0.0]],
        human_goal=[[0.7, 0.0]],
        theta=0.0,
    )
    res = w.step(np.array([[[1.0, 0.0]]]))
    assert res.outcome[0, 0] == OUTCOME_COLLISION
    assert res.reward_terms["social"][0, 0] == 0.0 and res.reward[0, 0] == -10.0


def test_proxemic_carry_after_an_auto_reset_is_the_new_episodes_c0():
    env = VectorEnv(3, None, num_humans=15, social="proxemic", time_limit=4)
    env.reset(seed=2)
    w = env.world
    for _ in range(4):
        obs, rew, term, trunc, infos = env.step(np.zeros((3, 1, 2)))
    assert infos["world_done"].all()
    # the carry is C_0 of the new episode, from the post-reset detections
    s, sen = w.state, w.sensed
    det = sen.human_detected[:, 0]
    assert det.any()  # the case needs detected humans, so C_0 > 0
    c0 = proxemic_cost(sen.human_rel[:, 0], det, proxemic_params(w.cfg))
    np.testing.assert_allclose(s.social_carry[:, 0], c0, atol=1e-6)
    assert (c0 > 0).any()
    # and the first step of the new episode pays -lam (C_1 - C_0), not a jump across episodes
    obs, rew, term, trunc, infos = env.step(np.zeros((3, 1, 2)))
    c1 = proxemic_cost(w.sensed.human_rel[:, 0], w.sensed.human_detected[:, 0], proxemic_params(w.cfg))
    np.testing.assert_allclose(infos["reward_terms"]["social"][:, 0], -15.0 * (c1 - c0), atol=1e-5)


def test_humans_change_goal_in_the_middle_of_an_episode():
    # a human one step short of its goal takes a new one in that step, long before the time limit
    w = world(**{"env.time_limit": 100})
    place(
        w,
        robot_pos=[[-4.0, -4.0]],
        robot_goal=[[4.0, -4.0]],
        human_pos=[[0.0, 3.0]],
        human_goal=[[0.0, 3.2]],
        theta=0.0,
    )
    old_goal = w.state.human_goal[0, 0].copy()
    w.step(np.zeros((1, 1, 2)))
    assert w.state.t[0] == 1 and not w.episode_done()[0]
    assert np.linalg.norm(w.state.human_goal[0, 0] - old_goal) > 1.0  # a new goal, elsewhere
    # and the human walks towards it in the next steps
    d0 = np.linalg.norm(w.state.human_goal[0, 0] - w.state.human_pos[0, 0])
    for _ in range(3):
        w.step(np.zeros((1, 1, 2)))
    assert np.linalg.norm(w.state.human_goal[0, 0] - w.state.human_pos[0, 0]) < d0 - 0.5


def test_true_tunnelling_crossing_is_a_collision():
    # robot and human start 2.3 m apart on crossing lines and end 2.3 m apart after the step: both
    # endpoints are collision-free, their paths cross at mid-step (a fast robot, dt = 1 s)
    w = world(**{"env.dt": 1.0, "env.robots.v_pref": 3.0, "env.humans.v_pref": 3.0})
    place(
        w,
        robot_pos=[[-1.5, 0.0]],
        robot_goal=[[9.0, 0.0]],
        human_pos=[[0.0, -1.5]],
        human_goal=[[0.0, 20.0]],
        theta=0.0,
    )
    w.state.human_vpref[:] = 3.0
    res = w.step(np.array([[[3.0, 0.0]]]))
    np.testing.assert_allclose(w.state.robot_pos[0, 0], [1.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(w.state.human_pos[0, 0], [0.0, 1.5], atol=1e-9)
    start_gap = math.hypot(1.5, 1.5) - 0.6
    end_gap = math.hypot(1.5, 1.5) - 0.6
    assert start_gap > 1.0 and end_gap > 1.0
    assert res.outcome[0, 0] == OUTCOME_COLLISION
    # the same crossing, one second later for the human: no contact
    w = world(**{"env.dt": 1.0, "env.robots.v_pref": 3.0, "env.humans.v_pref": 3.0})
    place(
        w,
        robot_pos=[[-1.5, 0.0]],
        robot_goal=[[9.0, 0.0]],
        human_pos=[[0.0, -4.5]],
        human_goal=[[0.0, 20.0]],
        theta=0.0,
    )
    w.state.human_vpref[:] = 3.0
    res = w.step(np.array([[[3.0, 0.0]]]))
    assert res.outcome[0, 0] == 0


def test_a_standing_robot_keeps_its_heading():
    w = world(**{"env.num_humans": 0})
    place(
        w,
        robot_pos=[[0.0, 0.0]],
        robot_goal=[[5.0, 5.0]],
        human_pos=np.zeros((1, 0, 2)),
        human_goal=np.zeros((1, 0, 2)),
        theta=math.pi / 2,
    )
    w.step(np.zeros((1, 1, 2)))
    assert w.state.robot_theta[0, 0] == pytest.approx(math.pi / 2)  # not arctan2(0, 0) = 0
    w.step(np.array([[[0.0, 1.0]]]))  # heading frame: +y of the robot = world -x
    assert w.state.robot_theta[0, 0] == pytest.approx(math.pi, abs=1e-12)


def test_a_robot_finishing_in_a_step_is_still_seen_in_that_step():
    # robot 0 reaches its goal 1 m in front of robot 1: robot 1's observation of that step still
    # shows it (it ended there), the next step's does not (it has left the world)
    w = world(**{"env.num_humans": 0, "env.num_robots": 2})
    s = w.state
    s.robot_pos[0] = [[0.0, 0.0], [0.0, -1.0]]
    s.robot_goal[0] = [[0.25, 0.0], [0.0, -9.0]]
    s.robot_vel[:] = 0.0
    s.robot_theta[:] = 0.0
    w.refresh()
    res = w.step(np.array([[[1.0, 0.0], [0.0, 0.0]]]))
    assert res.terminated[0].tolist() == [True, False]
    assert w.observations()["robot_mask"][0, 1, 0]
    w.step(np.zeros((1, 2, 2)))
    assert not w.observations()["robot_mask"][0, 1, 0]


def test_the_proxemic_carry_advances_every_step():
    # r_t = -lam (C_t - C_{t-1}) with C_{t-1} the previous step's cost, step after step
    w = world(**{"reward.social": "proxemic"})
    place(w, **AHEAD)
    p = proxemic_params(w.cfg)
    prev = w.state.social_carry[0, 0]
    for _ in range(2):  # (the third step is the collision, which pays no social term)
        res = w.step(np.zeros((1, 1, 2)))
        c = proxemic_cost(w.sensed.human_rel[:, 0], w.sensed.human_detected[:, 0], p)[0]
        assert res.reward_terms["social"][0, 0] == pytest.approx(-15.0 * (c - prev), abs=1e-5)
        assert c != pytest.approx(prev, abs=1e-4)  # the human walks closer: the cost moves
        prev = c


def test_a_standing_robot_beside_a_moving_one_keeps_its_heading():
    w = world(**{"env.num_humans": 0, "env.num_robots": 2})
    s = w.state
    s.robot_pos[0] = [[0.0, 0.0], [3.0, 3.0]]
    s.robot_goal[0] = [[9.0, 0.0], [3.0, 9.0]]
    s.robot_vel[:] = 0.0
    s.robot_theta[0] = [0.0, math.pi / 2]
    w.refresh()
    w.step(np.array([[[1.0, 0.0], [0.0, 0.0]]]))  # robot 0 drives, robot 1 stands
    np.testing.assert_allclose(w.state.robot_theta[0], [0.0, math.pi / 2], atol=1e-12)


def test_partial_reset_with_several_robots_gives_each_robot_its_own_c0():
    # worlds 1 and 3 of 4 reset, 3 robots each: each reset robot's carry is the C_0 of its own
    # post-reset detections (not another robot's or another world's); the other worlds keep theirs
    w = World(load_config(None, {"env.num_humans": 12, "env.num_robots": 3, "reward.social": "proxemic"}), 4)
    w.reset(seed=5)
    for _ in range(6):
        w.step(np.zeros((4, 3, 2)))
    before = w.state.social_carry.copy()
    w.reset_worlds(np.array([1, 3]))
    s, sen, p = w.state, w.sensed, proxemic_params(w.cfg)
    for b in (1, 3):
        c0 = proxemic_cost(sen.human_rel[b], sen.human_detected[b], p)  # (K,) one per robot
        assert len(set(np.round(c0, 6))) == 3  # the robots see different crowds
        np.testing.assert_allclose(s.social_carry[b], c0, atol=1e-6)
    np.testing.assert_array_equal(s.social_carry[[0, 2]], before[[0, 2]])
