"""Baseline terms, base reward and the social-term registry."""

import math
import warnings

import numpy as np
import pytest

from multiprox.reward.base import base_reward
from multiprox.reward.baselines import distance_reward, velocity_reward
from multiprox.reward.proxemic import proxemic_cost
from multiprox.reward.terms import (
    SOCIAL_TERMS,
    DistanceParams,
    ProxemicParams,
    SocialInputs,
    VelocityParams,
    make_social_term,
)


def _inputs(pos, vel=None, rvel=None, radius=0.3, detected=None):
    pos = np.asarray(pos, dtype=float)
    M, H = pos.shape[:2]
    vel = np.zeros((M, H, 2)) if vel is None else np.asarray(vel, float)
    rvel = np.zeros((M, 2)) if rvel is None else np.asarray(rvel, float)
    sd = np.linalg.norm(pos, axis=-1) - 2 * radius
    det = np.ones((M, H), bool) if detected is None else detected
    return SocialInputs(pos, vel, rvel, sd, det)


# ----------------------------------------------------------------------------- base
def test_base_reward():
    r = base_reward(np.array([True, True, False, False]), np.array([True, False, True, False]),
                    np.array([5.0, 5.0, 5.0, 5.0]), np.array([4.0, 4.0, 4.0, 4.7]))  # fmt: skip
    np.testing.assert_allclose(r, [-10.0, -10.0, 10.0, 0.3])
    r = base_reward(np.array([False]), np.array([False]), np.array([2.0]), np.array([2.5]),
                    potential_weight=2.0)  # fmt: skip
    assert r[0] == pytest.approx(-1.0)
    with pytest.raises(ValueError):
        base_reward(np.array([False]), np.array([False, True]), np.zeros(1), np.zeros(1))


# ----------------------------------------------------------------------------- R_d
def test_distance_reward_hand_cases():
    d = np.array([[1.0, 0.1, 0.5], [0.3, 0.26, 2.0], [-0.05, 1.0, 1.0], [0.4, 0.3, 0.3]])
    r = distance_reward(d)
    # d_min: 0.1 -> 2.5 * (0.1 - 0.25) = -0.375; 0.26 -> 0; -0.05 -> -0.75; 0.3 -> 0
    np.testing.assert_allclose(r, [-0.375, 0.0, -0.75, 0.0])
    np.testing.assert_allclose(distance_reward(d, d_disc=0.5, k_d=1.0), [-0.4, -0.24, -0.55, -0.2])
    assert distance_reward(np.zeros((2, 0))).tolist() == [0.0, 0.0]


# ----------------------------------------------------------------------------- R_v
def test_velocity_reward_hand_cases():
    # robot moving +x at 1 m/s; human straight ahead, static, surface distance 0.6
    pos = np.array([[[1.2, 0.0]]])
    rv = np.array([[1.0, 0.0]])
    sd = np.array([[0.6]])
    r = velocity_reward(pos, np.zeros((1, 1, 2)), rv, sd)
    assert r[0] == pytest.approx(-0.5 * 1.0 * (1 - 0.6 / 1.2))  # -0.25
    # human coming towards the robot at 0.5 m/s: closing 1.5
    r = velocity_reward(pos, np.array([[[-0.5, 0.0]]]), rv, sd)
    assert r[0] == pytest.approx(-0.5 * 1.5 * 0.5)
    # moving away: no penalty; beyond d_p: no penalty
    assert velocity_reward(pos, np.array([[[2.0, 0.0]]]), rv, sd)[0] == 0.0
    assert velocity_reward(pos, np.zeros((1, 1, 2)), rv, np.array([[1.3]]))[0] == 0.0
    # diagonal human, two humans summed
    pos = np.array([[[1.0, 1.0], [0.0, -1.0]]])
    sd = np.array([[0.2, 0.4]])
    rv = np.array([[1.0, -1.0]])
    c1 = (1.0 * 1 + (-1.0) * 1) / math.sqrt(2)  # 0 -> no closing
    c2 = 1.0  # (1,-1).(0,-1) = 1
    expected = -0.5 * (max(c1, 0) * (1 - 0.2 / 1.2) + c2 * (1 - 0.4 / 1.2))
    r = velocity_reward(pos, np.zeros((1, 2, 2)), rv, sd)
    assert r[0] == pytest.approx(expected)
    # params
    r = velocity_reward(pos, np.zeros((1, 2, 2)), rv, sd, d_p=2.0, k_v=1.0)
    assert r[0] == pytest.approx(-(c2 * (1 - 0.4 / 2.0)))
    assert velocity_reward(np.zeros((3, 0, 2)), np.zeros((3, 0, 2)), np.zeros((3, 2)),
                           np.zeros((3, 0))).tolist() == [0.0] * 3  # fmt: skip
    # a human at the robot's centre has no direction
    assert velocity_reward(np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), rv[:, :], np.array([[-0.6]]))[0] == 0.0


