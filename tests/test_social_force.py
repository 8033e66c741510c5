"""Social-force humans: the numba kernel against its numpy reference, hand cases, the world's
human models (orca, social_force, mixed) and their config."""

import numpy as np
import pytest

from multiprox.config import ConfigError, load_config
from multiprox.env.social_force import (
    SocialForceParams,
    prepare_walls,
    social_force_velocities,
    social_force_velocities_reference,
)
from multiprox.env.world import World, WorldState, _wall_edges

CORRIDOR_WALLS = [
    np.array([[-4.75, 8.5], [-4.75, -8.5], [-4.25, -8.5], [-4.25, 8.5]]),
    np.array([[4.25, 8.5], [4.25, -8.5], [4.75, -8.5], [4.75, 8.5]]),
]


def _random_scene(rng, B, N, extent=5.0):
    pos = rng.uniform(-extent, extent, (B, N, 2))
    vel = rng.uniform(-1.0, 1.0, (B, N, 2))
    goal = rng.uniform(-extent, extent, (B, N, 2))
    radius = rng.uniform(0.2, 0.5, (B, N))
    vpref = rng.uniform(0.5, 1.5, (B, N))
    return pos, vel, goal, radius, vpref


@pytest.mark.parametrize("seed", range(6))
def test_kernel_matches_numpy_reference_on_random_scenes(seed):
    rng = np.random.default_rng(seed)
    B, N = 5, int(rng.integers(1, 20))
    pos, vel, goal, radius, vpref = _random_scene(rng, B, N, extent=5.5)
    params = SocialForceParams(
        A=rng.uniform(0, 4),
        B=rng.uniform(0.3, 2),
        KI=rng.uniform(0.5, 3),
        wall_A=rng.uniform(0, 4),
        wall_B=rng.uniform(0.1, 0.5),
    )
    walls = CORRIDOR_WALLS + [np.array([[-1.0, -1.0], [1.0, -1.0], [0.0, 1.0]])]  # a triangle too
    cm = rng.random((B, N)) < 0.8
    nm = rng.random((B, N)) < 0.8
    pos[0, 0] = pos[0, min(1, N - 1)]  # coincident agents and an agent on its goal: no force
    goal[1, 0] = pos[1, 0]
    kw = dict(params=params, dt=0.25, walls=walls, compute_mask=cm, neighbor_mask=nm)
    a = social_force_velocities(pos, vel, goal, radius, vpref, **kw)
    b = social_force_velocities_reference(pos, vel, goal, radius, vpref, **kw)
    assert np.isfinite(a).all()
    assert np.abs(a - b).max() < 1e-9
    np.testing.assert_array_equal(a[~cm], vel[~cm])
    a = social_force_velocities(pos, vel, goal, radius, vpref, params=params)  # no walls: clipped
    assert (np.linalg.norm(a, axis=-1) <= vpref + 1e-12).all()


