"""World physics, rewards and bad input, with hand-built states."""

import math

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
        env = VectorEnv(
            B,
            scenario=scenario,
            num_robots=2,
            num_humans=8,
            time_limit=30,
            human_model=model,
            **{"env.robots.visible_to_humans": True},
        )
        env.reset(seed=seed)
        rng = np.random.default_rng(123)
        traj = []
        for _ in range(80):  # several episodes per world
            obs, r, te, tr, info = env.step(rng.uniform(-1, 1, (B, 2, 2)))
            traj.append(
                np.concatenate(
                    [
                        env.world.state.human_pos.reshape(-1),
                        r.reshape(-1),
                        env.world.state.human_sf.reshape(-1),
                    ]
                )
            )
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
    obs, rew, term, trunc, info = env.step(
        {a: np.array([0.5, 0.0]) if a == "robot_0" else np.zeros(2) for a in env.agents}
    )
    assert term["robot_0"] and rew["robot_0"] == 10.0 and info["robot_0"]["outcome"] == OUTCOME_SUCCESS
    assert not info["robot_0"]["active"] and info["robot_1"]["active"]
    assert env.agents == ["robot_1", "robot_2"]
    # an action for the finished robot is ignored (not even validated), the others still apply
    pos0 = s.robot_pos[0, 0].copy()
    obs, rew, term, trunc, info = env.step(
        {"robot_0": np.array([np.nan, 7.0]), "robot_1": np.array([1.0, 0.0]), "robot_2": np.zeros(2)}
    )
    assert set(obs) == {"robot_1", "robot_2"}
    np.testing.assert_array_equal(s.robot_pos[0, 0], pos0)
    assert np.linalg.norm(s.robot_vel[0, 1]) == pytest.approx(1.0)
    with pytest.raises(ValueError, match=r"live agent\(s\) \['robot_2'\]"):
        env.step({"robot_1": np.zeros(2)})
    with pytest.raises(ValueError, match="unknown agent 'robot_9'"):
        env.step({"robot_1": np.zeros(2), "robot_2": np.zeros(2), "robot_9": np.zeros(2)})


@pytest.mark.parametrize(
    "bad,match",
    [
        (np.array([np.nan, 0.0]), "non-finite action for robot_1"),
        (np.array([np.inf, 0.0]), "non-finite action for robot_1"),
        (np.zeros(3), "shape"),
    ],
)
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
            sc, rest = (
                ("circle_crossing", f.stem[16:])
                if f.stem.startswith("circle_crossing")
                else ("corridor", f.stem[9:])
            )
            net, rw = rest.split("_", 1)
            assert (cfg.env.scenario, cfg.policy.network, cfg.reward.social) == (sc, net, rw), f


@pytest.mark.parametrize("social", ["proxemic", "proxemic_anisotropic", "distance", "velocity"])
def test_social_term_on_acting_robots_only_is_bit_identical(social):
    """The world evaluates the social term on the acting robots only; the result equals the
    term on all B x K rows (the previous computation, written out here) bit for bit."""
    from multiprox.env.sensing import rotate_to_frame
    from multiprox.reward.terms import SocialInputs

    w = World(load_config(None, {"env.num_humans": 6, "env.num_robots": 3, "reward.social": social}), 6)
    w.reset(seed=3)
    checked = {"steps": 0, "inactive": 0}
    own = w._social_step

    def all_rows(s, acting):
        r, c = own(s, acting)
        sen, th = w.sensed, s.robot_theta
        hv = rotate_to_frame(np.broadcast_to(s.human_vel[:, None], sen.human_rel.shape), th[:, :, None])
        n = w.B * w.K
        inputs = SocialInputs(
            sen.human_rel.reshape(n, -1, 2),
            hv.reshape(n, -1, 2),
            rotate_to_frame(s.robot_vel, th).reshape(n, 2),
            sen.human_surface.reshape(n, -1),
            sen.human_detected.reshape(n, -1),
        )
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
    assert checked["steps"] == 60 and checked["inactive"] > 20  # robots that had left were seen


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


