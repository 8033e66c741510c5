"""The three readings of R_p's difference (``reward.proxemic.difference``: state | pose | shaping)
through the world, against hand cases and the float64 reference, and the telescoping identities
of docs/rewards.md on recorded episodes; the C-against-distance curve of the docs."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from hand_worlds import place
from hand_worlds import world as one_human_world

from multiprox.config import ConfigError, load_config
from multiprox.env import VectorEnv
from multiprox.env.sensing import in_fov
from multiprox.env.world import World, proxemic_params
from multiprox.reward.proxemic import ProxemicParams, proxemic_cost, proxemic_cost_reference
from multiprox.reward.terms import (
    PROXEMIC_DIFFERENCES,
    SocialInputs,
    fov_mask,
    make_social_term,
    proxemic_reward_reference,
)

ROOT = Path(__file__).resolve().parent.parent
LAM = 15.0


def world(B=1, difference="state", **ov):
    return one_human_world(B, **{"reward.social": "proxemic", "reward.proxemic.difference": difference, **ov})


def cost_now(w):
    """C_t of every robot row (B*K,), recomputed with the kernel from the world's sensing."""
    sen = w.sensed
    B, K = w.B, w.K
    return proxemic_cost(
        sen.human_rel.reshape(B * K, w.H, 2), sen.human_detected.reshape(B * K, w.H), proxemic_params(w.cfg)
    ).reshape(B, K)


# ------------------------------------------------------------------------------- config, options
def test_difference_config_reaches_the_term_with_the_trainers_gamma():
    assert load_config(None).reward.proxemic.difference == "state"
    for d in PROXEMIC_DIFFERENCES:
        w = world(difference=d, **{"train.gamma": 0.9})
        assert w.social.difference == d and w.social.gamma == 0.9
    assert world(difference="shaping").social.gamma == load_config(None).train.gamma == 0.99
    with pytest.raises(ConfigError, match="reward.proxemic.difference must be 'state', 'pose' or 'shaping'"):
        load_config(None, {"reward.proxemic.difference": "previous"})
    # the carry: C_{t-1} for state / shaping, [C, x, y, heading] for pose
    assert world(B=2, difference="state").state.social_carry.shape == (2, 1)
    assert world(B=2, difference="shaping").state.social_carry.shape == (2, 1)
    assert world(B=2, difference="pose").state.social_carry.shape == (2, 1, 4)


def test_term_options_are_validated():
    with pytest.raises(ValueError, match="difference must be one of"):
        make_social_term("proxemic", difference="nope")
    for g in (None, 0.0, 1.5, True):
        with pytest.raises(ValueError, match="needs the discount gamma"):
            make_social_term("proxemic", difference="shaping", gamma=g)
    with pytest.raises(TypeError, match="takes no options"):
        make_social_term("distance", difference="pose")
    t = make_social_term("proxemic_anisotropic", difference="shaping", gamma=1.0)
    assert t.pays_terminal and not t.needs_pose and t.carry_shape == ()
    assert "difference='shaping', gamma=1.0" in repr(t)
    t = make_social_term("proxemic", difference="pose")
    assert t.needs_pose and not t.pays_terminal and t.carry_shape == (4,)
    inp = SocialInputs(
        np.ones((2, 1, 2)), np.zeros((2, 1, 2)), np.zeros((2, 2)), np.ones((2, 1)), np.ones((2, 1))
    )
    with pytest.raises(ValueError, match="needs SocialInputs.robot_pose"):
        t.init(inp)
    fields = (inp.human_rel_pos, inp.human_rel_vel, inp.robot_vel, inp.surface_dist, inp.detected)
    with pytest.raises(ValueError, match=r"robot_pose must have shape \(2, 3\)"):
        SocialInputs(*fields, robot_pose=np.zeros(3))
    with pytest.raises(ValueError, match=r"carry must have shape \(2, 4\)"):
        t(SocialInputs(*fields, robot_pose=np.zeros((2, 3))), np.zeros(2))


def test_fov_mask_is_the_worlds_detection_rule():
    rng = np.random.default_rng(0)
    rel = rng.uniform(-7, 7, (50, 15, 2))
    rel[0, :4] = [[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0], [-2.0, -0.0]]  # bearings 0, pi and degenerate
    sd = np.linalg.norm(rel, axis=-1) - 0.6
    sd[1, :3] = 5.0  # on the range border
    for deg in (360.0, 359.0, 240.0, 180.0, 90.0):
        a = math.radians(deg)
        np.testing.assert_array_equal(fov_mask(rel, sd, 5.0, a), in_fov(rel, sd, 5.0, a))


