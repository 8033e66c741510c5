"""multiprox.env.orca: the batched numba port of RVO2's ORCA, checked against pyrvo (RVO2 C++).

pyrvo computes in float32 and rounds every input to float32, so every oracle scene is built from
float32-representable values; the port computes in float64 from the same values.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from multiprox.env.orca import OrcaParams, PreparedObstacles, compute_velocities, prepare_obstacles

DT = 0.25
TOL = 1e-4

BOX = np.array([[-1.5, -1.5], [1.5, -1.5], [1.5, 1.5], [-1.5, 1.5]])
WALL_TOP = np.array([[-8.0, 4.0], [8.0, 4.0], [8.0, 4.3], [-8.0, 4.3]])  # thin corridor walls
WALL_BOT = np.array([[-8.0, -4.3], [8.0, -4.3], [8.0, -4.0], [-8.0, -4.0]])
L_SHAPE = np.array([[2.0, -2.0], [5.0, -2.0], [5.0, -1.0], [3.0, -1.0], [3.0, 1.5], [2.0, 1.5]])
TRIANGLE = np.array([[-5.0, 1.0], [-3.0, 0.5], [-4.0, 2.5]])
SEGMENT = np.array([[-6.0, -2.0], [-3.0, -3.0]])  # two vertices: a two-sided segment
POLYGONS = [BOX, WALL_TOP, WALL_BOT, L_SHAPE, TRIANGLE, SEGMENT]


def f32(a):
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def make_scene(rng, n, spread):
    """Random agents; about half are placed nearly touching / overlapping an earlier agent."""
    radius = rng.uniform(0.2, 0.5, n)
    pos = rng.uniform(-spread, spread, (n, 2))
    for i in range(1, n):
        if rng.random() < 0.5:
            j = int(rng.integers(0, i))
            ang = rng.uniform(0, 2 * np.pi)
            d = (radius[i] + radius[j]) * rng.uniform(0.85, 1.05)
            pos[i] = pos[j] + d * np.array([np.cos(ang), np.sin(ang)])
    vel = rng.uniform(-1.0, 1.0, (n, 2))
    pref = rng.uniform(-1.2, 1.2, (n, 2))
    max_speed = rng.uniform(0.5, 1.5, n)
    return f32(pos), f32(vel), f32(pref), f32(radius), f32(max_speed)


def pyrvo_step(pos, vel, pref, radius, max_speed, params, polygons=(), dt=DT):
    """One RVO2 doStep with every per-agent parameter set explicitly; returns new velocities."""
    import pyrvo

    p = params
    sim = pyrvo.RVOSimulator(
        dt, p.neighbor_dist, p.max_neighbors, p.time_horizon, p.time_horizon_obst, 0.3, 1.0
    )
    for i in range(len(pos)):
        sim.add_agent(
            tuple(pos[i]),
            p.neighbor_dist,
            p.max_neighbors,
            p.time_horizon,
            p.time_horizon_obst,
            float(radius[i]),
            float(max_speed[i]),
            tuple(vel[i]),
        )
        sim.set_agent_pref_velocity(i, tuple(pref[i]))
    for poly in polygons:
        sim.add_obstacle([tuple(map(float, v)) for v in poly])
    sim.process_obstacles()
    sim.do_step()
    return np.array([sim.get_agent_velocity(i).to_tuple() for i in range(len(pos))]).reshape(-1, 2)


SIZES = [(5, 2.0), (15, 3.0), (15, 1.5), (50, 4.0), (50, 2.5)]
SEEDS = range(8)


def scene_params(rng, n, seed):
    if seed % 4 == 1:
        return OrcaParams(10.0, n - 1, 5.0, 5.0)  # "all", as the world passes
    if seed % 4 == 2:
        return OrcaParams(float(f32(rng.uniform(1.0, 6.0))), int(rng.integers(0, n + 2)), 5.0, 2.0)
    return OrcaParams(10.0, 10, 5.0, 5.0)


@pytest.fixture(scope="module")
def oracle_runs():
    import pyrvo  # noqa: F401  (a dev dependency: an ImportError is a failure)

    prepared = prepare_obstacles(POLYGONS)
    runs = {}
    for with_obst in (False, True):
        rows = []
        for n, spread in SIZES:
            for seed in SEEDS:
                rng = np.random.default_rng(1000 * n + 10 * seed + int(spread * 2))
                scene = make_scene(rng, n, spread)
                params = scene_params(rng, n, seed)
                polys = POLYGONS if with_obst else []
                ref = pyrvo_step(*scene, params, polys)
                ours = compute_velocities(
                    *(a[None] for a in scene), params=params, dt=DT, obstacles=prepared if with_obst else None
                )[0]
                rows.append(
                    {
                        "n": n,
                        "spread": spread,
                        "seed": seed,
                        "scene": scene,
                        "params": params,
                        "ref": ref,
                        "ours": ours,
                    }
                )
        runs[with_obst] = rows
    return runs


@pytest.mark.parametrize("with_obst", [False, True], ids=["free", "obstacles"])
def test_matches_pyrvo(oracle_runs, with_obst):
    rows = oracle_runs[with_obst]
    err = np.concatenate([np.linalg.norm(r["ours"] - r["ref"], axis=1) for r in rows])
    frac = float(np.mean(err <= TOL))
    worst = max(rows, key=lambda r: np.abs(r["ours"] - r["ref"]).max())
    i = int(np.argmax(np.linalg.norm(worst["ours"] - worst["ref"], axis=1)))
    summary = {
        "case": "obstacles" if with_obst else "free",
        "agents": int(err.size),
        "frac_within_tol": frac,
        "n_outside": int((err > TOL).sum()),
        "max_err": float(err.max()),
        "p99_err": float(np.quantile(err, 0.99)),
        "median_err": float(np.median(err)),
        "worst": {
            "n": worst["n"],
            "spread": worst["spread"],
            "seed": worst["seed"],
            "agent": i,
            "ours": worst["ours"][i].tolist(),
            "pyrvo": worst["ref"][i].tolist(),
        },
    }
    print("\nORCA oracle:", json.dumps(summary))
    assert err.size >= 700
    assert frac >= 0.99, summary
    assert np.median(err) < 1e-6


def _ulp_jitter(a, rng):
    a32 = a.astype(np.float32)
    d = rng.integers(-1, 2, a32.shape)
    up = np.nextafter(a32, np.float32(np.inf))
    down = np.nextafter(a32, np.float32(-np.inf))
    return np.where(d > 0, up, np.where(d < 0, down, a32)).astype(np.float64)


@pytest.mark.parametrize("with_obst", [False, True], ids=["free", "obstacles"])
def test_every_outlier_is_ill_conditioned(oracle_runs, with_obst):
    """Each agent off pyrvo by > 1e-4 is either (a) a knife-edge case: a 1-float32-ulp jitter
    of the positions/velocities moves pyrvo's or our answer by a comparable amount, or
    (b) pyrvo's float32 LP lands off its own max-speed circle (cancellation in linearProgram1's
    discriminant) by about the deviation, while ours is on it."""
    rng = np.random.default_rng(0)
    polys = POLYGONS if with_obst else []
    for r in oracle_runs[with_obst]:
        err = np.linalg.norm(r["ours"] - r["ref"], axis=1)
        pos, vel, pref, radius, max_speed = r["scene"]
        for i in np.nonzero(err > TOL)[0]:
            off_ref = abs(np.linalg.norm(r["ref"][i]) - max_speed[i])
            off_ours = abs(np.linalg.norm(r["ours"][i]) - max_speed[i])
            if off_ref > 0.5 * err[i] and off_ours < 1e-9:
                continue
            moved = 0.0
            for _ in range(12):
                s2 = (_ulp_jitter(pos, rng), _ulp_jitter(vel, rng), pref, radius, max_speed)
                ref2 = pyrvo_step(*s2, r["params"], polys)[i]
                ours2 = compute_velocities(
                    *(a[None] for a in s2), params=r["params"], dt=DT, obstacles=polys or None
                )[0, i]
                moved = max(moved, np.linalg.norm(ref2 - r["ref"][i]), np.linalg.norm(ours2 - r["ours"][i]))
                if moved > 0.1 * err[i]:
                    break
            assert moved > 0.1 * err[i], (r["n"], r["spread"], r["seed"], i, err[i])


def test_agents_in_collision_are_exercised(oracle_runs):
    overlaps = 0
    for r in oracle_runs[False]:
        pos, _, _, radius, _ = r["scene"]
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        overlaps += int(np.sum(np.triu(d < radius[:, None] + radius[None], 1)))
    assert overlaps > 100


def test_obstacle_ring_and_kd_splits_match_pyrvo():
    import pyrvo

    prep = prepare_obstacles(POLYGONS)
    sim = pyrvo.RVOSimulator()
    for poly in POLYGONS:
        sim.add_obstacle([tuple(v) for v in poly])
    sim.process_obstacles()
    nv = sim.get_num_obstacle_vertices()
    assert prep.n_input_vertices == sum(len(p) for p in POLYGONS) == 23
    assert prep.num_vertices == nv > prep.n_input_vertices  # the kd-tree split some edges
    pts = np.array([sim.get_obstacle_vertex(k).to_tuple() for k in range(nv)])
    np.testing.assert_allclose(prep.point, pts, atol=1e-6)
    assert [sim.get_next_obstacle_vertex(k) for k in range(nv)] == prep.next.tolist()
    assert [sim.get_prev_obstacle_vertex(k) for k in range(nv)] == prep.prev.tolist()


_EMULATE = textwrap.dedent("""
    import importlib.util, json, sys
    import numpy as np
    spec = importlib.util.spec_from_file_location("orca_nojit", sys.argv[1])
    O = importlib.util.module_from_spec(spec); sys.modules["orca_nojit"] = O
    spec.loader.exec_module(O)
    d = json.loads(sys.stdin.read())
    F = np.float32
    pos, vel, pref = (np.array(d[k], F)[None] for k in ("pos", "vel", "pref"))
    rad, ms = (np.array(d[k], F)[None] for k in ("radius", "max_speed"))
    pr = O.prepare_obstacles([np.array(p) for p in d["polygons"]])
    N = pos.shape[1]; V = pr.num_vertices; L = V + N + 1
    out = []
    for i in range(N):
        res = np.zeros(2, F)
        O.computeNewVelocity(0, i, pos, vel, pref, rad, ms, np.ones((1, N), bool), F(10.0), 10,
            F(5.0), F(5.0), F(d["dt"]), pr.point.astype(F), pr.direction.astype(F),
            pr.is_convex, pr.next, pr.prev, pr.tree_obstacle, pr.tree_left, pr.tree_right,
            pr.tree_root, np.zeros((L, 4), F), np.zeros((L, 4), F), np.zeros(N + 1, F),
            np.zeros(N + 1, np.int64), np.zeros(V + 1, F), np.zeros(V + 1, np.int64),
            np.zeros(2 * len(pr.tree_obstacle) + 2, np.int64), res)
        out.append(res.astype(float).tolist())
    print(json.dumps(out))
