"""Every kernel of multiprox/env/step_kernels.py against its hand-written float64 numpy version
(tests/step_kernels_numpy.py) on random scenes: crowded (collisions of every kind), robots that no
longer act, walls, narrow and full apertures, observation frames apart from the heading, K = 1
(no other robots) and H = 0 (no humans)."""

import numpy as np
import pytest
import step_kernels_numpy as ref

from multiprox.config import load_config
from multiprox.env import step_kernels as sk
from multiprox.env.sensing import other_robot_index
from multiprox.env.world import World, _wall_edges, _wall_kernel_arrays

TOL = {"rtol": 0.0, "atol": 1e-12}
SHAPES = [(6, 3, 7), (4, 1, 7), (3, 3, 0), (1, 5, 15), (1, 1, 15)]


def scene(B, K, H, seed):
    rng = np.random.default_rng(seed)
    u = rng.uniform
    return {
        "rpos": u(-2.0, 2.0, (B, K, 2)),
        "rvel": u(-1.2, 1.2, (B, K, 2)),
        "rgoal": u(-2.0, 2.0, (B, K, 2)),
        "rrad": u(0.2, 0.5, (B, K)),
        "rvpref": u(0.5, 1.5, (B, K)),
        "rtheta": u(-np.pi, np.pi, (B, K)),
        "rframe": u(-np.pi, np.pi, (B, K)),
        "acting": rng.random((B, K)) < 0.75,
        "hpos": u(-3.0, 3.0, (B, H, 2)),
        "hvel": u(-1.2, 1.2, (B, H, 2)),
        "hgoal": u(-3.0, 3.0, (B, H, 2)),
        "hrad": u(0.2, 0.8, (B, H)),
        "hvpref": u(0.5, 1.5, (B, H)),
    }


def check(got, want):
    """Floats to TOL (float64 rounding), the rest exactly."""
    if got.dtype.kind == "f":
        np.testing.assert_allclose(got, want, **TOL)
    else:
        np.testing.assert_array_equal(got, want)


def corridor_edges():
    w = World(load_config(None, {"env.scenario": "corridor"}), 1)
    return w._wall_edges


@pytest.mark.parametrize("shape", SHAPES)
def test_robot_velocities(shape):
    B, K, _ = shape
    s = scene(*shape, 1)
    rng = np.random.default_rng(2)
    actions = rng.uniform(-2.0, 2.0, (B, K, 2))
    actions[0, 0] = (3.0e300, -1.0e299)  # huge and finite: the scaled norm
    actions[-1, -1] = 0.0
    out = np.empty((B, K, 2))
    sk.robot_velocities(actions, s["rvpref"], s["rframe"], s["acting"], out)
    np.testing.assert_allclose(
        out, ref.robot_velocities(actions, s["rvpref"], s["rframe"], s["acting"]), **TOL
    )
    assert (np.linalg.norm(out, axis=-1) <= s["rvpref"] * (1 + 1e-12)).all()