@pytest.mark.parametrize("model,visible", [("social_force", False), ("social_force", True), ("mixed", True)])
def test_world_steps_agree_with_the_reference_every_step(model, visible):
    """Roll out corridor worlds; each step's social-force velocities equal the numpy reference
    computed from the state before the step (within 1e-9)."""
    cfg = load_config(
        None,
        {
            "env.scenario": "corridor",
            "env.human_model": model,
            "env.num_robots": 2,
            "env.robots.visible_to_humans": visible,
            "env.humans.randomize_attributes": True,
        },
    )
    w = World(cfg, 4)
    w.reset(seed=3)
    rng = np.random.default_rng(0)
    H = w.H
    worst = 0.0
    for _ in range(60):
        s = w.state.copy()
        w.step(rng.uniform(-1, 1, (4, 2, 2)))
        if visible:
            pos = np.concatenate([s.human_pos, s.robot_pos], 1)
            vel = np.concatenate([s.human_vel, s.robot_vel], 1)
            goal = np.concatenate([s.human_goal, s.robot_goal], 1)
            rad = np.concatenate([s.human_radius, s.robot_radius], 1)
            vp = np.concatenate([s.human_vpref, s.robot_vpref], 1)
            nm = np.concatenate([np.ones_like(s.human_sf), s.robot_active], 1)
        else:
            pos, vel, goal, rad, vp = s.human_pos, s.human_vel, s.human_goal, s.human_radius, s.human_vpref
            nm = None
        ref = social_force_velocities_reference(
            pos, vel, goal, rad, vp, params=w.sf_params, dt=w.dt, walls=w.walls, neighbor_mask=nm
        )[:, :H]
        sf = s.human_sf
        worst = max(worst, float(np.abs(w.state.human_vel[sf] - ref[sf]).max(initial=0.0)))
    assert worst < 1e-9


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _lone_world(**ov):
    base = {"env.num_humans": 1, "env.human_model": "social_force", "env.humans.v_pref": 1.2}
    base.update(ov)
    w = World(load_config(None, base), 1)
    w.reset(seed=0)
    s = w.state
    s.robot_pos[:] = [[[-8.0, -8.0]]]  # far away and invisible
    s.robot_goal[:] = [[[-8.0, 8.0]]]
    s.human_pos[:] = [[[-5.0, 2.0]]]
    s.human_goal[:] = [[[7.0, 2.0 + 12.0 * np.tan(0.3)]]]
    s.human_vel[:] = 0.0
    w.refresh()
    return w


def test_lone_human_walks_straight_to_its_goal_at_its_preferred_speed():
    w = _lone_world()
    start, goal = w.state.human_pos[0, 0].copy(), w.state.human_goal[0, 0].copy()
    u = (goal - start) / np.linalg.norm(goal - start)
    speeds = []
    for _ in range(40):
        w.step(np.zeros((1, 1, 2)))
        p, v = w.state.human_pos[0, 0], w.state.human_vel[0, 0]
        assert abs(_cross(u, p - start)) < 1e-12  # on the straight line
        assert np.dot(v, u) >= 0.0 and abs(_cross(u, v)) < 1e-12
        speeds.append(np.linalg.norm(v))
    speeds = np.array(speeds)
    assert (np.diff(speeds) > 0).all() and (speeds <= 1.2 + 1e-12).all()
    # relaxation with KI = 1/s, dt = 0.25 s: v_n = v0 (1 - 0.75^n)
    np.testing.assert_allclose(speeds, 1.2 * (1 - 0.75 ** np.arange(1, 41)), rtol=1e-12)
    assert speeds[-1] == pytest.approx(1.2, abs=1e-4)


def test_two_humans_head_on_deflect_symmetrically():
    # parallel lanes 0.2 m apart, walking towards each other; the scene is point symmetric
    pos = np.array([[[-4.0, 0.1], [4.0, -0.1]]])
    goal = np.array([[[4.0, 0.1], [-4.0, -0.1]]])
    vel = np.zeros((1, 2, 2))
    r, vp = np.full((1, 2), 0.3), np.ones((1, 2))
    lateral, closest = 0.0, np.inf
    for _ in range(50):
        vel = social_force_velocities(pos, vel, goal, r, vp)
        pos = pos + vel * 0.25
        np.testing.assert_allclose(pos[0, 0], -pos[0, 1], atol=1e-12)  # point symmetry
        lateral = max(lateral, pos[0, 0, 1])
        closest = min(closest, np.linalg.norm(pos[0, 0] - pos[0, 1]))
    assert lateral > 0.5  # both sidestep, away from each other
    assert closest > 0.6  # never touch
    assert pos[0, 0, 0] > 3.0 and pos[0, 1, 0] < -3.0  # and pass each other


