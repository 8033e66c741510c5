"""World physics, rewards and bad input, with hand-built states."""

import numpy as np
import pytest

from multiprox.config import ConfigError, load_config
from multiprox.env import VectorEnv, parallel_env
from multiprox.env.sensing import flatten_obs, unflatten_obs
from multiprox.env.world import OUTCOME_COLLISION, OUTCOME_SUCCESS, OUTCOME_TIMEOUT, World


def make_world(B=1, **ov):
    base = {"env.num_humans": 2, "env.num_robots": 1}
    base.update(ov)
    w = World(load_config(None, base), B)
    w.reset(seed=0)
    return w


def place(w, robot_pos, robot_goal, human_pos, human_goal=None, human_vel=None, theta=None):
    s = w.state
    s.robot_pos[:] = np.asarray(robot_pos, float)
    s.robot_goal[:] = np.asarray(robot_goal, float)
    s.robot_vel[:] = 0.0
    s.human_pos[:] = np.asarray(human_pos, float)
    s.human_goal[:] = np.asarray(human_goal if human_goal is not None else human_pos, float)
    s.human_vel[:] = 0.0 if human_vel is None else np.asarray(human_vel, float)
    if theta is not None:
        s.robot_theta[:] = theta
    w.refresh()


def test_same_seed_same_episode_bit_for_bit():
    def run(seed, noise_first):
        if noise_first:  # unrelated random draws before must not matter
            np.random.default_rng().random(100)
            np.random.random(10)
        env = VectorEnv(3, num_robots=2, num_humans=8)
        obs = env.reset(seed=seed)
        rng = np.random.default_rng(123)
        traj = [env.world.state.human_pos.copy()]
        for _ in range(150):
            obs, r, te, tr, info = env.step(rng.uniform(-1, 1, (3, 2, 2)))
            traj.append(np.concatenate([env.world.state.human_pos.reshape(-1), r.reshape(-1)]))
        return traj

    a, b = run(7, False), run(7, True)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    c = run(8, False)
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize("model", ["orca", "social_force", "mixed"])
@pytest.mark.parametrize("scenario", ["circle_crossing", "corridor"])
def test_vector_env_seeding_is_deterministic_for_every_human_model(model, scenario):
    """Same seed: the same episodes bit for bit, auto-resets (and mixed crowds' model draws)
    included, whatever ran before; another seed differs."""
    def run(seed, B=3, noise_first=False):
        if noise_first:
            np.random.default_rng().random(100)
            np.random.random(10)
        env = VectorEnv(B, scenario=scenario, num_robots=2, num_humans=8, time_limit=30, human_model=model,
                        **{"env.robots.visible_to_humans": True})
        env.reset(seed=seed)
        rng = np.random.default_rng(123)
        traj = []
        for _ in range(80):  # several episodes per world
            obs, r, te, tr, info = env.step(rng.uniform(-1, 1, (B, 2, 2)))
            traj.append(np.concatenate([env.world.state.human_pos.reshape(-1), r.reshape(-1),
                                        env.world.state.human_sf.reshape(-1)]))
        return traj, env

    (a, env), (b, _) = run(7), run(7, noise_first=True)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    c, _ = run(8)
    assert not np.array_equal(a[0], c[0])
    if model == "mixed":
        assert 0 < env.world.state.human_sf.mean() < 1


def test_robot_moves_in_robot_frame_and_potential_reward():
    w = make_world(**{"env.num_humans": 0})
    place(w, [[0.0, 0.0]], [[0.0, 5.0]], np.zeros((0, 2)), theta=np.pi / 2)  # heading +y
    res = w.step(np.array([[[1.0, 0.0]]]))  # forward in the robot frame = +y in the world
    np.testing.assert_allclose(w.state.robot_pos[0, 0], [0.0, 0.25], atol=1e-12)
    np.testing.assert_allclose(res.reward[0, 0], 0.25, atol=1e-12)  # d_prev - d_now
    # action norm is clipped to v_pref
    res = w.step(np.array([[[3.0, 4.0]]]))
    assert np.linalg.norm(w.state.robot_vel[0, 0]) == pytest.approx(1.0)