# ----------------------------------------------------------------------------- registry
def test_registry_names_and_errors():
    assert set(SOCIAL_TERMS) == {"base", "distance", "velocity", "proxemic", "proxemic_anisotropic"}
    with pytest.raises(ValueError, match="unknown social term 'prox'"):
        make_social_term("prox")
    with pytest.raises(ValueError):
        make_social_term(None)
    with pytest.raises(TypeError):
        make_social_term("distance", VelocityParams())
    with pytest.raises(TypeError):
        make_social_term("base", DistanceParams())
    assert isinstance(make_social_term("distance").params, DistanceParams)
    assert isinstance(make_social_term("velocity").params, VelocityParams)
    assert make_social_term("proxemic").params == ProxemicParams()
    assert make_social_term("proxemic_anisotropic").params == ProxemicParams()
    assert make_social_term("base").params is None
    t = make_social_term("distance", DistanceParams(d_disc=0.5, k_d=1.0))
    assert t.params.d_disc == 0.5


def test_terms_match_the_functions():
    rng = np.random.default_rng(0)
    pos = rng.uniform(-3, 3, (5, 6, 2))
    vel = rng.normal(0, 1, (5, 6, 2))
    rv = rng.normal(0, 1, (5, 2))
    inp = _inputs(pos, vel, rv)
    for name, fn in [("distance", lambda i: distance_reward(i.surface_dist)),
                     ("velocity", lambda i: velocity_reward(i.human_rel_pos, i.human_rel_vel,
                                                            i.robot_vel, i.surface_dist))]:  # fmt: skip
        term = make_social_term(name)
        carry = term.init(inp)
        assert carry.tolist() == [0.0] * 5
        r, carry2 = term(inp, carry)
        np.testing.assert_allclose(r, fn(inp))
        assert carry2.tolist() == [0.0] * 5
    r, _ = make_social_term("base")(inp, np.zeros(5))
    assert r.tolist() == [0.0] * 5


def test_proxemic_temporal_difference():
    term = make_social_term("proxemic")
    p0 = np.array([[[2.0, 0.0], [0.0, 3.0]], [[4.0, 1.0], [1.0, 1.0]]])
    p1 = p0 * 0.8  # humans closer: cost up, reward negative
    det = np.array([[True, True], [True, False]])
    i0, i1 = _inputs(p0, detected=det), _inputs(p1, detected=det)
    c0 = term.init(i0)
    np.testing.assert_allclose(c0, proxemic_cost(p0, det))
    r, c1 = term(i1, c0)
    np.testing.assert_allclose(c1, proxemic_cost(p1, det))
    np.testing.assert_allclose(r, -15.0 * (c1 - c0))
    assert np.all(r < 0)
    # going back: the reward is the exact negative (telescoping)
    r_back, c2 = term(i0, c1)
    np.testing.assert_allclose(r_back, -r, atol=1e-15)
    np.testing.assert_allclose(c2, c0)
    # lam is the params' one; only detected humans count
    term2 = make_social_term("proxemic", ProxemicParams(lam=2.0))
    r2, _ = term2(i1, c0)
    np.testing.assert_allclose(r2, -2.0 * (c1 - c0))
    undetected = _inputs(p1, detected=np.zeros((2, 2), bool))
    assert term.init(undetected).tolist() == [0.0, 0.0]
    # the carry is not mutated
    c0_copy = c0.copy()
    term(i1, c0)
    np.testing.assert_array_equal(c0, c0_copy)


def test_proxemic_anisotropic_term_uses_velocities():
    pos = np.array([[[1.0, 0.0]]])
    still = _inputs(pos)
    moving = _inputs(pos, vel=np.array([[[-1.5, 0.0]]]))  # walking towards the robot
    iso = make_social_term("proxemic").init(moving)
    an_still = make_social_term("proxemic_anisotropic").init(still)
    an_moving = make_social_term("proxemic_anisotropic").init(moving)
    assert an_still[0] == pytest.approx(iso[0], abs=1e-15)
    assert an_moving[0] > iso[0]  # the stretched front covers the robot's side


def test_inputs_validation():
    inp = _inputs(np.zeros((3, 2, 2)))
    assert inp.n_rows == 3 and inp.n_humans == 2 and inp.detected.dtype == bool
    with pytest.raises(ValueError):
        SocialInputs(np.zeros((3, 2, 2)), np.zeros((3, 2, 2)), np.zeros((3, 2)),
                     np.zeros((3, 3)), np.ones((3, 2), bool))  # fmt: skip
    with pytest.raises(ValueError):
        make_social_term("proxemic")(inp, np.zeros(2))
    # zero humans
    empty = _inputs(np.zeros((2, 0, 2)))
    for name in SOCIAL_TERMS:
        term = make_social_term(name)
        r, _c = term(empty, term.init(empty))
        assert r.tolist() == [0.0, 0.0]