@pytest.mark.parametrize(
    "model,visible,humans", [("social_force", False, 15), ("social_force", True, 22), ("mixed", True, 22)]
)
def test_no_human_enters_a_wall_over_300_steps(model, visible, humans):
    cfg = load_config(
        None,
        {
            "env.scenario": "corridor",
            "env.human_model": model,
            "env.num_humans": humans,
            "env.num_robots": 2,
            "env.robots.visible_to_humans": visible,
            "env.humans.randomize_attributes": True,
        },
    )
    w = World(cfg, 6)
    w.reset(seed=1)
    edges = _wall_edges(w.walls)
    a, b, poly_id, n_poly = edges
    rng = np.random.default_rng(1)
    for _ in range(300):
        w.step(rng.uniform(-1, 1, (6, 2, 2)))
        s = w.state
        p = s.human_pos
        # distance from every human centre to every wall edge, and inside tests
        ab = b - a
        ap = p[..., None, :] - a
        t = np.clip(np.einsum("...ei,ei->...e", ap, ab) / np.einsum("ei,ei->e", ab, ab), 0, 1)
        d = np.linalg.norm(p[..., None, :] - (a + t[..., None] * ab), axis=-1)
        sf = s.human_sf
        assert (d.min(-1)[sf] >= s.human_radius[sf] - 1e-9).all()
        cross = ab[:, 0] * ap[..., 1] - ab[:, 1] * ap[..., 0]
        for i in range(n_poly):
            assert not (cross[..., poly_id == i] >= 0).all(-1)[sf].any()


def test_social_force_humans_are_repelled_by_visible_robots_only():
    def human_velocity(visible):
        w = _lone_world(**{"env.robots.visible_to_humans": visible})
        s = w.state
        s.robot_pos[:] = [[[-4.0, 2.5]]]  # just left of the human's path, ahead
        s.human_goal[:] = [[[7.0, 2.0]]]
        w.refresh()
        w.step(np.zeros((1, 1, 2)))
        return w.state.human_vel[0, 0]

    blind, sees = human_velocity(False), human_velocity(True)
    assert blind[1] == 0.0
    assert sees[1] < -0.05  # pushed away from the robot (down), and held back
    assert sees[0] < blind[0]


def test_orca_humans_are_unchanged_by_the_human_model_switch():
    """mixed with fraction 0 is ORCA bit for bit, fraction 1 is social force bit for bit."""

    def run(model, fraction=0.5):
        cfg = load_config(
            None,
            {
                "env.num_humans": 8,
                "env.num_robots": 2,
                "env.human_model": model,
                "env.humans.social_force_fraction": fraction,
                "env.robots.visible_to_humans": True,
            },
        )
        w = World(cfg, 3)
        w.reset(seed=5)
        rng = np.random.default_rng(2)
        out = []
        for _ in range(40):  # no human reaches its goal (no goal redraw), worlds do not reset
            w.step(rng.uniform(-1, 1, (3, 2, 2)))
            out.append(w.state.human_pos.copy())
        return np.array(out)

    orca, sf = run("orca"), run("social_force")
    assert not np.allclose(orca, sf)
    mixed0, mixed1 = run("mixed", 0.0), run("mixed", 1.0)
    # mixed draws the models after the spawn (the same spawn); fraction 0 / 1 gives all one model
    np.testing.assert_array_equal(mixed0, orca)
    np.testing.assert_array_equal(mixed1, sf)