def test_collision_is_evaluated_after_the_action():
    w = make_world(**{"env.num_humans": 1})
    # human standing 1.0 m ahead (centre); robot moves 0.25 m -> centres 0.75 apart > 0.6: no collision
    place(w, [[0.0, 0.0]], [[0.0, 9.0]], [[1.0, 0.0]], theta=0.0)
    res = w.step(np.array([[[1.0, 0.0]]]))
    assert not res.terminated[0, 0]
    # next step ends 0.5 m apart < 0.6: collision now, not one step later
    w.state.human_vel[:] = 0.0
    w.state.human_goal[:] = w.state.human_pos
    res = w.step(np.array([[[1.0, 0.0]]]))
    assert res.terminated[0, 0] and res.outcome[0, 0] == OUTCOME_COLLISION
    assert res.reward[0, 0] == -10.0
    assert not w.state.robot_active[0, 0]


def test_collision_cannot_tunnel():
    w = make_world(**{"env.num_humans": 1})
    # a human walking straight through the robot's path between two samples
    place(w, [[0.0, 0.0]], [[9.0, 0.0]], [[0.45, 0.0]], theta=0.0)
    s = w.state
    s.human_vel[:] = 0.0
    res = w.step(np.array([[[-1.0, 0.0]]]))  # robot backs off, ends 0.7 away but started 0.45 away
    assert res.outcome[0, 0] == OUTCOME_COLLISION


def test_goal_reached_and_success_reward():
    w = make_world(**{"env.num_humans": 0})
    place(w, [[0.0, 0.0]], [[0.4, 0.0]], np.zeros((0, 2)), theta=0.0)
    res = w.step(np.array([[[1.0, 0.0]]]))  # ends 0.15 from the goal < radius 0.3
    assert res.outcome[0, 0] == OUTCOME_SUCCESS and res.reward[0, 0] == 10.0


def test_time_limit_truncates():
    w = make_world(**{"env.num_humans": 0, "env.time_limit": 5})
    place(w, [[0.0, 0.0]], [[9.0, 0.0]], np.zeros((0, 2)))
    for _ in range(5):
        res = w.step(np.zeros((1, 1, 2)))
    assert res.truncated[0, 0] and not res.terminated[0, 0] and res.outcome[0, 0] == OUTCOME_TIMEOUT
    assert w.episode_done()[0]


def test_time_limit_step_ends_every_robot_and_keeps_terminations():
    # robot 0 arrives exactly in the time-limit step (0.75 m at 0.25 m/step, radius 0.3: step 2);
    # robot 1 is still on its way. Both are truncated; robot 0 is terminated too (success).
    w = make_world(**{"env.num_humans": 0, "env.num_robots": 2, "env.time_limit": 2})
    place(w, [[0.0, 0.0], [5.0, 5.0]], [[0.75, 0.0], [5.0, 9.0]], np.zeros((0, 2)), theta=0.0)
    res = w.step(np.array([[[1.0, 0.0], [0.0, 0.0]]]))
    assert not res.terminated.any() and not res.truncated.any()
    res = w.step(np.array([[[1.0, 0.0], [0.0, 0.0]]]))
    np.testing.assert_array_equal(res.terminated[0], [True, False])
    np.testing.assert_array_equal(res.truncated[0], [True, True])
    np.testing.assert_array_equal(res.outcome[0], [OUTCOME_SUCCESS, OUTCOME_TIMEOUT])
    assert res.reward[0, 0] == pytest.approx(10.0) and w.episode_done()[0]
    # the PettingZoo shell reports the same, so every reported robot is done in that step
    env = parallel_env(num_robots=2, num_humans=0, time_limit=2)
    env.reset(seed=0)
    env.world.state = w.state.copy()
    env.world.state.t[:] = 1
    env.world.state.robot_pos[0] = [[0.25, 0.0], [5.0, 5.0]]  # robot 0 arrives in this step
    env.world.state.robot_active[:] = True
    env.world.refresh()
    obs, rew, term, trunc, info = env.step({"robot_0": np.array([2.0, 0.0]), "robot_1": np.zeros(2)})
    assert term == {"robot_0": True, "robot_1": False} and trunc == {"robot_0": True, "robot_1": True}
    assert [info[a]["outcome"] for a in ("robot_0", "robot_1")] == [OUTCOME_SUCCESS, OUTCOME_TIMEOUT]
    assert rew["robot_0"] == pytest.approx(10.0) and info["robot_0"]["reward_success"] == 10.0
    assert env.agents == []