def test_reward_package_is_a_leaf():
    import ast
    import pathlib

    import multiprox.reward as pkg

    for f in pathlib.Path(pkg.__file__).parent.glob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                mod = node.module or ""
                assert "env" not in mod.split("."), f"{f.name} imports {mod}"
            if isinstance(node, ast.Import):
                for a in node.names:
                    assert not a.name.startswith("multiprox.env"), f"{f.name} imports {a.name}"


def test_params_validation_bounds():
    # boundaries that are allowed: zero distances / weights where the docs say ">= 0"
    assert DistanceParams(d_disc=0.0, k_d=0.0) == DistanceParams(0.0, 0.0)
    assert DistanceParams(k_d=0.5).k_d == 0.5
    assert VelocityParams(d_p=0.5, k_v=0.0) == VelocityParams(0.5, 0.0)
    for kw, msg in [
        ({"d_disc": -0.1}, "d_disc must be >= 0"),
        ({"d_disc": math.inf}, "d_disc must be >= 0"),
        ({"k_d": -1.0}, "k_d must be >= 0"),
        ({"k_d": math.inf}, "k_d must be >= 0"),
    ]:
        with pytest.raises(ValueError, match=msg):
            DistanceParams(**kw)
    for kw, msg in [
        ({"d_p": 0.0}, "d_p must be > 0"),
        ({"d_p": math.inf}, "d_p must be > 0"),
        ({"k_v": -1.0}, "k_v must be >= 0"),
        ({"k_v": math.inf}, "k_v must be >= 0"),
    ]:
        with pytest.raises(ValueError, match=msg):
            VelocityParams(**kw)


def test_baseline_shape_validation_names_the_argument():
    z3, z2 = np.zeros((2, 3, 2)), np.zeros((2, 3))
    with pytest.raises(ValueError, match="surface_dist must have shape"):
        distance_reward(np.zeros(3))
    with pytest.raises(ValueError, match="human_rel_pos and human_rel_vel must have shape"):
        velocity_reward(z3, np.zeros((2, 4, 2)), np.zeros((2, 2)), z2)  # vel differs from pos
    with pytest.raises(ValueError, match="human_rel_pos and human_rel_vel must have shape"):
        velocity_reward(z2, z2, np.zeros((2, 2)), z2)  # pos is (M, 2)
    for bad in (np.zeros((2, 2)), np.zeros((2, 3, 3))):  # (M, 2), (M, H, 3)
        with pytest.raises(ValueError, match="human_rel_pos and human_rel_vel must have shape"):
            velocity_reward(bad, bad, np.zeros((2, 2)), bad[..., 0])
    with pytest.raises(ValueError, match="robot_vel must be"):
        velocity_reward(z3, z3, np.zeros((2, 3)), z2)  # robot_vel wrong only
    with pytest.raises(ValueError, match="robot_vel must be"):
        velocity_reward(z3, z3, np.zeros((2, 2)), np.zeros((2, 4)))  # surface_dist wrong only


def test_baselines_compute_in_float64():
    # float32 inputs (exactly representable values) give the float64 result of the same values
    d = np.array([[0.125, 2.0], [0.5, 1.0]], dtype=np.float32)
    r = distance_reward(d)
    assert r.dtype == np.float64
    np.testing.assert_array_equal(r, [2.5 * (0.125 - 0.25), 0.0])
    rng = np.random.default_rng(3)
    q = lambda *s: (np.round(rng.uniform(-2, 2, s) * 64) / 64).astype(np.float32)  # noqa: E731
    pos, vel, rv = q(4, 5, 2), q(4, 5, 2), q(4, 2)
    sd = (np.round(rng.uniform(0, 1.5, (4, 5)) * 64) / 64).astype(np.float32)
    r32 = velocity_reward(pos, vel, rv, sd)
    r64 = velocity_reward(*(a.astype(np.float64) for a in (pos, vel, rv, sd)))
    assert r32.dtype == np.float64 and np.any(r64 != 0.0)
    np.testing.assert_allclose(r32, r64, rtol=1e-15, atol=0)