@pytest.mark.parametrize("joint", [False, True])
@pytest.mark.parametrize("shape", SHAPES)
def test_orca_inputs(shape, joint):
    B, K, H = shape
    s = scene(*shape, 3)
    s["hgoal"][:, : H // 2] = s["hpos"][:, : H // 2] + 0.3  # within 1 m of the goal: the offset itself
    compute_h = np.random.default_rng(4).random((B, H)) < 0.7
    N = H + K if joint else H
    outs = [np.empty((B, N, 2)) for _ in range(3)] + [np.empty((B, N)) for _ in range(2)]
    outs += [np.empty((B, N), bool), np.empty((B, N), bool)]
    humans = [s[k] for k in ("hpos", "hvel", "hgoal", "hrad", "hvpref")]
    robots = [s[k] for k in ("rpos", "rvel", "rrad", "rvpref", "acting")]
    args = (*humans, compute_h, *robots, 0.01)
    sk.orca_inputs(*args, *outs)
    want = ref.orca_inputs(*args, joint)
    for got, w in zip(outs, want):
        check(got, w)


@pytest.mark.parametrize("walls", [False, True])
@pytest.mark.parametrize("shape", SHAPES)
def test_advance(shape, walls):
    B, K, H = shape
    s = scene(*shape, 5)
    edges = corridor_edges() if walls else None
    if walls:  # robots near and inside the corridor walls (x = +-4.25 .. +-4.75 with the defaults)
        x = np.random.default_rng(6).uniform(3.8, 5.2, (B, K))
        s["rpos"][..., 0] = np.where(np.arange(K) % 2, x, -x)
    s["hgoal"][:, :2] = s["hpos"][:, :2] + s["hvel"][:, :2] * 0.25  # some humans arrive
    v_robot = np.where(s["acting"][..., None], s["rvel"], 0.0)
    v_robot[0, 0] = 0.01  # below the heading threshold: the heading stays
    outs = [
        np.empty((B, K, 2)),
        np.empty((B, K)),
        np.empty((B, K)),
        np.empty((B, K), bool),
        np.empty((B, K), bool),
        np.empty((B, K), np.int8),
        np.empty((B, H, 2)),
        np.empty((B, H), bool),
    ]
    rest = [s[k] for k in ("rgoal", "rrad", "rtheta", "acting", "hpos", "hvel", "hgoal", "hrad")]
    args = (s["rpos"], v_robot, *rest, 0.25, 0.05)
    any_arrived = sk.advance(*args, *_wall_kernel_arrays(edges), *outs)
    want = ref.advance(*args, edges)
    for got, w in zip(outs, want):
        check(got, w)
    assert any_arrived == bool(want[-1].any())
    if shape == SHAPES[0]:  # the crowded scene hits what it should
        assert (want[5] == (3 if walls else 1)).any() and (want[5] == 0).any()


def test_wall_edges_kernel_arrays_match_the_numpy_contact():
    edges = _wall_edges([np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])])
    a, ab, abab, poly, n = _wall_kernel_arrays(edges)
    assert n == 1 and poly.dtype == np.int64 and np.array_equal(abab, np.ones(4))


@pytest.mark.parametrize("fov", [2 * np.pi, np.radians(200.0), np.radians(90.0)])
@pytest.mark.parametrize("shape", SHAPES)
def test_sense(shape, fov):
    B, K, H = shape
    s = scene(*shape, 7)
    others = other_robot_index(K)
    R = others.shape[1]
    outs = ref.sense_outputs(B, K, H, R)
    args = (
        s["rpos"],
        s["rvel"],
        s["rtheta"],
        s["rrad"],
        s["acting"],
        s["hpos"],
        s["hvel"],
        s["hrad"],
        others,
        2.0,
        1.5,
        fov,
    )
    sk.sense(*args, *outs)
    want = ref.sense(*args)
    for got, w in zip(outs, want):
        check(got, w)
    if H:
        assert want[2].any() and not want[2].all()
    # without the social views (no rows): the rest is the same
    part = [np.empty_like(o) for o in outs[:6]]
    sk.sense(*args, *part, np.empty((0, 1, 1, 2)), np.empty((0, 1, 2)))
    for got, w in zip(part, want):
        np.testing.assert_array_equal(got, w) if got.dtype.kind != "f" else np.testing.assert_allclose(
            got, w, **TOL
        )


@pytest.mark.parametrize("pays_terminal", [False, True])
@pytest.mark.parametrize("shape", SHAPES)
def test_step_rewards(shape, pays_terminal):
    B, K, _ = shape
    rng = np.random.default_rng(8)
    acting = rng.random((B, K)) < 0.8
    collided = acting & (rng.random((B, K)) < 0.3)
    reached = acting & ~collided & (rng.random((B, K)) < 0.3)
    t = rng.integers(95, 102, B)
    d_prev, d_goal = rng.uniform(0, 5, (B, K)), rng.uniform(0, 5, (B, K))
    r_social, r_end = rng.normal(size=(B, K)), rng.normal(size=(B, K))
    consts = (-10.0, 10.0, 1.3)
    f = lambda dt=np.float64: np.empty((B, K), dt)  # noqa: E731
    outs = [f(), f(), f(), f(), f(), f(np.int64), f(bool), f(bool), f(bool), f()]
    sk.step_rewards(
        collided, reached, acting, t, 100, d_prev, d_goal, r_social, r_end, pays_terminal, *consts, *outs
    )
    want = ref.step_rewards(
        collided, reached, acting, t, 100, d_prev, d_goal, r_social, r_end, pays_terminal, *consts
    )
    for got, w in zip(outs, want):
        check(got, w)