def test_observation_in_robot_frame():
    w = make_world(**{"env.num_humans": 2})
    place(w, [[1.0, 1.0]], [[1.0, 6.0]], [[1.0, 3.0], [20.0, 20.0]], theta=np.pi / 2)
    obs = w.observations()
    # a human 2 m ahead (world +y) is at (+2, 0) in the robot frame; the far one is undetected
    np.testing.assert_allclose(obs["humans"][0, 0, 0], [2.0, 0.0], atol=1e-6)
    assert obs["human_mask"][0, 0].tolist() == [True, False]
    np.testing.assert_allclose(obs["humans"][0, 0, 1], [0.0, 0.0])
    np.testing.assert_allclose(obs["ego"][0, 0, 4:6], [5.0, 0.0], atol=1e-6)  # goal ahead
    flat = flatten_obs(obs)
    back = unflatten_obs(flat, 2, 0)
    for k in obs:
        np.testing.assert_allclose(back[k], obs[k])


def test_narrow_fov_detects_only_in_front():
    w = make_world(**{"env.num_humans": 2, "env.sensing.fov_angle": 90.0})
    place(w, [[0.0, 0.0]], [[9.0, 0.0]], [[2.0, 0.5], [-2.0, 0.0]], theta=0.0)
    assert w.sensed.human_detected[0, 0].tolist() == [True, False]


def test_surface_distance_range():
    w = make_world(**{"env.num_humans": 2})
    # surface distance = centre distance - 0.6; 5.5 -> 4.9 detected, 5.7 -> 5.1 not
    place(w, [[0.0, 0.0]], [[9.0, 0.0]], [[5.5, 0.0], [0.0, 5.7]])
    assert w.sensed.human_detected[0, 0].tolist() == [True, False]


def test_corridor_walls_hold_humans():
    env = VectorEnv(4, scenario="corridor", num_humans=15, num_robots=1)
    env.reset(seed=5)
    half = env.cfg.env.corridor.width / 2
    L = env.cfg.env.corridor.length / 2
    worst = 0.0
    for _ in range(300):
        env.step(np.zeros((4, 1, 2)))
        hp, hr = env.world.state.human_pos, env.world.state.human_radius
        inside = np.abs(hp[..., 1]) < L
        over = np.where(inside, np.abs(hp[..., 0]) + hr - half, -1)
        worst = max(worst, over.max())
    assert worst <= 0.02, f"a human penetrated a wall by {worst:.3f} m"


def test_robot_wall_collision():
    w = make_world(**{"env.scenario": "corridor", "env.num_humans": 0})
    place(w, [[3.9, 0.0]], [[3.9, 8.0]], np.zeros((0, 2)), theta=0.0)
    res = w.step(np.array([[[1.0, 0.0]]]))  # +x into the right wall at x = 4.25
    assert res.outcome[0, 0] == OUTCOME_COLLISION


def test_humans_get_new_goals_and_never_teleport():
    env = VectorEnv(2, num_humans=10)
    env.reset(seed=1)
    prev = env.world.state.human_pos.copy()
    goals0 = env.world.state.human_goal.copy()
    for _ in range(100):
        env.step(np.zeros((2, 1, 2)))
        cur = env.world.state.human_pos
        done = env.world.state.t == 0  # freshly reset worlds respawn everyone
        step = np.linalg.norm(cur - prev, axis=-1)[~done]
        assert step.max() <= 1.5 * 0.25 + 1e-9
        prev = cur.copy()
    assert not np.allclose(env.world.state.human_goal, goals0)


