"""The observation / action frame (env.observation.frame): heading, world, goal."""

import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from multiprox.config import ConfigError, load_config
from multiprox.env import parallel_env
from multiprox.env.sensing import rotate_to_frame
from multiprox.env.world import World
from multiprox.eval.runner import OrcaPolicy, StraightPolicy, run_suite

FRAMES = ("heading", "world", "goal")


def make_world(frame, B=1, **ov):
    base = {"env.num_humans": 2, "env.num_robots": 1, "env.observation.frame": frame}
    base.update(ov)
    w = World(load_config(None, base), B)
    w.reset(seed=0)
    return w


def place(w, robot_pos, robot_goal, human_pos, theta=None):
    s = w.state
    s.robot_pos[:] = np.asarray(robot_pos, float)
    s.robot_goal[:] = np.asarray(robot_goal, float)
    s.robot_vel[:] = 0.0
    s.human_pos[:] = np.asarray(human_pos, float)
    s.human_goal[:] = s.human_pos
    s.human_vel[:] = 0.0
    if theta is not None:
        s.robot_theta[:] = theta
    w.refresh()


def test_unknown_frame_is_a_config_error():
    with pytest.raises(ConfigError, match="env.observation.frame"):
        load_config(None, {"env.observation.frame": "body"})


def test_world_frame_observations_are_world_offsets():
    w = make_world("world")
    place(w, [[1.0, 2.0]], [[-3.0, 5.0]], [[2.0, 2.0], [1.0, -1.0]], theta=0.7)
    w.step(np.array([[[0.0, 0.0]]]))
    w.state.robot_vel[:] = [0.3, -0.4]
    ego = w.observations()["ego"][0, 0]
    np.testing.assert_allclose(ego[4:6], [-4.0, 3.0], atol=1e-6)  # goal offset = world offset
    np.testing.assert_allclose(ego[6:8], [0.3, -0.4], atol=1e-6)  # velocity = world velocity
    np.testing.assert_allclose(w.observations()["humans"][0, 0], [[1.0, 0.0], [0.0, -3.0]], atol=1e-6)
    # the heading (FOV direction) is still reported in cos th, sin th
    np.testing.assert_allclose(ego[8:10], [math.cos(0.7), math.sin(0.7)], atol=1e-6)
    # an action (1, 0) moves along world +x whatever the heading
    w.state.robot_vel[:] = 0.0
    w.step(np.array([[[1.0, 0.0]]]))
    np.testing.assert_allclose(w.state.robot_pos[0, 0], [1.25, 2.0], atol=1e-12)


def test_goal_frame_is_fixed_while_the_robot_moves_sideways():
    w = make_world("goal", **{"env.num_humans": 0})
    place(w, [[0.0, 0.0]], [[0.0, 5.0]], np.zeros((0, 2)))
    assert w.state.robot_frame[0, 0] == pytest.approx(math.pi / 2)
    ego = w.observations()["ego"][0, 0]
    np.testing.assert_allclose(ego[4:6], [5.0, 0.0], atol=1e-6)  # x axis towards the goal
    for step in range(1, 5):
        w.step(np.array([[[0.0, 1.0]]]))  # frame +y = world -x (sideways, left of the goal line)
        np.testing.assert_allclose(w.state.robot_pos[0, 0], [-0.25 * step, 0.0], atol=1e-12)
        assert w.state.robot_frame[0, 0] == pytest.approx(math.pi / 2)  # the frame did not turn ...
        assert w.state.robot_theta[0, 0] == pytest.approx(math.pi)  # ... the heading did
        # world goal offset (0.25 step, 5) seen from the frame at pi/2: (5, -0.25 step)
        np.testing.assert_allclose(w.observations()["ego"][0, 0, 4:6], [5.0, -0.25 * step], atol=1e-6)


def test_heading_frame_turns_with_the_velocity():
    w = make_world("heading", **{"env.num_humans": 0})
    place(w, [[0.0, 0.0]], [[0.0, 5.0]], np.zeros((0, 2)), theta=math.pi / 2)
    w.step(np.array([[[0.0, 1.0]]]))  # frame +y = world -x
    np.testing.assert_allclose(w.state.robot_pos[0, 0], [-0.25, 0.0], atol=1e-12)
    assert w.state.robot_frame[0, 0] == pytest.approx(math.pi)  # now the heading is -x
    # the goal offset (0.25, 5) seen along -x: (-0.25, -5)
    np.testing.assert_allclose(w.observations()["ego"][0, 0, 4:6], [-0.25, -5.0], atol=1e-6)


@pytest.mark.parametrize("frame,straight", [("world", True), ("goal", True), ("heading", False)])
def test_constant_action_straight_line(frame, straight):
    w = make_world(frame, **{"env.num_humans": 0, "env.time_limit": 50})
    place(w, [[0.0, 0.0]], [[100.0, 100.0]], np.zeros((0, 2)), theta=0.0)
    p = [w.state.robot_pos[0, 0].copy()]
    for _ in range(12):
        w.step(np.array([[[0.6, 0.8]]]))
        p.append(w.state.robot_pos[0, 0].copy())
    d = np.diff(np.array(p), axis=0)
    same = np.allclose(d, d[0], atol=1e-12)
    assert same == straight
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 0.25, atol=1e-12)


def _drive_same_world_motion(frame, social, fov_angle):
    """Three worlds from the same seed, driven by the same world-frame velocities converted into
    each frame: physics, detection and rewards must not depend on the frame."""
    w = make_world(
        frame, B=3, **{"env.num_humans": 6, "reward.social": social, "env.sensing.fov_angle": fov_angle}
    )
    rng = np.random.default_rng(5)
    out = []
    for _ in range(30):
        v_world = rng.uniform(-1.0, 1.0, (3, 1, 2))
        res = w.step(rotate_to_frame(v_world, w.state.robot_frame))
        out.append((w.state.robot_pos.copy(), res.reward.copy(), w.sensed.human_detected.copy()))
    return out


@pytest.mark.parametrize("social", ["proxemic", "velocity"])
def test_frame_changes_nothing_but_the_interface(social):
    ref = _drive_same_world_motion("heading", social, 120.0)
    for frame in ("world", "goal"):
        got = _drive_same_world_motion(frame, social, 120.0)
        for (p0, r0, d0), (p1, r1, d1) in zip(ref, got):
            np.testing.assert_allclose(p1, p0, atol=1e-9)
            np.testing.assert_array_equal(d1, d0)
            np.testing.assert_allclose(r1, r0, atol=1e-9)
        assert any(np.abs(r).sum() > 0 for _, r, _ in ref)


@pytest.mark.parametrize("policy", [StraightPolicy, OrcaPolicy])
def test_reference_policies_do_not_depend_on_the_frame(policy):
    aggs = []
    for frame in FRAMES:
        cfg = load_config(None, {"env.num_humans": 5, "env.observation.frame": frame})
        out = run_suite(cfg, policy(), episodes=6, seed=3, record=False)
        aggs.append([(e["outcome"], e["TL"]) for e in out["episodes"]])
    for a in aggs[1:]:
        assert [o for o, _ in a] == [o for o, _ in aggs[0]]
        np.testing.assert_allclose([t for _, t in a], [t for _, t in aggs[0]], atol=1e-6)


@pytest.mark.parametrize("frame", ["world", "goal"])
def test_parallel_api_per_frame(frame):
    env = parallel_env(num_robots=3, num_humans=5, **{"env.observation.frame": frame})
    parallel_api_test(env, num_cycles=120)
    parallel_seed_test(lambda: parallel_env(num_robots=2, num_humans=5, **{"env.observation.frame": frame}))
