"""World events with several robots, humans and worlds at once, by hand: robot-robot collisions
(only between acting robots), a human reaching its goal mid-episode, and the per-term rewards of
robots that did not collide or have left. (Mutation testing found these untested: every collision
test had one robot, every goal-resampling check one human or an auto-reset that redraws goals.)"""

import numpy as np

from multiprox.config import load_config
from multiprox.contract import EGO_GXR, EGO_GYR, EGO_VXR, EGO_VYR
from multiprox.env.world import OUTCOME_COLLISION, OUTCOME_SUCCESS, World


def make_world(B=1, **ov):
    w = World(load_config(None, {"env.num_humans": 0, "env.num_robots": 1, **ov}), B)
    w.reset(seed=0)
    return w


def place(w, robot_pos, robot_goal, human_pos=None, human_goal=None):
    s = w.state
    s.robot_pos[:] = np.asarray(robot_pos, float)
    s.robot_goal[:] = np.asarray(robot_goal, float)
    s.robot_vel[:] = 0.0
    s.robot_theta[:] = 0.0
    if human_pos is not None:
        s.human_pos[:] = np.asarray(human_pos, float)
        s.human_goal[:] = np.asarray(human_goal, float)
        s.human_vel[:] = 0.0
    w.refresh()


def test_two_robots_driving_into_each_other_both_collide():
    # radius 0.3 each: centres 1.0 apart, each drives 0.25 m towards the other -> 0.5 < 0.6
    w = make_world(**{"env.num_robots": 2})
    place(w, [[[0.0, 0.0], [1.0, 0.0]]], [[[9.0, 0.0], [-9.0, 0.0]]])
    res = w.step(np.array([[[1.0, 0.0], [-1.0, 0.0]]]))  # both drive towards their own goal
    assert res.outcome[0].tolist() == [OUTCOME_COLLISION, OUTCOME_COLLISION]
    np.testing.assert_array_equal(res.reward[0], [-10.0, -10.0])
    assert res.terminated[0].all() and not w.state.robot_active[0].any()


def test_three_robots_only_the_pair_that_meets_collides():
    w = make_world(**{"env.num_robots": 3})
    # robots 0 and 1 as above; robot 2 drives on, 5 m away
    place(w, [[[0.0, 0.0], [1.0, 0.0], [0.0, 5.0]]], [[[9.0, 0.0], [-9.0, 0.0], [0.0, 9.0]]])
    res = w.step(np.array([[[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]]]))
    assert res.outcome[0].tolist() == [OUTCOME_COLLISION, OUTCOME_COLLISION, 0]
    assert w.state.robot_active[0].tolist() == [False, False, True]
    # and robots 0.61 m apart (surfaces 1 cm apart) standing still do not collide
    w = make_world(**{"env.num_robots": 2})
    place(w, [[[0.0, 0.0], [0.61, 0.0]]], [[[0.0, 9.0], [0.61, 9.0]]])
    res = w.step(np.zeros((1, 2, 2)))
    assert (res.outcome[0] == 0).all()


def test_a_robot_that_left_is_no_obstacle():
    # robot 1 reaches its goal in step 1 and stays parked there; robot 0 then drives through
    # that spot: no collision with a robot that has left the world
    w = make_world(**{"env.num_robots": 2})
    place(w, [[[0.0, 0.0], [0.9, 0.1]]], [[[9.0, 0.0], [1.0, 0.0]]])
    res = w.step(np.array([[[1.0, 0.0], [1.0, 0.0]]]))
    assert res.outcome[0].tolist() == [0, OUTCOME_SUCCESS]
    for _ in range(6):  # robot 0 passes x = 1.0 (the parked robot's centre) at step 4
        res = w.step(np.array([[[1.0, 0.0], [1.0, 0.0]]]))
        assert res.outcome[0, 0] == 0 and w.state.robot_active[0, 0]
    assert w.state.robot_pos[0, 0, 0] > 1.6


def test_a_human_at_its_goal_gets_a_new_one_mid_episode_and_no_one_else_does():
    # two worlds, three humans each, far from the robot; world 1's human 0 stands on its goal
    w = make_world(B=2, **{"env.num_humans": 3})
    hp = np.array([[[-4.0, 0.0], [0.0, 4.0], [4.0, 0.0]]] * 2)
    hg = np.array([[[-4.0, 3.0], [0.0, 1.0], [4.0, -3.0]]] * 2)
    hg[1, 0] = hp[1, 0]
    place(w, [[[0.0, -6.0]], [[0.0, -6.0]]], [[[0.0, -9.0]], [[0.0, -9.0]]], hp, hg)
    w.step(np.zeros((2, 1, 2)))
    g = w.state.human_goal
    assert (w.state.t == 1).all()  # no reset happened
    assert np.linalg.norm(g[1, 0] - hp[1, 0]) > 1.0  # a new goal, away from where it stands
    np.testing.assert_array_equal(g[0], hg[0])
    np.testing.assert_array_equal(g[1, 1:], hg[1, 1:])