""")


def test_float32_emulation_explains_degenerate_outlier():
    """A known outlier: the agent overlaps an obstacle corner and its obstacle lines all pass
    through (almost) the origin, so the feasible region is a single point: float32 (pyrvo) and
    float64 round it differently.  The same code run un-jitted in float32 (NumPy 2 keeps
    float32 arithmetic) reproduces pyrvo."""
    import pyrvo  # noqa: F401  (a dev dependency: an ImportError is a failure)

    pos = f32(
        [
            [1.5505871772766113, -1.182091236114502],
            [0.7887635827064514, 1.5238404273986816],
            [0.4195623993873596, -0.05278560891747475],
            [-1.272367238998413, 0.2092563807964325],
            [-1.6129952669143677, -1.9476755857467651],
        ]
    )
    vel = f32(
        [
            [0.14587195217609406, 0.769100546836853],
            [0.6589099168777466, -0.2691250741481781],
            [-0.5193052291870117, 0.9561474919319153],
            [-0.3900062143802643, -0.931573748588562],
            [-0.8522494435310364, 0.2030210644006729],
        ]
    )
    pref = f32(
        [
            [-1.1966123580932617, -0.44565802812576294],
            [0.512042760848999, 0.9435151815414429],
            [0.6600903272628784, -0.45716673135757446],
            [1.1282691955566406, 0.9389885067939758],
            [-0.4013558030128479, 0.11031211912631989],
        ]
    )
    radius = f32(
        [0.4366720914840698, 0.3510507047176361, 0.2196153849363327, 0.3532554805278778, 0.3981441557407379]
    )
    max_speed = f32(
        [1.3522387742996216, 1.494618535041809, 0.9349681735038757, 0.9631494879722595, 0.9676143527030945]
    )
    params = OrcaParams(10.0, 10, 5.0, 5.0)
    ref = pyrvo_step(pos, vel, pref, radius, max_speed, params, POLYGONS)
    ours = compute_velocities(
        pos[None], vel[None], pref[None], radius[None], max_speed[None], params, DT, obstacles=POLYGONS
    )[0]
    err = np.linalg.norm(ours - ref, axis=1)
    assert err[0] > 0.1 and np.all(err[1:] < TOL)
    import multiprox.env.orca as orca_mod

    payload = {
        "pos": pos.tolist(),
        "vel": vel.tolist(),
        "pref": pref.tolist(),
        "radius": radius.tolist(),
        "max_speed": max_speed.tolist(),
        "dt": DT,
        "polygons": [p.tolist() for p in POLYGONS],
    }
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run(
        [sys.executable, "-c", _EMULATE, orca_mod.__file__],
        input=json.dumps(payload),
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    emu = np.array(json.loads(proc.stdout))
    np.testing.assert_allclose(emu, ref, atol=1e-6)


def test_py_func_matches_compiled():
    from multiprox.env.orca import _orca_kernel

    rng = np.random.default_rng(3)
    pos, vel, pref, radius, max_speed = make_scene(rng, 4, 1.5)
    args = [a[None] for a in (pos, vel, pref, radius, max_speed)]
    prep = prepare_obstacles(POLYGONS)
    m = np.ones((1, 4), dtype=bool)
    tail = (
        10.0,
        3,
        5.0,
        5.0,
        DT,
        prep.point,
        prep.direction,
        prep.is_convex,
        prep.next,
        prep.prev,
        prep.tree_obstacle,
        prep.tree_left,
        prep.tree_right,
        prep.tree_root,
    )
    out_py = np.empty((1, 4, 2))
    _orca_kernel.py_func(*args, m, m, *tail, out_py)
    out_jit = compute_velocities(*args, OrcaParams(10.0, 3, 5.0, 5.0), DT, obstacles=prep)
    np.testing.assert_array_equal(out_py, out_jit)


def test_hand_computed_no_neighbours():
    # Alone (or max_neighbors = 0, no obstacles): the preferred velocity clipped to max speed.
    pos = np.array([[[0.0, 0.0], [0.5, 0.0]]])
    vel = np.zeros((1, 2, 2))
    pref = np.array([[[3.0, 4.0], [0.3, -0.4]]])
    out = compute_velocities(
        pos, vel, pref, np.full((1, 2), 0.3), np.ones((1, 2)), OrcaParams(10.0, 0, 5.0, 5.0), DT
    )
    np.testing.assert_allclose(out[0], [[0.6, 0.8], [0.3, -0.4]], atol=1e-15)


def test_hand_computed_head_on_pair():
    # Two equal agents 4 m apart walking head-on at 1 m/s, time horizon 5 s: the VO apex cone
    # is hit along its axis, u points sideways and each takes half.  RVO2's result is
    # symmetric: equal and opposite velocities, not faster than max speed, slower along x.
    pos = np.array([[[-2.0, 0.0], [2.0, 0.0]]])
    vel = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    out = compute_velocities(
        pos, vel, vel.copy(), np.full((1, 2), 0.5), np.ones((1, 2)), OrcaParams(10.0, 10, 5.0, 5.0), DT
    )[0]
    np.testing.assert_allclose(out[0], -out[1], atol=1e-12)
    assert np.linalg.norm(out[0]) <= 1.0 + 1e-12 and out[0, 0] < 1.0
    # Relative velocity 2 m/s vs cone: |w| is on the right leg (det(p, w) = 0 -> right leg).
    p, r = np.array([4.0, 0.0]), 1.0
    leg = np.sqrt(16.0 - r * r)
    d = -np.array([p[0] * leg + p[1] * r, -p[0] * r + p[1] * leg]) / 16.0
    rv = np.array([2.0, 0.0])
    u = (rv @ d) * d - rv
    point = np.array([1.0, 0.0]) + 0.5 * u
    # The new velocity lies on agent 0's ORCA line (it is the closest feasible point to pref).
    q = point - out[0]
    assert abs(d[0] * q[1] - d[1] * q[0]) < 1e-12


def test_compute_mask_returns_vel_and_does_not_change_others():
    rng = np.random.default_rng(7)
    scene = [a[None] for a in make_scene(rng, 12, 2.0)]
    params = OrcaParams(10.0, 11, 5.0, 5.0)
    full = compute_velocities(*scene, params, DT, obstacles=POLYGONS)
    cm = np.ones((1, 12), dtype=bool)
    cm[0, [1, 4, 9]] = False
    part = compute_velocities(*scene, params, DT, obstacles=POLYGONS, compute_mask=cm)
    np.testing.assert_array_equal(part[0, [1, 4, 9]], scene[1][0, [1, 4, 9]])
    np.testing.assert_array_equal(part[cm], full[cm])


def test_neighbor_mask_equals_removing_agents():
    rng = np.random.default_rng(8)
    pos, vel, pref, radius, max_speed = make_scene(rng, 15, 2.0)
    params = OrcaParams(10.0, 14, 5.0, 5.0)
    keep = np.ones(15, dtype=bool)
    keep[[0, 5, 6, 13]] = False
    nm = keep[None].copy()
    out = compute_velocities(
        pos[None],
        vel[None],
        pref[None],
        radius[None],
        max_speed[None],
        params,
        DT,
        obstacles=POLYGONS,
        neighbor_mask=nm,
    )[0]
    alone = compute_velocities(
        pos[keep][None],
        vel[keep][None],
        pref[keep][None],
        radius[keep][None],
        max_speed[keep][None],
        params,
        DT,
        obstacles=POLYGONS,
    )[0]
    np.testing.assert_array_equal(out[keep], alone)
    # An invisible agent still gets its own velocity computed (it sees the others).
    assert not np.allclose(out[~keep], vel[~keep])
    ref = pyrvo_step(
        pos[keep], vel[keep], pref[keep], radius[keep], max_speed[keep], params, POLYGONS
    )  # pyrvo is a dev dependency: no skip
    assert np.mean(np.linalg.norm(out[keep] - ref, axis=1) <= TOL) >= 0.9


def test_worlds_are_independent():
    rng = np.random.default_rng(9)
    worlds = [make_scene(rng, 10, s) for s in (1.0, 2.0, 3.0, 6.0)]
    batch = [np.stack([w[k] for w in worlds]) for k in range(5)]
    params = OrcaParams(10.0, 9, 5.0, 5.0)
    prep = prepare_obstacles(POLYGONS)
    cm = rng.random((4, 10)) < 0.8
    nm = rng.random((4, 10)) < 0.8
    out = compute_velocities(*batch, params, DT, obstacles=prep, compute_mask=cm, neighbor_mask=nm)
    for b, w in enumerate(worlds):
        single = compute_velocities(
            *(a[None] for a in w),
            params,
            DT,
            obstacles=prep,
            compute_mask=cm[b : b + 1],
            neighbor_mask=nm[b : b + 1],
        )
        np.testing.assert_array_equal(out[b], single[0])
    # Same answer from a polygon list and from the prepared object; deterministic.
    again = compute_velocities(*batch, params, DT, obstacles=POLYGONS, compute_mask=cm, neighbor_mask=nm)
    np.testing.assert_array_equal(out, again)


def test_max_neighbors_larger_than_n_and_small_shapes():
    rng = np.random.default_rng(10)
    scene = [a[None] for a in make_scene(rng, 6, 2.0)]
    a = compute_velocities(*scene, OrcaParams(10.0, 5, 5.0, 5.0), DT)
    b = compute_velocities(*scene, OrcaParams(10.0, 1000, 5.0, 5.0), DT)
    np.testing.assert_array_equal(a, b)
    one = compute_velocities(
        np.zeros((2, 1, 2)),
        np.zeros((2, 1, 2)),
        np.ones((2, 1, 2)),
        np.full((2, 1), 0.3),
        np.full((2, 1), 2.0),
    )
    np.testing.assert_array_equal(one, np.ones((2, 1, 2)))
    empty = compute_velocities(
        np.zeros((3, 0, 2)), np.zeros((3, 0, 2)), np.zeros((3, 0, 2)), np.zeros((3, 0)), np.zeros((3, 0))
    )
    assert empty.shape == (3, 0, 2) and empty.dtype == np.float64


def test_inputs_of_other_dtypes_and_layouts():
    rng = np.random.default_rng(11)
    pos, vel, pref, radius, max_speed = (a[None] for a in make_scene(rng, 8, 2.0))
    ref = compute_velocities(pos, vel, pref, radius, max_speed)
    out = compute_velocities(pos.astype(np.float32), np.asfortranarray(vel), pref.tolist(), radius, max_speed)
    np.testing.assert_array_equal(ref, out)


def _good():
    return {
        "pos": np.zeros((2, 3, 2)),
        "vel": np.zeros((2, 3, 2)),
        "pref_vel": np.zeros((2, 3, 2)),
        "radius": np.full((2, 3), 0.3),
        "max_speed": np.ones((2, 3)),
    }


@pytest.mark.parametrize(
    "name,value,match",
    [
        ("pos", np.zeros((3, 2)), "pos"),
        ("pos", np.zeros((2, 3, 3)), "pos"),
        ("vel", np.zeros((2, 4, 2)), "vel"),
        ("pref_vel", np.zeros((1, 3, 2)), "pref_vel"),
        ("radius", np.zeros((2, 4)), "radius"),
        ("max_speed", np.zeros(3), "max_speed"),
        ("pos", np.full((2, 3, 2), np.nan), "pos.*non-finite"),
        ("vel", np.full((2, 3, 2), np.inf), "vel.*non-finite"),
        ("pref_vel", np.full((2, 3, 2), np.nan), "pref_vel.*non-finite"),
        ("radius", np.full((2, 3), -0.1), "radius"),
        ("max_speed", np.full((2, 3), np.nan), "max_speed"),
        ("compute_mask", np.ones((2, 3)), "compute_mask.*bool"),
        ("compute_mask", np.ones((2, 2), dtype=bool), "compute_mask"),
        ("neighbor_mask", np.ones((3, 3), dtype=bool), "neighbor_mask"),
        ("dt", 0.0, "dt"),
        ("dt", float("nan"), "dt"),
        ("params", {"a": 1}, "params"),
        ("obstacles", [np.zeros((1, 2))], r"obstacles\[0\]"),
        ("obstacles", [BOX, np.array([[0, 0], [1, 0], [1, 0]])], r"obstacles\[1\].*zero-length"),
        ("obstacles", [np.array([[0, 0], [np.nan, 1]])], r"obstacles\[0\].*non-finite"),
        ("obstacles", BOX, "list"),
    ],
)
def test_validation_errors(name, value, match):
    kw = _good()
    kw[name] = value
    with pytest.raises(ValueError, match=match):
        compute_velocities(**kw)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"max_neighbors": -1}, "max_neighbors"),
        ({"max_neighbors": 2.5}, "max_neighbors"),
        ({"neighbor_dist": float("inf")}, "neighbor_dist"),
        ({"time_horizon": 0.0}, "time_horizon"),
        ({"time_horizon_obst": -1.0}, "time_horizon_obst"),
    ],
)
def test_params_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        OrcaParams(**kw)


def test_prepare_obstacles_object():
    prep = prepare_obstacles(POLYGONS)
    assert isinstance(prep, PreparedObstacles)
    assert prepare_obstacles(prep) is prep
    assert prep.is_convex.tolist()[:4] == [True] * 4
    # The L shape's inner corner (3, -1) is RVO2-non-convex; a two-vertex segment is convex.
    k = sum(len(p) for p in POLYGONS[:3]) + 3
    assert prep.point[k].tolist() == [3.0, -1.0] and not prep.is_convex[k]
    assert prep.is_convex[prep.n_input_vertices - 2 : prep.n_input_vertices].all()
    assert prepare_obstacles([]).tree_root == -1