# ----------------------------------------------------------------- pinned by mutation testing
def test_wall_contact_hand_cases():
    from multiprox.env.world import _wall_contact, _wall_edges

    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])  # counter-clockwise
    pts = np.array(
        [
            [
                [0.5, -0.2],
                [0.5, -0.3],
                [0.5, 0.5],
                [2.0, 0.5],
                [1.25, 1.25],
                [-0.25, -0.25],
                [1.2, 1.1],
                [0.5, 1.05],
            ]
        ]
    )
    radius = np.array([[0.3, 0.3, 0.1, 0.3, 0.3, 0.3, 0.3, 0.1]])
    # 0.2 < 0.3 | exactly 0.3 is no contact | inside | far | 0.354 from the corner (0.25 from the
    # edges' extensions) x2 | 0.224 from the corner | 0.05 above the top edge
    expect = [True, False, True, False, False, False, True, True]
    assert _wall_contact(pts, radius, *_wall_edges([square])).tolist() == [expect]
    # two polygons: each point tested against each
    other = square + [3.0, 0.0]
    two = _wall_contact(
        np.array([[[3.5, 0.5], [0.5, 0.5], [2.0, 0.5]]]), np.full((1, 3), 0.1), *_wall_edges([square, other])
    )
    assert two.tolist() == [[True, True, False]]
    # a slanted edge: inside / outside by the sign of the cross product, not by the distance
    tri = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    t = _wall_contact(
        np.array([[[0.5, 0.5], [1.5, 1.5], [1.2, 0.3]]]), np.full((1, 3), 0.1), *_wall_edges([tri])
    )
    assert t.tolist() == [[True, False, True]]


def test_proxemic_params_follow_the_config():
    from multiprox.env.world import proxemic_params
    from multiprox.reward.proxemic import DEFAULT_ZONES, ProxemicParams, ProxemicZone

    assert proxemic_params(load_config(None, {})) == ProxemicParams()  # paper defaults
    cfg = load_config(
        None,
        {
            "reward.proxemic.lam": 3.0,
            "reward.proxemic.resolution": 0.2,
            "reward.proxemic.kernel_sigma": 2.0,
            "reward.proxemic.aniso_speed_threshold": 0.1,
            "env.sensing.fov_range": 4.0,
            "env.sensing.fov_angle": 180.0,
        },
    )
    p = proxemic_params(cfg)
    assert p.zones == DEFAULT_ZONES
    one = load_config(None, {"reward.proxemic.zones": {"near": [0.1, 0.5, 2.0]}})
    assert proxemic_params(one).zones == (ProxemicZone("near", 0.1, 0.5, 2.0),)
    assert (p.lam, p.resolution, p.kernel_sigma, p.aniso_speed_threshold) == (3.0, 0.2, 2.0, 0.1)
    assert p.fov_range == 4.0 and p.fov_angle == pytest.approx(np.pi)


def test_refresh_recomputes_goal_distances():
    w = make_world()
    place(w, [[[1.0, 1.0]]], [[[4.0, 5.0]]], [[[9.0, 9.0], [-9.0, 9.0]]])
    assert w.state.d_goal.tolist() == [[5.0]]


def test_orca_humans_head_for_their_goals_and_ignore_robots_that_left():
    # two humans far apart walk straight at v_pref (diagonal: the norm is per human), a human
    # near its goal asks for to_goal; a robot that finished stands in the first one's way
    w = make_world(
        **{
            "env.num_humans": 2,
            "env.num_robots": 2,
            "env.robots.visible_to_humans": True,
            "env.humans.v_pref_range": [1.0, 1.0],
        }
    )
    place(
        w,
        [[[0.6, 0.8], [20.0, 20.0]]],
        [[[9.0, 9.0], [21.0, 21.0]]],
        [[[0.0, 0.0], [30.0, -30.0]]],
        human_goal=[[[3.0, 4.0], [30.5, -30.0]]],
    )
    w.state.human_vpref[:] = 1.0
    w.state.robot_active[0, 0] = False
    w.step(np.zeros((1, 2, 2)))
    np.testing.assert_allclose(w.state.human_vel[0], [[0.6, 0.8], [0.5, 0.0]], atol=1e-9)


@pytest.mark.parametrize("visible", [False, True])
def test_orca_radius_includes_pad_and_safety_space(visible):
    # humans (and a visible robot) on a collision course: the world's ORCA step is the kernel's
    # with radius + radius_pad + safety_space (0.16 m by default) for every agent
    from multiprox.env.orca import compute_velocities

    w = make_world(**{"env.num_humans": 2, "env.num_robots": 1, "env.robots.visible_to_humans": visible})
    place(
        w,
        [[[1.0, -1.5]]],
        [[[1.0, 5.0]]],
        [[[0.0, 0.0], [2.0, 0.05]]],
        human_goal=[[[4.0, 0.0], [-2.0, 0.0]]],
    )
    w.state.robot_vel[:] = [[[0.0, 1.0]]]
    s, pad = w.state, 0.16
    pref = (s.human_goal - s.human_pos) / np.linalg.norm(s.human_goal - s.human_pos, axis=-1)[..., None]
    pref = pref * s.human_vpref[..., None]
    if visible:
        want = compute_velocities(
            np.concatenate([s.human_pos, s.robot_pos], 1),
            np.concatenate([s.human_vel, s.robot_vel], 1),
            np.concatenate([pref, s.robot_vel], 1),
            np.concatenate([s.human_radius, s.robot_radius], 1) + pad,
            np.concatenate([s.human_vpref, s.robot_vpref], 1),
            params=w.orca_params,
            dt=w.dt,
            compute_mask=np.array([[True, True, False]]),
        )[:, :2]
    else:
        want = compute_velocities(
            s.human_pos, s.human_vel, pref, s.human_radius + pad, s.human_vpref, params=w.orca_params, dt=w.dt
        )
    got = w._orca(s)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert np.abs(got - pref).max() > 0.05  # they do avoid each other