def test_robots_invisible_to_humans_by_default():
    def human_vel(visible):
        w = make_world(**{"env.num_humans": 1, "env.robots.visible_to_humans": visible})
        place(w, [[0.0, 0.0]], [[-9.0, 0.0]], [[2.0, 0.2]], human_goal=[[-8.0, 0.2]], theta=np.pi)
        w.step(np.zeros((1, 1, 2)))
        return w.state.human_vel[0, 0].copy()

    v_blind, v_seen = human_vel(False), human_vel(True)
    np.testing.assert_allclose(v_blind, [-1.0, 0.0], atol=1e-9)  # walks straight through
    assert np.linalg.norm(v_seen - v_blind) > 1e-3  # reacts to the visible robot


def test_vector_env_auto_reset_and_final_obs():
    env = VectorEnv(2, num_humans=0, time_limit=3)
    env.reset(seed=0)
    for _ in range(3):
        obs, r, te, tr, info = env.step(np.zeros((2, 1, 2)))
    assert tr.all() and info["world_done"].all()
    assert info["active"].all()  # new episodes
    assert (env.world.state.t == 0).all()
    assert not np.allclose(info["final_obs"]["ego"], obs["ego"])


def test_multi_robot_agents_leave_and_their_actions_are_ignored():
    env = parallel_env(num_robots=3, num_humans=0)
    env.reset(seed=0)
    # drive robot_0 onto its goal: teleport it next to the goal by hand
    s = env.world.state
    s.robot_pos[0, 0] = s.robot_goal[0, 0] - np.array([0.35, 0.0])
    s.robot_theta[0, 0] = 0.0
    env.world.refresh()
    obs, rew, term, trunc, info = env.step({a: np.array([0.5, 0.0]) if a == "robot_0" else np.zeros(2)
                                            for a in env.agents})
    assert term["robot_0"] and rew["robot_0"] == 10.0 and info["robot_0"]["outcome"] == OUTCOME_SUCCESS
    assert not info["robot_0"]["active"] and info["robot_1"]["active"]
    assert env.agents == ["robot_1", "robot_2"]
    # an action for the finished robot is ignored (not even validated), the others still apply
    pos0 = s.robot_pos[0, 0].copy()
    obs, rew, term, trunc, info = env.step({"robot_0": np.array([np.nan, 7.0]),
                                            "robot_1": np.array([1.0, 0.0]), "robot_2": np.zeros(2)})
    assert set(obs) == {"robot_1", "robot_2"}
    np.testing.assert_array_equal(s.robot_pos[0, 0], pos0)
    assert np.linalg.norm(s.robot_vel[0, 1]) == pytest.approx(1.0)
    with pytest.raises(ValueError, match=r"live agent\(s\) \['robot_2'\]"):
        env.step({"robot_1": np.zeros(2)})
    with pytest.raises(ValueError, match="unknown agent 'robot_9'"):
        env.step({"robot_1": np.zeros(2), "robot_2": np.zeros(2), "robot_9": np.zeros(2)})


@pytest.mark.parametrize("bad,match", [
    (np.array([np.nan, 0.0]), "non-finite action for robot_1"),
    (np.array([np.inf, 0.0]), "non-finite action for robot_1"),
    (np.zeros(3), "shape"),
])
def test_bad_actions_rejected_and_world_unchanged(bad, match):
    env = parallel_env(num_robots=2, num_humans=4)
    env.reset(seed=0)
    before = env.world.state.copy()
    with pytest.raises(ValueError, match=match):
        env.step({"robot_0": np.zeros(2), "robot_1": bad})
    after = env.world.state
    for f in before.__dataclass_fields__:
        assert np.array_equal(getattr(before, f), getattr(after, f)), f