def test_velocity_reward_human_at_centre_in_a_batch():
    # rows whose human sits exactly at the robot centre contribute 0 whatever the robot does,
    # next to rows that do get a penalty (the direction there must not be left undefined)
    pos = np.zeros((8, 2, 2))
    pos[:, 1] = [0.9, 0.0]
    ang = np.arange(8) * np.pi / 4
    rv = np.stack([np.cos(ang), np.sin(ang)], -1)
    sd = np.tile([[-0.6, 0.3]], (8, 1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy warns when a masked ufunc leaves cells unset
        r = velocity_reward(pos[:, :1], np.zeros((8, 1, 2)), rv, sd[:, :1])
    np.testing.assert_array_equal(r, np.zeros(8))
    r = velocity_reward(pos, np.zeros((8, 2, 2)), rv, sd)
    np.testing.assert_allclose(r, -0.5 * np.maximum(np.cos(ang), 0) * 0.75, atol=1e-15)


def test_baseline_terms_see_undetected_humans_and_use_their_params():
    # R_d and R_v use ground truth: a human outside the FOV still counts; the params' slopes are used
    pos = np.array([[[0.7, 0.0], [0.0, 1.0]]])  # surface distances 0.1 and 0.4
    inp = _inputs(pos, rvel=np.array([[0.0, 1.0]]), detected=np.array([[False, True]]))
    d = make_social_term("distance", DistanceParams(d_disc=0.5, k_d=4.0))
    r, _ = d(inp, np.zeros(1))
    assert r[0] == pytest.approx(4.0 * (0.1 - 0.5))
    v = make_social_term("velocity", VelocityParams(d_p=0.8, k_v=3.0))
    r, _ = v(inp, np.zeros(1))
    assert r[0] == pytest.approx(-3.0 * 1.0 * (1 - 0.4 / 0.8))
    assert repr(d) == "DistanceTerm(name='distance', params=DistanceParams(d_disc=0.5, k_d=4.0))"


def test_proxemic_term_uses_its_params():
    # a half-aperture FOV (the robot's front) ignores the human behind; the term must build
    # the cost with its own params, not the defaults
    params = ProxemicParams(fov_range=3.0, fov_angle=math.pi, resolution=0.2)
    pos = np.array([[[1.0, 0.3], [-1.0, 0.0]]])
    inp = _inputs(pos)
    c = make_social_term("proxemic", params).init(inp)
    np.testing.assert_allclose(c, proxemic_cost(pos, np.ones((1, 2), bool), params))
    assert c[0] < 0.999 * proxemic_cost(pos, np.ones((1, 2), bool), ProxemicParams(fov_range=3.0))[0]


def test_inputs_and_carry_are_cast_and_errors_name_the_field():
    # plain lists / ints are stored as the documented float64 / bool arrays
    inp = SocialInputs([[[1, 0], [0, 2]]], [[[0, 1], [1, 0]]], [[1, 0]], [[0, 1]], [[1, 0]])
    for name, dt in (
        ("human_rel_pos", np.float64),
        ("human_rel_vel", np.float64),
        ("robot_vel", np.float64),
        ("surface_dist", np.float64),
        ("detected", np.bool_),
    ):
        assert isinstance(getattr(inp, name), np.ndarray) and getattr(inp, name).dtype == dt, name
    assert inp.n_rows == 1 and inp.n_humans == 2
    z = np.zeros((2, 3, 2))
    with pytest.raises(ValueError, match=r"human_rel_pos must have shape \(M, H, 2\)"):
        SocialInputs(np.zeros((2, 3, 3)), np.zeros((2, 3, 3)), np.zeros((2, 2)), np.zeros((2, 3)),
                     np.ones((2, 3), bool))  # fmt: skip
    with pytest.raises(ValueError, match=r"surface_dist must have shape \(2, 3\)"):
        SocialInputs(z, z, np.zeros((2, 2)), np.zeros((2, 4)), np.ones((2, 3), bool))
    # an integer carry comes back as float64; a wrong one is named
    for name in ("distance", "proxemic"):
        _r, c = make_social_term(name)(_inputs(np.ones((2, 1, 2))), np.zeros(2, dtype=np.int64))
        assert c.dtype == np.float64, name
    with pytest.raises(ValueError, match=r"carry must have shape \(2,\)"):
        make_social_term("base")(_inputs(np.ones((2, 1, 2))), np.zeros(3))


def test_registry_error_messages():
    with pytest.raises(ValueError, match="known: base, distance, proxemic, proxemic_anisotropic, velocity"):
        make_social_term("nope")
    with pytest.raises(TypeError, match="social term 'base' takes no params"):
        make_social_term("base", DistanceParams())
    with pytest.raises(TypeError, match="social term 'distance' needs DistanceParams, got VelocityParams"):
        make_social_term("distance", VelocityParams())
    with pytest.raises(ValueError, match=r"must all have shape \(M,\)"):
        base_reward(np.array([False]), np.array([False, True]), np.zeros(1), np.zeros(1))