# ------------------------------------------------------------------------------- hand cases
# a robot facing world +y stands still at the origin; a human 1.2 m ahead walks straight at it
AHEAD = dict(
    robot_pos=[[0.0, 0.0]], robot_goal=[[5.0, 0.0]], human_pos=[[0.0, 1.2]], human_goal=[[0.0, -10.0]],
    theta=math.pi / 2,
)  # fmt: skip


@pytest.mark.parametrize("social", ["proxemic", "proxemic_anisotropic"])
def test_a_human_walking_into_a_standing_robot(social):
    """state penalises the human's approach, pose gives exactly 0, shaping -lam (gamma C_t - C_{t-1})."""
    got = {}
    for d in PROXEMIC_DIFFERENCES:
        w = world(difference=d, **{"reward.social": social})
        place(w, **AHEAD)
        c_prev = w.social.current_cost(w.state.social_carry)[0, 0]
        rs = []
        for _ in range(2):  # human at 0.95 m, then 0.70 m (surface 0.10): no collision yet
            res = w.step(np.zeros((1, 1, 2)))
            assert not res.terminated.any()
            c = w.social.current_cost(w.state.social_carry)[0, 0]
            rs.append((res.reward_terms["social"][0, 0], c, c_prev))
            c_prev = c
        got[d] = rs
    for (r_s, c, cp), (r_p, _, _), (r_sh, _, _) in zip(got["state"], got["pose"], got["shaping"]):
        assert r_s == -LAM * (c - cp) and abs(r_s) > 1e-3
        if social == "proxemic":  # (the anisotropic field also turns with the human's new velocity)
            assert c > cp and r_s < 0  # the human came closer: state penalises the robot
        assert r_p == 0.0
        assert r_sh == -LAM * (0.99 * c - cp)


def test_a_robot_walking_towards_a_standing_human():
    """Static humans: pose equals state (to rounding), both penalise; shaping = -lam (gamma C_t - C_{t-1})."""
    out = {}
    for d in PROXEMIC_DIFFERENCES:
        w = world(difference=d)
        place(w, robot_pos=[[0.0, 0.0]], robot_goal=[[8.0, 0.0]], human_pos=[[2.5, 0.0]],
              human_goal=[[2.5, 0.0]], theta=0.0)  # fmt: skip
        c0 = cost_now(w)[0, 0]
        res = w.step(np.array([[[1.0, 0.0]]]))
        np.testing.assert_array_equal(w.state.human_pos[0, 0], [2.5, 0.0])  # the human stands
        assert w.state.robot_pos[0, 0, 0] == 0.25
        out[d] = (res.reward_terms["social"][0, 0], cost_now(w)[0, 0], c0)
    r_s, c1, c0 = out["state"]
    assert c1 > c0 and r_s == -LAM * (c1 - c0) and r_s < -1e-3
    assert out["pose"][0] == pytest.approx(r_s, abs=1e-12)
    assert out["shaping"][0] == -LAM * (0.99 * c1 - c0)
    # the same against the float64 reference from world coordinates
    ref = {
        d: proxemic_reward_reference(
            d, [[0.0, 0.0, 0.0]], [[0.25, 0.0, 0.0]], [[[2.5, 0.0]]], [[[2.5, 0.0]]], [[0.6]], gamma=0.99
        )[0]  # fmt: skip
        for d in PROXEMIC_DIFFERENCES
    }
    for d in PROXEMIC_DIFFERENCES:
        assert out[d][0] == pytest.approx(ref[d], abs=1e-5)


def test_pose_takes_position_heading_and_detection_from_the_previous_pose():
    """A 120 deg aperture turning with the robot, static humans: C(pose_{t-1}, H_t) is C_{t-1}, so
    pose equals state only if the previous heading *and* the previous detection are used (the
    robot turns from +x to +y; one human leaves the FOV, one enters it)."""
    humans = [[3.0, -0.5], [0.5, 3.0], [2.0, 2.0]]  # bearings -9, 81, 45 deg; after the turn -104, 10, 49
    out = {}
    for d in ("state", "pose"):
        w = world(difference=d, **{"env.num_humans": 3, "env.sensing.fov_angle": 120.0})
        place(w, robot_pos=[[0.0, 0.0]], robot_goal=[[0.0, 8.0]], human_pos=[humans], human_goal=[humans],
              theta=0.0)  # fmt: skip
        det0 = w.sensed.human_detected[0, 0].copy()
        c0 = cost_now(w)[0, 0]
        res = w.step(np.array([[[0.0, 1.0]]]))  # heading frame: +y of the robot = world +y
        assert w.state.robot_theta[0, 0] == pytest.approx(math.pi / 2)
        out[d] = res.reward_terms["social"][0, 0]
        det1 = w.sensed.human_detected[0, 0]
    assert det0.tolist() == [True, False, True] and det1.tolist() == [False, True, True]
    assert abs(out["state"]) > 1e-2  # the case is not trivial
    assert out["pose"] == pytest.approx(out["state"], abs=1e-12)
    assert out["state"] == -LAM * (cost_now(w)[0, 0] - c0)