def test_global_state_layout_by_hand():
    w = make_world(**{"env.num_humans": 2, "env.num_robots": 2})
    place(
        w,
        [[[1.0, 2.0], [3.0, 4.0]]],
        [[[5.0, 6.0], [7.0, 8.0]]],
        [[[9.0, 10.0], [11.0, 12.0]]],
        human_vel=[[[0.5, -0.5], [0.25, 0.75]]],
        theta=[[0.5, -1.0]],
    )
    w.state.robot_vel[:] = [[[0.1, 0.2], [0.3, 0.4]]]
    w.state.robot_active[0, 1] = False
    g = w.global_state()
    assert g.dtype == np.float32 and g.shape == (1, w.state_dim) == (1, 8 * 2 + 4 * 2)
    want = [
        1,
        2,
        0.1,
        0.2,
        5,
        6,
        0.5,
        1,
        3,
        4,
        0.3,
        0.4,
        7,
        8,
        -1,
        0,  # robots: pos vel goal th act
        9,
        10,
        0.5,
        -0.5,
        11,
        12,
        0.25,
        0.75,
    ]  # humans: pos vel
    np.testing.assert_array_equal(g[0], np.asarray(want, np.float32))


def test_unseen_robots_observe_as_zeros_and_the_time_limit_ends_the_episode():
    w = make_world(
        **{"env.num_humans": 0, "env.num_robots": 3, "env.time_limit": 2, "env.sensing.robot_range": 2.0}
    )
    place(
        w,
        [[[0.0, 0.0], [1.0, 0.0], [9.0, 0.0]]],
        [[[0.0, 9.0], [1.0, 9.0], [9.0, 9.0]]],
        np.zeros((1, 0, 2)),
        theta=[[0.0, 0.0, 0.0]],
    )
    o = w.observations()
    assert o["robot_mask"][0, 0].tolist() == [True, False]  # robot 2 out of range
    np.testing.assert_array_equal(o["robots"][0, 0, 1], np.zeros(4, np.float32))
    np.testing.assert_allclose(o["robots"][0, 0, 0], [1.0, 0.0, 0.0, 0.0])
    w.step(np.zeros((1, 3, 2)))
    assert not w.episode_done()[0]
    w.step(np.zeros((1, 3, 2)))
    assert w.episode_done()[0]  # t == time_limit


def test_min_dist_along_is_over_the_step_only():
    from multiprox.env.step_kernels import _min_dist_along

    def d(p0, p1):
        return _min_dist_along(p0[0], p0[1], p1[0], p1[1])

    # moving apart from 1 m (the line through the offsets passes 0.1 m away *behind* the start)
    assert d((1.0, 0.1), (2.0, 0.1)) == pytest.approx(np.hypot(1.0, 0.1), abs=1e-12)
    # crossing: closest inside the step; no relative motion: the offset itself
    assert d((-1.0, 0.2), (1.0, 0.2)) == pytest.approx(0.2, abs=1e-12)
    assert d((0.3, 0.4), (0.3, 0.4)) == pytest.approx(0.5, abs=1e-12)


def test_float32_actions_step_like_float64():
    runs = []
    for dt in (np.float32, np.float64):
        w = make_world(**{"env.num_robots": 2})
        a = np.array([[[3.0, 4.0], [0.25, -0.5]]], dtype=dt)  # one clipped, one not
        w.step(a)
        runs.append(w.state.robot_pos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])
    # huge finite actions are clipped to v_pref without overflowing
    w = make_world()
    place(w, [[0.0, 0.0]], [[9.0, 9.0]], [[[5.0, -5.0], [-5.0, 5.0]]], theta=0.0)
    w.step(np.array([[[1e308, 1e308]]]))
    np.testing.assert_allclose(w.state.robot_pos[0, 0], [0.25 / math.sqrt(2)] * 2)