@pytest.mark.parametrize("shape", SHAPES)
def test_observe(shape):
    B, K, H = shape
    s = scene(*shape, 9)
    R = max(K - 1, 0) if K > 1 else 0
    rng = np.random.default_rng(10)
    sensed = (
        rng.normal(size=(B, K, H, 2)),
        rng.random((B, K, H)) < 0.6,
        rng.normal(size=(B, K, R, 2)),
        rng.normal(size=(B, K, R, 2)),
        rng.random((B, K, R)) < 0.6,
    )
    args = (s["rpos"], s["rgoal"], s["rvel"], s["rtheta"], s["rframe"], s["rrad"], s["rvpref"], *sensed)
    want_obs, want_flat = ref.observe(*args)
    layout = sk.obs_layout(H, R)
    obs = {k: np.empty(v.shape, v.dtype) for k, v in want_obs.items()}
    sk.observe(*args, layout, *obs.values(), np.empty((0, 1, 1), np.float32))
    for k, v in want_obs.items():
        np.testing.assert_array_equal(obs[k], v, err_msg=k)  # float32 of the same float64: exact
    flat = np.empty(want_flat.shape, np.float32)
    sk.observe(
        *args,
        layout,
        np.empty((0, 1, 12), np.float32),
        np.empty((0, 1, 1, 2), np.float32),
        np.empty((0, 1, 1), bool),
        np.empty((0, 1, 1, 4), np.float32),
        np.empty((0, 1, 1), bool),
        flat,
    )
    np.testing.assert_array_equal(flat, want_flat)


def test_the_world_uses_the_kernels_for_one_world_and_many():
    """The same world, stepped as B = 1 and inside B = 3 (a world's result depends on its own
    state only), with the flat observations equal to the flattened dict."""
    from multiprox.env.sensing import flatten_obs

    cfg = load_config(None, {"env.num_robots": 3, "reward.social": "proxemic"})
    one, three = World(cfg, 1), World(cfg, 3)
    one.reset(seed=0)
    three.reset(seed=0)
    for f in vars(one.state):
        getattr(three.state, f)[1] = getattr(one.state, f)[0]
    three.refresh()
    one.refresh()
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-1, 1, (3, 3, 2))
        r1, r3 = one.step(a[1:2]), three.step(a)
        assert np.array_equal(r1.reward[0], r3.reward[1])
        assert np.array_equal(flatten_obs(three.observations()), three.flat_observations())
        assert np.array_equal(one.flat_observations()[0], three.flat_observations()[1])


def test_serial_and_parallel_orca_and_proxemic_kernels_give_the_same_bits():
    """One world uses the serial ORCA and R_p kernels, many worlds the parallel ones: the same
    code, the same numbers."""
    from multiprox.env import orca
    from multiprox.reward import proxemic as px

    rng = np.random.default_rng(11)
    B, N = 3, 20
    pos, vel = rng.uniform(-4, 4, (B, N, 2)), rng.uniform(-1, 1, (B, N, 2))
    pref, radius, vmax = rng.uniform(-1, 1, (B, N, 2)), rng.uniform(0.2, 0.4, (B, N)), np.ones((B, N))
    m = np.ones((B, N), dtype=bool)
    obs = orca.prepare_obstacles([np.array([[5.0, -1.0], [6.0, -1.0], [6.0, 1.0], [5.0, 1.0]])])
    tail = (10.0, 10, 5.0, 5.0, 0.25, obs.point, obs.direction, obs.is_convex, obs.next, obs.prev,
            obs.tree_obstacle, obs.tree_left, obs.tree_right, int(obs.tree_root))  # fmt: skip
    outs = [np.empty((B, N, 2)), np.empty((B, N, 2))]
    orca._orca_kernel(pos, vel, pref, radius, vmax, m, m, *tail, outs[0])
    orca._orca_kernel_parallel(pos, vel, pref, radius, vmax, m, m, *tail, outs[1])
    assert np.array_equal(outs[0], outs[1])
    t = px.proxemic_tables(px.ProxemicParams())
    xy, vv = rng.uniform(-5, 5, (6, 15, 2)), rng.uniform(-1.5, 1.5, (6, 15, 2))
    mask = rng.random((6, 15)) < 0.6
    c = np.ascontiguousarray
    args = (c(xy[..., 0]), c(xy[..., 1]), c(vv[..., 0]), c(vv[..., 1]), mask, 0.1, 1.0, t.xs, t.run_k,
            t.run_i0, t.run_i1, t.run_off, t.kern, t.TK[0], t.TK[1], t.TK[2], t.shift, t.s_min,
            t.s_cut)  # fmt: skip
    assert np.array_equal(px._cost_iso(*args), px._cost_iso_parallel(*args))
    assert np.array_equal(px._cost_aniso(*args), px._cost_aniso_parallel(*args))