def test_reward_terms_are_zero_for_robots_without_the_event_and_for_robots_that_left():
    w = make_world(**{"env.num_robots": 2, "env.num_humans": 1, "reward.social": "proxemic"})
    # robot 1 arrives in step 1; the human stands 2 m from robot 0 (inside its cost map)
    place(w, [[[0.0, 0.0], [5.0, 5.0]]], [[[0.0, 9.0], [5.25, 5.0]]], [[[2.0, 0.0]]], [[[2.0, 0.0]]])
    res = w.step(np.array([[[0.0, 1.0], [1.0, 0.0]]]))
    t = res.reward_terms
    assert res.outcome[0].tolist() == [0, OUTCOME_SUCCESS]
    np.testing.assert_array_equal(t["collision"][0], [0.0, 0.0])
    np.testing.assert_array_equal(t["success"][0], [0.0, 10.0])
    assert t["proxemic_cost"][0, 0] > 0.0  # robot 0 carries a cost
    res = w.step(np.array([[[0.0, 1.0], [1.0, 0.0]]]))
    t = res.reward_terms
    assert not res.acting[0, 1]
    for name in ("collision", "success", "potential", "social", "proxemic_cost"):
        assert t[name][0, 1] == 0.0, name  # robot 1 has left: nothing at all
    assert t["proxemic_cost"][0, 0] > 0.0 and t["collision"][0, 0] == 0.0
    np.testing.assert_allclose(res.reward[0], [sum(t[k][0, 0] for k in w.reward_term_names[:4]), 0.0])


def _snapshot(w):
    s = w.state
    return np.concatenate(
        [s.robot_pos.ravel(), s.robot_goal.ravel(), s.human_pos.ravel(), s.human_goal.ravel()]
    )


def test_reset_with_a_seed_reseeds_and_without_one_continues_the_generators():
    a, b = make_world(B=2, **{"env.num_humans": 4}), make_world(B=2, **{"env.num_humans": 4})
    a.reset(seed=3)
    first = _snapshot(a)
    a.step(np.zeros((2, 1, 2)))
    a.reset(seed=3)  # a seed reseeds: the same episodes again
    np.testing.assert_array_equal(_snapshot(a), first)
    a.reset()  # no seed: the generators go on, so new episodes ...
    assert not np.array_equal(_snapshot(a), first)
    b.reset(seed=3)
    b.reset()  # ... and the same ones for any world that went the same way
    np.testing.assert_array_equal(_snapshot(a), _snapshot(b))


def test_a_reset_world_starts_still_facing_each_goal_and_leaves_the_other_worlds_alone():
    w = make_world(B=3, **{"env.num_robots": 2, "env.num_humans": 3})
    for _ in range(3):
        w.step(np.full((3, 2, 2), 0.5))  # everybody moving
    s = w.state
    before = {k: getattr(s, k).copy() for k in ("robot_pos", "robot_vel", "robot_theta", "human_vel")}
    w.reset_worlds(np.array([1]))
    to_goal = s.robot_goal[1] - s.robot_pos[1]
    np.testing.assert_allclose(s.robot_theta[1], np.arctan2(to_goal[:, 1], to_goal[:, 0]), atol=1e-12)
    assert (s.robot_vel[1] == 0.0).all() and (s.human_vel[1] == 0.0).all()
    assert s.t[1] == 0 and s.t[0] == s.t[2] == 3 and s.robot_active[1].all()
    for k, v in before.items():  # worlds 0 and 2 untouched
        np.testing.assert_array_equal(getattr(s, k)[[0, 2]], v[[0, 2]], err_msg=k)
    assert (before["robot_vel"][[0, 2]] != 0.0).any()
    # the goal lies straight ahead in the heading frame
    ego = w.observations()["ego"].reshape(3, 2, -1)[1]
    np.testing.assert_allclose(ego[:, EGO_GXR], np.linalg.norm(to_goal, axis=-1), atol=1e-5)
    np.testing.assert_allclose(ego[:, EGO_GYR], 0.0, atol=1e-5)
    assert (ego[:, [EGO_VXR, EGO_VYR]] == 0.0).all()