# ------------------------------------------------------------------------------- reference, resets
def _policy(w, rng, noise=0.6):
    obs = w.observations()
    goal = obs["ego"][..., 4:6].astype(np.float64)
    a = goal / np.maximum(np.linalg.norm(goal, axis=-1, keepdims=True), 1e-9)
    return a + rng.normal(0.0, noise, a.shape)


@pytest.mark.parametrize("social", ["proxemic", "proxemic_anisotropic"])
def test_every_reading_matches_the_reference_on_random_steps(social):
    """15 humans, two robots, a 240 deg FOV, turning robots: each step's social reward against
    proxemic_reward_reference from world coordinates (the shaping terminal refund included)."""
    for d in PROXEMIC_DIFFERENCES:
        w = world(B=2, difference=d, **{"reward.social": social, "env.num_humans": 15, "env.num_robots": 2,
                                        "env.sensing.fov_angle": 240.0, "train.gamma": 0.9})  # fmt: skip
        w.reset(seed=5)
        rng = np.random.default_rng(1)
        checked = 0
        for _ in range(6):
            s = w.state
            pose0 = np.concatenate([s.robot_pos, s.robot_theta[..., None]], -1).reshape(-1, 3)
            h0, v0 = s.human_pos.copy(), s.human_vel.copy()
            res = w.step(_policy(w, rng))
            s = w.state
            pose1 = np.concatenate([s.robot_pos, s.robot_theta[..., None]], -1).reshape(-1, 3)
            rep = lambda a, K=w.K: np.repeat(a, K, axis=0)  # noqa: E731  (per world -> per robot row)
            rs = (s.robot_radius[..., None] + s.human_radius[:, None, :]).reshape(-1, w.H)
            ref = proxemic_reward_reference(
                d, pose0, pose1, rep(h0), rep(s.human_pos), rs, proxemic_params(w.cfg), gamma=0.9,
                terminated=res.terminated.reshape(-1), vel_prev=rep(v0), vel=rep(s.human_vel),
                anisotropic=social == "proxemic_anisotropic",
            )  # fmt: skip
            rows = res.acting.reshape(-1) & (d == "shaping" or ~res.terminated.reshape(-1))
            got = res.reward_terms["social"].reshape(-1)
            np.testing.assert_allclose(got[rows], ref[rows], atol=1e-5, rtol=0)
            checked += rows.sum()
            if w.episode_done().any():
                break
        assert checked >= 8