def test_vector_env_bad_actions():
    env = VectorEnv(2, num_robots=2, num_humans=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 2)))
    a = np.zeros((2, 2, 2))
    a[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match="robot_0 in world 1"):
        env.step(a)


def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match="env.nmu_humans"):
        load_config(None, {"env.nmu_humans": 3})
    p = tmp_path / "c.yaml"
    p.write_text("env:\n  sensing:\n    fov_angle: 400\n")
    with pytest.raises(ConfigError, match="env.sensing.fov_angle"):
        load_config(p)
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.yaml")
    with pytest.raises(TypeError, match="unknown environment option"):
        parallel_env(num_hmans=3)


def test_all_shipped_configs_load():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "configs"
    files = sorted(root.glob("*.yaml")) + sorted((root / "paper").glob("*.yaml"))
    assert len(files) >= 22
    for f in files:
        cfg = load_config(f)
        if f.parent.name == "paper":
            sc, rest = (("circle_crossing", f.stem[16:]) if f.stem.startswith("circle_crossing")
                        else ("corridor", f.stem[9:]))
            net, rw = rest.split("_", 1)
            assert (cfg.env.scenario, cfg.policy.network, cfg.reward.social) == (sc, net, rw), f


@pytest.mark.parametrize("social", ["proxemic", "proxemic_anisotropic", "distance", "velocity"])
def test_social_term_on_acting_robots_only_is_bit_identical(social):
    """The world evaluates the social term on the acting robots only; the result equals the
    term on all B x K rows (the previous computation, written out here) bit for bit."""
    from multiprox.env.sensing import rotate_to_frame
    from multiprox.reward.terms import SocialInputs

    w = World(load_config(None, {"env.num_humans": 6, "env.num_robots": 3,
                                 "reward.social": social}), 6)
    w.reset(seed=3)
    checked = {"steps": 0, "inactive": 0}
    own = w._social_step

    def all_rows(s, acting):
        r, c = own(s, acting)
        sen, th = w.sensed, s.robot_theta
        hv = rotate_to_frame(np.broadcast_to(s.human_vel[:, None], sen.human_rel.shape),
                             th[:, :, None])
        n = w.B * w.K
        inputs = SocialInputs(sen.human_rel.reshape(n, -1, 2), hv.reshape(n, -1, 2),
                              rotate_to_frame(s.robot_vel, th).reshape(n, 2),
                              sen.human_surface.reshape(n, -1), sen.human_detected.reshape(n, -1),
                              np.ones((n, w.H), dtype=bool))
        r_all, c_all = w.social(inputs, s.social_carry.reshape(-1))
        r_all, c_all = r_all.reshape(w.B, w.K), c_all.reshape(w.B, w.K)
        assert np.array_equal(r[acting], r_all[acting]) and np.array_equal(c[acting], c_all[acting])
        assert (r[~acting] == 0).all() and np.array_equal(c[~acting], s.social_carry[~acting])
        checked["steps"] += 1
        checked["inactive"] += int((~acting).sum())
        return r, c

    w._social_step = all_rows
    rng = np.random.default_rng(0)
    for _ in range(60):
        w.step(rng.uniform(-1.5, 1.5, (6, 3, 2)))
        done = w.episode_done()
        if done.any():
            w.reset_worlds(np.flatnonzero(done))
    assert checked["steps"] == 60 and checked["inactive"] > 20   # robots that had left were seen


def test_base_reward_builds_no_social_inputs():
    w = make_world(B=4, **{"env.num_humans": 5, "env.num_robots": 2})

    def boom(*a, **k):
        raise AssertionError("social inputs built for the base reward")

    w._social_inputs = boom
    rng = np.random.default_rng(1)
    for _ in range(30):
        res = w.step(rng.uniform(-1, 1, (4, 2, 2)))
        assert (res.reward_terms["social"] == 0).all() and (w.state.social_carry == 0).all()
        w.reset_worlds(np.flatnonzero(w.episode_done()))
    w.refresh()