def test_other_robots_are_observed_in_the_ego_frame_within_the_surface_range():
    # robot 0 heads +y; robot 1 at (1, 2) moving (0.5, 0); robot 2 straight behind robot 0 with
    # centres 5.55 m apart: surfaces 4.95 m apart, inside the 5 m range (5.65 m: outside)
    for far, seen, fov in ((5.55, True, 360.0), (5.65, False, 360.0), (5.55, False, 90.0)):
        # (a 90 deg aperture around the heading: robot 1, 27 deg right of it, seen; robot 2 behind not)
        w = make_world(**{"env.num_robots": 3, "env.sensing.fov_angle": fov})
        place(w, [[[0.0, 0.0], [1.0, 2.0], [0.0, -far]]], [[[0.0, 9.0], [9.0, 9.0], [-9.0, -9.0]]])
        s = w.state
        s.robot_theta[0, 0] = s.robot_frame[0, 0] = np.pi / 2
        s.robot_vel[0, 1] = [0.5, 0.0]
        w.refresh()
        obs = w.observations()
        rob, mask = obs["robots"][0, 0], obs["robot_mask"][0, 0]  # robot 0's view of robots 1, 2
        assert mask.tolist() == [True, seen]
        np.testing.assert_allclose(rob[0], [2.0, -1.0, 0.0, -0.5], atol=1e-6)  # x ahead, y left
        np.testing.assert_allclose(rob[1], [-far, 0.0, 0.0, 0.0] if seen else [0.0] * 4, atol=1e-6)
        if fov == 360.0:  # robot 1 (heading 0, world frame) sees robot 0 at (-1, -2)
            np.testing.assert_allclose(obs["robots"][0, 1, 0, :2], [-1.0, -2.0], atol=1e-6)


def test_every_physics_and_reward_setting_reaches_the_component_that_uses_it():
    # non-default values everywhere; each must arrive where it is used (a dropped keyword
    # argument falls back to a default silently)
    ov = {
        "env.num_humans": 3,
        "env.orca.neighbor_dist": 7.5,
        "env.orca.max_neighbors": 4,
        "env.orca.time_horizon": 3.5,
        "env.orca.time_horizon_obst": 2.5,
        "env.social_force.A": 3.0,
        "env.social_force.B": 0.7,
        "env.social_force.KI": 1.5,
        "env.social_force.wall_A": 4.0,
        "env.social_force.wall_B": 0.3,
        "env.sensing.robot_range": 2.5,
        "env.humans.random_goal_change.enabled": True,
        "env.humans.random_goal_change.period": 2.0,
    }
    w = World(load_config(None, ov), 1)
    o, sf = w.orca_params, w.sf_params
    assert (o.neighbor_dist, o.max_neighbors, o.time_horizon, o.time_horizon_obst) == (7.5, 4, 3.5, 2.5)
    assert (sf.A, sf.B, sf.KI, sf.wall_A, sf.wall_B) == (3.0, 0.7, 1.5, 4.0, 0.3)
    assert w.robot_range == 2.5 and w._goal_change_steps == 8  # 2 s / 0.25 s
    assert World(load_config(None, {"env.sensing.fov_range": 4.0}), 1).robot_range == 4.0
    # max_neighbors -1: every other agent of the world (robots included only when visible)
    assert World(load_config(None, {"env.num_humans": 5}), 1).orca_params.max_neighbors == 4
    seen = {"env.num_humans": 5, "env.num_robots": 2, "env.robots.visible_to_humans": True}
    assert World(load_config(None, seen), 1).orca_params.max_neighbors == 6
    assert World(load_config(None, {"env.orca.max_neighbors": 0}), 1).orca_params.max_neighbors == 0
    # a goal-change period of one step is one step; one world unless told otherwise
    one = {"env.humans.random_goal_change.enabled": True, "env.humans.random_goal_change.period": 0.25}
    assert World(load_config(None, one))._goal_change_steps == 1 and World(load_config(None)).B == 1
    for social, keys, attrs in (
        ("distance", {"reward.distance.d_disc": 0.4, "reward.distance.k_d": 3.0}, ("d_disc", "k_d")),
        ("velocity", {"reward.velocity.d_p": 1.5, "reward.velocity.k_v": 0.8}, ("d_p", "k_v")),
        ("proxemic", {"reward.proxemic.lam": 7.5, "reward.proxemic.resolution": 0.2}, ("lam", "resolution")),
        (
            "proxemic_anisotropic",
            {"reward.proxemic.lam": 3.0, "reward.proxemic.resolution": 0.1},
            ("lam", "resolution"),
        ),
    ):
        p = World(load_config(None, {"reward.social": social, **keys}), 1).social.params
        assert tuple(getattr(p, a) for a in attrs) == tuple(keys.values()), social