@pytest.mark.parametrize("difference", ["pose", "shaping"])
def test_first_step_after_an_auto_reset_and_the_truncation_step(difference):
    env = VectorEnv(3, None, num_humans=15, social="proxemic", time_limit=4,
                    **{"reward.proxemic.difference": difference})  # fmt: skip
    env.reset(seed=2)
    w = env.world
    rng = np.random.default_rng(0)
    for t in range(4):
        c_before = w.social.current_cost(w.state.social_carry)[:, 0].copy()
        obs, rew, term, trunc, infos = env.step(_policy(w, rng, noise=0.0))
        if difference == "shaping" and t == 3:
            # the time-limit step: bootstrapped by the trainer, so -lam (gamma C_T - C_{T-1}), no refund
            c_T = infos["reward_terms"]["proxemic_cost"][:, 0]
            live = trunc[:, 0] & ~term[:, 0]
            assert live.any()
            np.testing.assert_array_equal(
                infos["reward_terms"]["social"][live, 0], -LAM * (0.99 * c_T[live] - c_before[live])
            )
    assert infos["world_done"].all()
    s, p = w.state, proxemic_params(w.cfg)
    c0 = cost_now(w)[:, 0]
    assert (c0 > 0).all()
    carry = s.social_carry[:, 0]
    if difference == "pose":  # [C_0, x_0, y_0, heading_0] of the new episode
        np.testing.assert_array_equal(carry[:, 0], c0)
        np.testing.assert_array_equal(carry[:, 1:3], s.robot_pos[:, 0])
        np.testing.assert_array_equal(carry[:, 3], s.robot_theta[:, 0])
    else:
        np.testing.assert_array_equal(carry, c0)
    pose0 = np.concatenate([s.robot_pos[:, 0], s.robot_theta[:, :1]], -1)
    h0 = s.human_pos.copy()
    obs, rew, term, trunc, infos = env.step(_policy(w, rng, noise=0.0))
    pose1 = np.concatenate([s.robot_pos[:, 0], s.robot_theta[:, :1]], -1)
    rs = s.robot_radius[:, :1] + s.human_radius
    ref = proxemic_reward_reference(difference, pose0, pose1, h0, s.human_pos, rs, p, gamma=0.99,
                                    terminated=term[:, 0])  # fmt: skip
    np.testing.assert_allclose(infos["reward_terms"]["social"][:, 0], ref, atol=1e-5, rtol=0)
    if difference == "shaping":
        np.testing.assert_array_equal(
            infos["reward_terms"]["social"][:, 0], -LAM * (0.99 * cost_now(w)[:, 0] - c0)
        )


def test_state_is_eq5_bit_for_bit_and_the_default():
    """``difference: state`` (explicit or default) pays exactly -lam (C_t - C_{t-1}) with both C
    from the kernel on the world's sensing (the formula of every earlier version), and 0 on
    terminating steps."""
    runs = []
    for ov in ({}, {"reward.proxemic.difference": "state"}):
        w = World(load_config(None, {"env.num_humans": 15, "env.num_robots": 2, "reward.social": "proxemic",
                                     "env.sensing.fov_angle": 240.0, **ov}), 3)  # fmt: skip
        w.reset(seed=11)
        rng = np.random.default_rng(4)
        rec = []
        c_prev = cost_now(w)
        for _ in range(30):
            res = w.step(_policy(w, rng))
            c = cost_now(w)
            live = res.acting & ~res.terminated
            expect = np.where(live, -LAM * (c - c_prev), 0.0)
            np.testing.assert_array_equal(res.reward_terms["social"], expect)
            c_prev = np.where(res.acting, c, c_prev)
            rec.append(res.reward)
            done = np.flatnonzero(w.episode_done())
            if done.size:
                w.reset_worlds(done)
                c_prev[done] = cost_now(w)[done]
        runs.append(np.array(rec))
    np.testing.assert_array_equal(runs[0], runs[1])


# ------------------------------------------------------------------------------- telescoping
def _record_episodes(difference, gamma, K, seed, n_steps=130):
    """Whole episodes of a 4-world, 15-human world under a noisy goal-seeking policy (two speeds):
    per robot episode the social rewards r_1..r_T, the costs C_0..C_T, and how it ended."""
    w = World(load_config(None, {"env.num_humans": 15, "env.num_robots": K, "reward.social": "proxemic",
                                 "reward.proxemic.difference": difference, "train.gamma": gamma,
                                 "env.time_limit": 60}), 4)  # fmt: skip
    w.reset(seed=seed)
    rng = np.random.default_rng(seed)
    speed = np.array([1.0, 1.0, 1.0, 0.3])[:, None, None]
    open_ = {(b, k): {"r": [], "C": [cost_now(w)[b, k]]} for b in range(4) for k in range(K)}
    done_eps, traj = [], []
    for _ in range(n_steps):
        res = w.step(speed * _policy(w, rng, noise=0.25))
        c = cost_now(w)
        traj.append(w.state.robot_pos.copy())
        for b, k in zip(*np.nonzero(res.acting)):
            ep = open_[(b, k)]
            ep["r"].append(res.reward_terms["social"][b, k])
            ep["C"].append(c[b, k])
            if res.terminated[b, k] or res.truncated[b, k]:
                ep["terminated"] = bool(res.terminated[b, k])
                ep["outcome"] = int(res.outcome[b, k])
                done_eps.append(ep)
        done = np.flatnonzero(w.episode_done())
        if done.size:
            w.reset_worlds(done)
            c0 = cost_now(w)
            for b in done:
                for k in range(K):
                    open_[(b, k)] = {"r": [], "C": [c0[b, k]]}
    return done_eps, np.array(traj)