@pytest.mark.parametrize("visible", [False, True])
def test_world_passes_its_orca_params_dt_and_walls(visible):
    # corridor walls, a non-default step and ORCA constants reach the kernel; the check below
    # makes sure each of them changes this scene (a dropped argument would use the defaults)
    from multiprox.env.orca import OrcaParams, compute_velocities

    cfg = load_config(
        None,
        {
            "env.scenario": "corridor",
            "env.num_humans": 12,
            "env.num_robots": 2,
            "env.robots.visible_to_humans": visible,
            "env.dt": 0.1,
            "env.orca.time_horizon": 1.0,
            "env.orca.neighbor_dist": 2.0,
        },
    )
    w = World(cfg, 2)
    w.reset(seed=4)
    s = w.state
    s.human_vel[:] = np.random.default_rng(1).normal(0, 1.0, s.human_vel.shape)
    s.robot_vel[:] = np.random.default_rng(2).normal(0, 1.0, s.robot_vel.shape)
    d = np.linalg.norm(s.human_goal - s.human_pos, axis=-1, keepdims=True)
    to_goal = s.human_goal - s.human_pos
    pref = np.where(d > 1.0, to_goal / d * s.human_vpref[..., None], to_goal)
    args = [s.human_pos, s.human_vel, pref, s.human_radius + 0.16, s.human_vpref]
    if visible:
        args = [
            np.concatenate([a, b], 1)
            for a, b in zip(
                args, [s.robot_pos, s.robot_vel, s.robot_vel, s.robot_radius + 0.16, s.robot_vpref]
            )
        ]
    kw = {"compute_mask": np.arange(args[0].shape[1])[None].repeat(2, 0) < 12} if visible else {}
    want = (
        lambda **o: compute_velocities(
            *args,
            **{
                "params": w.orca_params,
                "dt": 0.1,  # noqa: E731
                "obstacles": w.obstacles,
                **kw,
                **o,
            },
        )[:, :12]
    )
    got = w._orca(s)
    np.testing.assert_allclose(got, want(), atol=1e-12)
    for other in (
        {"params": OrcaParams(max_neighbors=w.orca_params.max_neighbors)},
        {"dt": 0.25},
        {"obstacles": None},
    ):
        assert np.abs(want(**other) - got).max() > 1e-6, other


def test_mixed_humans_each_get_their_own_model():
    w = World(
        load_config(
            None, {"env.num_humans": 10, "env.human_model": "mixed", "env.humans.social_force_fraction": 0.5}
        ),
        3,
    )
    w.reset(seed=5)
    s = w.state
    s.human_vel[:] = np.random.default_rng(3).normal(0, 0.5, s.human_vel.shape)
    sf = s.human_sf
    assert sf.any() and (~sf).any()
    got = w._human_velocities(s)
    np.testing.assert_array_equal(got[sf], w._social_force(s)[sf])
    np.testing.assert_array_equal(got[~sf], w._orca(s)[~sf])


def test_step_rewards_heading_and_finished_robots_by_hand():
    # reward weights from the config; robot 0 walks (0.6, 0.8) m/s -> heading atan2(0.8, 0.6);
    # robot 1 arrives in step 1, then is idle: reward 0, velocity 0, heading kept
    w = make_world(
        **{
            "env.num_humans": 0,
            "env.num_robots": 2,
            "reward.collision": -7.0,
            "reward.success": 3.0,
            "reward.potential_weight": 2.0,
        }
    )
    place(w, [[0.0, 0.0], [5.0, 5.0]], [[6.0, 8.0], [5.25, 5.0]], np.zeros((0, 2)), theta=0.0)
    res = w.step(np.array([[[0.6, 0.8], [1.0, 0.0]]]))
    assert w.state.robot_theta[0, 0] == pytest.approx(math.atan2(0.8, 0.6))
    np.testing.assert_allclose(res.reward[0], [2.0 * 0.25, 3.0])  # potential 2 * 0.25 m; success
    np.testing.assert_allclose(res.reward_terms["potential"][0], [0.5, 0.0])
    np.testing.assert_allclose(res.reward_terms["success"][0], [0.0, 3.0])
    res = w.step(np.array([[[1.0, 0.0], [1.0, 0.0]]]))  # robot frame: straight on
    np.testing.assert_allclose(res.reward[0], [0.5, 0.0])
    np.testing.assert_allclose(res.reward_terms["potential"][0], [0.5, 0.0])
    np.testing.assert_array_equal(w.state.robot_vel[0, 1], [0.0, 0.0])
    assert w.state.robot_theta[0, 1] == 0.0
    # a collision costs the configured penalty
    w2 = make_world(**{"env.num_humans": 1, "reward.collision": -7.0})
    place(w2, [[0.0, 0.0]], [[9.0, 0.0]], [[0.7, 0.0]], theta=0.0)
    assert w2.step(np.array([[[1.0, 0.0]]])).reward[0, 0] == -7.0