def test_mixed_models_are_drawn_per_human_per_episode_from_the_world_generator():
    cfg = load_config(
        None, {"env.human_model": "mixed", "env.num_humans": 20, "env.humans.social_force_fraction": 0.3}
    )
    w = World(cfg, 50)
    w.reset(seed=0)
    first = w.state.human_sf.copy()
    assert 0.2 < first.mean() < 0.4
    assert len({tuple(r) for r in first}) > 40  # worlds differ
    w2 = World(cfg, 50)
    w2.reset(seed=0)
    np.testing.assert_array_equal(w2.state.human_sf, first)
    for _ in range(10):
        w.step(np.zeros((50, 1, 2)))
    np.testing.assert_array_equal(w.state.human_sf, first)  # fixed within an episode
    w.reset_worlds(np.array([0, 1, 2]))
    assert not np.array_equal(w.state.human_sf[:3], first[:3])  # redrawn at reset
    np.testing.assert_array_equal(w.state.human_sf[3:], first[3:])
    # orca and social_force draw nothing extra: the same spawns as each other
    a = World(load_config(None, {"env.human_model": "orca"}), 4)
    b = World(load_config(None, {"env.human_model": "social_force"}), 4)
    a.reset(seed=9)
    b.reset(seed=9)
    np.testing.assert_array_equal(a.state.human_pos, b.state.human_pos)
    assert not a.state.human_sf.any() and b.state.human_sf.all()


def test_a_state_saved_before_human_models_means_orca():
    w = World(load_config(None, {"env.num_humans": 3}), 2)
    w.reset(seed=0)
    d = {k: v for k, v in vars(w.state).items() if k != "human_sf"}
    s = WorldState(**d)
    assert s.human_sf.shape == (2, 3) and not s.human_sf.any()
    assert s.copy().human_sf.shape == (2, 3)


def test_config_validation():
    with pytest.raises(ConfigError, match="env.human_model must be one of"):
        load_config(None, {"env.human_model": "helbing"})
    with pytest.raises(ConfigError, match="env.humans.social_force_fraction must be in"):
        load_config(None, {"env.humans.social_force_fraction": 1.5})
    with pytest.raises(ConfigError, match="env.social_force.B must be > 0"):
        load_config(None, {"env.social_force.B": 0})
    with pytest.raises(ValueError, match="KI"):
        SocialForceParams(KI=0.0)
    with pytest.raises(ValueError, match="wall polygon 0"):
        prepare_walls([np.array([[0.0, np.nan], [1.0, 1.0]])])


@pytest.mark.parametrize("visible", [False, True])
def test_world_passes_its_social_force_params_and_dt(visible):
    # non-default constants and step length reach the kernel (a dropped argument would fall back
    # on the kernel's defaults, which equal the config's)
    from multiprox.config import load_config
    from multiprox.env.social_force import SocialForceParams, social_force_velocities
    from multiprox.env.world import World

    cfg = load_config(
        None,
        {
            "env.num_humans": 3,
            "env.num_robots": 1,
            "env.human_model": "social_force",
            "env.robots.visible_to_humans": visible,
            "env.dt": 0.1,
            "env.social_force.A": 5.0,
            "env.social_force.B": 0.5,
            "env.social_force.KI": 2.0,
        },
    )
    w = World(cfg, 2)
    w.reset(seed=3)
    s = w.state
    s.human_vel[:] = np.random.default_rng(0).normal(0, 0.5, s.human_vel.shape)
    p = SocialForceParams(A=5.0, B=0.5, KI=2.0)
    if visible:
        cat = lambda h, r: np.concatenate([h, r], axis=1)  # noqa: E731
        want = social_force_velocities(
            cat(s.human_pos, s.robot_pos),
            cat(s.human_vel, s.robot_vel),
            cat(s.human_goal, s.robot_goal),
            cat(s.human_radius, s.robot_radius),
            cat(s.human_vpref, s.robot_vpref),
            params=p,
            dt=0.1,
            compute_mask=np.array([[True] * 3 + [False]] * 2),
        )[:, :3]
    else:
        want = social_force_velocities(
            s.human_pos, s.human_vel, s.human_goal, s.human_radius, s.human_vpref, params=p, dt=0.1
        )
    np.testing.assert_allclose(w._social_force(s), want, atol=1e-12)
    default = social_force_velocities(s.human_pos, s.human_vel, s.human_goal, s.human_radius, s.human_vpref)
    assert np.abs(want - default).max() > 1e-3