def _discounted(r, gamma):
    return sum(gamma**t * x for t, x in enumerate(r))  # r_1 undiscounted: sum_t gamma^(t-1) r_t


def state_closed_form(C, terminated, gamma, lam=LAM):
    """docs/rewards.md: with L the last step that pays R_p (T - 1 when terminated at T, T when
    truncated), sum_t gamma^(t-1) r_t = lam [C_0 - gamma^(L-1) C_L - (1-gamma) sum_{t<L} gamma^(t-1) C_t]
    (0 when L = 0)."""
    T = len(C) - 1
    L = T - 1 if terminated else T
    if L == 0:
        return 0.0
    run = sum(gamma ** (t - 1) * C[t] for t in range(1, L))
    return lam * (C[0] - gamma ** (L - 1) * C[L] - (1 - gamma) * run)


def shaping_closed_form(C, terminated, gamma, lam=LAM):
    """sum_t gamma^(t-1) F_t = gamma^T Phi(s_T) - Phi(s_0), Phi = -lam C, Phi(terminal) = 0."""
    T = len(C) - 1
    return lam * C[0] if terminated else lam * (C[0] - gamma**T * C[T])


@pytest.mark.parametrize("gamma, K", [(0.99, 1), (0.9, 2)])
def test_discounted_rp_sum_telescopes_on_recorded_episodes(gamma, K):
    """The discounted R_p sum of every recorded episode equals the closed form (to float64
    rounding), for state and for exact shaping; the two readings differ per step by the running
    cost -(1-gamma) lam C_t and, on a terminating step, by the refund lam C_{T-1}."""
    eps = {}
    for d in ("state", "shaping"):
        eps[d], traj = _record_episodes(d, gamma, K, seed=7)
        eps[d + "_traj"] = traj
    np.testing.assert_array_equal(eps["state_traj"], eps["shaping_traj"])  # rewards do not steer
    # terminated (success or collision: no bootstrap, Phi(terminal) = 0) and truncated episodes
    assert {e["terminated"] for e in eps["state"]} == {True, False}
    assert len(eps["state"]) >= 8
    for e_st, e_sh in zip(eps["state"], eps["shaping"], strict=True):
        C, term = e_st["C"], e_st["terminated"]
        assert e_sh["C"] == C and e_sh["terminated"] == term
        g_st, g_sh = _discounted(e_st["r"], gamma), _discounted(e_sh["r"], gamma)
        assert g_st == pytest.approx(state_closed_form(C, term, gamma), abs=1e-11, rel=0)
        assert g_sh == pytest.approx(shaping_closed_form(C, term, gamma), abs=1e-11, rel=0)
        T = len(C) - 1
        for t in range(1, T + 1):
            if t == T and term:
                assert e_st["r"][t - 1] == 0.0 and e_sh["r"][t - 1] == LAM * C[T - 1]
            else:
                diff = e_st["r"][t - 1] - e_sh["r"][t - 1]
                assert diff == pytest.approx(-(1 - gamma) * LAM * C[t], abs=1e-12)


# ------------------------------------------------------------------------------- the C-distance curve
def _figure_script():
    spec = importlib.util.spec_from_file_location("make_rp_distance", ROOT / "docs/img/make_rp_distance.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_rp_cost_against_distance_curve():
    """lambda C for one human: 0.89 at contact, 0.87 at 0.4 m, 0.82 at 0.9 m, 0.61 at 2.4 m, 0.25 at
    4.4 m (surface distances, radii 0.3 + 0.3), the same at 45 deg, and 0 beyond detection."""
    mod = _figure_script()
    assert (ROOT / "docs/img/rp_cost_vs_distance.png").is_file()
    d = np.array(sorted(mod.QUOTED))
    quoted = np.array([mod.QUOTED[x] for x in d])
    ahead, side = mod.lam_cost(d, 0.0), mod.lam_cost(d, 45.0)
    np.testing.assert_allclose(ahead, quoted, atol=0.01)
    np.testing.assert_allclose(side, quoted, atol=0.01)
    xy = (d + 0.6)[:, None, None] * np.array([1.0, 0.0])
    np.testing.assert_allclose(
        ahead, LAM * proxemic_cost_reference(xy, np.ones((len(d), 1), bool)), atol=1e-5
    )
    assert np.all(np.diff(mod.lam_cost(np.linspace(0, 5, 51))) < 0)  # decreasing in distance
    assert mod.lam_cost(5.01)[0] == 0.0
    assert ProxemicParams().lam == LAM
